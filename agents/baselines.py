"""Baseline controllers of the slider-chain tasks, with the SB3 ``predict`` interface.

Every policy here has ``predict(obs, state=None, episode_start=None, deterministic=True) ->
(actions, state)`` like an SB3 model: ``obs`` is one observation (shape (dim,)) or a batch
(shape (K, dim)); the actions have shape (1,) or (K, 1) (float32 in [-1, 1]). They decode what
they need from the observation with ``ObservationDecoder``, which is built from the env's own
``observer`` (``slider_env.envs.observations.ObservationBuilder``), physical parameters and
``two_amp_max``, so nothing is hard-coded about the layout:

* ``FixedAmplitude(two_amp)``: the paper's protocol, the same 2A every half-cycle (reads
  nothing).
* ``Eq11Feedback(decoder, safety)``: inverts eq. 11 for the distance left d (decoded from the
  progress entry of the observation: unjam d = D - x, position d = D - x to the window's centre)
  and theta (decoded from the theta / A_max entry): the next swing s = 2A* + safety * d / 7500,
  i.e. 2A = 2 (s - |theta|), clipped to [0, 2A_max]. Works with the full and the partial view.
* ``TensionHeuristic(decoder, ...)``: the eq.-11 swing corrected by what the spring tensions say
  (full view only; see its docstring).
* ``PerStateBest``: for each start state of a bank, the best fixed amplitude found by search on
  that very state. It sees the future (it has tried every amplitude on the state it is asked
  about), so it is a bound on what a fixed-amplitude-per-state choice can give, reported as the
  headroom, not a policy. It recognises a start state by its exact observation and carries the
  chosen amplitude through the episode in the SB3 ``state``.

The searches (``best_fixed_amplitude``, ``per_state_table``, ``tune_eq11``, ``tune_tension``)
run fixed-order episodes on a bank with ``rollout`` and cache their results (JSON/npz) in the
cache directory (``$SLIDER_CHAIN_AGENTS_CACHE``, else ``~/.cache/slider-chain/agents``): a
search is a pure function of the task, the env kwargs, the bank and the grid.

Selection rule of every search (``select_best``): the highest success rate first, then the
lowest mean heat over *all* episodes of the bank, a failure counted with the heat it spent up to
the end of its episode (truncation at the 200-half-cycle budget, or the overshoot that ended it);
ties go to the smaller parameter.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

#: The tasks and their registered env ids.
TASK_ENV_IDS = {"unjam": "SliderChain-v0", "position": "SliderChainPosition-v0"}
#: The randomised tasks (issue 12: physical parameters drawn per episode, hidden; baselines in
#: ``agents.random_baselines``) and their env ids; their env's own task name is the part after
#: "random_" (``env_task``).
RANDOM_TASK_ENV_IDS = {"random_unjam": "SliderChainRandom-v0", "random_position": "SliderChainRandomPosition-v0"}
ALL_TASK_ENV_IDS = {**TASK_ENV_IDS, **RANDOM_TASK_ENV_IDS}

#: Default grid of the fixed-amplitude searches: 2A from 0.0072 to 0.0146, step 2e-5 (371 values).
#: Below 2A* = 0.007276 nothing creeps (an unjam episode is truncated after 200 half-cycles,
#: heat ~1.4); above 0.0146 a position episode always overshoots and unjam heat only grows.
DEFAULT_GRID = tuple(round(0.0072 + 2e-5 * i, 7) for i in range(371))
#: Default grid of the eq.-11 safety factor search.
EQ11_SAFETY_GRID = tuple(round(0.70 + 0.01 * i, 3) for i in range(71))


# ---------------------------------------------------------------------------------- envs
def register() -> None:
    """Make sure the env ids are registered (``import slider_env`` may not do it yet)."""
    from slider_env.envs.registration import register_envs

    register_envs()


def check_task(task: str) -> str:
    if task not in ALL_TASK_ENV_IDS:
        raise ValueError(f"task must be one of {tuple(ALL_TASK_ENV_IDS)}, got {task!r}")
    return task


def env_task(task: str) -> str:
    """The env's own task name ("unjam" | "position") of a task (v0 or randomised)."""
    return check_task(task).removeprefix("random_")


def is_random_task(task: str) -> bool:
    return check_task(task) in RANDOM_TASK_ENV_IDS


