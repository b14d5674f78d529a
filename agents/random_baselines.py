"""Baselines and ceilings of the randomised tasks (issue 12), with the SB3 ``predict`` interface.

Tasks ``random_unjam`` (``SliderChainRandom-v0``: creep D = 10) and ``random_position``
(``SliderChainRandomPosition-v0``: land in 20 +- 1): every episode has its own hidden context
(tan_alpha, l0, mu_s, mu_d), so 2A* = (N / l0)(mu_d cos a - sin a) and the eq.-11 slope
l0 (N / 2) tan(a) / mu_d move from episode to episode. The machinery is ``agents.baselines``'
(``BaselinePolicy.predict``, ``rollout``, ``run_bank``, ``select_best``, ``per_state_choice``,
``PerStateBest``, the on-disk cache); what is new is what each rule may read and the searches'
grids, which follow the context.

Policies (each ``predict(obs, state, episode_start, deterministic) -> (actions, state)``):

* ``FixedAmplitude`` (``agents.baselines``): (a) the best fixed amplitude over the training
  contexts (``best_fixed``: ``select_best`` on a grid of 2A over a training subset: the
  highest success rate, then the lowest mean heat).
* ``ContextOracle(decoder, c)``: (b) the context oracle, 2A = c x 2A* of the episode's own
  context every half-cycle, c tuned on the training subset (``tune_oracle``). **Mechanism**: it
  reads 2A* from the context features the env appends with ``context_obs=True`` (the last five
  entries; ``ContextObservationDecoder.context`` inverts their affine map), so it is evaluated
  on the same bank entries with ``context_obs=True``: an honest policy of the env's oracle view,
  not a side channel into ``info``. Because c x 2A* creeps ~C (c - 1) per half-cycle with
  C = slope x 2A* = N^2 tan(a) (mu_d cos a - sin a) / (2 mu_d) in [51.7, 54.6] over the
  training box, one c suits every context, which is what makes this the "best fixed amplitude
  for each context's true parameters".
* ``Eq11True(decoder, safety)``: (c) the eq.-11 feedback rule with the true parameters: the next
  swing s = 2A* + safety d / slope (d the distance left, 2A* and slope l0 (N/2) tan(a) / mu_d
  of the context, decoded from the features as the oracle does), 2A = 2 (s - |theta|); safety
  tuned on the training subset (``tune_eq11_true``).
* ``ProbingRule(decoder, first_swing, safety, growth, C)``: (d) knows no parameters. It swings
  ``first_swing`` (an absolute swing |d theta|, tuned), then, while nothing creeps, ``growth``
  x the last swing; the first creeping swing s with jump j > ``ONSET_JUMP`` gives the estimate
  2A* ~ s C / (C + j) (eq. 11 with slope x 2A* = C, nearly a constant of the training box, see
  the oracle), and every later swing inverts eq. 11 with that estimate:
  s = 2A*_est (1 + safety d / C) (each later creeping swing refreshes the estimate). It reads
  only the displacement, the last jump and theta, so it runs on the full and the partial
  observation. C is the mean of slope x 2A* over the training subset's contexts, first_swing
  and safety are tuned on the training subset (``tune_probe``), growth is fixed at 1.15 (a
  wider step wastes a whole sub-critical swing less often but overshoots 2A* by up to 15 %).
* ``StartThetaRule(decoder, safety, k)``: a hand-written rule that reads what the start state
  leaks. The bank procedure jams each chain by cycling it at 2A0 = 0.962-1.017 x its own 2A*, so
  the start theta = +-A0 gives 2A* to +-2.8 % without any probing: 2A*_est = k x 2 |theta_0|,
  then the eq.-11 inversion above (C as the probing rule's). It runs on the partial observation
  (theta is in it); it shows what a partial-observation agent can read without probing.
* ``PerStateBest`` (``agents.baselines``): (e) the per-state bound, the best fixed amplitude of
  each evaluated state found on that very state (``per_state_bound``: a grid of r x 2A* of the
  state's context, then a finer grid around each state's best; it sees the future).
* ``SimulatorPlanner(task)``: (f) the ceiling of sequential strategies. Bound to the env it acts
  in (``bind(env)``, done by ``evaluate_random``), it copies the env's state
  (``get_state``/``set_state`` on a private ``deepcopy`` of the env) and searches over plans of
  one or two swings: the cheapest single swing that finishes (unjam: x >= D; position: lands in
  the window), found by a scan of 12 amplitudes then bisection; and for each of ~10 first swings
  that do not finish (0, i.e. a pure phase flip, up to 0.98 x the single swing), the cheapest
  finishing second swing, with a refinement of the best first swing between its grid
  neighbours. It executes the first action of the cheapest plan and keeps the rest while the
  env does what the simulation said (bit for bit; else it replans). It reads the simulator, so
  it is a ceiling, not a policy. Bisection assumes that the displacement of one swing grows with
  its amplitude (true of the staircase up to small non-monotone steps), so the ceiling is a
  lower estimate of what a perfect planner of two swings gets.

Searches (cached as npz/JSON in ``agents.baselines.cache_dir()`` keyed by the task, the bank
entries' fingerprint, the grid and the env kwargs) run their episodes on
``slider_env.sweep.parallel.parallel_map`` (chunks of states; ``workers`` processes, default
``$SLIDER_CHAIN_AGENT_WORKERS`` or 1), in a fixed order, so the results do not depend on the
number of workers. Tuning uses only the first ``TRAIN_SUBSET`` = 512 entries of the train bank
(best fixed amplitude, oracle c; 4096 would cost 8x more for one number whose sampling error on
512 states is already below the grid step), the rules' 2-D grids the first ``RULE_SUBSET`` = 256;
evaluation uses the held-out sets (``agents.evaluate_random``).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import baselines as B

RANDOM_TASKS = tuple(B.RANDOM_TASK_ENV_IDS)
#: Training entries used by every search (the first ones of the train bank).
TRAIN_SUBSET = 512
#: A jump larger than this (distance units) counts as creep for the probing rule.
ONSET_JUMP = 0.01
#: Growth of the probing rule's swing while nothing creeps.
PROBE_GROWTH = 1.15
#: Grids. Absolute 2A of the best fixed amplitude (coarse; refined around the best):
FIXED_GRID = {"random_unjam": tuple(round(0.0100 + 1e-4 * i, 7) for i in range(101)),      # 0.0100-0.0200
              "random_position": tuple(round(0.0040 + 1.5e-4 * i, 7) for i in range(121))}  # 0.0040-0.0220
FIXED_REFINE_STEP = 1e-5
#: Multiples r of 2A* of the context oracle's c (step 0.005, no refinement: c is one number):
REL_GRID = {"random_unjam": tuple(round(1.10 + 0.005 * i, 4) for i in range(121)),          # 1.10-1.70
            "random_position": tuple(round(1.04 + 0.005 * i, 4) for i in range(153))}      # 1.04-1.80
#: ... extended below its lower edge by this grid when the best c sits on that edge (position:
#: success keeps rising toward c = 1 as the creep per swing shrinks; on the 512 training entries
#: it was 65 % at the edge c = 1.04, 2026-12-16), so that the oracle is not an artefact of the grid:
REL_BELOW = {"random_unjam": (), "random_position": tuple(round(0.98 + 0.005 * i, 4) for i in range(12))}  # 0.98-1.035
#: ... and of the per-state bound (coarse, step 0.01, then step ``REL_REFINE_STEP`` over +-0.01
#: around each state's best: 2A to ~4e-6, finer than the 2-3 % spread of the thresholds):
PER_STATE_GRID = {"random_unjam": tuple(round(1.10 + 0.01 * i, 4) for i in range(61)),     # 1.10-1.70
                  "random_position": tuple(round(1.04 + 0.01 * i, 4) for i in range(77))}  # 1.04-1.80
REL_REFINE_STEP = 0.0005
SAFETY_GRID = tuple(round(0.70 + 0.02 * i, 3) for i in range(51))                          # 0.70-1.70
#: The probing rule's first swing |d theta| (it cannot be smaller than |theta_0|) and safety:
PROBE_FIRST_GRID = {"random_unjam": tuple(round(0.0060 + 0.001 * i, 5) for i in range(9)),   # 0.006-0.014
                    "random_position": tuple(round(0.0040 + 0.00075 * i, 5) for i in range(9))}  # 0.004-0.010
PROBE_SAFETY_GRID = (0.6, 0.8, 1.0, 1.2, 1.4, 1.7, 2.0)
THETA_K_GRID = (0.98, 1.0, 1.02)
THETA_SAFETY_GRID = (0.6, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.6, 1.8, 2.0)
#: Training entries of the rules' tuning (the first ones of the train bank; fewer than
#: ``TRAIN_SUBSET``: their grids are 2-D and the episodes longer).
RULE_SUBSET = 256


def check_random_task(task: str) -> str:
    if task not in RANDOM_TASKS:
        raise ValueError(f"task must be one of {RANDOM_TASKS}, got {task!r}")
    return task


def agent_workers(workers=None) -> int:
    """Processes of the searches: ``workers``, else ``$SLIDER_CHAIN_AGENT_WORKERS``, else 1."""
    if workers is None:
        env = os.environ.get("SLIDER_CHAIN_AGENT_WORKERS", "")
        if not env:
            return 1
        try:
            workers = int(env)
        except ValueError:
            raise ValueError(f"$SLIDER_CHAIN_AGENT_WORKERS must be an integer >= 1, got {env!r}") from None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return workers


# ---------------------------------------------------------------------------------- decoding
class ContextObservationDecoder(B.ObservationDecoder):
    """``ObservationDecoder`` of the randomised envs (``ContextObservationBuilder`` layouts).

    The same entries as v0's (the base layout comes first), with the progress entry at
    ``base_dim - 1`` (the context features, with ``context_obs=True``, come after it), the
    tensions over the envelope's fixed bounds, and no physical parameters: ``params`` is None
    (the context is hidden). ``context(obs)`` decodes the context features (``context_obs=True``
    only); ``jump(obs)`` the last centre-of-mass jump (full: its entry; partial: the newest of
    the history).
    """

    def __init__(self, observer, two_amp_max: float):
        base = observer.base
        self.observer = observer
        self.params = None
        self.mode = observer.mode
        self.dim = observer.dim
        self.base_dim = observer.base_dim
        self.n = base.n
        self.task = base.task.name
        self.target_distance = float(base.task.target_distance)
        self.delta = float(getattr(base.task, "delta", 0.0))
        self.p_off, self.p_sgn = base.p_off, base.p_sgn
        self.a_max = float(base.a_max)
        self.i_theta = base.i_theta
        self.history = base.history
        self.bounds = np.asarray(observer.bounds, dtype=np.float64)
        self.two_amp_max = float(two_amp_max)
        self.context_obs = bool(observer.context_obs)
        self.space = observer.context_space

    @classmethod
    def from_env(cls, env) -> "ContextObservationDecoder":
        e = getattr(env, "unwrapped", env)
        e = getattr(e, "venv", e)
        while not hasattr(e, "observer") and hasattr(e, "venv"):
            e = e.venv
        if not hasattr(e.observer, "context_space"):
            raise ValueError("ContextObservationDecoder needs a randomised env (SliderChainRandom*-v0)")
        return cls(e.observer, e.two_amp_max)

    @classmethod
    def for_task(cls, task: str, **env_kwargs) -> "ContextObservationDecoder":
        from slider_env.envs.random_chain import make_random_components

        c = make_random_components(task=B.env_task(check_random_task(task)), **env_kwargs)
        return cls(c.observer, c.two_amp_max)

    def progress(self, obs) -> np.ndarray:
        y = obs[:, self.base_dim - 1].astype(np.float64)
        return y / np.maximum(1.0 - np.abs(y), 1e-12)

    def jump(self, obs) -> np.ndarray:
        i = self.n + 1 if self.mode == "full" else self.history - 1  # full: T_0..T_{N-2}, theta, phase, jump
        y = obs[:, i].astype(np.float64)
        return y / np.maximum(1.0 - np.abs(y), 1e-12) * self.target_distance

    def context(self, obs) -> dict:
        """The context decoded from the features: tan_alpha, l0, mu_s, mu_d, two_amp_critical,
        eq11_slope ([K] arrays; float32 features give ~1e-7 relative precision)."""
        if not self.context_obs:
            raise ValueError("the context features are only in the observation with context_obs=True")
        f = obs[:, self.base_dim:self.base_dim + 5].astype(np.float64)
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


def decoder_for(task: str, **env_kwargs) -> ContextObservationDecoder:
    return ContextObservationDecoder.for_task(task, **env_kwargs)


# ---------------------------------------------------------------------------------- policies
class ContextOracle(B.BaselinePolicy):
    """2A = c x 2A* of the episode's context, read from the context features (module docstring)."""

    name = "oracle"

    def __init__(self, decoder: ContextObservationDecoder, c: float):
        super().__init__(decoder.two_amp_max)
        if not decoder.context_obs:
            raise ValueError("ContextOracle reads the context features: it needs context_obs=True")
        c = float(c)
        if not (math.isfinite(c) and c > 0):
            raise ValueError(f"c must be a real number > 0, got {c!r}")
        self.decoder, self.c = decoder, c

    def two_amps(self, obs, state, episode_start):
        return self.c * self.decoder.context(obs)["two_amp_critical"], state

    def describe(self):
        return {"name": self.name, "c": self.c}


