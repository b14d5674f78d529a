"""Policies, rollouts and searches of the slider-chain tasks, with the SB3 ``predict`` interface.

Every policy has ``predict(obs, state=None, episode_start=None, deterministic=True) ->
(actions, state)`` like an SB3 model (obs (dim,) or a batch (K, dim); actions (1,) or (K, 1),
float32 in [-1, 1]). Rules decode what they read with ``ObservationDecoder`` (from the env's
``observer.layout`` and context space); 2A* and the eq.-11 slope l0 (N/2) tan(alpha) / mu_d are
the known point's (one-point context) or decoded from the context features (``context_obs=True``),
and a rule that needs them refuses a hidden context. With d the distance left (unjam: to D;
position: to the window's centre) and a swing |d theta| = |theta| + A:

* ``FixedAmplitude(2A)``: the same 2A every half-cycle; ``ContextOracle(dec, c)``: 2A = c x 2A*.
* ``Eq11Feedback(dec, safety)``: the next swing s = 2A* + safety d / slope, 2A = 2 (s - |theta|).
* ``TensionHeuristic(dec, safety, gain, dead_ref)``: eq. 11 with 2A* + gain (dead_swing(obs) -
  dead_ref) for 2A* (the spring tensions: full view of a known point).
* ``ProbingRule(dec, first_swing, safety, growth, C)``: swings ``first_swing``, then ``growth`` x
  the last swing while nothing creeps; a creeping swing s with jump j > ``ONSET_JUMP`` estimates
  2A* ~ s C / (C + j), and every later swing is 2A*_est (1 + safety d / C).
  ``StartThetaRule(dec, safety, k, C)`` starts from 2A*_est = k x 2 |theta_0| instead. C: mean of
  slope x 2A* over the tuning states' contexts (``train_C``).
* ``SimulatorPlanner`` (``planner``; with ``BaselinePolicy`` and ``ObservationDecoder`` of ``policy``,
  re-exported here): plans of one or two swings searched on a copy of the env (a ceiling).
* ``make_policy(spec, env, task)``: any of these (and a saved SB3 model) from a JSON-able spec.

Per-state results (``state_results``): the searches and the evaluation run a job on each bank
entry: "outcomes" (success, heat and half-cycles of a list of policy specs' episodes) or
"episode" (one policy's episode with its trace). Missing states are computed in chunks on
``slider_env.parallel.parallel_map`` (``workers`` processes: the argument, else
``$SLIDER_CHAIN_AGENT_WORKERS``, else 1); each state's result is a JSON file in
``cache_dir()/<job>/`` (``$SLIDER_CHAIN_AGENTS_CACHE``, else ``~/.cache/slider-chain/agents``)
named by the hash of the job, the env id, its registration and env kwargs, the bank, the state's
bits (``Bank.fingerprint``), the payload (policy specs, with a model file's digest) and the exact
solver's version: neither results nor keys depend on the chunking or the number of workers. A
cached result is validated on read (fields, lengths, types, finite values) and recomputed if it
fails; ``use_cache=False`` only skips reading.

Searches on the first ``n_train`` / ``n_rules`` entries of the train bank (``GRIDS`` by kind of
context and env task): ``best_fixed`` (2A on ``fixed``, refined by ``fixed_refine`` over +-1 step
around the best when set), ``tune_oracle`` (c on ``oracle``, extended by ``oracle_below`` when the
best is its lowest), ``tune_rule`` (the specs of a rule: eq11 safety; tension gain x safety; probe
first swing x safety x growth; start-theta k x safety), and ``per_state_bound`` (each state's best fixed
amplitude on ``per_state``, x the state's 2A* when ``per_state_relative``, refined by
``per_state_refine`` around its best: a bound, as it has seen every amplitude's outcome). Every
selection (``select_best``): the highest success rate (within a tolerance), then the lowest mean
heat over all episodes (a failure counted with the heat spent until its end), then the smaller
parameter (a rule spec's index).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
import zlib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from slider_env.envs.banks import get_banks
from slider_env.parallel import ParallelMapError, parallel_map
from slider_env.physics.layout import EXACT_SOLVER_VERSION

from . import components, make_env, task_spec
from .planner import SimulatorPlanner
from .policy import BaselinePolicy, ObservationDecoder, file_digest, one_thread
from .policy import positive as _positive
from .policy import row_state as _row_state
from .train import load_sb3_policy

#: A jump larger than this (distance units) counts as creep for the probing rule.
ONSET_JUMP = 0.01
#: Growth of the probing rule's swing while nothing creeps.
PROBE_GROWTH = 1.15
#: Amplitude of the action perturbation of an evaluation replica (``rollout``), in action units.
ACTION_NOISE = 1e-6


def banks_of(task: str, env_kwargs: dict | None = None) -> dict:
    return components(task, env_kwargs).start.banks


@dataclass(frozen=True)
class SearchGrids:
    """The grids of a kind of context and env task (module docstring)."""

    n_train: int | None           # first train entries of best_fixed / tune_oracle (None: all)
    n_rules: int | None           # ... of tune_rule
    fixed: tuple
    fixed_refine: float | None
    per_state: tuple
    per_state_relative: bool
    per_state_refine: float | None
    eq11: tuple
    oracle: tuple
    oracle_below: tuple
    probe_first: tuple
    probe_safety: tuple = (0.6, 0.8, 1.0, 1.2, 1.4, 1.7, 2.0)
    probe_growth: tuple = (PROBE_GROWTH,)
    theta_k: tuple = (0.98, 1.0, 1.02)
    theta_safety: tuple = (0.6, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.6, 1.8, 2.0)
    tension_gain: tuple = (0.0, 0.5, 1.0)
    tension_safety: tuple = tuple(round(0.80 + 0.04 * i, 3) for i in range(16))
    planner: dict = field(default_factory=dict)   # SimulatorPlanner's search (default: dense grids)
    n_supervised: int = 2048      # first train entries of fit_supervised
    margin: tuple = tuple(round(-0.10 + 0.01 * i, 3) for i in range(51))   # log margins of fit_supervised
    ladder_first: tuple = ()      # 2A of the ladder's first half-cycle (empty: the fixed grid's)
    ladder_growth: tuple = (1.0, 1.05, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0)


def _steps(lo: float, step: float, n: int, digits: int = 7) -> tuple:
    return tuple(round(lo + step * i, digits) for i in range(n))


_POINT_FIXED = _steps(0.0072, 2e-5, 371)                        # 0.0072-0.0146
_ORACLE = {"unjam": _steps(1.10, 0.005, 121, 4), "position": _steps(1.04, 0.005, 153, 4)}
_PROBE_FIRST = {"unjam": _steps(0.0060, 0.001, 9, 5), "position": _steps(0.0040, 0.00075, 9, 5)}
GRIDS = {
    ("point", t): SearchGrids(None, None, _POINT_FIXED, None, _POINT_FIXED, False, None,
                              _steps(0.70, 0.01, 71, 3), _ORACLE[t], (), _PROBE_FIRST[t])
    for t in ("unjam", "position")
}
GRIDS[("box", "unjam")] = SearchGrids(512, 256, _steps(0.0100, 1e-4, 101), 1e-5, _steps(1.10, 0.01, 61, 4), True,
                                      0.0005, _steps(0.70, 0.02, 51, 3), _ORACLE["unjam"], (),
                                      _PROBE_FIRST["unjam"])
GRIDS[("box", "position")] = SearchGrids(512, 256, _steps(0.0040, 1.5e-4, 121), 1e-5, _steps(1.04, 0.01, 77, 4),
                                         True, 0.0005, _steps(0.70, 0.02, 51, 3), _ORACLE["position"],
                                         _steps(0.98, 0.005, 12, 4), _PROBE_FIRST["position"])
# the probing rule from a settled position start: near the onset the chain moves in bursts of up
# to ~7 distance units from swings 1 % apart, so it creeps up in small steps from a small first
# swing and aims short (a first search on 0.002-0.004 x 0.2-1.0 x growth 1.01-1.15 peaked at its
# small-growth, small-safety, large-first-swing edges: growth 1.04 / 1.08 / 1.15 landed at most
# 80 / 70 / 59 % of the tuning states, safety 0.8 / 1.0 77 / 71 %; this grid extends those edges)
_SETTLED_PROBE = {"probe_first": _steps(0.0025, 0.0005, 6, 5), "probe_safety": (0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6),
                  "probe_growth": (1.005, 1.01, 1.02, 1.04)}
for _t in ("unjam", "position"):
    # the v0 randomised tables' planner bisected the reaching swing; the settled starts' searches
    # are dense (the grids above cover their amplitudes: one swing from theta = 0 unjams at 2A =
    # 1.1-1.6 x 2A*)
    GRIDS[("box", _t)] = replace(GRIDS[("box", _t)], planner={"scan": 12, "fine": 0, "bisect": 12})
    GRIDS[("box-settled", _t)] = replace(GRIDS[("box", _t)], planner={},
                                         ladder_first=_steps(0.0110, 5e-4, 15) if _t == "unjam" else _steps(0.004, 1e-3, 13),
                                         # position episodes cost ~3x unjam's: the supervised fit on 1024 entries
                                         # and the oracle's multiple on a grid of step 0.02 (v0: 0.005),
                                         # extended down to 0.84 when its best is 1.04
                                         n_supervised=2048 if _t == "unjam" else 1024,
                                         **({} if _t == "unjam" else {"oracle": _steps(1.04, 0.02, 39, 4),
                                                                      "oracle_below": _steps(0.84, 0.02, 10, 4),
                                                                      **_SETTLED_PROBE}))


def grids_of(task: str) -> SearchGrids:
    s = task_spec(task)
    kind = "point" if not s.varies else "box-settled" if s.kwargs.get("start") == "settled" else "box"
    return GRIDS[(kind, s.env_task)]


# ---------------------------------------------------------------------------------- cache
def cache_dir() -> Path:
    d = os.environ.get("SLIDER_CHAIN_AGENTS_CACHE")
    p = Path(d) if d else Path.home() / ".cache" / "slider-chain" / "agents"
    p.mkdir(parents=True, exist_ok=True)
    return p


def cache_key(*parts) -> str:
    """Hash of a result's inputs and the exact solver's version."""
    return hashlib.sha256(json.dumps(("solver", EXACT_SOLVER_VERSION) + tuple(parts), sort_keys=True,
                                     default=str).encode()).hexdigest()[:20]


def agent_workers(workers=None) -> int:
    """Processes of the searches: ``workers``, else ``$SLIDER_CHAIN_AGENT_WORKERS``, else 1."""
    if workers is None:
        text = os.environ.get("SLIDER_CHAIN_AGENT_WORKERS") or "1"
        workers = int(text) if text.strip().isdigit() else text
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers (or $SLIDER_CHAIN_AGENT_WORKERS) must be an integer >= 1, got {workers!r}")
    return workers


# ---------------------------------------------------------------------------------- policies
class FixedAmplitude(BaselinePolicy):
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
    name = "oracle"

    def __init__(self, decoder: ObservationDecoder, c: float):
        super().__init__(decoder.two_amp_max)
        decoder.require_physics("ContextOracle")
        self.decoder, self.c = decoder, _positive("c", c)

    def two_amps(self, obs, state, episode_start):
        return self.c * self.decoder.physics(obs)[0], state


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


class Supervised(BaselinePolicy):
    """The "read the chain" baseline: at the start of an episode 2A = exp(f(obs) + margin), kept
    for the whole episode, with f a regressor of the log of each training state's per-state best
    amplitude from its reset observation (``fit_supervised``: gradient boosting, trained on
    training entries only, the margin chosen out of fold). SB3 ``state``: the 2A per row."""

    name = "supervised"

    def __init__(self, decoder: ObservationDecoder, path: str, margin: float = 0.0, digest: str | None = None):
        import pickle

        super().__init__(decoder.two_amp_max)
        with open(path, "rb") as f:
            self.model = pickle.load(f)  # noqa: S301 - the project's own cache file, checked by its digest
        if digest is not None and file_digest(path) != digest:
            raise ValueError(f"the supervised model {path!r} is not the one its spec names (digest)")
        self.margin = float(margin)

    def two_amps(self, obs, state, episode_start):
        st, starts = _row_state(state, episode_start, obs.shape[0], 1)
        if starts.any():
            with one_thread():
                st[starts, 0] = np.exp(self.model.predict(obs[starts].astype(np.float64)) + self.margin)
        return st[:, 0].copy(), st


class ModelPolicy(BaselinePolicy):
    """The model-based agent's policy (``model_based``): a learned model of the jump of the next
    half-cycle, quantile regressors j_q(obs, 2A) (q in ``quantiles``), inverted on a dense grid of
    2A over (0, 2A_max] at every step. Unjam: the smallest 2A whose q-quantile jump reaches the
    distance left (``q``: an index of ``quantiles``). Position: the 2A whose median jump lands at
    the window's centre minus ``kappa`` x the half-width of its (low, high) quantile interval
    (the median when kappa = 0; aiming short when the model is unsure, to land with the next
    swing). ``q`` and ``kappa`` are tuned on training entries. SB3 ``state``: unused."""

    name = "model"
    GRID = 160

    def __init__(self, decoder: ObservationDecoder, path: str, q: int = 1, kappa: float = 0.0,
                 digest: str | None = None):
        import pickle

        super().__init__(decoder.two_amp_max)
        if digest is not None and file_digest(path) != digest:
            raise ValueError(f"the model {path!r} is not the one its spec names (digest)")
        with open(path, "rb") as f:
            saved = pickle.load(f)  # noqa: S301 - the project's own cache file, checked by its digest
        self.models, self.quantiles = saved["models"], saved["quantiles"]
        self.decoder, self.q, self.kappa = decoder, int(q), float(kappa)
        self.grid = np.linspace(0.0, self.two_amp_max, self.GRID + 1)[1:]

    def jumps(self, obs: np.ndarray, which) -> np.ndarray:
        """[K, len(which), GRID] predicted jumps (quantile models ``which``) of every grid 2A
        (features: the observation and log 2A, as ``model_based.collect`` records them)."""
        K, G = obs.shape[0], self.grid.size
        X = np.concatenate([np.repeat(obs.astype(np.float64), G, axis=0),
                            np.tile(np.log(self.grid), K)[:, None]], axis=1)
        with one_thread():
            return np.stack([self.models[i].predict(X).reshape(K, G) for i in which], axis=1)

    def two_amps(self, obs, state, episode_start):
        x = self.decoder.displacement(obs)
        out = np.empty(obs.shape[0])
        D = self.decoder.target_distance
        if self.decoder.task == "unjam":
            J = self.jumps(obs, [self.q])[:, 0]
            for k in range(obs.shape[0]):
                ok = np.flatnonzero(x[k] + J[k] >= D)
                out[k] = self.grid[ok[0]] if ok.size else self.grid[-1]
            return out, state
        lo, mid, hi = 0, len(self.quantiles) // 2, len(self.quantiles) - 1
        J = self.jumps(obs, [lo, mid, hi])
        for k in range(obs.shape[0]):
            aim = D - self.kappa * 0.5 * (J[k, 2] - J[k, 0])
            out[k] = self.grid[int(np.argmin(np.abs(x[k] + J[k, 1] - aim)))]
        return out, state


RULES = {"eq11": Eq11Feedback, "tension": TensionHeuristic, "oracle": ContextOracle, "probe": ProbingRule,
         "start-theta": StartThetaRule, "ladder": Ladder, "supervised": Supervised, "model": ModelPolicy}


def make_policy(spec: dict, env, task: str):
    """The policy of a JSON-able spec {"policy": "fixed" | "eq11" | "tension" | "oracle" |
    "probe" | "start-theta" | "ladder" | "supervised" | "model" | "planner" | "identify" | "probe-fixed" |
    "probe-read" | "sb3", its arguments...} acting in ``env``."""
    kind = spec["policy"]
    kw = {k: v for k, v in spec.items()
          if k != "policy" and (k != "digest" or kind in ("supervised", "model", "probe-read"))}
    if kind == "fixed":
        return FixedAmplitude(two_amp_max=env.unwrapped.two_amp_max, **kw)
    if kind == "planner":
        return SimulatorPlanner(**kw).bind(env)
    if kind == "identify":
        from .sysid import IdentifyingPlanner

        return IdentifyingPlanner(two_amp_max=env.unwrapped.two_amp_max, **kw).bind(env)
    if kind in ("probe-fixed", "probe-read"):
        from . import probe_policies as pp

        cls = pp.ProbeThenFixed if kind == "probe-fixed" else pp.ProbeReader
        return cls(ObservationDecoder.from_env(env), **kw)
    if kind == "sb3":
        return load_sb3_policy(task=task, **kw)
    if kind not in RULES:
        raise ValueError(f"unknown policy {kind!r}")
    return RULES[kind](ObservationDecoder.from_env(env), **kw)


# ---------------------------------------------------------------------------------- rollouts
@dataclass
class Episode:
    """One episode's outcome and per-half-cycle trace."""

    index: int
    success: bool
    heat: float
    steps: int
    work: float
    dissipation: float
    displacement: float
    truncated: bool
    two_amp: list = field(default_factory=list)
    x: list = field(default_factory=list)
    heat_steps: list = field(default_factory=list)


