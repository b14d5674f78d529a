"""Observation builders of the slider-chain environments (batched; the single env uses K = 1).

The builder takes the chains' displacements U [K, N] (x_n = n l0 + U[:, n] + offset), theta [K],
the last jump [K], the displacement since reset x [K] and the history of the last H jumps
hist [K, H] (newest last), and writes float32 rows with small numba kernels (a row costs ~1 us,
a NumPy version ~50 us, which mattered next to a cheap half-cycle). The single env and the native
vector env call the same compiled row function, and only exactly rounded IEEE operations are
used (no transcendental functions, no fast-math), so their observations are bit-identical.

Full view (``observation="full"``), dim = (N - 1) + 4::

    [0, N-1)   T_i / b_i, the spring tensions T_i = x_{i+1} - x_i - l0 (1 + theta) (the
               episode's own l0) over bounds b_i that hold for every context of the env's
               context space (below), clipped to [-1, 1]
    N-1        theta / A_max                       (A_max = two_amp_max / 2)
    N          phase: +1 if the next half-cycle dilates (theta <= 0), -1 if it contracts
    N+1        softsign(jump / D)                  (last centre-of-mass jump; 0 after reset)
    N+2        softsign(p)                         (unjam: p = x / D, the displacement so far;
                                                    position: p = (D - x) / D, the distance left
                                                    to the window's centre)

Partial view (``observation="partial"``: what an experimenter sees), dim = H + 3::

    [0, H)     softsign(jump_{t-H+1..t} / D)      (the last H centre-of-mass jumps, oldest first;
                                                    zeros before the first half-cycle)
    H          theta / A_max
    H+1        phase
    H+2        softsign(p)

with softsign(y) = y / (1 + |y|) and D the task's target distance. With a visible context
(``context_obs=True``) the five context features (``context.ContextSpace.features``) follow
either view, within the space's ``feature_bounds``.

Bounds (the Box provably contains every observation):

* Tensions. With every slider at rest, |F_n| <= mu_s cos(alpha) =: m for all n, where
  F_0 = s + T_0, F_n = s + T_n - T_{n-1}, F_{N-1} = s - T_{N-2} and s = sin(alpha). Summing from
  the top, T_i = sum_{n<=i} (F_n - s), so -(i+1)(m + s) <= T_i <= (i+1)(m - s); summing from the
  bottom, T_i = sum_{n>i} (s - F_n), so -(N-1-i)(m - s) <= T_i <= (N-1-i)(m + s). Hence
  |T_i| <= b_i := max(min((i+1)(m - s), (N-1-i)(m + s)), min((i+1)(m + s), (N-1-i)(m - s))),
  and b_i > 0 because tan(alpha) < mu_d <= mu_s (``context.tension_bounds``). The bounds the
  builder divides by are the context space's (``tension_bounds()``): a one-point space's own
  b_i, or for a box the maximum of b_i over its envelope (``context``), so that the
  normalisation never depends on a hidden context. Every observation is taken with the chain at
  rest (after reset and after each half-cycle), so |T_i / b_i| <= 1 up to the solver's at-rest
  tolerance (relative ~1e-12); the clip to [-1, 1] absorbs only that rounding.
* theta. A validated state has |theta| < 1, and after the first half-cycle |theta| = A <= A_max;
  so |theta / A_max| < 1 / A_max always (the bound of that entry), and <= 1 after the first
  step (only a reset from a given state with |theta| > A_max exceeds 1). Rounding to float32 is
  monotone, so the rounded value stays within float32(1 / A_max).
* phase is +-1; softsign maps every finite y into [-1, 1] (in floating point too: fl(1 + |y|)
  >= |y| and 1 is representable). Jumps and displacements are finite (a non-finite position
  raises ``RearrangementError`` in the kernel).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from numba import njit

from .context import FEATURE_NAMES, tension_bounds

OBSERVATION_MODES = ("full", "partial")
__all__ = ["ObservationBuilder", "OBSERVATION_MODES", "softsign", "tension_bounds"]


def softsign(y):
    """y / (1 + |y|): (-inf, inf) -> (-1, 1), odd, slope 1 at 0."""
    return y / (1.0 + np.abs(y))


@njit(cache=True)
def full_row(u, theta, jump, x, inv_b, l0, a_max, scale, p_off, p_sgn, out):
    """One full-view row (float32 ``out``) from the displacements u [N] of a chain at rest."""
    n = u.size
    l0th = l0 * theta
    for i in range(n - 1):
        r = ((u[i + 1] - u[i]) - l0th) * inv_b[i]
        if r > 1.0:
            r = 1.0
        elif r < -1.0:
            r = -1.0
        out[i] = r
    out[n - 1] = theta / a_max
    out[n] = 1.0 if theta <= 0.0 else -1.0
    y = jump / scale
    out[n + 1] = y / (1.0 + abs(y))
    y = (p_off + p_sgn * x) / scale
    out[n + 2] = y / (1.0 + abs(y))


@njit(cache=True)
def partial_row(hist, theta, x, a_max, scale, p_off, p_sgn, out):
    """One partial-view row from the jump history hist [H] (newest last)."""
    h = hist.size
    for j in range(h):
        y = hist[j] / scale
        out[j] = y / (1.0 + abs(y))
    out[h] = theta / a_max
    out[h + 1] = 1.0 if theta <= 0.0 else -1.0
    y = (p_off + p_sgn * x) / scale
    out[h + 2] = y / (1.0 + abs(y))


@njit(cache=True)
def full_rows(U, theta, jump, x, inv_b, L0, a_max, scale, p_off, p_sgn, out):
    """``full_row`` for K chains with per-chain l0 (``out`` [K, >= N + 3])."""
    n = U.shape[1]
    for k in range(U.shape[0]):
        full_row(U[k], theta[k], jump[k], x[k], inv_b, L0[k], a_max, scale, p_off, p_sgn, out[k, :n + 3])


@njit(cache=True)
def partial_rows(hist, theta, x, a_max, scale, p_off, p_sgn, out):
    h = hist.shape[1]
    for k in range(hist.shape[0]):
        partial_row(hist[k], theta[k], x[k], a_max, scale, p_off, p_sgn, out[k, :h + 3])


class ObservationBuilder:
    """Builds observation rows (``build`` for K chains, ``build_one`` for one); ``space`` is the
    single-env Box. Both call the same compiled row functions, so they agree bit for bit.

    Args: ``mode`` ("full" | "partial"), ``n_sliders``, ``task`` (for D and the progress
    feature), ``two_amp_max``, ``history`` (H, partial view), ``bounds`` (the tension bounds
    b_i, [N - 1]: ``space.tension_bounds()``), ``features`` (None, or the (low, high) float32
    bounds of the context features appended to every row: a visible context).

    ``layout`` names the entries: "tensions", "history", "features" (slices, or None),
    "theta", "phase", "jump" (None in the partial view: the newest history entry), "progress".
    """

    def __init__(self, mode: str, n_sliders: int, task, two_amp_max: float, history: int = 8,
                 bounds=None, features=None):
        if mode not in OBSERVATION_MODES:
            raise ValueError(f"observation must be one of {OBSERVATION_MODES}, got {mode!r}")
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) or not (1 <= history <= 1024):
            raise ValueError(f"history must be an integer with 1 <= history <= 1024, got {history!r}")
        self.mode = mode
        self.history = int(history)
        self.n = int(n_sliders)
        self.task = task
        self.scale = float(task.target_distance)
        # progress p = (p_off + p_sgn * x) / D: x / D (unjam) or (D - x) / D (position)
        self.p_off, self.p_sgn = task.progress_affine()
        self.a_max = 0.5 * float(two_amp_max)
        self.bounds = np.asarray(bounds, dtype=np.float64)
        if self.bounds.shape != (self.n - 1,):
            raise ValueError(f"bounds must have shape ({self.n - 1},), got {self.bounds.shape}")
        self.inv_bounds = 1.0 / self.bounds
        th = np.float32(1.0 / self.a_max)
        if mode == "full":
            m = self.n - 1
            self.base_dim = m + 4
            self.i_theta = m
            labels = [f"T{i}/b{i}" for i in range(m)] + ["theta/A_max", "phase", "jump", "progress"]
            layout = {"tensions": slice(0, m), "history": None, "theta": m, "phase": m + 1, "jump": m + 2}
        else:
            h = self.history
            self.base_dim = h + 3
            self.i_theta = h
            labels = [f"jump[t-{h - 1 - k}]" for k in range(h)] + ["theta/A_max", "phase", "progress"]
            layout = {"tensions": None, "history": slice(0, h), "theta": h, "phase": h + 1, "jump": None}
        high = np.ones(self.base_dim, dtype=np.float32)
        high[self.i_theta] = th
        low = -high
        layout["progress"] = self.base_dim - 1
        self.context_obs = features is not None
        if self.context_obs:
            flo, fhi = features
            low = np.concatenate([low, np.asarray(flo, dtype=np.float32)])
            high = np.concatenate([high, np.asarray(fhi, dtype=np.float32)])
            labels += [f"context:{k}" for k in FEATURE_NAMES]
            layout["features"] = slice(self.base_dim, self.base_dim + len(FEATURE_NAMES))
        else:
            layout["features"] = None
        self.dim = int(low.size)
        self.labels = labels
        self.layout = layout
        self.space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

    def build(self, U, theta, jump, x, hist, L0, FEATS=None) -> np.ndarray:
        """Rows for K chains: U [K, N], theta, jump, x, L0 [K], hist [K, H], FEATS [K, 5] ->
        float32 [K, dim]."""
        out = np.empty((U.shape[0], self.dim), dtype=np.float32)
        if self.mode == "full":
            full_rows(U, theta, jump, x, self.inv_bounds, L0, self.a_max, self.scale, self.p_off, self.p_sgn, out)
        else:
            partial_rows(hist, theta, x, self.a_max, self.scale, self.p_off, self.p_sgn, out)
        if self.context_obs:
            out[:, self.base_dim:] = FEATS
        return out

    def build_one(self, u, theta: float, jump: float, x: float, hist, l0: float, feats=None) -> np.ndarray:
        """One row: u [N], scalars, hist [H], feats [5] -> float32 [dim]."""
        out = np.empty(self.dim, dtype=np.float32)
        if self.mode == "full":
            full_row(u, theta, jump, x, self.inv_bounds, l0, self.a_max, self.scale, self.p_off, self.p_sgn,
                     out[:self.base_dim])
        else:
            partial_row(hist, theta, x, self.a_max, self.scale, self.p_off, self.p_sgn, out[:self.base_dim])
        if self.context_obs:
            out[self.base_dim:] = feats
        return out


# ---------------------------------------------------------------------------------- decoding
def _unsoft(y: np.ndarray) -> np.ndarray:
    return y / np.maximum(1.0 - np.abs(y), 1e-12)


class ObservationDecoder:
    """The physical quantities of observations (rows of a batch [K, dim] -> [K] float64 arrays)
    for one env configuration, from its observation builder's ``layout`` and context space."""

    def __init__(self, observer, space, params, two_amp_max: float):
        self.observer, self.space, self.layout = observer, space, observer.layout
        self.mode, self.dim, self.n = observer.mode, observer.dim, observer.n
        self.task = observer.task.name
        self.target_distance = float(observer.task.target_distance)
        self.delta = float(getattr(observer.task, "delta", 0.0))
        self.p_off, self.p_sgn = observer.p_off, observer.p_sgn
        self.a_max = float(observer.a_max)
        self.bounds = np.asarray(observer.bounds, dtype=np.float64)
        self.two_amp_max = float(two_amp_max)
        self.context_obs = bool(observer.context_obs)
        #: the physical parameters when they are known (a one-point context), else None
        self.params = None if space.varies else params

    @classmethod
    def from_env(cls, env) -> "ObservationDecoder":
        """From a ``gym.make`` env, the native vector env, ``SB3VecEnv`` or its SB3 wrappers."""
        e = getattr(env, "unwrapped", env)
        while not hasattr(e, "observer") and hasattr(e, "venv"):
            e = e.venv
        return cls(e.observer, e.space, e.components.params, e.two_amp_max)

    def theta(self, obs) -> np.ndarray:
        return obs[:, self.layout["theta"]].astype(np.float64) * self.a_max

    def displacement(self, obs) -> np.ndarray:
        """x, the centre-of-mass displacement since reset (from the progress entry)."""
        p = _unsoft(obs[:, self.layout["progress"]].astype(np.float64))
        return (p * self.target_distance - self.p_off) / self.p_sgn

    def distance_left(self, obs) -> np.ndarray:
        """D - x: to the target distance (unjam) or to the window's centre (position)."""
        return self.target_distance - self.displacement(obs)

    def jump(self, obs) -> np.ndarray:
        """The last centre-of-mass jump (full: its entry; partial: the newest of the history)."""
        i = self.layout["jump"] if self.layout["jump"] is not None else self.layout["history"].stop - 1
        return _unsoft(obs[:, i].astype(np.float64)) * self.target_distance

    def tensions(self, obs) -> np.ndarray:
        """The N - 1 spring tensions T_i (full view only)."""
        if self.layout["tensions"] is None:
            raise ValueError("the spring tensions are only in the full observation (observation='full')")
        return obs[:, self.layout["tensions"]].astype(np.float64) * self.bounds

    def context(self, obs) -> dict:
        """The context decoded from the features (``context_obs=True``): tan_alpha, l0, mu_s, mu_d,
        two_amp_critical, eq11_slope ([K] arrays; float32 features: ~1e-7 relative)."""
        if not (self.context_obs and self.space.varies):
            raise ValueError("the context features are only in the observation of a varying context with "
                             "context_obs=True")
        f = obs[:, self.layout["features"]].astype(np.float64)
        R = self.space.ranges

        def inv(col, r):
            lo, hi = r
            return np.full(f.shape[0], lo) if hi == lo else lo + 0.5 * (f[:, col] + 1.0) * (hi - lo)

        t, l0, gap, md = inv(0, R["tan_alpha"]), inv(1, R["l0"]), inv(2, R["friction_gap"]), inv(3, R["mu_d"])
        cos = 1.0 / np.sqrt(1.0 + t * t)
        sin = t * cos
        N = self.space.n_sliders
        return {"tan_alpha": t, "l0": l0, "mu_s": md + gap, "mu_d": md,
                "two_amp_critical": N / l0 * (md * cos - sin), "eq11_slope": l0 * N / 2.0 * t / md}

    def require_physics(self, who: str) -> None:
        if self.params is None and not self.context_obs:
            raise ValueError(f"{who} reads 2A* and the eq.-11 slope: with a varying context it needs "
                             "context_obs=True")

    def physics(self, obs) -> tuple[np.ndarray, np.ndarray]:
        """(2A* [K], eq.-11 slope [K]): the known point's, or decoded from the context features."""
        if self.params is None:
            c = self.context(obs)
            return c["two_amp_critical"], c["eq11_slope"]
        K = obs.shape[0]
        return np.full(K, self.params.two_amp_critical), np.full(K, self.params.eq11_slope)