def make_env(task: str, **env_kwargs):
    """``gym.make`` of the task's env id (TimeLimit 200, the registration's wrappers)."""
    import gymnasium as gym

    register()
    return gym.make(ALL_TASK_ENV_IDS[check_task(task)], **env_kwargs)


def cache_dir() -> Path:
    d = os.environ.get("SLIDER_CHAIN_AGENTS_CACHE")
    p = Path(d) if d else Path.home() / ".cache" / "slider-chain" / "agents"
    p.mkdir(parents=True, exist_ok=True)
    return p


def _key(*parts) -> str:
    """Cache key of a search: its parts and the exact solver's version (a search's episodes,
    hence its result, change with the solver's arithmetic)."""
    from slider_env.physics.layout import EXACT_SOLVER_VERSION

    return hashlib.sha256(json.dumps(("solver", EXACT_SOLVER_VERSION) + tuple(parts), sort_keys=True,
                                     default=str).encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------------- decoding
class ObservationDecoder:
    """Decodes the physical quantities of an observation (rows of a batch) for one env config.

    Built from the env's ``observer``, ``params`` and ``two_amp_max`` (``from_env`` accepts a
    ``gym.make`` env, the native vector env or ``SB3VecEnv``; ``for_task`` builds them from env
    kwargs without a chain). All methods take a 2-D float array [K, dim] and return [K] (or
    [K, N - 1]) float64 arrays.
    """

    def __init__(self, observer, params, two_amp_max: float):
        self.observer = observer
        self.params = params
        self.mode = observer.mode
        self.dim = observer.dim
        self.n = observer.n
        self.task = observer.task.name
        self.target_distance = float(observer.task.target_distance)
        self.delta = float(getattr(observer.task, "delta", 0.0))
        self.p_off, self.p_sgn = observer.p_off, observer.p_sgn
        self.a_max = float(observer.a_max)
        self.i_theta = observer.i_theta
        self.bounds = np.asarray(observer.bounds, dtype=np.float64)
        self.two_amp_max = float(two_amp_max)
        self.two_amp_critical = float(params.two_amp_critical)
        self.eq11_slope = float(params.eq11_slope)

    @classmethod
    def from_env(cls, env) -> "ObservationDecoder":
        e = getattr(env, "unwrapped", env)
        e = getattr(e, "venv", e)  # SB3VecEnv -> native vector env
        while not hasattr(e, "observer") and hasattr(e, "venv"):  # SB3 VecEnvWrappers
            e = e.venv
        return cls(e.observer, e.params, e.two_amp_max)

    @classmethod
    def for_task(cls, task: str, **env_kwargs) -> "ObservationDecoder":
        from slider_env.envs.slider_chain import make_components

        c = make_components(task=check_task(task), **env_kwargs)
        return cls(c.observer, c.params, c.two_amp_max)

    # -- entries
    def theta(self, obs) -> np.ndarray:
        return obs[:, self.i_theta].astype(np.float64) * self.a_max

    def progress(self, obs) -> np.ndarray:
        """p (unjam: x / D; position: (D - x) / D), inverting the softsign."""
        y = obs[:, -1].astype(np.float64)
        return y / np.maximum(1.0 - np.abs(y), 1e-12)

    def displacement(self, obs) -> np.ndarray:
        """x, the centre-of-mass displacement since reset."""
        return (self.progress(obs) * self.target_distance - self.p_off) / self.p_sgn

    def distance_left(self, obs) -> np.ndarray:
        """D - x: to the target distance (unjam) or to the window's centre (position)."""
        return self.target_distance - self.displacement(obs)

    def tensions(self, obs) -> np.ndarray:
        """The N - 1 spring tensions T_i (full view only)."""
        if self.mode != "full":
            raise ValueError("the spring tensions are only in the full observation (observation='full')")
        return obs[:, : self.n - 1].astype(np.float64) * self.bounds


def _as_batch(obs) -> tuple[np.ndarray, bool]:
    o = np.asarray(obs, dtype=np.float32)
    if o.ndim == 1:
        return o[None, :], True
    if o.ndim != 2:
        raise ValueError(f"obs must have shape (dim,) or (K, dim), got {o.shape}")
    return o, False


# ---------------------------------------------------------------------------------- policies
class BaselinePolicy:
    """Base class: subclasses implement ``two_amps(obs [K, dim], state, episode_start) ->
    (2A [K], state)``; ``predict`` wraps it in the SB3 interface."""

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

    def describe(self) -> dict:
        return {"name": self.name}


class FixedAmplitude(BaselinePolicy):
    """The same peak-to-peak amplitude 2A every half-cycle (the paper's protocol)."""

    name = "fixed"

    def __init__(self, two_amp: float, two_amp_max: float = 0.02):
        super().__init__(two_amp_max)
        two_amp = float(two_amp)
        if not (math.isfinite(two_amp) and 0.0 <= two_amp <= self.two_amp_max):
            raise ValueError(f"2A must satisfy 0 <= 2A <= two_amp_max = {self.two_amp_max}, got {two_amp!r}")
        self.two_amp = two_amp

    def two_amps(self, obs, state, episode_start):
        return np.full(obs.shape[0], self.two_amp), state

    def describe(self):
        return {"name": self.name, "two_amp": self.two_amp}


class Eq11Feedback(BaselinePolicy):
    """Next swing from the distance left by eq. 11: s = 2A* + safety * d / slope.

    d is decoded from the observation (``ObservationDecoder.distance_left``; unjam: to D,
    position: to the window's centre), |theta| from its entry; the swing of the next half-cycle
    is |theta| + A, so 2A = 2 (s - |theta|), clipped to [0, 2A_max]. ``safety`` scales the
    distance (> 1 aims long, < 1 short); ``slope`` defaults to the params' eq-11 slope
    l0 (N/2) tan(alpha)/mu_d (7500) and 2A* to ``params.two_amp_critical``.
    """

    name = "eq11"

    def __init__(self, decoder: ObservationDecoder, safety: float = 1.0):
        super().__init__(decoder.two_amp_max)
        self.decoder = decoder
        self.safety = float(safety)

    def swing(self, obs) -> np.ndarray:
        d = np.maximum(self.decoder.distance_left(obs), 0.0)
        return self.decoder.two_amp_critical + self.safety * d / self.decoder.eq11_slope

    def two_amps(self, obs, state, episode_start):
        s = self.swing(obs)
        return 2.0 * (s - np.abs(self.decoder.theta(obs))), state

    def describe(self):
        return {"name": self.name, "safety": self.safety}


def dead_swing(decoder: ObservationDecoder, obs: np.ndarray) -> np.ndarray:
    """Quasi-static estimate, from the spring tensions, of the swing after which the whole chain
    slips in the next half-cycle (the "dead" swing before it creeps), for each row of ``obs``.

    A half-cycle changes every tension by -l0 dtheta at fixed positions (only the end sliders
    feel theta directly). Treating the slip quasi-statically with dynamic friction
    m_d = mu_d cos(alpha) in the slipping parts: in a dilation the top part slides up and the
    bottom part down; a top part 0..k-1 that slides has T_{k-1} = -k (m_d + s) (s = sin(alpha)),
    so slider k (at rest, tension T_k - l0 D) yields when s + T_k - l0 D + k (m_d + s) < -m_s:
    D_top(k) = (s + m_s + T_k + k (m_d + s)) / l0; a sliding bottom part j+1..N-1 has
    T_j = (N-1-j) (s - m_d), so slider j yields (downwards) at
    D_bot(j) = (m_s - s - (N-1-j) (s - m_d) + T_{j-1}) / l0. The fronts advance with the running
    maxima of these thresholds and the chain slips as a whole once they meet:
    dead = min_k max(cummax D_top(0..k), max D_bot(k+1..N-1)). A contraction mirrors it
    (the top slides down, the bottom up): D_top(k) = (m_s - s - T_k + k (m_d - s)) / l0,
    D_bot(j) = (s + m_s + (N-1-j) (s + m_d) - T_{j-1}) / l0. The direction is the observation's
    phase (theta <= 0: dilation). This ignores inertia and the static/dynamic overshoot that
    make the real staircase, so it is a correction to be scaled (``TensionHeuristic.gain``).
    """
    p = decoder.params
    T = decoder.tensions(obs)
    K, M = T.shape
    N = M + 1
    ms, md, s, l0 = p.static_threshold, p.dynamic_friction, p.sin_alpha, p.l0
    k = np.arange(M, dtype=np.float64)          # top slider k = 0..N-2 (spring k)
    below = (N - 1) - np.arange(1, N, dtype=np.float64)  # N-1-j for j = 1..N-1 (spring j-1)
    dil = (decoder.theta(obs) <= 0.0)[:, None]
    top = np.where(dil, (s + ms + T + k * (md + s)) / l0, (ms - s - T + k * (md - s)) / l0)
    bot = np.where(dil, (ms - s - below * (s - md) + T) / l0, (s + ms + below * (s + md) - T) / l0)
    ct = np.maximum.accumulate(top, axis=1)
    cb = np.maximum.accumulate(bot[:, ::-1], axis=1)[:, ::-1]  # cb[k] = max_{j >= k+1} D_bot(j)
    return np.min(np.maximum(ct, cb), axis=1)


class TensionHeuristic(Eq11Feedback):
    """Eq.-11 feedback whose dead swing is read from the spring tensions (full view only).

    The eq.-11 rule assumes every state needs the same dead swing 2A* before it creeps. This
    rule replaces it by 2A* + gain * (dead_swing(obs) - dead_ref), where ``dead_swing`` is the
    quasi-static front-meeting estimate from the N - 1 tensions decoded from the observation
    (``ObservationDecoder.tensions``) and the phase, and ``dead_ref`` its mean over the train
    bank's start states (so gain = 0 is exactly ``Eq11Feedback``):

        s = 2A* + gain (dead - dead_ref) + safety d / slope,   2A = 2 (s - |theta|).

    ``gain`` and ``safety`` are tuned jointly on the train bank (``tune_tension``).
    """

    name = "tension"

    def __init__(self, decoder: ObservationDecoder, safety: float = 1.0, gain: float = 0.5,
                 dead_ref: float | None = None):
        super().__init__(decoder, safety)
        if decoder.mode != "full":
            raise ValueError("TensionHeuristic reads the spring tensions: it needs observation='full'")
        self.gain = float(gain)
        self.dead_ref = float(dead_ref) if dead_ref is not None else reference_dead_swing(decoder)

    def swing(self, obs):
        base = super().swing(obs)
        return base + self.gain * (dead_swing(self.decoder, obs) - self.dead_ref)

    def describe(self):
        return {"name": self.name, "safety": self.safety, "gain": self.gain, "dead_ref": self.dead_ref}


_DEAD_REF: dict = {}


def reference_dead_swing(decoder: ObservationDecoder, bank: str = "train") -> float:
    """Mean ``dead_swing`` over the start states of ``bank`` (cached per physical parameters)."""
    key = (decoder.task, json.dumps(decoder.params.to_dict(), sort_keys=True, default=str), decoder.mode, bank)
    if key not in _DEAD_REF:
        from slider_env.envs.banks import get_banks

        b = get_banks(decoder.params)[bank]
        th = np.asarray(b.theta, dtype=np.float64)
        T = np.diff(np.asarray(b.u, dtype=np.float64), axis=1) - decoder.params.l0 * th[:, None]
        obs = np.zeros((len(th), decoder.dim), dtype=np.float32)
        obs[:, : decoder.n - 1] = np.clip(T / decoder.bounds, -1.0, 1.0)
        obs[:, decoder.i_theta] = th / decoder.a_max
        _DEAD_REF[key] = float(np.mean(dead_swing(decoder, obs)))
    return _DEAD_REF[key]

class PerStateBest(BaselinePolicy):
    """The best fixed amplitude of each start state, found by search on that state: a bound.

    ``start_obs`` [M, dim] are the bank's reset observations (``bank_start_observations``) and
    ``two_amps`` [M] the amplitude the search found best for each (``per_state_table``). At an
    episode's start (``episode_start`` True, or ``state`` None) the row is matched *exactly* to
    a start observation and its amplitude is kept in the returned SB3 ``state`` (one 2A per row)
    for the rest of the episode; an unknown start raises ``ValueError``. It has seen every
    amplitude's outcome on these very states, so it is no policy: it bounds what choosing one
    amplitude per state can achieve (the headroom over the best fixed amplitude).
    """

    name = "per-state"

    def __init__(self, start_obs: np.ndarray, two_amps: np.ndarray, two_amp_max: float = 0.02):
        super().__init__(two_amp_max)
        self.start_obs = np.asarray(start_obs, dtype=np.float32)
        self.table = np.asarray(two_amps, dtype=np.float64)
        self._lookup = {row.tobytes(): i for i, row in enumerate(self.start_obs)}

    def two_amps(self, obs, state, episode_start):
        K = obs.shape[0]
        cur = np.full(K, np.nan) if state is None else np.array(state, dtype=np.float64).reshape(K)
        starts = np.ones(K, dtype=bool) if episode_start is None else np.asarray(episode_start, bool).reshape(K)
        for k in range(K):
            if starts[k] or not np.isfinite(cur[k]):
                i = self._lookup.get(np.ascontiguousarray(obs[k]).tobytes())
                if i is None:
                    if starts[k] and np.isfinite(cur[k]) and episode_start is None:
                        continue
                    raise ValueError("PerStateBest: the observation is not a start state of its bank")
                cur[k] = self.table[i]
        return cur.copy(), cur

    def describe(self):
        return {"name": self.name, "n_states": int(self.table.size)}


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


def is_success(task: str, terminated: bool, info: dict) -> bool:
    """unjam: terminated (x >= D); position: ``info["is_success"]`` (landed in the window)."""
    return bool(info["is_success"]) if env_task(task) == "position" else bool(terminated)


def rollout(policy, env, task: str, bank: str, index: int, trace: bool = True) -> Episode:
    """One episode from bank entry ``index`` (``env.reset(options={"bank", "index"})``),
    deterministic actions, until termination or truncation."""
    obs, info = env.reset(options={"bank": bank, "index": int(index)})
    state, start = None, np.ones(1, dtype=bool)
    work = diss = 0.0
    tas, xs, hs = [], [], []
    steps = 0
    while True:
        action, state = policy.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.zeros(1, dtype=bool)
        obs, _, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32).reshape(1))
        steps += 1
        work += info["work"]
        diss += info["dissipation"]
        if trace:
            tas.append(info["two_amp"])
            xs.append(info["displacement"])
            hs.append(info["heat"])
        if terminated or truncated:
            break
    return Episode(int(index), is_success(task, terminated, info), float(info["heat_total"]), steps,
                   float(work), float(diss), float(info["displacement"]), bool(truncated and not terminated),
                   tas, xs, hs)


