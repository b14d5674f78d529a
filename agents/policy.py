"""The policy interface of the agents: ``BaselinePolicy`` (SB3's ``predict`` around a
``two_amps`` of physical amplitudes) and ``ObservationDecoder`` (the physical quantities of an
observation, from the env's observation layout and context space)."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from . import components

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

    @classmethod
    def for_task(cls, task: str, **env_kwargs) -> "ObservationDecoder":
        c = components(task, env_kwargs)
        return cls(c.observer, c.space, c.params, c.action.two_amp_max)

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


def _as_batch(obs) -> tuple[np.ndarray, bool]:
    o = np.asarray(obs, dtype=np.float32)
    if o.ndim not in (1, 2):
        raise ValueError(f"obs must have shape (dim,) or (K, dim), got {o.shape}")
    return (o[None, :], True) if o.ndim == 1 else (o, False)



class BaselinePolicy:
    """Base class: ``two_amps(obs [K, dim], state, episode_start) -> (2A [K], state)``, wrapped
    by ``predict`` in the SB3 interface."""

    name = "baseline"

    def __init__(self, two_amp_max: float = 0.02):
        self.two_amp_max = float(two_amp_max)

    def two_amps(self, obs: np.ndarray, state, episode_start):
        raise NotImplementedError

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        o, single = _as_batch(obs)
        ta, state = self.two_amps(o, state, episode_start)
        ta = np.clip(np.asarray(ta, dtype=np.float64).reshape(-1), 0.0, self.two_amp_max)
        a = np.clip(2.0 * ta / self.two_amp_max - 1.0, -1.0, 1.0).astype(np.float32).reshape(-1, 1)
        return (a[0] if single else a), state


def positive(name: str, v, lo: float = 0.0) -> float:
    """A real number > ``lo`` (``ValueError`` naming ``name`` otherwise)."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (math.isfinite(v) and v > lo):
        raise ValueError(f"{name} must be a real number > {lo:g}, got {v!r}")
    return float(v)


def row_state(state, episode_start, K: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(an SB3 state per row [K, width], NaN where an episode starts; the start mask [K])."""
    st = np.full((K, width), np.nan) if state is None else np.array(state, dtype=np.float64).reshape(K, width)
    starts = np.ones(K, dtype=bool) if state is None or episode_start is None else \
        np.asarray(episode_start, bool).reshape(K)
    st[starts] = np.nan
    return st, starts


def one_thread():
    """scikit-learn's OpenMP on one thread: a policy predicts a few rows per step, where thread
    start-up and spinning cost more than the work (and the pool's processes share the cores)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


def file_digest(path) -> str:
    """The first 20 hex digits of a file's SHA-256 (a saved model's identity in a policy spec)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:20]
