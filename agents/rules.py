"""The hand-made policies: rules that read the observation, with the SB3 ``predict`` interface
(``slider_env.benchmark.policies.BaselinePolicy``). Importable without torch or SB3.

With d the distance left (unjam: to D; position: to the window's centre) and a swing
|d theta| = |theta| + A; 2A* and the eq.-11 slope l0 (N/2) tan(alpha) / mu_d are the known
point's (one-point context) or decoded from the context features (``context_obs=True``), and a
rule that needs them refuses a hidden context:

* ``FixedAmplitude(2A)``: the same 2A every half-cycle; ``ContextOracle(dec, c)``: 2A = c x 2A*
  (both from ``slider_env.benchmark.policies``: they define the normalised score);
* ``Eq11Feedback(dec, safety)``: the next swing s = 2A* + safety d / slope, 2A = 2 (s - |theta|);
* ``TensionHeuristic(dec, safety, gain, dead_ref)``: eq. 11 with 2A* + gain (dead_swing(obs) -
  dead_ref) for 2A* (the spring tensions: full view of a known point);
* ``ProbingRule(dec, first_swing, safety, growth, C)``: swings ``first_swing``, then ``growth`` x
  the last swing while nothing creeps; a creeping swing s with jump j > ``ONSET_JUMP`` estimates
  2A* ~ s C / (C + j), and every later swing is 2A*_est (1 + safety d / C).
  ``StartThetaRule(dec, safety, k, C)`` starts from 2A*_est = k x 2 |theta_0| instead. C: mean of
  slope x 2A* over the tuning states' contexts (``baselines.train_C``);
* ``Ladder(dec, first, growth)``: ``first``, then ``growth`` x the last swing while nothing creeps.
"""

from __future__ import annotations


import numpy as np

from slider_env.benchmark.policies import ContextOracle, FixedAmplitude  # noqa: F401  (the rules' two references)
from slider_env.envs.banks import get_banks

from .policy import BaselinePolicy, ObservationDecoder
from .policy import positive as _positive
from .policy import row_state as _row_state

#: A jump larger than this (distance units) counts as creep for the probing rule.
ONSET_JUMP = 0.01
#: Growth of the probing rule's swing while nothing creeps.
PROBE_GROWTH = 1.15


class Eq11Feedback(BaselinePolicy):
    name = "eq11"

    def __init__(self, decoder: ObservationDecoder, safety: float = 1.0):
        super().__init__(decoder.two_amp_max)
        decoder.require_physics(type(self).__name__)
        self.decoder, self.safety = decoder, float(safety)

    def swing(self, obs) -> np.ndarray:
        tac, slope = self.decoder.physics(obs)
        return tac + self.safety * np.maximum(self.decoder.distance_left(obs), 0.0) / slope

    def two_amps(self, obs, state, episode_start):
        return 2.0 * (self.swing(obs) - np.abs(self.decoder.theta(obs))), state


def dead_swing(decoder: ObservationDecoder, obs: np.ndarray) -> np.ndarray:
    """Quasi-static estimate, from the tensions, of the swing after which the whole chain slips in
    the next half-cycle (per row). A half-cycle shifts every tension by -l0 dtheta; with s =
    sin(alpha), m_s, m_d = mu_s, mu_d cos(alpha), in a dilation slider k yields under a sliding top
    part at D_top(k) = (s + m_s + T_k + k (m_d + s)) / l0 and slider j above a sliding bottom part
    at D_bot(j) = (m_s - s - (N-1-j) (s - m_d) + T_{j-1}) / l0; the fronts advance with the
    running maxima and meet at dead = min_k max(cummax D_top(0..k), max D_bot(k+1..N-1)). A
    contraction mirrors it: D_top(k) = (m_s - s - T_k + k (m_d - s)) / l0, D_bot(j) = (s + m_s +
    (N-1-j) (s + m_d) - T_{j-1}) / l0.
    """
    p = decoder.params
    T = decoder.tensions(obs)
    K, M = T.shape
    N = M + 1
    ms, md, s, l0 = p.static_threshold, p.dynamic_friction, p.sin_alpha, p.l0
    k = np.arange(M, dtype=np.float64)
    below = (N - 1) - np.arange(1, N, dtype=np.float64)
    dil = (decoder.theta(obs) <= 0.0)[:, None]
    top = np.where(dil, (s + ms + T + k * (md + s)) / l0, (ms - s - T + k * (md - s)) / l0)
    bot = np.where(dil, (ms - s - below * (s - md) + T) / l0, (s + ms + below * (s + md) - T) / l0)
    ct = np.maximum.accumulate(top, axis=1)
    cb = np.maximum.accumulate(bot[:, ::-1], axis=1)[:, ::-1]
    return np.min(np.maximum(ct, cb), axis=1)