#: The per-half-cycle fields of an ``Episode`` (its traces); the rest are its scalars.
TRACES = ("two_amp", "x", "heat_steps")


def is_success(env_task: str, terminated: bool, info: dict) -> bool:
    """unjam: terminated (x >= D); position: ``info["is_success"]`` (landed in the window)."""
    return bool(info["is_success"]) if env_task == "position" else bool(terminated)


def rollout(policy, env, bank: str, index: int, trace: bool = True, replica: int = 0,
            noise: float = ACTION_NOISE) -> Episode:
    """One episode from bank entry ``index``, deterministic actions, until it ends.

    ``replica`` r > 0 adds to every action a perturbation u ``noise`` with u ~ U(-1, 1) drawn from
    ``default_rng([r, index, crc32(bank)])`` (float64, then clipped to the action space): far
    below any physical scale (``ACTION_NOISE`` = 1e-6 of the action range, 1.5e-8 in 2A at
    two_amp_max 0.03) but above the last bits, so replicas sample the neighbourhood in which
    another machine's arithmetic would put the episode. Replica 0 is the unperturbed episode."""
    obs, info = env.reset(options={"bank": bank, "index": int(index)})
    env_task = env.unwrapped.task.name
    rng = np.random.default_rng([int(replica), int(index), zlib.crc32(bank.encode())]) if replica else None
    state, start = None, np.ones(1, dtype=bool)
    work = diss = 0.0
    tas, xs, hs = [], [], []
    steps = 0
    while True:
        action, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.zeros(1, dtype=bool)
        a = np.asarray(action, dtype=np.float32).reshape(1)
        if rng is not None:
            a = np.clip(a.astype(np.float64) + noise * rng.uniform(-1.0, 1.0), -1.0, 1.0)
        obs, _, terminated, truncated, info = env.step(a)
        steps += 1
        work += info["work"]
        diss += info["dissipation"]
        if trace:
            tas.append(info["two_amp"])
            xs.append(info["displacement"])
            hs.append(info["heat"])
        if terminated or truncated:
            break
    return Episode(int(index), is_success(env_task, terminated, info), float(info["heat_total"]), steps,
                   float(work), float(diss), float(info["displacement"]), bool(truncated and not terminated),
                   tas, xs, hs)