def run_bank(policy, task: str, bank: str = "eval", indices: Sequence[int] | None = None,
             env_kwargs: dict | None = None, trace: bool = True, env=None) -> list[Episode]:
    """``rollout`` on every entry of ``indices`` (default: the whole bank, in order)."""
    own = env is None
    if own:
        env = make_env(task, **(env_kwargs or {}))
    try:
        if indices is None:
            indices = range(len(env.unwrapped.banks[bank]))
        return [rollout(policy, env, task, bank, i, trace) for i in indices]
    finally:
        if own:
            env.close()


def bank_start_observations(task: str, bank: str = "eval", env_kwargs: dict | None = None) -> np.ndarray:
    """The reset observation [M, dim] of every entry of a bank, in order."""
    env = make_env(task, **(env_kwargs or {}))
    try:
        return np.stack([env.reset(options={"bank": bank, "index": i})[0]
                         for i in range(len(env.unwrapped.banks[bank]))])
    finally:
        env.close()


# ---------------------------------------------------------------------------------- searches
def select_best(params: Sequence[float], success: np.ndarray, heat: np.ndarray,
                success_tol: float = 0.0) -> int:
    """Index of the best parameter: highest success rate (within ``success_tol``), then lowest
    mean heat over all episodes, then the smaller parameter.

    ``success`` and ``heat`` are [S, G] (S episodes/states, G parameter values) or [G] (already
    averaged)."""
    p = np.asarray(params, dtype=np.float64)
    s = np.asarray(success, dtype=np.float64)
    h = np.asarray(heat, dtype=np.float64)
    rate = s.mean(axis=0) if s.ndim == 2 else s
    mh = h.mean(axis=0) if h.ndim == 2 else h
    if rate.shape != p.shape or mh.shape != p.shape:
        raise ValueError(f"shapes disagree: params {p.shape}, success {s.shape}, heat {h.shape}")
    ok = rate >= rate.max() - success_tol - 1e-12
    cand = np.flatnonzero(ok)
    order = np.lexsort((p[cand], mh[cand]))  # by heat, then by parameter
    return int(cand[order[0]])


