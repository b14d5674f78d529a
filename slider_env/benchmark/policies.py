"""The policies of this package and the base class of every project policy.

``BaselinePolicy`` is SB3's ``predict`` template around ``two_amps``: a subclass returns the
physical amplitudes 2A [K] of a batch of observations [K, dim] (and its state: SB3's per-row
state arrays, NaN rows where an episode starts, ``row_state``); ``predict`` maps them to
actions a = 2 (2A / two_amp_max) - 1 (float32, 2A clipped to [0, two_amp_max]). Anything with
``predict`` is a benchmark policy (``slider_env.benchmark.policy``), so every agent of the
project is scored by the same loop as a researcher's own.

The two policies that define the normalised score live here, importable with the base install:

* ``FixedAmplitude(2A)``: the same 2A every half-cycle (the best fixed amplitude is this, at the
  2A the reference data records);
* ``ContextOracle(decoder, c)``: 2A = c x 2A* of the true context, read from the context
  features (an env made with ``context_obs=True``): 2A* = (N / l0)(mu_d cos(alpha) - sin(alpha)).
"""

from __future__ import annotations

import math

import numpy as np

from ..envs.observations import ObservationDecoder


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


class FixedAmplitude(BaselinePolicy):
    """The same 2A every half-cycle."""

    name = "fixed"

    def __init__(self, two_amp: float, two_amp_max: float = 0.02):
        super().__init__(two_amp_max)
        two_amp = float(two_amp)
        if not (math.isfinite(two_amp) and 0.0 <= two_amp <= self.two_amp_max):
            raise ValueError(f"2A must satisfy 0 <= 2A <= two_amp_max = {self.two_amp_max}, got {two_amp!r}")
        self.two_amp = two_amp

    def two_amps(self, obs, state, episode_start):
        return np.full(obs.shape[0], self.two_amp), state


class ContextOracle(BaselinePolicy):
    """2A = c x 2A* of the true context (decoded from the context features)."""

    name = "oracle"

    def __init__(self, decoder: ObservationDecoder, c: float):
        super().__init__(decoder.two_amp_max)
        decoder.require_physics("ContextOracle")
        self.decoder, self.c = decoder, positive("c", c)

    def two_amps(self, obs, state, episode_start):
        return self.c * self.decoder.physics(obs)[0], state