def run_bank(policy, task: str, bank: str = "eval", indices: Sequence[int] | None = None,
             env_kwargs: dict | None = None, trace: bool = True, env=None) -> list[Episode]:
    """``rollout`` on every entry of ``indices`` (default: the whole bank, in order)."""
    own = env is None
    env = make_env(task, **(env_kwargs or {})) if own else env
    try:
        if indices is None:
            indices = range(len(env.unwrapped.banks[bank]))
        return [rollout(policy, env, bank, i, trace) for i in indices]
    finally:
        if own:
            env.close()


def start_observations(task: str, bank: str, indices=None, env_kwargs: dict | None = None) -> np.ndarray:
    """The reset observation [S, dim] of bank entries (default: all), in order."""
    env = make_env(task, **(env_kwargs or {}))
    try:
        if indices is None:
            indices = range(len(env.unwrapped.banks[bank]))
        return np.stack([env.reset(options={"bank": bank, "index": int(i)})[0] for i in indices])
    finally:
        env.close()


# ---------------------------------------------------------------------------------- per-state results
def _outcomes_job(env, bank, i, specs, policy) -> dict:
    eps = [rollout(policy(s), env, bank, i, trace=False) for s in specs]
    return {"success": [e.success for e in eps], "heat": [e.heat for e in eps], "steps": [e.steps for e in eps]}