@dataclass
class SearchResult:
    """A 1-D search: the grid, per-value success rate and mean heat, and the selected value."""

    what: str
    task: str
    bank: str
    grid: list
    success_rate: list
    mean_heat: list
    best: float
    best_success_rate: float
    best_mean_heat: float
    n_states: int
    wall_s: float
    extra: dict = field(default_factory=dict)

    def to_dict(self):
        return asdict(self)


def search_best_fixed(evaluate: Callable[[float], tuple], grid: Sequence[float],
                      success_tol: float = 0.0) -> tuple[int, np.ndarray, np.ndarray]:
    """Evaluate ``evaluate(2A) -> (success [S], heat [S])`` on every grid value and select with
    ``select_best``. Returns (best index, success [S, G], heat [S, G])."""
    cols = [evaluate(float(g)) for g in grid]
    succ = np.stack([np.asarray(c[0], dtype=bool) for c in cols], axis=1)
    heat = np.stack([np.asarray(c[1], dtype=np.float64) for c in cols], axis=1)
    return select_best(grid, succ, heat, success_tol), succ, heat


def _fixed_episode(env, task, bank, index, action) -> tuple[bool, float, int]:
    """A fixed-amplitude episode without the policy machinery (the search's inner loop)."""
    env.reset(options={"bank": bank, "index": int(index)})
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(action)
        steps += 1
        if terminated or truncated:
            return is_success(task, terminated, info), float(info["heat_total"]), steps


