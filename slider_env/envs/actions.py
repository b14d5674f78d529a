"""The action of the slider-chain environments: the amplitude of the next half-cycle.

``AmplitudeAction(two_amp_max)``: the action space is ``Box(-1, 1, shape=(1,), float32)`` and an
action a maps affinely to the peak-to-peak amplitude

    2A = (a + 1) / 2 * two_amp_max,   2A in [0, two_amp_max],

always in physical units (a scale taken from a hidden context would leak it). The half-cycle
drives theta to +A if the previous one was a contraction (theta <= 0, also at theta = 0) and to
-A after a dilation (theta > 0): the alternation of the paper's fixed-amplitude protocol. An
action outside [-1, 1], NaN or infinite, of another shape, or complex, string, boolean or object
typed raises ``ValueError``: nothing is clipped (SB3 clips its Box actions itself).
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from ..params import TWO_AMP_MAX

#: Smallest 2A_max accepted: the observation bound of theta / A_max is 1 / A_max (float32).
TWO_AMP_MAX_MIN = 1e-6


def check_two_amp_max(two_amp_max) -> float:
    """``two_amp_max`` as a float in [TWO_AMP_MAX_MIN, TWO_AMP_MAX), else ``ValueError``."""
    if isinstance(two_amp_max, (bool, np.bool_)) or not isinstance(two_amp_max, (int, float, np.integer, np.floating)):
        raise ValueError(f"two_amp_max must be a real number with {TWO_AMP_MAX_MIN} <= two_amp_max "
                         f"< {TWO_AMP_MAX}, got {two_amp_max!r}")
    tam = float(two_amp_max)
    if not (math.isfinite(tam) and TWO_AMP_MAX_MIN <= tam < TWO_AMP_MAX):
        raise ValueError(f"two_amp_max must satisfy {TWO_AMP_MAX_MIN} <= two_amp_max < {TWO_AMP_MAX} "
                         f"(below, 1 / A_max overflows the float32 observation bound), got {two_amp_max!r}")
    return tam


class AmplitudeAction:
    """Decoder of actions into amplitudes 2A (module docstring)."""

    def __init__(self, two_amp_max: float = 0.02):
        self.two_amp_max = check_two_amp_max(two_amp_max)
        self.space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def decode(self, action) -> float:
        """2A of one action (shape (1,)), validated."""
        a = _action_value(action)
        return (a + 1.0) * 0.5 * self.two_amp_max

    def decode_batch(self, actions, num_envs: int) -> np.ndarray:
        """2A [K] of K actions (shape (K, 1) or (K,)), validated; the same IEEE operations as
        ``decode``, so a batch and single actions give the same amplitudes bit for bit."""
        K = num_envs
        try:
            a = np.asarray(actions)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be a real array of shape ({K}, 1)") from None
        if a.dtype.kind not in "fiu":
            raise ValueError(f"actions must be a real (float or integer) array of shape ({K}, 1), "
                             f"got dtype {a.dtype}")
        a = a.astype(np.float64)
        if a.shape == (K,):
            a = a[:, None]
        if a.shape != (K, 1):
            raise ValueError(f"actions must have shape ({K}, 1), got {a.shape}")
        a = a[:, 0]
        bad = ~np.isfinite(a) | (a < -1.0) | (a > 1.0)
        if bad.any():
            idx = np.flatnonzero(bad)
            raise ValueError(f"actions of sub-env(s) {idx.tolist()} are {a[idx].tolist()}: each must be "
                             "finite and lie in the action space [-1, 1] (no clipping)")
        return (a + 1.0) * 0.5 * self.two_amp_max

    def encode(self, two_amp: float) -> np.ndarray:
        """The action (float32, shape (1,)) whose amplitude is (the float32 rounding of) 2A."""
        return action_for_two_amp(two_amp, self.two_amp_max)


def _action_value(action) -> float:
    """The real number of a (1,)-shaped action; complex, string, boolean and object actions are
    refused (numpy would silently drop an imaginary part or parse a string)."""
    try:
        a = np.asarray(action)
    except (TypeError, ValueError):
        raise ValueError(f"action must be a real array of shape (1,), got {action!r}") from None
    if a.dtype.kind not in "fiu":
        raise ValueError(f"action must be a real (float or integer) array of shape (1,), got "
                         f"{action!r} of dtype {a.dtype}")
    if a.shape != (1,):
        raise ValueError(f"action must have shape (1,), got shape {a.shape}")
    v = float(a[0])
    if not math.isfinite(v):
        raise ValueError(f"action must be finite, got {v!r}")
    if not (-1.0 <= v <= 1.0):
        raise ValueError(f"action must lie in the action space [-1, 1] (no clipping), got {v!r}")
    return v


def action_for_two_amp(two_amp: float, two_amp_max: float) -> np.ndarray:
    """The action of an amplitude 2A in [0, two_amp_max]; ``ValueError`` outside."""
    if isinstance(two_amp, (bool, np.bool_)):
        raise ValueError(f"2A must be a real number, got {two_amp!r}")
    try:
        x = float(two_amp)
    except (TypeError, ValueError):
        raise ValueError(f"2A must be a real number, got {two_amp!r}") from None
    if not (math.isfinite(x) and 0.0 <= x <= two_amp_max):
        raise ValueError(f"2A must satisfy 0 <= 2A <= two_amp_max = {two_amp_max!r}, got {two_amp!r}")
    return np.array([min(1.0, max(-1.0, 2.0 * x / two_amp_max - 1.0))], dtype=np.float32)