def _episode_job(env, bank, i, spec, policy) -> dict:
    pol = {k: v for k, v in spec.items() if k not in ("replica", "noise")}
    return asdict(rollout(policy(pol), env, bank, i, replica=int(spec.get("replica", 0)),
                          noise=float(spec.get("noise", ACTION_NOISE))))


JOBS = {"outcomes": _outcomes_job, "episode": _episode_job}
#: Most states per work item of each job (the results are per state: chunking changes nothing).
CHUNK = {"outcomes": 2, "episode": 16}


def _real(v, lo=-math.inf) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= lo


def _count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 1


def _valid(job: str, rec, index: int, payload) -> bool:
    """Whether a cached per-state result has its job's fields, lengths, types and finite values."""
    if not isinstance(rec, dict):
        return False
    if job == "outcomes":
        return (sorted(rec) == ["heat", "steps", "success"] and all(isinstance(rec[k], list) and len(rec[k]) ==
                                                                    len(payload) for k in rec)
                and all(isinstance(v, bool) for v in rec["success"]) and all(_real(v, 0.0) for v in rec["heat"])
                and all(_count(v) for v in rec["steps"]))
    traces = [rec.get(k) for k in TRACES]
    return (sorted(rec) == sorted(f.name for f in fields(Episode)) and rec["index"] == index and _count(rec["steps"])
            and all(isinstance(t, list) and len(t) == rec["steps"] and all(map(_real, t)) for t in traces)
            and isinstance(rec["success"], bool) and isinstance(rec["truncated"], bool) and _real(rec["heat"], 0.0)
            and all(_real(rec[k]) for k in ("work", "dissipation", "displacement")))