class Eq11True(B.Eq11Feedback):
    """The eq.-11 rule with the context's true 2A* and slope (read from the context features)."""

    name = "eq11-true"

    def __init__(self, decoder: ContextObservationDecoder, safety: float = 1.0):
        if not decoder.context_obs:
            raise ValueError("Eq11True reads the context features: it needs context_obs=True")
        super().__init__(decoder, safety)

    def swing(self, obs):
        ctx = self.decoder.context(obs)
        d = np.maximum(self.decoder.distance_left(obs), 0.0)
        return ctx["two_amp_critical"] + self.safety * d / ctx["eq11_slope"]


def _rows_state(state, K: int, width: int, episode_start) -> tuple[np.ndarray, np.ndarray]:
    """(state array [K, width] with NaN rows for new episodes, the start mask [K])."""
    st = np.full((K, width), np.nan) if state is None else np.array(state, dtype=np.float64).reshape(K, width)
    starts = np.ones(K, dtype=bool) if episode_start is None else np.asarray(episode_start, bool).reshape(K)
    if state is None:
        starts[:] = True
    st[starts] = np.nan
    return st, starts


class ProbingRule(B.BaselinePolicy):
    """Probe upwards from ``first_swing`` until creep starts, estimate 2A*, invert eq. 11.

    Per half-cycle, from the observation only: the last swing |theta_now - theta_prev|, its jump
    j (decoded) and the distance left d. While no estimate exists, a swing that does not creep
    (j <= ``ONSET_JUMP``) is followed by ``growth`` x it; a creeping swing s sets (or refreshes)
    2A*_est = s C / (C + j); with an estimate, a swing that did not creep means the estimate was
    too low, and it grows by ``growth``. The next swing is 2A*_est (1 + safety d / C), so
    2A = 2 (swing - |theta|) (>= 0). ``start_k``: start with the estimate k x 2 |theta_0| instead
    of probing (``StartThetaRule``). SB3 ``state`` per row: (2A*_est or NaN, previous theta).
    """

    name = "probe"

    def __init__(self, decoder: ContextObservationDecoder, first_swing: float | None = None, safety: float = 1.0,
                 growth: float = PROBE_GROWTH, C: float = 53.0, start_k: float | None = None):
        super().__init__(decoder.two_amp_max)
        if (first_swing is None) == (start_k is None):
            raise ValueError("give exactly one of first_swing (probe from it) and start_k (estimate from theta_0)")
        checks = [("safety", safety, 0.0), ("growth", growth, 1.0), ("C", C, 0.0)]
        checks += [("first_swing", first_swing, 0.0)] if first_swing is not None else [("start_k", start_k, 0.0)]
        for nm, v, lo in checks:
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (math.isfinite(v) and v > lo):
                raise ValueError(f"{nm} must be a real number > {lo}, got {v!r}")
        self.decoder = decoder
        self.first_swing = None if first_swing is None else float(first_swing)
        self.start_k = None if start_k is None else float(start_k)
        self.safety, self.growth, self.C = float(safety), float(growth), float(C)

    def two_amps(self, obs, state, episode_start):
        K = obs.shape[0]
        st, starts = _rows_state(state, K, 2, episode_start)
        theta = self.decoder.theta(obs)
        d = np.maximum(self.decoder.distance_left(obs), 0.0)
        j = self.decoder.jump(obs)
        swing = np.zeros(K)
        for k in range(K):
            if starts[k]:
                if self.start_k is not None:
                    st[k, 0] = self.start_k * 2.0 * abs(theta[k])
                else:
                    swing[k] = self.first_swing
                    continue
            else:
                last = abs(theta[k] - st[k, 1])
                if j[k] > ONSET_JUMP:
                    st[k, 0] = last * self.C / (self.C + j[k])   # refresh the estimate from this creep
                elif np.isnan(st[k, 0]):
                    swing[k] = last * self.growth               # still probing
                    continue
                else:
                    st[k, 0] *= self.growth                     # no creep: the estimate was too low
            swing[k] = st[k, 0] * (1.0 + self.safety * d[k] / self.C)
        st[:, 1] = theta
        return 2.0 * np.maximum(swing - np.abs(theta), 0.0), st

    def describe(self):
        return {"name": self.name, "first_swing": self.first_swing, "start_k": self.start_k,
                "safety": self.safety, "growth": self.growth, "C": self.C}