def fixed_amplitude_table(task: str, bank: str, grid: Sequence[float] = DEFAULT_GRID,
                          indices: Sequence[int] | None = None, env_kwargs: dict | None = None,
                          use_cache: bool = True, progress: bool = False) -> dict:
    """success [S, G], heat [S, G], steps [S, G] of every fixed amplitude of ``grid`` on every
    bank entry of ``indices`` (default: all), cached as npz in ``cache_dir()``."""
    check_task(task)
    env_kwargs = dict(env_kwargs or {})
    grid = [float(g) for g in grid]
    env = make_env(task, **env_kwargs)
    if indices is None:
        indices = list(range(len(env.unwrapped.banks[bank])))
    indices = [int(i) for i in indices]
    path = cache_dir() / f"fixed_{task}_{bank}_{_key(task, bank, grid, indices, env_kwargs)}.npz"
    if use_cache and path.exists():
        env.close()
        d = np.load(path)
        return {k: d[k] for k in d.files}
    t0 = time.perf_counter()
    S, G = len(indices), len(grid)
    succ = np.zeros((S, G), dtype=bool)
    heat = np.zeros((S, G))
    steps = np.zeros((S, G), dtype=np.int64)
    it = range(G)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"fixed 2A grid ({task}, {bank})")
    u = env.unwrapped
    for j in it:
        a = u.action_for_two_amp(grid[j])
        for k, i in enumerate(indices):
            succ[k, j], heat[k, j], steps[k, j] = _fixed_episode(env, task, bank, i, a)
    env.close()
    out = {"grid": np.array(grid), "indices": np.array(indices), "success": succ, "heat": heat,
           "steps": steps, "wall_s": np.array(time.perf_counter() - t0)}
    if use_cache:
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **out)
        os.replace(tmp, path)
    return out