def _read(path: Path, job: str, index: int, payload):
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return rec if _valid(job, rec, index, payload) else None


def _state_chunk(item) -> list:
    """Worker: a job on a chunk of requests (bank, index, payload, env kwargs, cache path), each
    result written to its cache file; one env per env kwargs, one policy per (env, spec)."""
    job, task, requests = item
    envs, policies, out = {}, {}, []
    try:
        for bank, i, payload, env_kwargs, path in requests:
            ek = json.dumps(env_kwargs, sort_keys=True)
            if ek not in envs:
                envs[ek] = make_env(task, **env_kwargs)
            env = envs[ek]

            def policy(spec):
                k = (ek, json.dumps(spec, sort_keys=True))
                if k not in policies:
                    policies[k] = make_policy(spec, env, task)
                return policies[k]

            out.append(JOBS[job](env, bank, i, payload, policy))
            try:
                Path(f"{path}.{os.getpid()}.tmp").write_text(json.dumps(out[-1]))
                os.replace(f"{path}.{os.getpid()}.tmp", path)
            except OSError:
                pass  # a read-only cache: the result is still returned
        return out
    finally:
        for env in envs.values():
            env.close()


def state_results(job: str, task: str, requests: Sequence[tuple], workers=None, use_cache: bool = True,
                  progress: bool = False, desc: str = "") -> list:
    """The results of ``job`` for ``requests`` = (bank, index, payload, env kwargs) tuples, in
    order: cached ones read, the others computed in parallel (module docstring)."""
    spec, d = task_spec(task), cache_dir() / job
    d.mkdir(exist_ok=True)
    reqs, paths = [], []
    for bank, i, payload, env_kwargs in requests:
        b = banks_of(task, env_kwargs)[bank]
        if not 0 <= int(i) < len(b):
            raise ValueError(f"bank {bank!r} has entries 0..{len(b) - 1}, not {i!r}")
        reqs.append((bank, int(i), payload, dict(env_kwargs or {})))
        paths.append(d / f"{cache_key(job, spec.env_id, spec.kwargs, reqs[-1][3], bank, b.fingerprint([i]), payload)}.json")
    out = [_read(p, job, r[1], r[2]) if use_cache else None for p, r in zip(paths, reqs)]
    todo = [k for k, r in enumerate(out) if r is None]
    if todo:
        w = agent_workers(workers)
        n = max(math.ceil(len(todo) / CHUNK[job]), min(len(todo), 4 * w))
        parts = [p for p in np.array_split(np.array(todo), n) if len(p)]
        items = [(job, task, [(*reqs[k], str(paths[k])) for k in p]) for p in parts]
        try:
            res = parallel_map(_state_chunk, items, workers=w, progress=progress, unit="chunk",
                               desc=desc or f"{job}: {len(todo)} states ({task})")
        except ParallelMapError as e:
            err = e.errors[0]
            raise ValueError(f"{desc or job}: {err.type}: {err.message}") from None
        for p, r in zip(parts, res):
            for k, v in zip(p, r):
                out[k] = v
    return out