class StartThetaRule(ProbingRule):
    """``ProbingRule`` that starts from 2A*_est = k x 2 |theta_0| (module docstring) instead of probing."""

    name = "start-theta"

    def __init__(self, decoder: ContextObservationDecoder, safety: float = 1.0, k: float = 1.0, C: float = 53.0,
                 growth: float = PROBE_GROWTH):
        super().__init__(decoder, None, safety, growth, C, start_k=k)


class SimulatorPlanner(B.BaselinePolicy):
    """Plans of one or two swings searched on a copy of the env's simulator (module docstring).

    ``bind(env)`` attaches it to the (single, ``gym.make``) env it acts in; ``predict`` then
    checks that the observation is that env's current one, and returns the first action of the
    cheapest plan. SB3 ``state``: unused (the plan is kept in the planner, per bound env).
    Counters: ``n_sims`` (simulated half-cycles), ``n_plans``.
    """

    name = "planner"
    SCAN = 12
    BISECT = 12
    FIRST = (0.0, 0.2, 0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.98)

    def __init__(self, task: str, two_amp_max: float = 0.03):
        super().__init__(two_amp_max)
        self.task = B.env_task(check_random_task(task))
        self.env = None
        self.sim = None
        self._plan: list = []
        self._expect = None
        self.n_sims = 0
        self.n_plans = 0

    def bind(self, env) -> "SimulatorPlanner":
        u = env.unwrapped
        if not hasattr(u, "get_state"):
            raise ValueError("SimulatorPlanner needs a randomised env with get_state/set_state")
        self.env = env
        self.sim = copy.deepcopy(u)
        self.two_amp_max = float(u.two_amp_max)
        self._plan, self._expect = [], None
        return self

    # -- simulation
    def _step(self, snap, two_amp: float):
        """(snap after, x, heat, terminated, success, obs) of one half-cycle of 2A from ``snap``."""
        s = self.sim
        s.set_state(snap)
        obs, _, term, _, info = s.step(s.action_for_two_amp(float(two_amp)))
        self.n_sims += 1
        ok = bool(info["is_success"]) if self.task == "position" else bool(term)
        return s.get_state(), float(info["displacement"]), float(info["heat"]), bool(term), ok, obs

    def _target(self) -> float:
        u = self.sim
        return float(u.task.target_distance) - (float(u.task.delta) if self.task == "position" else 0.0)

    def _reach(self, snap):
        """The smallest single swing whose displacement reaches the target (unjam D, position
        D - delta) from ``snap``: (2A, result of ``_step``) or None; a scan of ``SCAN`` amplitudes
        then ``BISECT`` bisections."""
        lo_x = self._target()
        grid = np.linspace(0.0, self.two_amp_max, self.SCAN + 1)[1:]
        prev, hit = 0.0, None
        for a in grid:
            r = self._step(snap, a)
            if r[1] >= lo_x:
                hit = (a, r)
                break
            prev = a
        if hit is None:
            return None
        hi, rhi = hit
        lo = prev
        for _ in range(self.BISECT):
            mid = 0.5 * (lo + hi)
            r = self._step(snap, mid)
            if r[1] >= lo_x:
                hi, rhi = mid, r
            else:
                lo = mid
        return hi, rhi

    def _finish(self, snap):
        """(reach 2A or None, the cheapest single finishing swing (2A, heat, obs) or None): for
        unjam reaching D finishes; for position the reaching swing must land in the window."""
        r = self._reach(snap)
        if r is None:
            return None, None
        a, res = r
        return a, ((a, res[2], res[5]) if res[4] else None)

    def _two(self, snap, a1: float):
        r1 = self._step(snap, a1)
        if r1[3]:  # the episode ended with the first swing: not a two-swing plan
            return None
        _, f = self._finish(r1[0])
        if f is None:
            return None
        return (r1[2] + f[1], [a1, f[0]], r1[5])

    def plan(self, snap) -> tuple[float, list, np.ndarray | None]:
        """(predicted heat, [2A ...], predicted observation after the first action)."""
        self.n_plans += 1
        best = None
        reach, one = self._finish(snap)
        if one is not None:
            best = (one[1], [one[0]], one[2])
        # first swings: fractions of the smallest swing that reaches the target (all the range if none)
        scale = reach if reach is not None else self.two_amp_max
        cands = []
        for f in self.FIRST:
            c = self._two(snap, f * scale)
            cands.append((f, c))
            if c is not None and (best is None or c[0] < best[0]):
                best = c
        # refinement of the best first swing between its grid neighbours
        ok = [(f, c) for f, c in cands if c is not None]
        if ok:
            i = min(range(len(ok)), key=lambda m: ok[m][1][0])
            fb = ok[i][0]
            j = self.FIRST.index(fb)
            lo = self.FIRST[j - 1] if j > 0 else fb
            hi = self.FIRST[j + 1] if j + 1 < len(self.FIRST) else min(1.0, fb + 0.02)
            for f in np.linspace(lo, hi, 6)[1:-1]:
                c = self._two(snap, float(f) * scale)
                if c is not None and c[0] < best[0]:
                    best = c
        if best is None:
            # nothing finishes within two swings: the largest first swing that keeps the episode
            # going (the most progress), then replan
            for f in reversed(self.FIRST):
                r = self._step(snap, f * scale)
                if not r[3]:
                    return (float("inf"), [f * scale], r[5])
            return (float("inf"), [self.two_amp_max], None)
        return best

    # -- policy
    def two_amps(self, obs, state, episode_start):
        if obs.shape[0] != 1:
            raise ValueError("SimulatorPlanner acts in one bound env: obs must be a single observation")
        if self.env is None:
            raise ValueError("SimulatorPlanner is not bound to an env: call bind(env) first")
        u = self.env.unwrapped
        cur = u._observation()
        if not np.array_equal(cur, obs[0]):
            raise ValueError("SimulatorPlanner: the observation is not its bound env's current one")
        start = episode_start is None or bool(np.asarray(episode_start).reshape(-1)[0])
        if start or not self._plan or self._expect is None or not np.array_equal(self._expect, cur):
            # plan from the env's current state; keep the rest of the plan and the observation
            # the simulation predicts after its first action
            _, plan, self._expect = self.plan(u.get_state())
            a, self._plan = plan[0], list(plan[1:])
        else:
            # the env did what the simulation said: the plan's next action, then replan
            a = self._plan.pop(0)
            self._expect = None
        return np.array([a]), state

    def describe(self):
        return {"name": self.name, "n_sims": self.n_sims, "n_plans": self.n_plans}