def best_fixed_amplitude(task: str, grid: Sequence[float] = DEFAULT_GRID, bank: str = "train",
                         env_kwargs: dict | None = None, success_tol: float = 0.0,
                         indices: Sequence[int] | None = None, use_cache: bool = True,
                         progress: bool = False) -> SearchResult:
    """The fixed amplitude with the highest success rate on ``bank`` and, among those, the lowest
    mean heat (failures counted with the heat spent up to their episode's end)."""
    t0 = time.perf_counter()
    tab = fixed_amplitude_table(task, bank, grid, indices, env_kwargs, use_cache, progress)
    j = select_best(tab["grid"], tab["success"], tab["heat"], success_tol)
    rate = tab["success"].mean(axis=0)
    mh = tab["heat"].mean(axis=0)
    return SearchResult("best-fixed", task, bank, tab["grid"].tolist(), rate.tolist(), mh.tolist(),
                        float(tab["grid"][j]), float(rate[j]), float(mh[j]), int(tab["success"].shape[0]),
                        float(tab["wall_s"]) if "wall_s" in tab else time.perf_counter() - t0,
                        {"success_tol": success_tol,
                         "mean_steps": tab["steps"].mean(axis=0).tolist()})


def per_state_choice(tab: dict) -> dict:
    """For each state (row of a fixed-amplitude table) the best amplitude (``select_best`` on
    that row alone) with its success and heat."""
    grid = tab["grid"]
    S = tab["success"].shape[0]
    best = np.array([select_best(grid, tab["success"][k], tab["heat"][k]) for k in range(S)])
    r = np.arange(S)
    return {"indices": tab["indices"].tolist(), "two_amp": grid[best].tolist(),
            "success": tab["success"][r, best].tolist(), "heat": tab["heat"][r, best].tolist(),
            "steps": tab["steps"][r, best].tolist()}