# ---------------------------------------------------------------------------------- searches
def select_best(params: Sequence[float], success, heat, success_tol: float = 0.0) -> int:
    """Index of the best parameter: highest success rate (within ``success_tol``), then lowest
    mean heat, then the smaller parameter. ``success``, ``heat``: [S, G] or [G] (averaged)."""
    p = np.asarray(params, dtype=np.float64)
    s = np.asarray(success, dtype=np.float64)
    h = np.asarray(heat, dtype=np.float64)
    rate = s.mean(axis=0) if s.ndim == 2 else s
    mh = h.mean(axis=0) if h.ndim == 2 else h
    if rate.shape != p.shape or mh.shape != p.shape:
        raise ValueError(f"shapes disagree: params {p.shape}, success {s.shape}, heat {h.shape}")
    cand = np.flatnonzero(rate >= rate.max() - success_tol - 1e-12)
    return int(cand[np.lexsort((p[cand], mh[cand]))[0]])


@dataclass
class Search:
    """A search's result: the grid (amplitudes, multiples of 2A* or rule specs), the success rate
    and mean heat of each value on the tuning states, and the selected value."""

    what: str
    task: str
    bank: str
    n_states: int
    grid: list
    success_rate: list
    mean_heat: list
    best: object
    best_success_rate: float
    best_mean_heat: float
    wall_s: float
    extra: dict = field(default_factory=dict)

    def to_dict(self):
        return asdict(self)


def bank_physics(task: str, bank: str, indices) -> tuple[list, np.ndarray, np.ndarray]:
    """(indices, 2A* [S], eq.-11 slope [S]) of bank entries' contexts (None: all entries)."""
    b = banks_of(task)[bank]
    idx = list(range(len(b))) if indices is None else [int(i) for i in indices]
    N = components(task).space.n_sliders
    ps = [b.context_of(i).params(N) for i in idx]
    return idx, np.array([p.two_amp_critical for p in ps]), np.array([p.eq11_slope for p in ps])


def train_indices(task: str, n: int | None) -> list:
    return list(range(len(banks_of(task)["train"]) if n is None else int(n)))


def amplitude_table(task: str, bank: str, indices: Sequence[int], amps, workers=None, use_cache: bool = True,
                    progress: bool = False, label: str = "fixed-amplitude table", base: dict | None = None) -> dict:
    """success, heat, steps [S, G] of fixed-amplitude episodes: state ``indices[s]`` with
    2A = ``amps[s, g]`` every half-cycle (``base``: the spec {**base, "two_amp": 2A} of another
    policy of one amplitude instead of {"policy": "fixed", ...}, e.g. a probe first)."""
    idx = [int(i) for i in indices]
    amps = np.asarray(amps, dtype=np.float64)
    if amps.shape[0] != len(idx):
        raise ValueError(f"amps must have one row per state ({len(idx)}), got shape {amps.shape}")
    base = {"policy": "fixed"} if base is None else dict(base)
    reqs = [(bank, i, [{**base, "two_amp": a} for a in row], {}) for i, row in zip(idx, amps.tolist())]
    recs = state_results("outcomes", task, reqs, workers, use_cache, progress,
                         f"{label}: {amps.shape[1]} amplitudes x {len(idx)} states ({task}, {bank})")
    return {"indices": np.array(idx), "amps": amps, **{k: np.array([r[k] for r in recs]).reshape(amps.shape)
                                                       for k in ("success", "heat", "steps")}}


def _merge(tabs: list[dict], grid: np.ndarray) -> tuple:
    """Tables side by side, columns sorted by ``grid`` (first of equal values kept)."""
    succ = np.concatenate([t["success"] for t in tabs], axis=1)
    heat = np.concatenate([t["heat"] for t in tabs], axis=1)
    order = np.argsort(grid, kind="stable")
    grid, succ, heat = grid[order], succ[:, order], heat[:, order]
    grid, first = np.unique(grid, return_index=True)
    return grid, succ[:, first], heat[:, first]


def _search(what, task, idx, grid, succ, heat, j, t0, extra=None) -> Search:
    return Search(what, task, "train", len(idx), list(grid), succ.mean(0).tolist(), heat.mean(0).tolist(), grid[j],
                  float(succ[:, j].mean()), float(heat[:, j].mean()), time.perf_counter() - t0, extra or {})


def best_fixed(task: str, success_tol: float = 0.0, workers=None, use_cache: bool = True,
               progress: bool = False) -> Search:
    """The best fixed 2A on the first ``n_train`` train entries (``grids_of(task).fixed``, refined
    over +-1 step around the best by ``fixed_refine`` when set), by ``select_best`` with
    ``success_tol``."""
    g, t0 = grids_of(task), time.perf_counter()
    idx = train_indices(task, g.n_train)
    grid = np.array(g.fixed)
    tab = amplitude_table(task, "train", idx, np.tile(grid, (len(idx), 1)), workers, use_cache, progress,
                          "best-fixed search")
    succ, heat = tab["success"], tab["heat"]
    if g.fixed_refine:
        j, step = select_best(grid, succ, heat, success_tol), grid[1] - grid[0]
        fine = np.round(np.arange(grid[j] - step, grid[j] + step + 1e-12, g.fixed_refine), 7)
        fine = fine[(fine > 0) & (fine <= grid[-1] + step)]
        tab2 = amplitude_table(task, "train", idx, np.tile(fine, (len(idx), 1)), workers, use_cache, progress,
                               "best-fixed refinement")
        grid, succ, heat = _merge([tab, tab2], np.concatenate([grid, fine]))
    j = select_best(grid, succ, heat, success_tol)
    return _search("best-fixed", task, idx, grid.tolist(), succ, heat, j, t0, {"success_tol": success_tol})