# ---------------------------------------------------------------------------------- tables
def _fingerprint(bank, indices) -> str:
    h = hashlib.sha256()
    idx = np.asarray(indices, dtype=np.int64)
    h.update(np.ascontiguousarray(bank.context[idx]).tobytes())
    h.update(np.ascontiguousarray(bank.u[idx]).tobytes())
    h.update(np.ascontiguousarray(bank.theta[idx]).tobytes())
    return h.hexdigest()[:16]


def bank_info(task: str, bank: str, indices=None, env_kwargs: dict | None = None):
    """(indices, contexts' 2A* [S], fingerprint) of bank entries."""
    env = B.make_env(task, **(env_kwargs or {}))
    try:
        b = env.unwrapped.banks[bank]
        n = len(b)
        idx = list(range(n)) if indices is None else [int(i) for i in indices]
        if any(not (0 <= i < n) for i in idx):
            raise ValueError(f"indices must lie in 0..{n - 1} for bank {bank!r}")
        N = env.unwrapped.space.n_sliders
        tac = np.array([b.context_of(i).params(N).two_amp_critical for i in idx])
        slope = np.array([b.context_of(i).params(N).eq11_slope for i in idx])
        return idx, tac, slope, _fingerprint(b, idx)
    finally:
        env.close()


def _table_chunk(args):
    """Worker: fixed-amplitude episodes amps [s, g] on the chunk's states."""
    task, bank, idx, amps, env_kwargs = args
    env = B.make_env(task, **env_kwargs)
    u = env.unwrapped
    S, G = amps.shape
    succ = np.zeros((S, G), dtype=bool)
    heat = np.zeros((S, G))
    steps = np.zeros((S, G), dtype=np.int64)
    for k, i in enumerate(idx):
        for j in range(G):
            succ[k, j], heat[k, j], steps[k, j] = B._fixed_episode(env, task, bank, i, u.action_for_two_amp(amps[k, j]))
    env.close()
    return succ, heat, steps