def per_state_best(task: str, bank: str = "eval", grid: Sequence[float] = DEFAULT_GRID,
                   env_kwargs: dict | None = None, use_cache: bool = True,
                   progress: bool = False) -> PerStateBest:
    """``PerStateBest`` for every entry of ``bank`` (the search is cached, see
    ``fixed_amplitude_table``)."""
    tab = fixed_amplitude_table(task, bank, grid, None, env_kwargs, use_cache, progress)
    choice = per_state_choice(tab)
    start = bank_start_observations(task, bank, env_kwargs)
    dec = ObservationDecoder.for_task(task, **(env_kwargs or {}))
    pol = PerStateBest(start[tab["indices"]], np.array(choice["two_amp"]), dec.two_amp_max)
    pol.choice = choice
    return pol


def _tune(task: str, what: str, make_policy: Callable[[float], BaselinePolicy], values: Sequence[float],
          bank: str, env_kwargs: dict | None, use_cache: bool, progress: bool,
          extra_key=()) -> SearchResult:
    env_kwargs = dict(env_kwargs or {})
    values = [float(v) for v in values]
    path = cache_dir() / f"tune_{what}_{task}_{bank}_{_key(task, what, bank, values, env_kwargs, extra_key)}.json"
    if use_cache and path.exists():
        return SearchResult(**json.loads(path.read_text()))
    t0 = time.perf_counter()
    env = make_env(task, **env_kwargs)
    n = len(env.unwrapped.banks[bank])

    def evaluate(v):
        eps = run_bank(make_policy(v), task, bank, range(n), trace=False, env=env)
        return [e.success for e in eps], [e.heat for e in eps]

    it = values
    if progress:
        from tqdm import tqdm

        it = tqdm(values, desc=f"tune {what} ({task}, {bank})")
    j, succ, heat = search_best_fixed(evaluate, it)
    env.close()
    rate, mh = succ.mean(axis=0), heat.mean(axis=0)
    res = SearchResult(what, task, bank, values, rate.tolist(), mh.tolist(), values[j], float(rate[j]),
                       float(mh[j]), n, time.perf_counter() - t0)
    if use_cache:
        path.write_text(json.dumps(res.to_dict()))
    return res


def tune_eq11(task: str, safeties: Sequence[float] = EQ11_SAFETY_GRID, bank: str = "train",
              env_kwargs: dict | None = None, use_cache: bool = True, progress: bool = False) -> SearchResult:
    """The safety factor of ``Eq11Feedback`` selected on ``bank`` by ``select_best``."""
    dec = ObservationDecoder.for_task(task, **(env_kwargs or {}))
    return _tune(task, "eq11", lambda v: Eq11Feedback(dec, v), safeties, bank, env_kwargs, use_cache,
                 progress)


#: Default grids of the tension heuristic's joint search.
#: (3 x 16 = 48 pairs: each pair is a full pass over the 256 training states, ~10 s per pass.)
TENSION_GAIN_GRID = (0.0, 0.5, 1.0)
TENSION_SAFETY_GRID = tuple(round(0.80 + 0.04 * i, 3) for i in range(16))


def tune_tension(task: str, gains: Sequence[float] = TENSION_GAIN_GRID,
                 safeties: Sequence[float] = TENSION_SAFETY_GRID, bank: str = "train",
                 env_kwargs: dict | None = None, use_cache: bool = True, progress: bool = False) -> SearchResult:
    """(gain, safety) of ``TensionHeuristic`` selected on ``bank`` by ``select_best`` over the
    product grid (the result's ``grid`` holds the pair index; ``extra`` the pairs)."""
    dec = ObservationDecoder.for_task(task, **(env_kwargs or {}))
    ref = reference_dead_swing(dec)
    pairs = [(float(g), float(sf)) for g in gains for sf in safeties]
    res = _tune(task, "tension", lambda v: TensionHeuristic(dec, pairs[int(v)][1], pairs[int(v)][0], ref),
                range(len(pairs)), bank, env_kwargs, use_cache, progress, extra_key=(pairs, ref))
    j = int(res.best)
    res.extra = {"pairs": pairs, "gain": pairs[j][0], "safety": pairs[j][1], "dead_ref": ref}
    return res