def tune_oracle(task: str, success_tol: float = 0.0, workers=None, use_cache: bool = True,
                progress: bool = False) -> Search:
    """c of ``ContextOracle`` (2A = c x 2A* of each context) on the first ``n_train`` train
    entries: ``oracle`` grid, extended by ``oracle_below`` when the best c is its lowest."""
    g, t0 = grids_of(task), time.perf_counter()
    idx, tac, _ = bank_physics(task, "train", train_indices(task, g.n_train))
    rel = np.array(g.oracle)
    tab = amplitude_table(task, "train", idx, tac[:, None] * rel[None, :], workers, use_cache, progress,
                          "oracle search")
    succ, heat = tab["success"], tab["heat"]
    j = select_best(rel, succ, heat, success_tol)
    below = np.array([c for c in g.oracle_below if c < rel[0]])
    if j == 0 and len(below):
        low = amplitude_table(task, "train", idx, tac[:, None] * below[None, :], workers, use_cache, progress,
                              "oracle search below")
        rel = np.concatenate([below, rel])
        succ, heat = np.concatenate([low["success"], succ], axis=1), np.concatenate([low["heat"], heat], axis=1)
        j = select_best(rel, succ, heat, success_tol)
    return _search("oracle", task, idx, rel.tolist(), succ, heat, j, t0, {"success_tol": success_tol})


def per_state_choice(tab: dict) -> dict:
    """For each state (row of a table with "amps" [S, G] or "grid" [G]) its best amplitude
    (``select_best`` on its row alone), with the success, heat and half-cycles there."""
    succ, heat, steps = tab["success"], tab["heat"], tab["steps"]
    amps = np.broadcast_to(np.asarray(tab["amps"] if "amps" in tab else tab["grid"], dtype=np.float64), succ.shape)
    out = {"indices": [int(i) for i in tab["indices"]], "two_amp": [], "success": [], "heat": [], "steps": []}
    for k in range(succ.shape[0]):
        o = np.argsort(amps[k], kind="stable")
        j = o[select_best(amps[k][o], succ[k][o], heat[k][o])]
        out["two_amp"].append(float(amps[k, j]))
        out["success"].append(bool(succ[k, j]))
        out["heat"].append(float(heat[k, j]))
        out["steps"].append(int(steps[k, j]))
    return out


def per_state_bound(task: str, bank: str, indices: Sequence[int], workers=None, use_cache: bool = True,
                    progress: bool = False, policy: dict | None = None) -> dict:
    """Each state's best fixed amplitude (``per_state_choice``) on ``per_state`` (x the state's
    2A* when ``per_state_relative``), refined over +-1 step around each state's best by
    ``per_state_refine`` when set (``policy``: ``amplitude_table``'s ``base``)."""
    g = grids_of(task)
    idx, tac, _ = bank_physics(task, bank, indices)
    base = np.array(g.per_state)
    amps = tac[:, None] * base[None, :] if g.per_state_relative else np.tile(base, (len(idx), 1))
    tab = amplitude_table(task, bank, idx, amps, workers, use_cache, progress, "per-state bound", policy)
    if g.per_state_refine:
        best = [select_best(base, tab["success"][k], tab["heat"][k]) for k in range(len(idx))]
        step = base[1] - base[0]
        offs = np.arange(-step, step + 1e-12, g.per_state_refine)
        fine = amplitude_table(task, bank, idx, tac[:, None] * np.array([base[b] + offs for b in best]), workers,
                               use_cache, progress, "per-state refinement", policy)
        tab = {k: np.concatenate([tab[k], fine[k]], axis=1) if k != "indices" else tab[k] for k in tab}
    return per_state_choice(tab)


def train_C(task: str, n: int | None = None) -> float:
    """Mean of slope x 2A* over the first ``n`` (default ``n_train``) train entries' contexts."""
    _, tac, slope = bank_physics(task, "train", train_indices(task, grids_of(task).n_train if n is None else n))
    return float(np.mean(tac * slope))


def rule_specs(task: str, rule: str) -> tuple[list, dict]:
    """(the specs of a rule's tuning grid, the env kwargs it needs)."""
    g, spec = grids_of(task), task_spec(task)
    if rule == "oracle":
        return [{"policy": "oracle", "c": c} for c in g.oracle], spec.context_kwargs
    if rule == "eq11":
        return [{"policy": "eq11", "safety": s} for s in g.eq11], spec.context_kwargs
    if rule == "tension":
        if spec.varies:
            raise ValueError(f"the tension heuristic needs the known physical parameters: not for {task}")
        ref = reference_dead_swing(ObservationDecoder.for_task(task))
        return [{"policy": "tension", "gain": a, "safety": s, "dead_ref": ref}
                for a in g.tension_gain for s in g.tension_safety], {}
    if rule == "ladder":
        return [{"policy": "ladder", "first": f, "growth": q} for f in (g.ladder_first or g.fixed)
                for q in g.ladder_growth], {"observation": "partial"}
    C = train_C(task)
    if rule == "probe":
        return [{"policy": "probe", "first_swing": f, "safety": s, "growth": q, "C": C}
                for f in g.probe_first for s in g.probe_safety for q in g.probe_growth], {"observation": "partial"}
    if rule == "start-theta":
        return [{"policy": "start-theta", "safety": s, "k": k, "C": C}
                for k in g.theta_k for s in g.theta_safety], {"observation": "partial"}
    raise ValueError(f"no tuning grid for rule {rule!r}")


