"""Identify the hidden context from the chain's own response, then plan on the simulator.

``IdentifyingPlanner`` is a model-based agent of the full observation whose model is the known
physics (the simulator) with unknown parameters: it never reads the true context or state, only
the observations its own actions produce (a test feeds its observations to a copy bound to
another episode and gets the same actions). Each episode:

1. **Probe.** From the start it swings a small ``probe`` 2A (default ``PROBE`` = 5e-4, heat
   2.5e-4, far below every context's 2A* >= 3.7e-3): the chain does not creep, but a few
   sliders at each end slip and stick again, and every spring tension changes.
2. **Identify** (``ContextFit``). A half-cycle from a state at rest is a deterministic function
   of the state, the dilation and the context (tan_alpha, l0, mu_s - mu_d; mu_d is the space's
   fixed value). The state before it is known from the observation up to the context: the
   tensions give u_{n+1} - u_n = T_n + l0 theta (the offset drops out of every force). The fit
   minimises, over the context, the residuals between the simulated and the observed tensions
   (each divided by its observation bound b_n) and jump of every half-cycle seen so far:

   * l0 in closed form: where neither slider of a spring slipped, its tension moved by exactly
     -l0 (theta' - theta), so l0 = median_n (T_n - T'_n) / (theta' - theta);
   * each half-cycle alone: a 61 x 61 grid over the envelope's (tan_alpha, mu_s - mu_d) at that
     l0, then ``scipy.optimize.least_squares`` over (tan_alpha, l0, gap) from the grid's best
     points until one fits within ``fit_tol`` (1e-5 of the bounds); if none does, once more on a
     grid three times as fine;
   * a candidate is accepted when it explains every half-cycle seen (a second probe checks the
     first), else refined on all of them; the least residual wins.

   The true context's residual is the float32 rounding of the observation; the residual surface
   is piecewise smooth with small basins (slips switch on and off), hence the many starts
   (measurements by probe size: the design notes). If no slider slipped (a chain settled by a contraction, then dilated), the data give l0 and
   an inequality only: the next probe is twice as large (up to ``max_probes`` probes).
3. **Plan.** ``SimulatorPlanner``'s one- and two-swing search, run on a private copy of the env
   whose state is the reconstruction above under the identified context (positions from the
   tensions, theta and the displacement from their entries: float32 rounding, ~1e-7 relative).
   After every half-cycle it replans from the new observation with the same context, so a swing
   that the reconstruction got wrong (large swings amplify a 1e-7 error of the state: near the
   onset the chain moves in bursts) is corrected by the next one. A correction is dear (the
   next half-cycle starts from theta = -A: it costs A + A'), so a plan's landing swing is made
   robust (``robust``, default ``ROBUST`` = 4): the smallest of 25 swings over [a, 1.1 a] that
   lands from the reconstruction and from ``robust`` copies of it with the observation's
   rounding redrawn (tensions by ~6e-8 of themselves, l0 by ~1e-7), else the planner's a.

Two stops bound what a wrong model can cost: if the reconstruction is not at rest under the
estimate (a slider's force above mu_s cos(alpha) by more than 1e-6 of it) the estimate is taken
to be wrong and it swings 2A = 0 from then on (the estimates it stops on are wrong fits that
explain the probes, far beyond the observation's rounding: the results page); and once ``heat_cap``
(30e-3, about four landing swings) is spent it does the same. Both are failures that cost little heat, instead of 200 swings on a wrong model.

With ``rest_check`` (spec ``identify-rest``) a fit must also keep every observed state at rest
(``ContextFit.rest_excess`` <= ``REST_TOL``, as the physics does: every half-cycle ends at rest).
A small probe slips few sliders, so a wrong context can explain its response to the rounding; the
rest of the chain's inequality max_n |F_n| <= mu_s cos(alpha) excludes some of those. A state that
contradicts the estimate later (after a swing) joins that set and the context is fitted again,
instead of the stop (at most ``max_refits`` times an episode, each a grid search; then the stop,
for good).

This is not a learned agent: it is the system-identification baseline a control engineer would
write first, and it says what an observation-only policy can reach. Its cost is compute (the
grids and the planner's ~10^3 simulated half-cycles per episode; measured on the results page).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from slider_env.chain import Chain, ChainState, RearrangementError
from slider_env.envs.context import Context
from slider_env.params import ChainParams
from slider_env.physics.forces import max_abs_rest_force

from .planner import SimulatorPlanner
from .policy import BaselinePolicy, ObservationDecoder
from .probe_policies import PROBE, check_probe

__all__ = ["ContextFit", "IdentifyingPlanner", "PROBE", "ROBUST"]

#: The perturbed copies of the reconstruction a landing swing must land from
#: (the values the v1 tables were measured with).
ROBUST = 4


def positions(T: np.ndarray, l0: float, theta: float) -> np.ndarray:
    """[N] slider positions of a chain with tensions T [N - 1] at ``theta`` under stiffness l0, up to
    their offset (which drops out of every force): u_0 = 0, u_{n+1} - u_n = T_n + l0 theta."""
    return np.concatenate(([0.0], np.cumsum(T + l0 * theta)))


#: How far beyond mu_s cos(alpha) (relative) a fit with ``rest_check`` may put an observed slider's
#: force: the reconstruction's float32 rounding is ~1e-7 of it; the wrong fits measured, >= 1e-3.
REST_TOL = 1e-5


class ContextFit:
    """Least-squares identification of (tan_alpha, l0, mu_s - mu_d) from observed half-cycles.

    ``add(T, theta, T', theta', jump')`` records one half-cycle from rest (tensions T [N - 1]
    at theta) to rest (T' at theta', centre-of-mass jump'); ``fit()`` returns (context,
    residual): the largest |simulated - observed| over the recorded half-cycles, tensions
    divided by ``bounds``, jump by ``jump_scale``.
    """

    #: how much finer the second grid of a half-cycle that the first did not fit is
    DENSER = 3

    def __init__(self, space, bounds: np.ndarray, jump_scale: float, grid: int = 61, starts: int = 40,
                 fit_tol: float = 1e-5, rest_check: bool = False):
        env = space.envelope
        if not isinstance(rest_check, bool):
            raise ValueError(f"rest_check must be a bool, got {rest_check!r}")
        md = env["mu_d"]
        if md[0] != md[1]:
            raise ValueError(f"ContextFit identifies tan_alpha, l0 and mu_s - mu_d: mu_d_range must be fixed, got {md}")
        if not (isinstance(grid, int) and grid >= 2):
            raise ValueError(f"grid must be an integer >= 2, got {grid!r}")
        if not (isinstance(starts, int) and starts >= 1):
            raise ValueError(f"starts must be an integer >= 1, got {starts!r}")
        if not (math.isfinite(fit_tol) and fit_tol > 0):
            raise ValueError(f"fit_tol must be > 0, got {fit_tol!r}")
        self.mu_d = float(md[0])
        self.n = int(space.n_sliders)
        self.box = (env["tan_alpha"], env["l0"], env["friction_gap"])
        self.bounds = np.asarray(bounds, dtype=np.float64)
        self.jump_scale = float(jump_scale)
        self.grid, self.starts, self.fit_tol = grid, starts, float(fit_tol)
        self.rest_check = rest_check
        #: observed states (T, theta) besides the half-cycles' own that a fit must keep at rest
        self.rest: list[tuple] = []
        self.data: list[tuple] = []
        self.n_sims = 0
        #: whether the data distinguish contexts beyond l0 (None before the first ``fit``)
        self.informative = None
        self._cands: list = []
        self._chain = None
        self._x = None

    # ------------------------------------------------------------------ model
    def _params(self, x):
        t, l0, gap = float(x[0]), float(x[1]), float(x[2])
        return ChainParams(n_sliders=self.n, l0=l0, tan_alpha=t, mu_s=self.mu_d + gap, mu_d=self.mu_d)

    def simulate(self, x, T, theta, theta_new):
        """(T' [N - 1], jump) of one half-cycle to ``theta_new`` from tensions T at ``theta``
        under the context x = (tan_alpha, l0, gap); None if the simulator refuses it."""
        p = self._params(x)
        if self._chain is None:
            self._chain = Chain(p)
        else:
            self._chain.set_params(p)
        c = self._chain
        u = positions(T, p.l0, theta)
        c.set_state(ChainState(u, float(theta), 0.0), validate=False)
        self.n_sims += 1
        try:
            rec = c.half_cycle(float(theta_new))
        except RearrangementError:
            return None
        return c.tensions(), rec["jump"]

    def _residuals(self, x, data) -> np.ndarray:
        out = []
        for T, th, T1, th1, j1 in data:
            r = self.simulate(x, T, th, th1)
            if r is None:
                return np.full(len(data) * self.n, 1.0)
            out.append((r[0] - T1) / self.bounds)
            out.append([(r[1] - j1) / self.jump_scale])
        return np.concatenate(out)

    def rest_excess(self, x) -> float:
        """max over the observed states (every half-cycle's start and end, and ``rest``) of
        (max_n |F_n| - mu_s cos(alpha)) / (mu_s cos(alpha)) under x: <= ``REST_TOL`` when x keeps
        every observed chain at rest, as the physics does (every half-cycle ends at rest)."""
        t, l0, mu_s = float(x[0]), float(x[1]), self.mu_d + float(x[2])
        cos = 1.0 / math.sqrt(1.0 + t * t)
        states = [(T, th) for T, th, _, _, _ in self.data] + [(T1, th1) for _, _, T1, th1, _ in self.data] + self.rest
        worst = -math.inf
        for T, th in states:
            f = max_abs_rest_force(positions(T, l0, th), t * cos, l0 * th)
            worst = max(worst, (f - mu_s * cos) / (mu_s * cos))
        return worst

    def _ok(self, r: float, x) -> bool:
        """A fit within ``fit_tol`` that (with ``rest_check``) keeps every observed state at rest."""
        return r <= self.fit_tol and (not self.rest_check or self.rest_excess(x) <= REST_TOL)

    def add_rest(self, T, theta) -> None:
        """Record an observed state at rest that the next ``fit`` must keep at rest (``rest_check``);
        the candidates are searched again."""
        self.rest.append((np.asarray(T, dtype=np.float64), float(theta)))
        self._cands, self._x = [], None

    # ------------------------------------------------------------------ data and fit
    def add(self, T, theta, T_new, theta_new, jump_new) -> None:
        self.data.append((np.asarray(T, dtype=np.float64), float(theta), np.asarray(T_new, dtype=np.float64),
                          float(theta_new), float(jump_new)))

    def l0_estimate(self, k: int) -> float:
        """The median over springs of (T - T') / (theta' - theta) of half-cycle k (exact for the
        springs whose two sliders did not slip), clipped to the envelope."""
        T, th, T1, th1, _ = self.data[k]
        lo, hi = self.box[1]
        return float(np.clip(np.median((T - T1) / (th1 - th)), lo, hi))

    def slipped(self, k: int) -> bool:
        """Whether a slider moved in half-cycle k: a tension that did not shift by the common
        -l0 (theta' - theta), or a jump (beyond ``fit_tol``, in the residuals' units)."""
        T, th, T1, th1, j1 = self.data[k]
        shift = (T1 - T) + self.l0_estimate(k) * (th1 - th)
        return bool(np.max(np.abs(shift) / self.bounds) > self.fit_tol or abs(j1) / self.jump_scale > self.fit_tol)

    def _solve(self, x0, data):
        """(residual on ``data``, x): least squares from x0 unless x0 already fits."""
        from scipy.optimize import least_squares

        lo, hi = self._lo_hi()
        x0 = np.clip(x0, lo, hi)
        r0 = float(np.max(np.abs(self._residuals(x0, data))))
        if r0 <= self.fit_tol:
            return r0, x0
        try:
            sol = least_squares(lambda x: self._residuals(x, data), x0, bounds=(lo, hi),
                                x_scale=np.array([0.01, 1.0, 0.01]), diff_step=1e-7, max_nfev=60)
        except ValueError:
            return r0, x0
        r = float(np.max(np.abs(self._residuals(sol.x, data))))
        return (r, sol.x) if r < r0 else (r0, x0)

    def _lo_hi(self):
        return np.array([b[0] for b in self.box]), np.array([b[1] for b in self.box])

    def _alone(self, k: int, dense: int = 1):
        """(informative, [candidates x]) for half-cycle k alone: the grid's points over (tan_alpha,
        gap) at its l0 estimate, best first, each refined by least squares until one fits; if
        none does, once more on a grid ``DENSER`` times as fine."""
        lo, hi = self._lo_hi()
        l0 = self.l0_estimate(k)
        one = self.data[k:k + 1]
        if not self.slipped(k):  # only l0 and an inequality: every context that keeps it still
            x = 0.5 * (lo + hi)
            x[1] = l0
            return False, [x]
        grid = []
        n = (self.grid - 1) * dense + 1
        for t in np.linspace(lo[0], hi[0], n):
            for g in np.linspace(lo[2], hi[2], n):
                x = np.array([t, l0, g])
                grid.append((float(np.max(np.abs(self._residuals(x, one)))), x))
        grid.sort(key=lambda r: r[0])
        out = []
        for _, x0 in grid[:self.starts]:
            r, x = self._solve(x0, one)
            out.append((r, x))
            if self._ok(r, x):
                break
        out.sort(key=lambda rx: (not self._ok(*rx), rx[0]))
        if not self._ok(*out[0]) and dense == 1:
            return True, self._alone(k, self.DENSER)[1] + [x for _, x in out]
        return True, [x for _, x in out]

    def fit(self):
        """(Context, residual) that best explain every recorded half-cycle.

        Each half-cycle is searched alone (``_alone``, once); a candidate from any of them is
        accepted when it explains all of them within ``fit_tol`` (a second half-cycle thus
        checks a fit of the first, which alone can be fitted within the tolerance by a wrong
        context when few sliders slipped), else refined by least squares on all; the least
        residual wins. ``informative``: whether any half-cycle distinguishes contexts beyond l0.
        """
        if not self.data:
            raise ValueError("ContextFit.fit needs at least one recorded half-cycle (add)")
        while len(self._cands) < len(self.data):
            self._cands.append(self._alone(len(self._cands)))
        self.informative = any(inf for inf, _ in self._cands)
        if self.rest_check:  # every candidate of every half-cycle that keeps the observed states at rest
            order = [x for inf, xs in reversed(self._cands) if inf for x in xs if self.rest_excess(x) <= REST_TOL]
            order += [x for inf, xs in reversed(self._cands) for x in xs[:1]]
        else:
            order = [x for inf, xs in reversed(self._cands) if inf for x in xs[:1]]
            order += [x for inf, xs in reversed(self._cands) if not inf for x in xs[:1]]
        if self._x is not None:
            order.insert(0, self._x)
        best = None
        for x0 in order:
            r, x = self._solve(x0, self.data)
            key = (not self._ok(r, x), r)
            if best is None or key < best[0]:
                best = (key, r, x)
            if self._ok(r, x):
                break
        _, r, x = best
        self._x = x
        return Context(float(x[0]), float(x[1]), self.mu_d + float(x[2]), self.mu_d), r


class IdentifyingPlanner(BaselinePolicy):
    """Probe, identify the context (``ContextFit``), plan on the simulator (module docstring).

    ``bind(env)`` gives it a private copy of the env's configuration to plan on (its own
    episode is replaced before every plan by the reconstruction from the observation: nothing of
    the true state or context is read). Full view of a varying context only.
    """

    name = "identify"

    def __init__(self, two_amp_max: float = 0.03, probe: float = PROBE, scan: int = 40, fine: int = 24,
                 grid: int = 61, starts: int = 40, fit_tol: float = 1e-5, max_probes: int = 4,
                 margin: float = 0.0, heat_cap: float = 0.03, robust: int = ROBUST, robust_span: float = 0.1,
                 rest_check: bool = False, max_refits: int = 2):
        super().__init__(two_amp_max)
        if not (isinstance(max_refits, int) and max_refits >= 0):
            raise ValueError(f"max_refits must be an integer >= 0, got {max_refits!r}")
        self.max_refits = max_refits
        if not (isinstance(max_probes, int) and max_probes >= 1):
            raise ValueError(f"max_probes must be an integer >= 1, got {max_probes!r}")
        self.max_probes = max_probes
        if not (math.isfinite(heat_cap) and heat_cap > 0):
            raise ValueError(f"heat_cap must be a finite number > 0, got {heat_cap!r}")
        self.heat_cap = float(heat_cap)
        if not (isinstance(robust, int) and robust >= 0):
            raise ValueError(f"robust must be an integer >= 0 (perturbed models), got {robust!r}")
        if not (math.isfinite(robust_span) and robust_span > 0):
            raise ValueError(f"robust_span must be a finite number > 0, got {robust_span!r}")
        self.robust, self.robust_span = robust, float(robust_span)
        self.probe = check_probe(probe, two_amp_max)
        self.planner = SimulatorPlanner(two_amp_max, scan=scan, fine=fine, margin=margin)
        self.fit_kw = {"grid": int(grid), "starts": int(starts), "fit_tol": float(fit_tol), "rest_check": rest_check}
        self.dec = self.fit = None
        self.residuals: list[float] = []

    def bind(self, env) -> "IdentifyingPlanner":
        u = env.unwrapped
        self.dec = ObservationDecoder.from_env(env)
        if self.dec.layout["tensions"] is None or not u.space.varies:
            raise ValueError("IdentifyingPlanner reads the tensions of a varying context: it needs "
                             "observation='full' and context='random'")
        self.space = u.space
        self.planner.bind(env)  # its private copy of the env (and the margin's check against delta)
        self.planner.env = None  # it plans from snapshots only, never from the bound env's state
        model = self.planner.sim
        model.reset(options={"bank": "train", "index": 0})  # a template episode, replaced before use
        self.template = model.get_state()
        self.two_amp_max = self.planner.two_amp_max
        return self

    def _model_state(self, ctx: Context, T: np.ndarray, theta: float, x: float, jump: float) -> dict:
        """The planner's snapshot of a chain at rest with tensions T at ``theta``, displacement x
        and last jump under the context ``ctx``: u from u_{n+1} - u_n = T_n + l0 theta, centred."""
        u = positions(T, ctx.l0, theta)
        u -= u.mean()
        snap = copy.deepcopy(self.template)
        snap.update(context=ctx, u=u, theta=theta, offset=0.0, _x=x, _xg0=0.5 * ctx.l0 * (u.size - 1) - x,
                    _jump=jump, _steps=self._steps, _heat_total=self._heat, _p0=u.copy())
        return snap

    def _snapshot(self, ctx: Context, obs: np.ndarray) -> dict | None:
        """The reconstruction of the observed chain under ``ctx`` (``_model_state``), or None when
        ``ctx`` says it is not at rest (module docstring)."""
        d = self.dec
        o = obs[None]
        T, th = d.tensions(o)[0], float(d.theta(o)[0])
        snap = self._model_state(ctx, T, th, float(d.displacement(o)[0]), float(d.jump(o)[0]))
        cos = 1.0 / math.sqrt(1.0 + ctx.tan_alpha ** 2)
        fmax = max_abs_rest_force(snap["u"], ctx.tan_alpha * cos, ctx.l0 * th)
        if fmax > ctx.mu_s * cos:  # a slider above the threshold: rounding (at rest means mu_s cos >= |F|)
            if fmax > ctx.mu_s * cos * (1.0 + 1e-6):  # or a wrong estimate: no model to plan on
                return None
            snap["context"] = Context(ctx.tan_alpha, ctx.l0, fmax / cos * (1.0 + 1e-12), ctx.mu_d)
        return snap

    def two_amps(self, obs, state, episode_start):
        if obs.shape[0] != 1:
            raise ValueError("IdentifyingPlanner acts in one episode at a time: obs must be a single observation")
        if self.dec is None:
            raise ValueError("IdentifyingPlanner is not bound to an env: call bind(env) first")
        d = self.dec
        start = episode_start is None or bool(np.asarray(episode_start).reshape(-1)[0])
        if start:
            self.fit = ContextFit(self.space, d.bounds, d.target_distance, **self.fit_kw)
            self._steps, self._heat, self._prev = 0, 0.0, obs[0]
            self.residuals, self.context, self.inconsistent, self.refits = [], None, 0, 0
            return np.array([self.probe]), state
        p, q = self._prev[None], obs[0][None]
        self._heat += abs(float(d.theta(q)[0] - d.theta(p)[0]))
        self._steps += 1
        self._prev = obs[0]
        if self._heat >= self.heat_cap:  # the model has not been right: stop spending (2A = 0)
            return np.array([0.0]), state
        if self.context is None:  # probing: fit every probe seen so far
            self.fit.add(d.tensions(p)[0], d.theta(p)[0], d.tensions(q)[0], d.theta(q)[0], d.jump(q)[0])
            ctx, r = self.fit.fit()
            self.residuals.append(r)
            k = len(self.fit.data)
            if (r > self.fit.fit_tol or not self.fit.informative) and k < self.max_probes:
                # nothing slipped yet: each probe twice the last; else the same probe again
                return np.array([self.probe * (2.0 ** k if not self.fit.informative else 1.0)]), state
            self.context = ctx
        snap = self._snapshot(self.context, obs[0])
        if snap is None and self.fit.rest_check:
            if self.inconsistent or self.refits >= self.max_refits:  # stopped: no more fits (each costs a grid)
                self.inconsistent += 1
                return np.array([0.0]), state
            # the estimate is wrong: fit again, keeping this state at rest too
            self.refits += 1
            self.fit.add_rest(d.tensions(q)[0], d.theta(q)[0])
            self.context, r = self.fit.fit()
            self.residuals.append(r)
            snap = self._snapshot(self.context, obs[0])
        if snap is None:  # the estimate says the observed chain is not at rest: it is wrong, stop
            self.inconsistent += 1
            return np.array([0.0]), state
        _, plan, _ = self.planner.plan(snap)
        a = plan[0]
        if self.robust and len(plan) == 1:
            a = self._robust_swing(snap, a)
        return np.array([a]), state

    def _perturbed(self, snap: dict) -> list[dict]:
        """``robust`` copies of the reconstruction with the observation's own rounding redrawn:
        each tension moved by ~6e-8 of itself (float32) and l0 by ~1e-7 of itself (the fit's
        precision), from fixed seeds; copies not at rest under the estimate are left out."""
        ctx, u = snap["context"], snap["u"]
        T = np.diff(u) - ctx.l0 * snap["theta"]
        out = []
        for k in range(self.robust):
            rng = np.random.default_rng([k, self._steps])
            l0 = ctx.l0 * (1.0 + 1e-7 * rng.standard_normal())
            T2 = T * (1.0 + 6e-8 * rng.standard_normal(T.size))
            s = self._model_state(Context(ctx.tan_alpha, l0, ctx.mu_s, ctx.mu_d), T2, snap["theta"], snap["_x"],
                                  snap["_jump"])
            try:
                self.planner.sim.set_state(s)
            except ValueError:
                continue
            out.append(s)
        return out

    def _robust_swing(self, snap: dict, a: float) -> float:
        """The smallest of 25 swings over [a, (1 + ``robust_span``) a] that lands in the window
        from the reconstruction and from every perturbed copy of it (``_perturbed``); else a."""
        models = [snap] + self._perturbed(snap)
        for c in np.linspace(a, min(a * (1.0 + self.robust_span), self.two_amp_max), 25):
            if all(self.planner.step_from(m, float(c))[4] for m in models):
                return float(c)
        return a
