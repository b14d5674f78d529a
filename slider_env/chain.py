"""A chain's state and the stateful Python handle on the compiled kernels.

``ChainState`` is what an experimenter could write down between half-cycles: every slider at
rest, its positions, and theta. ``Chain`` owns one state plus the workspaces of its solver and
advances it by half-cycles; ``simulate.py`` (long runs) and the Gymnasium environments are built
on it. No Python work happens inside a half-cycle.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .params import ChainParams, validate_two_amp
from .physics import layout as L
from .physics.driving import half_cycle, rearrange, run_half_cycles
from .physics.forces import max_abs_rest_force
from .physics.modes import build_tables

#: Maximal amplitude of the seeded perturbation of the spring lengths of the initial chain.
INITIAL_PERTURBATION = 0.05


class RearrangementError(RuntimeError):
    """A half-cycle could not be completed; carries the chain's state when it stopped.

    Attributes: status (a code of ``physics.layout``), state (``ChainState``, positions where
    the solver stopped), velocities and sliding (direction of each slider, 0 at rest), target.
    """

    def __init__(self, status, state, velocities, sliding, target, params):
        self.status = int(status)
        self.state = state
        self.velocities = velocities
        self.sliding = sliding
        self.target = target
        self.params = params
        msg = L.STATUS_MESSAGES.get(self.status, f"status {self.status}")
        n_sl = int(np.count_nonzero(sliding))
        super().__init__(
            f"half-cycle to theta={target!r} failed: {msg} (theta={state.theta!r}, "
            f"{n_sl} slider(s) still sliding; solver={params.solver!r}, "
            f"max_rearrangement_time={params.max_rearrangement_time!r}, "
            f"max_rearrangements={params.max_rearrangements!r})"
        )


@dataclass
class ChainState:
    """A chain at rest: displacements u_n = x_n - n l0 - offset, and the dilation theta."""

    u: np.ndarray
    theta: float = 0.0
    offset: float = 0.0

    def positions(self, l0: float) -> np.ndarray:
        """x_n = n l0 + u_n + offset."""
        return np.arange(self.u.size) * l0 + self.u + self.offset

    def copy(self) -> "ChainState":
        return ChainState(self.u.copy(), float(self.theta), float(self.offset))

    @classmethod
    def from_positions(cls, x, theta: float, l0: float) -> "ChainState":
        x = np.asarray(x, dtype=np.float64)
        off = float(x[0]) if x.size else 0.0
        return cls(x - off - np.arange(x.size) * l0, float(theta), off)

    def to_dict(self) -> dict:
        return {"u": self.u.copy(), "theta": float(self.theta), "offset": float(self.offset)}

    @classmethod
    def from_dict(cls, d) -> "ChainState":
        return cls(np.array(d["u"], dtype=np.float64), float(d["theta"]), float(d.get("offset", 0.0)))


def initial_state(params: ChainParams, seed=None) -> ChainState:
    """A uniform chain at rest (theta = 0) with seeded spring-length perturbations.

    Spring i gets length l0 + delta_i, delta_i ~ U(-eps, eps) with
    eps = min(0.05, (mu_s cos a - sin a) / 4), so |F_n| <= sin a + 2 eps < mu_s cos a: at rest.
    """
    rng = np.random.default_rng(seed)
    eps = min(INITIAL_PERTURBATION, 0.25 * (params.static_threshold - params.sin_alpha))
    delta = rng.uniform(-eps, eps, size=params.n_sliders - 1)
    u = np.concatenate(([0.0], np.cumsum(delta)))
    return ChainState(u, 0.0, 0.0)


def kernel_params(params: ChainParams) -> np.ndarray:
    phys = np.zeros(L.PH_SIZE)
    phys[L.PH_SIN] = params.sin_alpha
    phys[L.PH_MUS] = params.static_threshold
    phys[L.PH_MUD] = params.dynamic_friction
    phys[L.PH_L0] = params.l0
    phys[L.PH_DT] = params.dt
    phys[L.PH_TMAX] = params.max_rearrangement_time
    phys[L.PH_MAXREARR] = params.max_rearrangements
    phys[L.PH_QUASI] = 1.0 if params.quasistatic else 0.0
    phys[L.PH_SOLVER] = L.SOLVER_IDS[params.solver]
    return phys


_TABLES: dict[int, tuple] = {}


def mode_tables(params: ChainParams) -> tuple:
    """Eigen-decomposition tables for the exact solver (cached per N; tiny dummies otherwise)."""
    if params.solver != "exact" or params.quasistatic:
        return (np.zeros(1), np.zeros(1), np.zeros((3, 1), np.int64), np.zeros((3, 1), np.int64))
    n = params.n_sliders
    if n not in _TABLES:
        _TABLES[n] = build_tables(n)
    return _TABLES[n]


#: Largest |offset| + max |u_n| a state may have: positions x_n = n l0 + u_n + offset and the
#: centre of mass x_g are then resolved to ulp(2^33) = 2^-20 < 1e-6, so creep, displacements and
#: jumps computed from x_g are good to ~1e-6 (beyond, at 1e17, a displacement of 8.24 reads as
#: 16). The simulator's own runs stay far below it (1e6 half-cycles creep by < 1e8).
POSITION_MAX = 2.0 ** 33

_EPS = float(np.finfo(np.float64).eps)


def rest_force_tolerance(u, params: ChainParams) -> float:
    """How far above mu_s cos(alpha) a state the simulator left at rest can have |F_n| (rounding).

    A slider comes to rest with |F_n| <= mu_s cos(alpha) in exact arithmetic; in floating point
    its force is what rounding left of F_n = sin a + (u_{n+1} - u_n) - (u_n - u_{n-1}) (and
    sin a +- (u_1 - u_0 - l0 theta) at the ends). The dynamic solvers stop a slider only when
    this very expression, evaluated by ``forces.net_force``, is at most the threshold; the
    quasi-static solver (mu_s = mu_d) instead keeps sliding sliders *exactly* at threshold while
    moving them, so their final force carries the rounding of those moves. Per half-cycle a
    slider's displacement is updated at most N + 1 times (once per join), each update rounding by
    <= eps/2 W (W bounds |u_n| along the way) plus eps times its increment (<= 2 l0 N: a block
    slider moves by at most l0 N per unit of theta and |delta theta| < 2); theta's rounding moves
    the end forces by <= eps/2 l0 per update; F_n weighs three displacements by 1, 2, 1; the
    final evaluation adds <= 3 eps (W + l0). All of that is below

        tol = 4 (N + 2) eps (W + 3 l0 N),   W = max|u_n| + 4 (max u - min u) + 1024 + 2 l0 N,

    where W also covers the displacements of earlier half-cycles (the kernels keep |mean u| below
    max(1024, 4 spread) by exact recentring) and eps = 2^-52. For the paper's chain (N = 30,
    l0 = 1000) tol ~ 4e-9, i.e. 7e-9 of mu_s cos(alpha); the largest excesses measured over
    thousands of quasi-static states are 1e-3 (N = 30) to 0.1 (N = 256, l0 = 100) of tol
    (``tests/test_integrity.py`` checks both sides). The plain
    "few ulps of the largest term" bound is not enough: measured excesses reach 600-5000 ulps of
    max|u_n| at mu_s = mu_d (N = 30-256).
    """
    u = np.asarray(u, dtype=np.float64)
    N, l0 = params.n_sliders, params.l0
    spread = float(u.max() - u.min()) if u.size else 0.0
    W = float(np.max(np.abs(u))) + 4.0 * spread + 1024.0 + 2.0 * l0 * N
    return 4.0 * (N + 2) * _EPS * (W + 3.0 * l0 * N)


def validate_state(state: ChainState, params: ChainParams, name: str = "state") -> ChainState:
    """Check shape, finiteness, |offset| + max|u_n| <= ``POSITION_MAX`` and that every slider is
    at rest: max_n |F_n| <= mu_s cos(alpha) + ``rest_force_tolerance`` (the rounding bound of
    states the simulator produces; anything further above the threshold is refused)."""
    if not isinstance(state, ChainState):
        raise ValueError(f"{name} must be a ChainState, got {type(state).__name__}")
    u = np.asarray(state.u)
    if u.dtype == object or not (np.issubdtype(u.dtype, np.floating) or np.issubdtype(u.dtype, np.integer)):
        raise ValueError(f"{name}.u must be an array of real numbers, got dtype {u.dtype}")
    if u.shape != (params.n_sliders,):
        raise ValueError(f"{name}.u must have shape ({params.n_sliders},), got {u.shape}")
    u = u.astype(np.float64)
    try:
        theta, offset = float(state.theta), float(state.offset)
    except (TypeError, ValueError):
        raise ValueError(f"{name}.theta and {name}.offset must be real numbers") from None
    if not np.all(np.isfinite(u)) or not math.isfinite(theta) or not math.isfinite(offset):
        raise ValueError(f"{name} must hold finite values only")
    if not (-1.0 < theta < 1.0):
        raise ValueError(f"{name}.theta must satisfy -1 < theta < 1, got {theta!r}")
    reach = abs(offset) + float(np.max(np.abs(u)))
    if reach > POSITION_MAX:
        raise ValueError(
            f"{name} is too far from the origin: |offset| + max|u_n| = {reach:.6g} exceeds "
            f"2^33 = {POSITION_MAX:.6g}, beyond which positions and displacements lose precision "
            "(resolution > 1e-6); shift the state (e.g. offset = 0: the dynamics does not depend "
            "on it)")
    fmax = max_abs_rest_force(np.ascontiguousarray(u), params.sin_alpha, params.l0 * theta)
    tol = rest_force_tolerance(u, params)
    if not fmax <= params.static_threshold + tol:
        raise ValueError(
            f"{name} is not at rest: max |F_n| = {fmax:.12g} exceeds mu_s cos(alpha) = "
            f"{params.static_threshold:.12g} by {fmax - params.static_threshold:.3g} (more than "
            f"the rounding tolerance {tol:.3g})"
        )
    return ChainState(np.array(u, dtype=np.float64), theta, offset)


class Chain:
    """One chain advancing by half-cycles with the solver of ``params``.

    >>> chain = Chain(ChainParams(), seed=1)
    >>> rec = chain.half_cycle(+0.0037)      # a dilation to theta = +A
    >>> float(rec["jump"]) > -1e9
    True
    """

    def __init__(self, params: ChainParams | None = None, state: ChainState | None = None, seed=None):
        self.params = params if params is not None else ChainParams()
        n = self.params.n_sliders
        self._phys = kernel_params(self.params)
        self._tables = mode_tables(self.params)
        self._wf = np.zeros((L.WF_SIZE, n))
        self._wi = np.zeros((L.WI_SIZE, n), dtype=np.int64)
        exact = self.params.solver == "exact" and not self.params.quasistatic
        self._wq = np.zeros((n, n) if exact else (1, 1))
        self._sc = np.zeros(L.SC_SIZE)
        self._rec = np.zeros(L.R_SIZE)
        self._stopped: str | None = None
        self.set_state(state if state is not None else initial_state(self.params, seed), validate=state is not None)

    # ------------------------------------------------------------------ state
    def set_state(self, state: ChainState, validate: bool = True) -> None:
        if validate:
            state = validate_state(state, self.params)
        self._u = np.array(state.u, dtype=np.float64)
        self._sc[L.SC_THETA] = state.theta
        self._sc[L.SC_OFFSET] = state.offset
        self._wf[:] = 0.0
        self._wi[:] = 0
        self._stopped = None

    def set_params(self, params: ChainParams) -> None:
        """Swap the physical parameters (l0, alpha, friction) of this chain, keeping its
        workspaces: the state is left as it is (set it next, e.g. with ``set_state``).

        ``params`` must have this chain's N and solver and be quasi-static (mu_s == mu_d) exactly
        when the current ones are, since those fix the workspaces and mode tables; else
        ``ValueError``. Used by the randomised environments, whose chain changes its physics at
        every reset.
        """
        if not isinstance(params, ChainParams):
            raise ValueError(f"params must be a ChainParams, got {type(params).__name__}")
        old = self.params
        if (params.n_sliders, params.solver, params.quasistatic) != (old.n_sliders, old.solver, old.quasistatic):
            raise ValueError(
                "set_params keeps the workspaces: n_sliders, solver and quasistatic must not change "
                f"(have {(old.n_sliders, old.solver, old.quasistatic)}, got "
                f"{(params.n_sliders, params.solver, params.quasistatic)})")
        self.params = params
        self._phys = kernel_params(params)

    @property
    def state(self) -> ChainState:
        return ChainState(self._u.copy(), float(self._sc[L.SC_THETA]), float(self._sc[L.SC_OFFSET]))

    @property
    def theta(self) -> float:
        return float(self._sc[L.SC_THETA])

    @property
    def u_view(self) -> np.ndarray:
        """The displacements u themselves, without a copy (``state`` copies them, ~3 us): read
        only, and changed in place by the next half-cycle."""
        return self._u

    @property
    def xg(self) -> float:
        n = self.params.n_sliders
        return float(self._sc[L.SC_OFFSET] + self._u.mean() + 0.5 * self.params.l0 * (n - 1))

    def springs(self) -> np.ndarray:
        """Spring lengths l_i = x_{i+1} - x_i."""
        return self.params.l0 + np.diff(self._u)

    def tensions(self) -> np.ndarray:
        """T_i = l_i - l0 (1 + theta)."""
        return np.diff(self._u) - self.params.l0 * self.theta

    # ------------------------------------------------------------------ dynamics
    def _raise(self, status, target):
        st = self._wi[L.WI_ST].copy()
        err = RearrangementError(status, self.state, self._wf[L.WF_V].copy(), st, target, self.params)
        self._stopped = str(err)
        raise err

    def _check_running(self):
        if self._stopped is not None:
            raise RuntimeError("the chain stopped in the middle of a rearrangement (a "
                               "RearrangementError was raised: " + self._stopped + "); its state "
                               "is not at rest: call set_state() with a state at rest before "
                               "going on")

    def half_cycle(self, target: float) -> dict:
        """Drive theta to ``target`` (one half-cycle); returns its record as a dict of floats."""
        self._check_running()
        target = float(target)
        if not math.isfinite(target) or not (-1.0 < target < 1.0):
            raise ValueError(f"target theta must be finite with -1 < target < 1, got {target!r}")
        status = half_cycle(self._u, self._sc, target, self._phys, self._wf, self._wi, self._wq,
                            *self._tables, self._rec)
        if status != L.OK:
            self._raise(status, target)
        return {k: float(self._rec[i]) for i, k in enumerate(L.RECORD_FIELDS)}

    def rearrange(self, sliding, velocities) -> dict:
        """Solve one rearrangement at the current theta from the given motion.

        ``sliding[n]`` is -1 (sliding up), 0 (at rest) or +1 (down), ``velocities[n]`` the
        velocity (0 where at rest). Returns the counters of the rearrangement (dissipation,
        starts, stops, reversals, slide_time, ...) as a dict; the state is updated in place.
        """
        self._check_running()
        n = self.params.n_sliders
        sl = np.asarray(sliding, dtype=np.int64)
        vel = np.asarray(velocities, dtype=np.float64)
        if sl.shape != (n,) or vel.shape != (n,):
            raise ValueError(f"sliding and velocities must have shape ({n},)")
        if not np.all(np.isin(sl, (-1, 0, 1))):
            raise ValueError("sliding entries must be -1, 0 or +1")
        if not np.all(np.isfinite(vel)) or np.any(vel[sl == 0] != 0.0) or np.any(vel * sl < 0):
            raise ValueError("velocities must be finite, 0 at rest and of the sign of sliding")
        if self.params.quasistatic:
            raise ValueError("mu_s == mu_d has no rearrangement dynamics (quasi-static limit)")
        self._wf[:] = 0.0
        self._wi[:] = 0
        self._wi[L.WI_ST] = sl
        self._wf[L.WF_V] = vel
        self._rec[:] = 0.0
        status = rearrange(self._u, self._wf, self._wi, self._wq, self.params.l0 * self.theta,
                           self._phys, *self._tables, self._rec)
        if status != L.OK:
            self._raise(status, self.theta)
        return {k: float(self._rec[i]) for i, k in enumerate(L.RECORD_FIELDS)}

    def run(self, targets, record_springs: bool = True, rec=None, springs=None):
        """Run one half-cycle per entry of ``targets`` in a single compiled call.

        Returns (rec [n, R_SIZE], springs [n, N-1] or an empty array).
        """
        self._check_running()
        targets = np.ascontiguousarray(targets, dtype=np.float64)
        n = targets.size
        if n and (not np.all(np.isfinite(targets)) or np.any(np.abs(targets) >= 1.0)):
            raise ValueError("targets must be finite with -1 < target < 1")
        if rec is None:
            rec = np.zeros((n, L.R_SIZE))
        if springs is None:
            springs = np.zeros((n, self.params.n_sliders - 1) if record_springs else (0, 1))
        status, done = run_half_cycles(self._u, self._sc, targets, self._phys, self._wf, self._wi,
                                       self._wq, *self._tables, rec, springs, bool(record_springs))
        if status != L.OK:
            self._raise(status, float(targets[done]))
        return rec, springs


def fixed_amplitude_targets(two_amp: float, n: int, first_sign: float = 1.0) -> np.ndarray:
    """Targets +A, -A, +A, ... (first_sign=+1) of the paper's fixed-amplitude protocol."""
    a = 0.5 * validate_two_amp(two_amp)
    signs = np.where(np.arange(n) % 2 == 0, first_sign, -first_sign)
    return a * signs


_COMPILE_SECONDS: dict[str, float] = {}


def warm_up(params: ChainParams | None = None) -> float:
    """Compile (or load from numba's cache) the kernels for ``params``; returns the seconds spent.

    The first call in a process pays compilation (or cache loading); later calls return 0.
    """
    params = params or ChainParams()
    key = "quasi" if params.quasistatic else params.solver
    if key in _COMPILE_SECONDS:
        return 0.0
    t0 = time.perf_counter()
    small = ChainParams(n_sliders=4, l0=10.0, mu_s=params.mu_s, mu_d=params.mu_d,
                        tan_alpha=min(params.tan_alpha, 0.5 * params.mu_d), solver=params.solver,
                        dt=max(params.dt, 1e-2))
    Chain(small, seed=0).run(fixed_amplitude_targets(0.5, 2))
    dt = time.perf_counter() - t0
    _COMPILE_SECONDS[key] = dt
    return dt