def tune_rule(task: str, rule: str, success_tol: float = 0.0, workers=None, use_cache: bool = True,
              progress: bool = False) -> Search:
    """The spec of ``rule`` (``rule_specs``) selected on the first ``n_rules`` train entries
    (ties: the earlier spec)."""
    t0 = time.perf_counter()
    specs, env_kwargs = rule_specs(task, rule)
    idx = train_indices(task, grids_of(task).n_rules)
    recs = state_results("outcomes", task, [("train", i, specs, env_kwargs) for i in idx], workers, use_cache,
                         progress, f"tune {rule}: {len(specs)} rule specs x {len(idx)} train states ({task})")
    succ = np.array([r["success"] for r in recs])
    heat = np.array([r["heat"] for r in recs])
    j = select_best(range(len(specs)), succ, heat, success_tol)
    return _search(rule, task, idx, specs, succ, heat, j, t0, {"env_kwargs": env_kwargs})


def gbm():
    from sklearn.ensemble import HistGradientBoostingRegressor

    return HistGradientBoostingRegressor(max_iter=300, learning_rate=0.05, random_state=0)


def fit_with_margin(what: str, kind: str, task: str, idx: list, X: np.ndarray, y: np.ndarray, key_parts: tuple,
                    t0: float, *, base: dict | None = None, label: str, spec_extra: dict | None = None,
                    extra: dict | None = None, workers=None, use_cache: bool = True, progress: bool = False) -> Search:
    """A learned one-swing policy's regressor and margin: ``gbm()`` on (X, y), y the log of each
    train entry ``idx[s]``'s best amplitude; 5-fold out-of-fold predictions f_oof and the margin m
    of the task's ``margin`` grid whose episodes ({**base, "two_amp": exp(f_oof + m)}, ``base``
    default the fixed amplitude) give the best ``select_best`` on those entries; the final
    regressor fitted on all rows, pickled in ``cache_dir()/<kind>/`` named by ``cache_key(kind,
    *key_parts)`` (fitted and written atomically unless cached and ``use_cache``). ``best``: the
    policy spec {"policy": what, "path", **spec_extra, "margin", "digest"}; ``extra``: the
    out-of-fold R^2, the margin and ``extra``."""
    import pickle

    from sklearn.model_selection import KFold, cross_val_predict

    oof = cross_val_predict(gbm(), X, y, cv=KFold(5, shuffle=True, random_state=0))
    margins = np.array(grids_of(task).margin)
    tam = components(task).action.two_amp_max
    tab = amplitude_table(task, "train", idx, np.minimum(np.exp(oof)[:, None] * np.exp(margins)[None, :], tam),
                          workers, use_cache, progress, label, base)
    j = select_best(margins, tab["success"], tab["heat"])
    d = cache_dir() / kind
    d.mkdir(exist_ok=True)
    path = d / f"{cache_key(kind, *key_parts)}.pkl"
    if not (use_cache and path.is_file()):
        model = gbm().fit(X, y)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(pickle.dumps(model))
        os.replace(tmp, path)
    m = float(margins[j])
    best = {"policy": what, "path": str(path), **(spec_extra or {}), "margin": m, "digest": file_digest(path)}
    r2 = float(1.0 - np.mean((y - oof) ** 2) / np.var(y))
    return Search(what, task, "train", len(idx), margins.tolist(), tab["success"].mean(0).tolist(),
                  tab["heat"].mean(0).tolist(), best, float(tab["success"][:, j].mean()),
                  float(tab["heat"][:, j].mean()), time.perf_counter() - t0,
                  {"oof_r2": r2, "margin": m, **(extra or {})})


def fit_supervised(task: str, workers=None, use_cache: bool = True, progress: bool = False) -> Search:
    """The "read the chain" baseline's regressor and margin (``fit_with_margin``): on the first
    ``n_supervised`` train entries, the log of each state's per-state best amplitude
    (``per_state_bound``) regressed on its reset observation (the task's default, full view),
    the margin's episodes fixed amplitudes 2A = exp(f_oof + m), the regressor pickled in
    ``cache_dir()/supervised/``. ``best``: the policy spec {"policy": "supervised", "path",
    "margin", "digest"}; ``extra``: the out-of-fold R^2 and the margin."""
    import sklearn

    g, t0, spec = grids_of(task), time.perf_counter(), task_spec(task)
    idx = train_indices(task, g.n_supervised)
    ch = per_state_bound(task, "train", idx, workers, use_cache, progress)
    X = start_observations(task, "train", idx).astype(np.float64)
    y = np.log(np.array(ch["two_amp"]))
    key = (spec.env_id, spec.kwargs, banks_of(task)["train"].fingerprint(idx), hashlib.sha256(y.tobytes()).hexdigest(),
           sklearn.__version__)
    return fit_with_margin("supervised", "supervised", task, idx, X, y, key, t0, label="supervised margin",
                           workers=workers, use_cache=use_cache, progress=progress)