def amplitude_table(task: str, bank: str, indices: Sequence[int], amps: np.ndarray, env_kwargs: dict | None = None,
                    workers: int | None = None, use_cache: bool = True, progress: bool = False,
                    label: str = "table") -> dict:
    """success, heat, steps [S, G] of fixed-amplitude episodes: state ``indices[s]`` with 2A =
    ``amps[s, g]`` every half-cycle. Run on ``parallel_map`` in chunks of states; cached."""
    from slider_env.sweep.parallel import parallel_map

    check_random_task(task)
    env_kwargs = dict(env_kwargs or {})
    idx = [int(i) for i in indices]
    amps = np.asarray(amps, dtype=np.float64)
    if amps.shape[0] != len(idx):
        raise ValueError(f"amps must have one row per state ({len(idx)}), got shape {amps.shape}")
    _, _, _, fp = bank_info(task, bank, idx, env_kwargs)
    key = B._key(task, bank, fp, hashlib.sha256(amps.tobytes()).hexdigest(), env_kwargs, "v1")
    path = B.cache_dir() / f"rtable_{task}_{bank}_{label}_{key}.npz"
    if use_cache and path.exists():
        d = np.load(path)
        return {k: d[k] for k in d.files}
    t0 = time.perf_counter()
    w = agent_workers(workers)
    n_chunks = max(1, min(len(idx), 8 * w))
    parts = np.array_split(np.arange(len(idx)), n_chunks)
    items = [(task, bank, [idx[p] for p in part], amps[part], env_kwargs) for part in parts if len(part)]
    res = parallel_map(_table_chunk, items, workers=w, progress=progress, desc=f"{label} ({task}, {bank})",
                       unit="chunk")
    out = {"indices": np.array(idx), "amps": amps, "success": np.concatenate([r[0] for r in res]),
           "heat": np.concatenate([r[1] for r in res]), "steps": np.concatenate([r[2] for r in res]),
           "wall_s": np.array(time.perf_counter() - t0), "workers": np.array(w)}
    tmp = path.with_suffix(".tmp.npz")  # written even with use_cache=False (it only skips reading)
    np.savez_compressed(tmp, **out)
    os.replace(tmp, path)
    return out


