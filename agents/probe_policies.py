"""The probe-and-read agent's policies (the agent, its fit and its measurements: ``reader``):
``ProbeThenFixed`` (a probe, then one fixed 2A: the label and margin episodes) and
``ProbeReader`` (a probe, then the swing a regressor reads from the views before and after it)."""

from __future__ import annotations

import math

import numpy as np

from .policy import (
    BaselinePolicy,
    ObservationDecoder,
    load_regressor_file,
    one_thread,
    positive,
    row_state,
)

#: The probe's 2A (the first half-cycle of every episode).
PROBE = 5e-4


def check_probe(probe, two_amp_max: float) -> float:
    """The probe's 2A, in (0, two_amp_max] (``ValueError`` naming it otherwise)."""
    if isinstance(probe, bool) or not isinstance(probe, (int, float)) or not (
            math.isfinite(probe) and 0.0 < probe <= two_amp_max):
        raise ValueError(f"probe must satisfy 0 < probe <= two_amp_max = {two_amp_max}, got {probe!r}")
    return float(probe)


def features(o0: np.ndarray, o1: np.ndarray) -> np.ndarray:
    """[K, 3 dim] float64 regressor features of the observations at reset and after the probe:
    (o_0, o_1, o_1 - o_0)."""
    a, b = np.asarray(o0, dtype=np.float64), np.asarray(o1, dtype=np.float64)
    return np.concatenate([a, b, b - a], axis=1)


class ProbeThenFixed(BaselinePolicy):
    """2A = ``probe`` on the first half-cycle of an episode, then ``two_amp`` every half-cycle (the
    label and margin episodes of ``fit_reader``). SB3 ``state``: the half-cycle count per row."""

    name = "probe-fixed"

    def __init__(self, decoder: ObservationDecoder, probe: float, two_amp: float):
        super().__init__(decoder.two_amp_max)
        self.probe = check_probe(probe, self.two_amp_max)
        self.two_amp = positive("two_amp", two_amp)

    def two_amps(self, obs, state, episode_start):
        st, starts = row_state(state, episode_start, obs.shape[0], 1)
        k = np.where(starts, 0.0, st[:, 0] + 1.0)
        return np.where(k == 0, self.probe, self.two_amp), k[:, None]


def probe_rows(obs, state, episode_start, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(st, read) of a probe-then-read policy: its per-row state [K, 2 + dim] (half-cycles played,
    the swing read, the view at reset), reset where an episode starts, and the rows [K] whose view
    after the probe is to be read now (their swing goes into st[read, 1])."""
    st, starts = row_state(state, episode_start, obs.shape[0], 2 + dim)
    st[starts, 0] = 0.0
    st[starts, 2:] = obs[starts]
    return st, ~starts & (st[:, 0] == 1.0)


class ProbeReader(BaselinePolicy):
    """The probe-and-read agent (module docstring): ``probe`` on the first half-cycle, then
    exp(f(features(o_0, o_1)) + ``margin``) kept. SB3 ``state`` per row: (half-cycles played,
    the 2A read or NaN, o_0)."""

    name = "probe-read"

    def __init__(self, decoder: ObservationDecoder, path: str, probe: float = PROBE, margin: float = 0.0,
                 digest: str | None = None):
        super().__init__(decoder.two_amp_max)
        if decoder.layout["tensions"] is None or not decoder.space.varies:
            raise ValueError("the probe-and-read agent reads the tensions of a varying context (full view)")
        self.model = load_regressor_file(path, ("model",), digest, "reader model", 3 * decoder.dim,
                                         "(o_0, o_1, o_1 - o_0)")["model"]
        self.probe = check_probe(probe, self.two_amp_max)
        self.margin, self.dim = float(margin), decoder.dim

    def two_amps(self, obs, state, episode_start):
        st, read = probe_rows(obs, state, episode_start, self.dim)
        if read.any():
            with one_thread():
                f = self.model.predict(features(st[read, 2:], obs[read].astype(np.float64)), sequential=True)
            st[read, 1] = np.minimum(np.exp(f + self.margin), self.two_amp_max)
        out = np.where(st[:, 0] == 0.0, self.probe, st[:, 1])
        st[:, 0] += 1.0
        return out, st