class TensionHeuristic(Eq11Feedback):
    name = "tension"

    def __init__(self, decoder: ObservationDecoder, safety: float = 1.0, gain: float = 1.0,
                 dead_ref: float | None = None):
        if decoder.params is None or decoder.mode != "full":
            raise ValueError("TensionHeuristic reads the spring tensions with known physical parameters: it needs "
                             "a one-point context and observation='full'")
        super().__init__(decoder, safety)
        self.gain = float(gain)
        self.dead_ref = float(dead_ref) if dead_ref is not None else reference_dead_swing(decoder)

    def swing(self, obs):
        return super().swing(obs) + self.gain * (dead_swing(self.decoder, obs) - self.dead_ref)


def reference_dead_swing(decoder: ObservationDecoder, bank: str = "train") -> float:
    """Mean ``dead_swing`` over the start states of the env's ``bank``."""
    b = get_banks(decoder.space)[bank]
    th = np.asarray(b.theta, dtype=np.float64)
    T = np.diff(np.asarray(b.u, dtype=np.float64), axis=1) - decoder.params.l0 * th[:, None]
    obs = np.zeros((len(th), decoder.dim), dtype=np.float32)
    obs[:, decoder.layout["tensions"]] = np.clip(T / decoder.bounds, -1.0, 1.0)
    obs[:, decoder.layout["theta"]] = th / decoder.a_max
    return float(np.mean(dead_swing(decoder, obs)))


class ProbingRule(BaselinePolicy):
    """SB3 ``state`` per row: (2A*_est or NaN, previous theta); see the module docstring."""

    name = "probe"

    def __init__(self, decoder: ObservationDecoder, first_swing: float | None = None, safety: float = 1.0,
                 growth: float = PROBE_GROWTH, C: float = 53.0, start_k: float | None = None):
        super().__init__(decoder.two_amp_max)
        if (first_swing is None) == (start_k is None):
            raise ValueError("give exactly one of first_swing (probe from it) and start_k (estimate from theta_0)")
        self.decoder = decoder
        self.first_swing = None if first_swing is None else _positive("first_swing", first_swing)
        self.start_k = None if start_k is None else _positive("start_k", start_k)
        self.safety, self.C = _positive("safety", safety), _positive("C", C)
        self.growth = _positive("growth", growth, 1.0)

    def two_amps(self, obs, state, episode_start):
        K = obs.shape[0]
        st = np.full((K, 2), np.nan) if state is None else np.array(state, dtype=np.float64).reshape(K, 2)
        starts = np.ones(K, dtype=bool) if state is None or episode_start is None else \
            np.asarray(episode_start, bool).reshape(K)
        st[starts] = np.nan
        theta = self.decoder.theta(obs)
        d = np.maximum(self.decoder.distance_left(obs), 0.0)
        j = self.decoder.jump(obs)
        swing = np.zeros(K)
        for k in range(K):
            if starts[k]:
                if self.start_k is None:
                    swing[k] = self.first_swing
                    continue
                st[k, 0] = self.start_k * 2.0 * abs(theta[k])
            else:
                last = abs(theta[k] - st[k, 1])
                if j[k] > ONSET_JUMP:
                    st[k, 0] = last * self.C / (self.C + j[k])   # the estimate from this creep
                elif np.isnan(st[k, 0]):
                    swing[k] = last * self.growth               # still probing
                    continue
                else:
                    st[k, 0] *= self.growth                     # no creep: the estimate was too low
            swing[k] = st[k, 0] * (1.0 + self.safety * d[k] / self.C)
        st[:, 1] = theta
        return 2.0 * np.maximum(swing - np.abs(theta), 0.0), st


class StartThetaRule(ProbingRule):
    name = "start-theta"

    def __init__(self, decoder: ObservationDecoder, safety: float = 1.0, k: float = 1.0, C: float = 53.0,
                 growth: float = PROBE_GROWTH):
        super().__init__(decoder, None, safety, growth, C, start_k=k)


class Ladder(BaselinePolicy):
    """An escalation ladder: the k-th half-cycle of an episode (k = 0, 1, ...) has
    2A = first x growth^k (capped at 2A_max). It reads nothing but the episode's step count (a
    partial view whose reset tells nothing of the context); ``first`` and ``growth`` are tuned on
    training entries (``tune_rule``); growth 1 is a fixed amplitude. SB3 ``state``: the step
    count per row."""

    name = "ladder"

    def __init__(self, decoder: ObservationDecoder, first: float, growth: float = 1.2):
        super().__init__(decoder.two_amp_max)
        self.first, self.growth = _positive("first", first), _positive("growth", growth, 1.0 - 1e-12)

    def two_amps(self, obs, state, episode_start):
        st, starts = _row_state(state, episode_start, obs.shape[0], 1)
        k = np.where(starts, 0.0, st[:, 0] + 1.0)
        return self.first * self.growth ** k, k[:, None]