@dataclass
class RandomSearch:
    """A search's result: the grid, success rate and mean heat per value, the selected value."""

    what: str
    task: str
    bank: str
    n_states: int
    grid: list
    success_rate: list
    mean_heat: list
    best: float
    best_success_rate: float
    best_mean_heat: float
    wall_s: float
    extra: dict = field(default_factory=dict)

    def to_dict(self):
        return dict(self.__dict__)


def _train_indices(n: int | None) -> list:
    return list(range(TRAIN_SUBSET if n is None else int(n)))


def best_fixed(task: str, success_tol: float = 0.0, n_train: int | None = None, workers=None,
               use_cache: bool = True, progress: bool = False) -> RandomSearch:
    """(a) The best fixed 2A over the training subset: ``FIXED_GRID`` then a grid of step
    ``FIXED_REFINE_STEP`` over +-1 coarse step around the best; ``select_best`` (with
    ``success_tol``: the cheapest within that many points of the highest success rate)."""
    check_random_task(task)
    idx = _train_indices(n_train)
    coarse = np.array(FIXED_GRID[task])
    t0 = time.perf_counter()
    tab = amplitude_table(task, "train", idx, np.tile(coarse, (len(idx), 1)), workers=workers, use_cache=use_cache,
                          progress=progress, label="fixed")
    j = B.select_best(coarse, tab["success"], tab["heat"], success_tol)
    step = coarse[1] - coarse[0]
    fine = np.round(np.arange(coarse[j] - step, coarse[j] + step + 1e-12, FIXED_REFINE_STEP), 7)
    fine = fine[(fine > 0) & (fine <= coarse[-1] + step)]
    tab2 = amplitude_table(task, "train", idx, np.tile(fine, (len(idx), 1)), workers=workers, use_cache=use_cache,
                           progress=progress, label="fixed-fine")
    grid = np.concatenate([coarse, fine])
    succ = np.concatenate([tab["success"], tab2["success"]], axis=1)
    heat = np.concatenate([tab["heat"], tab2["heat"]], axis=1)
    order = np.argsort(grid, kind="stable")
    grid, succ, heat = grid[order], succ[:, order], heat[:, order]
    grid, first = np.unique(grid, return_index=True)
    succ, heat = succ[:, first], heat[:, first]
    jb = B.select_best(grid, succ, heat, success_tol)
    return RandomSearch("best-fixed", task, "train", len(idx), grid.tolist(), succ.mean(0).tolist(),
                        heat.mean(0).tolist(), float(grid[jb]), float(succ[:, jb].mean()), float(heat[:, jb].mean()),
                        time.perf_counter() - t0, {"success_tol": success_tol,
                                                   "table_wall_s": float(tab["wall_s"] + tab2["wall_s"])})


def tune_oracle(task: str, n_train: int | None = None, success_tol: float = 0.0, workers=None,
                use_cache: bool = True, progress: bool = False) -> RandomSearch:
    """(b) c of ``ContextOracle`` on the training subset: 2A = c x 2A*(context), c on ``REL_GRID``
    (and ``REL_BELOW`` when the best c is ``REL_GRID``'s lowest)."""
    check_random_task(task)
    idx, tac, _, _ = bank_info(task, "train", _train_indices(n_train))
    rel = np.array(REL_GRID[task])
    t0 = time.perf_counter()
    tab = amplitude_table(task, "train", idx, tac[:, None] * rel[None, :], workers=workers, use_cache=use_cache,
                          progress=progress, label="oracle")
    succ, heat, wall = tab["success"], tab["heat"], float(tab["wall_s"])
    j = B.select_best(rel, succ, heat, success_tol)
    below = np.array([c for c in REL_BELOW.get(task, ()) if c < rel[0]])
    if j == 0 and len(below):
        low = amplitude_table(task, "train", idx, tac[:, None] * below[None, :], workers=workers,
                              use_cache=use_cache, progress=progress, label="oracle-below")
        rel = np.concatenate([below, rel])
        succ = np.concatenate([low["success"], succ], axis=1)
        heat = np.concatenate([low["heat"], heat], axis=1)
        wall += float(low["wall_s"])
        j = B.select_best(rel, succ, heat, success_tol)
    return RandomSearch("oracle", task, "train", len(idx), rel.tolist(), succ.mean(0).tolist(),
                        heat.mean(0).tolist(), float(rel[j]), float(succ[:, j].mean()),
                        float(heat[:, j].mean()), time.perf_counter() - t0,
                        {"success_tol": success_tol, "table_wall_s": wall})


def per_state_bound(task: str, bank: str, indices: Sequence[int], workers=None, use_cache: bool = True,
                    progress: bool = False) -> dict:
    """(e) The per-state best fixed amplitude of each state: ``PER_STATE_GRID`` x the state's 2A*, then
    a grid of step ``REL_REFINE_STEP`` over +-1 coarse step around each state's best (the best of
    both by ``select_best`` on that state's row). Returns per_state_choice's dict (+ grids)."""
    check_random_task(task)
    idx, tac, _, _ = bank_info(task, bank, indices)
    rel = np.array(PER_STATE_GRID[task])
    tab = amplitude_table(task, bank, idx, tac[:, None] * rel[None, :], workers=workers, use_cache=use_cache,
                          progress=progress, label="per-state")
    best = [B.select_best(rel, tab["success"][k], tab["heat"][k]) for k in range(len(idx))]
    step = rel[1] - rel[0]
    offs = np.arange(-step, step + 1e-12, REL_REFINE_STEP)
    fine_rel = np.array([rel[b] + offs for b in best])
    tab2 = amplitude_table(task, bank, idx, tac[:, None] * fine_rel, workers=workers, use_cache=use_cache,
                           progress=progress, label="per-state-fine")
    amps = np.concatenate([tab["amps"], tab2["amps"]], axis=1)
    succ = np.concatenate([tab["success"], tab2["success"]], axis=1)
    heat = np.concatenate([tab["heat"], tab2["heat"]], axis=1)
    steps = np.concatenate([tab["steps"], tab2["steps"]], axis=1)
    choice = {"indices": idx, "two_amp": [], "success": [], "heat": [], "steps": [], "rel": []}
    for k in range(len(idx)):
        o = np.argsort(amps[k], kind="stable")
        jb = o[B.select_best(amps[k][o], succ[k][o], heat[k][o])]
        choice["two_amp"].append(float(amps[k, jb]))
        choice["rel"].append(float(amps[k, jb] / tac[k]))
        choice["success"].append(bool(succ[k, jb]))
        choice["heat"].append(float(heat[k, jb]))
        choice["steps"].append(int(steps[k, jb]))
    choice["wall_s"] = float(tab["wall_s"] + tab2["wall_s"])
    return choice


def per_state_policy(task: str, banks: dict, workers=None, use_cache: bool = True, progress: bool = False):
    """``PerStateBest`` over several banks: ``banks`` = {bank name: indices}; the start
    observations (full, hidden context) of every state with the amplitude of its bound."""
    obs, amps, choices = [], [], {}
    for bank, indices in banks.items():
        ch = per_state_bound(task, bank, indices, workers, use_cache, progress)
        choices[bank] = ch
        obs.append(start_observations(task, bank, ch["indices"]))
        amps.append(np.array(ch["two_amp"]))
    dec = decoder_for(task)
    pol = B.PerStateBest(np.concatenate(obs), np.concatenate(amps), dec.two_amp_max)
    pol.choice = choices
    return pol


def start_observations(task: str, bank: str, indices, env_kwargs: dict | None = None) -> np.ndarray:
    env = B.make_env(task, **(env_kwargs or {}))
    try:
        return np.stack([env.reset(options={"bank": bank, "index": int(i)})[0] for i in indices])
    finally:
        env.close()


# ---------------------------------------------------------------------------------- rule tuning
def _rule_chunk(args):
    """Worker: every rule spec of ``specs`` on the chunk's states -> success, heat [S, P]."""
    task, bank, idx, specs, env_kwargs = args
    env = B.make_env(task, **env_kwargs)
    dec = ContextObservationDecoder.from_env(env)
    S, P = len(idx), len(specs)
    succ = np.zeros((S, P), dtype=bool)
    heat = np.zeros((S, P))
    for p, spec in enumerate(specs):
        pol = make_rule(spec, dec)
        for k, e in enumerate(B.run_bank(pol, task, bank, idx, trace=False, env=env)):
            succ[k, p], heat[k, p] = e.success, e.heat
    env.close()
    return succ, heat


def make_rule(spec: dict, dec: ContextObservationDecoder) -> B.BaselinePolicy:
    """A rule from a JSON-able spec {"rule": "eq11-true" | "probe" | "start-theta", ...}."""
    kind = spec["rule"]
    kw = {k: v for k, v in spec.items() if k != "rule"}
    if kind == "eq11-true":
        return Eq11True(dec, **kw)
    if kind == "probe":
        return ProbingRule(dec, **kw)
    if kind == "start-theta":
        return StartThetaRule(dec, **kw)
    if kind == "oracle":
        return ContextOracle(dec, **kw)
    raise ValueError(f"unknown rule {kind!r}")


def rule_table(task: str, specs: list, env_kwargs: dict | None = None, n_train: int | None = None, workers=None,
               use_cache: bool = True, progress: bool = False, label: str = "rules") -> dict:
    """success, heat [S, P] of rule specs on the training subset (parallel over states; cached)."""
    from slider_env.sweep.parallel import parallel_map

    env_kwargs = dict(env_kwargs or {})
    idx, _, _, fp = bank_info(task, "train", list(range(RULE_SUBSET if n_train is None else int(n_train))), env_kwargs)
    key = B._key(task, fp, specs, env_kwargs, "v1")
    path = B.cache_dir() / f"rrules_{task}_{label}_{key}.npz"
    if use_cache and path.exists():
        d = np.load(path)
        return {k: d[k] for k in d.files}
    t0 = time.perf_counter()
    w = agent_workers(workers)
    parts = [p for p in np.array_split(np.arange(len(idx)), max(1, min(len(idx), 8 * w))) if len(p)]
    items = [(task, "train", [idx[q] for q in part], specs, env_kwargs) for part in parts]
    res = parallel_map(_rule_chunk, items, workers=w, progress=progress, desc=f"tune {label} ({task})", unit="chunk")
    out = {"success": np.concatenate([r[0] for r in res]), "heat": np.concatenate([r[1] for r in res]),
           "wall_s": np.array(time.perf_counter() - t0)}
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **out)
    os.replace(tmp, path)
    return out


def _select(task, what, specs, tab, values, extra=None, success_tol: float = 0.0) -> RandomSearch:
    j = B.select_best(list(range(len(specs))), tab["success"], tab["heat"], success_tol)
    return RandomSearch(what, task, "train", int(tab["success"].shape[0]), list(values),
                        tab["success"].mean(0).tolist(), tab["heat"].mean(0).tolist(), float(j),
                        float(tab["success"][:, j].mean()), float(tab["heat"][:, j].mean()), float(tab["wall_s"]),
                        {"spec": specs[j], "specs": specs, **(extra or {})})


def train_C(task: str, n_train: int | None = None) -> float:
    """Mean of slope x 2A* over the training subset's contexts (the rules' C)."""
    _, tac, slope, _ = bank_info(task, "train", _train_indices(n_train))
    return float(np.mean(tac * slope))


def tune_eq11_true(task: str, n_train=None, workers=None, use_cache=True, progress=False) -> RandomSearch:
    specs = [{"rule": "eq11-true", "safety": s} for s in SAFETY_GRID]
    tab = rule_table(task, specs, {"context_obs": True}, n_train, workers, use_cache, progress, "eq11-true")
    return _select(task, "eq11-true", specs, tab, SAFETY_GRID)


def tune_probe(task: str, n_train=None, workers=None, use_cache=True, progress=False) -> RandomSearch:
    C = train_C(task, n_train)
    specs = [{"rule": "probe", "first_swing": f, "safety": s, "growth": PROBE_GROWTH, "C": C}
             for f in PROBE_FIRST_GRID[task] for s in PROBE_SAFETY_GRID]
    tab = rule_table(task, specs, {"observation": "partial"}, n_train, workers, use_cache, progress, "probe")
    return _select(task, "probe", specs, tab, range(len(specs)), {"C": C})


def tune_start_theta(task: str, n_train=None, workers=None, use_cache=True, progress=False) -> RandomSearch:
    C = train_C(task, n_train)
    specs = [{"rule": "start-theta", "safety": s, "k": k, "C": C} for k in THETA_K_GRID for s in THETA_SAFETY_GRID]
    tab = rule_table(task, specs, {"observation": "partial"}, n_train, workers, use_cache, progress, "start-theta")
    return _select(task, "start-theta", specs, tab, range(len(specs)), {"C": C})
