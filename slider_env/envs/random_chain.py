"""``RandomChainEnv``: the slider chain with physical parameters the agent does not know.

Registered as ``SliderChainRandom-v0`` (task "unjam") and ``SliderChainRandomPosition-v0``
(task "position"); the class docstring is the environment's documentation.
"""

from __future__ import annotations

import copy
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numba import njit

from ..chain import ChainState
from ..params import ChainParams
from ..physics import layout as L
from ..physics.driving import recentre
from . import context_banks as CB
from .context import (DEFAULT_EXTRAP_MARGIN, DEFAULT_RANGES, FEATURE_NAMES, Context, ContextSpace,
                      context_info)
from .observations import ObservationBuilder, full_row, partial_row
from .slider_chain import (SliderChainEnv, check_bank_file, check_two_amp_max, draw_start)
from .tasks import HEAT_UNIT, make_task

#: Default largest peak-to-peak amplitude 2A_max of the randomised envs (v0: 0.02; see the
#: class docstring, "Action Space").
TWO_AMP_MAX_RANDOM = 0.03
#: Keys ``reset`` accepts in ``options``.
RANDOM_RESET_OPTIONS = ("bank", "index", "state", "context", "state_seed")
#: Keyword arguments of the randomised envs besides ``task`` and ``render_mode``.
RANDOM_ENV_KWARGS = ("n_sliders", "tan_alpha_range", "l0_range", "friction_gap_range", "mu_d_range",
                     "extrap_margin", "context_obs", "solver", "dt", "target_distance", "delta",
                     "two_amp_max", "heat_unit", "progress_bonus", "success_bonus", "observation",
                     "history", "bank", "bank_file")
N_FEATURES = len(FEATURE_NAMES)


# ---------------------------------------------------------------------------- observations
@njit(cache=True)
def full_rows_l0(U, theta, jump, x, inv_b, L0, a_max, scale, p_off, p_sgn, out):
    """``observations.full_row`` for K chains with per-chain l0 (``out`` [K, >= N + 3])."""
    n = U.shape[1]
    for k in range(U.shape[0]):
        full_row(U[k], theta[k], jump[k], x[k], inv_b, L0[k], a_max, scale, p_off, p_sgn,
                 out[k, :n + 3])


@njit(cache=True)
def partial_rows_h(hist, theta, x, a_max, scale, p_off, p_sgn, out):
    h = hist.shape[1]
    for k in range(hist.shape[0]):
        partial_row(hist[k], theta[k], x[k], a_max, scale, p_off, p_sgn, out[k, :h + 3])


class ContextObservationBuilder:
    """The observation rows of the randomised envs: v0's layouts (``observations``) with the
    tensions divided by the fixed bounds of the context space (``ContextSpace.tension_bounds``)
    and the episode's own l0 in T_i = u_{i+1} - u_i - l0 theta, plus, with ``context_obs``, the
    five context features. ``build_one`` (single env) and ``build`` (K chains) call the same
    compiled row functions, so they agree bit for bit."""

    def __init__(self, mode: str, space: ContextSpace, nominal: ChainParams, task, two_amp_max: float,
                 history: int, context_obs: bool):
        self.base = ObservationBuilder(mode, nominal, task, two_amp_max, history)
        self.context_space = space
        self.mode = self.base.mode
        self.history = self.base.history
        self.task = task
        self.context_obs = bool(context_obs)
        self.bounds = space.tension_bounds()
        self.inv_bounds = 1.0 / self.bounds
        self.base.bounds, self.base.inv_bounds = self.bounds, self.inv_bounds
        self.base_dim = self.base.dim
        self.dim = self.base_dim + (N_FEATURES if self.context_obs else 0)
        b = self.base.space
        low, high = b.low, b.high
        labels = list(self.base.labels)
        if self.context_obs:
            flo, fhi = space.feature_bounds()
            low = np.concatenate([low, flo])
            high = np.concatenate([high, fhi])
            labels += [f"context:{k}" for k in FEATURE_NAMES]
        self.labels = labels
        self.space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.i_theta = self.base.i_theta

    def build_one(self, u, theta: float, jump: float, x: float, hist, l0: float, feats) -> np.ndarray:
        b = self.base
        out = np.empty(self.dim, dtype=np.float32)
        if self.mode == "full":
            full_row(u, theta, jump, x, self.inv_bounds, l0, b.a_max, b.scale, b.p_off, b.p_sgn,
                     out[:self.base_dim])
        else:
            partial_row(hist, theta, x, b.a_max, b.scale, b.p_off, b.p_sgn, out[:self.base_dim])
        if self.context_obs:
            out[self.base_dim:] = feats
        return out

    def build(self, U, theta, jump, x, hist, L0, FEATS) -> np.ndarray:
        b = self.base
        out = np.empty((U.shape[0], self.dim), dtype=np.float32)
        if self.mode == "full":
            full_rows_l0(U, theta, jump, x, self.inv_bounds, L0, b.a_max, b.scale, b.p_off, b.p_sgn, out)
        else:
            partial_rows_h(hist, theta, x, b.a_max, b.scale, b.p_off, b.p_sgn, out)
        if self.context_obs:
            out[:, self.base_dim:] = FEATS
        return out


# ---------------------------------------------------------------------------- components
def make_random_components(*, task="unjam", n_sliders=30, tan_alpha_range=DEFAULT_RANGES["tan_alpha"],
                           l0_range=DEFAULT_RANGES["l0"], friction_gap_range=DEFAULT_RANGES["friction_gap"],
                           mu_d_range=DEFAULT_RANGES["mu_d"], extrap_margin=DEFAULT_EXTRAP_MARGIN,
                           context_obs=False, solver="exact", dt=1e-3, target_distance=None, delta=1.0,
                           two_amp_max=TWO_AMP_MAX_RANDOM, heat_unit=HEAT_UNIT, progress_bonus=10.0,
                           success_bonus=10.0, observation="full", history=8, bank="train",
                           bank_file=None) -> SimpleNamespace:
    """Validate the constructor arguments of the randomised envs and build their parts."""
    space = ContextSpace(n_sliders=n_sliders, tan_alpha_range=tan_alpha_range, l0_range=l0_range,
                         friction_gap_range=friction_gap_range, mu_d_range=mu_d_range,
                         extrap_margin=extrap_margin)
    if not isinstance(context_obs, (bool, np.bool_)):
        raise ValueError(f"context_obs must be True or False, got {context_obs!r}")
    R = space.ranges
    mid = Context(0.5 * sum(R["tan_alpha"]), 0.5 * sum(R["l0"]),
                  0.5 * sum(R["mu_d"]) + 0.5 * sum(R["friction_gap"]), 0.5 * sum(R["mu_d"]))
    nominal = mid.params(space.n_sliders, solver, dt)  # validates solver and dt too
    task_obj = make_task(task, target_distance, delta, heat_unit, progress_bonus, success_bonus)
    tam = check_two_amp_max(two_amp_max)
    observer = ContextObservationBuilder(observation, space, nominal, task_obj, tam, history, bool(context_obs))
    names = ("train", "eval", "extrap") if space.has_extrapolation else ("train", "eval")
    check_bank_file(bank_file)
    if bank not in names:
        raise ValueError(f"bank must be one of {names}, got {bank!r}")
    banks = CB.get_context_banks(space, bank_file)
    return SimpleNamespace(params=nominal, space=space, task=task_obj, observer=observer,
                           two_amp_max=tam, banks=banks, default_bank=bank,
                           bank_index=_bank_index(banks))


def _bank_index(banks: dict) -> dict:
    """{context tuple: (set, index)} over every bank (the first entry of a context wins)."""
    idx = {}
    for name, b in banks.items():
        for i, row in enumerate(b.context.tolist()):
            idx.setdefault(tuple(row), (name, i))
    return idx


def _state_seed(value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not (0 <= value < 2**63):
        raise ValueError(f"options['state_seed'] must be an integer with 0 <= state_seed < 2**63, got {value!r}")
    return int(value)


def draw_context_start(get_rng, c: SimpleNamespace, options):
    """The start of a reset of a randomised env: (u, sc, bank, index, Context).

    ``options`` (module ``RandomChainEnv`` docstring, "Starting State"): {} or {"bank"[, "index"]}
    draw a bank entry with its context (through ``slider_chain.draw_start``, which validates them);
    {"context": ctx[, "state_seed": k]} pins a context, with the bank entry of exactly that
    context if there is one and no state_seed is given, else the jammed state of
    ``context_banks.pinned_state(ctx, k)`` (bank "pinned", index k); {"context": ctx, "state": s}
    starts from a given state, validated against the context's physics.
    """
    opts = {} if options is None else options
    if not isinstance(opts, dict):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = set(opts) - set(RANDOM_RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: {RANDOM_RESET_OPTIONS}")
    space = c.space
    if "context" not in opts:
        if "state" in opts:
            raise ValueError("options['state'] needs options['context'] in a randomised env (the physical "
                             "parameters the state is for)")
        if "state_seed" in opts:
            raise ValueError("options['state_seed'] needs options['context']")
        u, sc, name, index = draw_start(get_rng, c.banks, c.default_bank, opts, c.params)
        return u, sc, name, index, c.banks[name].context_of(index)
    ctx = space.validate_context(opts["context"])
    if "bank" in opts or "index" in opts:
        raise ValueError("options['context'] excludes options['bank'] and options['index'] (a bank entry "
                         "brings its own context)")
    params = ctx.params(space.n_sliders, c.params.solver, c.params.dt)
    if "state" in opts:
        if "state_seed" in opts:
            raise ValueError("options['state'] excludes options['state_seed']")
        u, sc, name, index = draw_start(get_rng, c.banks, c.default_bank, {"state": opts["state"]}, params)
        return u, sc, name, index, ctx
    if "state_seed" not in opts and ctx.as_tuple() in c.bank_index:
        name, index = c.bank_index[ctx.as_tuple()]
        u, sc, name, index = draw_start(get_rng, c.banks, c.default_bank, {"bank": name, "index": index},
                                        params)
        return u, sc, name, index, ctx
    seed = _state_seed(opts.get("state_seed", 0))
    u0, theta, offset = CB.pinned_state(space, ctx, seed)[:3]
    u = np.array(u0, dtype=np.float64)
    sc = np.zeros(L.SC_SIZE)
    sc[L.SC_THETA] = theta
    sc[L.SC_OFFSET] = offset
    recentre(u, sc)
    return u, sc, "pinned", seed, ctx


# ---------------------------------------------------------------------------- the env
class RandomChainEnv(SliderChainEnv):
    r"""The slider chain of ``SliderChain-v0`` with physical parameters drawn per episode.

    ## Description

    The chain, the driving and the tasks are those of ``SliderChainEnv`` (``SliderChain-v0``,
    ``SliderChainPosition-v0``): N = 30 sliders joined by springs on an incline, a thermal
    dilation theta setting the springs' rest length l0 (1 + theta), one step = one thermal
    half-cycle to +-A solved exactly (event-driven, no time step). What changes is that every
    episode has its own *context*, the physical parameters (tan_alpha, l0, mu_s, mu_d), drawn
    with the jammed start state from a bank, and hidden from the agent by default. The critical
    amplitude 2A* = (N / l0)(mu_d cos(alpha) - sin(alpha)) and the eq.-11 creep slope
    l0 (N / 2) tan(alpha) / mu_d move with them, so no single amplitude suits every chain: the
    amplitude that unjams a jammed chain in one swing is ~1.35-1.37 x its own 2A* (issue 12),
    and a controller has to read it from the chain (its tension profile at rest, the creep of
    small swings). The defaults (``context``) move 2A* by a factor 2.4 (4.60e-3 to 1.103e-2).

    ## Action Space

    ``Box(-1, 1, shape=(1,), float32)`` mapped to 2A = (a + 1) / 2 * two_amp_max, in physical
    units (never scaled by the hidden 2A*, which would leak it), with v0's alternation (+A after
    a contraction, -A after a dilation) and validation (``ValueError`` outside [-1, 1], no
    clipping). two_amp_max defaults to ``TWO_AMP_MAX_RANDOM`` = 0.03 (v0: 0.02): the position
    task needs one swing that can overshoot its window from the hardest context of the
    extrapolation envelope (l0 = 687.5, tan_alpha = 0.175, mu_s - mu_d = 0.0125, 2A* = 0.01397,
    creep slope 3,609): measured from a jammed state of that context, one swing of 2A = 0.026
    creeps 22.7 (> 21) and 0.03 creeps 30; for the hardest training context (l0 = 800,
    tan_alpha = 0.20, 2A* = 0.01103) 2A = 0.020 already creeps 23. Unjamming needs
    ~1.37 x 2A* <= 0.0191 over the envelope. 0.02 would not cover the position task at the
    top of the range; a larger maximum only coarsens nothing (float32 actions resolve 2A to
    ~2e-9).

    ## Observation Space

    float32 ``Box``; v0's layouts (``observations``) with two changes that keep the hidden
    context out of the normalisation:

    * full (default, dim N + 3 = 33): T_i / B_i, i < N - 1, the spring tensions
      T_i = x_{i+1} - x_i - l0 (1 + theta) in physical units over *fixed* bounds B_i that hold
      for every context of the envelope (proof in ``context``; v0 divides by its own context's
      bound, which here would reveal mu_s and alpha), then theta / A_max, the phase,
      softsign(jump / D) and softsign(progress) as v0 (A_max = two_amp_max / 2 and D are
      context-free);
    * partial (``observation="partial"``, dim H + 3): the last H jumps, theta / A_max, phase,
      progress, as v0 (nothing there depends on the context's normalisation).

    ``context_obs=True`` appends five features (dim + 5): tan_alpha, l0, mu_s - mu_d, mu_d and
    2A*, each mapped affinely from its training range to [-1, 1] (0 for a fixed parameter);
    bounds: their extremes over the extrapolation envelope (about +-1.5, 2A* [-1.29, 1.91] with
    the defaults). ``observer.labels`` names every entry.

    ## Rewards

    v0's, unchanged (``tasks``; heat in units of 0.01 of swing, progress bonus B = 10 over the
    target D, success bonus S = 10 for "position"):

        unjam:    r_t = -heat_t / heat_unit + B (min(x_t, D) - min(x_{t-1}, D)) / D,   D = 10
        position: r_t = -heat_t / heat_unit + B (phi(x_t) - phi(x_{t-1}))
                        + S [D - delta <= x_t <= D + delta] - S [x_t > D + delta],     D = 20, delta = 1

    with heat_t = |theta_t - theta_{t-1}| and phi(x) = min(x, D - delta) / (D - delta), so a
    successful episode returns B - H / heat_unit (unjam) or B + S - H / heat_unit (position),
    H the episode's heat, and the numbers compare with v0's.

    ## Starting State

    An entry of a bank of (context, jammed state) pairs (``context_banks``): the jammed state
    made for its context by v0's bank procedure with 2A0 in 0.962-1.017 x the context's own 2A*.
    Sets: "train" (the default), "eval" (held out: other seeds and contexts), "extrap" (contexts
    just outside the training ranges: at least one parameter outside by up to 25 % of its
    range's width); 4096, 512 and 512 entries in the shipped file
    ``slider_env/data/context_banks.npz`` (made by ``context_banks.MAKE_COMMAND``; until it
    exists, a cached bank of 256 + 64 + 64 entries is generated on first use). ``reset(options=...)``:

    * ``{"bank": "eval"}``, ``{"bank": "eval", "index": i}``: as v0 (entry drawn with
      ``self.np_random``, or entry i);
    * ``{"context": {"tan_alpha": t, "l0": l, "mu_s": s, "mu_d": d}}`` pins a context (it must
      lie in the extrapolation envelope; ``ValueError`` naming the key otherwise; a copy of
      ``info["context"]``, with its two_amp_critical, is accepted): the bank entry with exactly
      that context if any (``start_bank``, ``start_index`` say which), else a jammed state made
      for it on the fly by the bank procedure, seeded by the context's bits and
      ``"state_seed"`` (an option, default 0: a different seed, a different jammed state of the
      same context), 0.05-4 s once (0.3 s typically) and then cached in memory and on disk;
    * ``{"context": ctx, "state": s}``: a given state (``ChainState`` or dict), validated
      against the context's physics (at rest: |F_n| <= mu_s cos(alpha));
    * unknown keys, ``state`` without ``context``, ``context`` with ``bank``/``index``:
      ``ValueError``.

    ``info["context"]`` (reset and every step): {tan_alpha, l0, mu_s, mu_d, two_amp_critical},
    Python floats, the true parameters of the episode (CARL / safe-control-gym convention; for
    evaluation and oracles, not for the policy).

    ## Episode End

    v0's: "unjam" terminates when x >= D, "position" on landing in [D - delta, D + delta]
    (``info["is_success"]``) or passing beyond; truncation at 200 steps (``TimeLimit`` of the
    registration; the native vector env counts itself).

    ## Arguments

    ``task``; ``n_sliders`` (N, fixed per env); the ranges ``tan_alpha_range`` (default
    (0.20, 0.30)), ``l0_range`` ((800, 1250)), ``friction_gap_range`` (mu_s - mu_d, (0.05, 0.20))
    and ``mu_d_range`` ((0.5, 0.5)), and ``extrap_margin`` (0.25), validated once by
    ``context.ContextSpace`` (``ValueError`` naming the range and its allowed values; every
    context of the envelope must be valid physics); ``context_obs`` (False); ``solver``, ``dt``,
    ``target_distance``, ``delta``, ``two_amp_max`` (0.03), ``heat_unit``, ``progress_bonus``,
    ``success_bonus``, ``observation``, ``history``, ``render_mode`` as v0; ``bank`` (default set
    of reset: "train" | "eval" | "extrap"), ``bank_file`` (a file of ``make-context-banks`` made
    for exactly these ranges and N). Ranges other than the defaults, or another N, get their
    banks generated on first use (256 + 64 + 64 entries, ~0.3 s each on one core, ~1 minute on
    two, on the local pool with a progress bar) and cached on disk (``context_banks``).

    ## Copying the state (planners)

    ``get_state()`` returns a dict of copies of everything that determines the future of the
    episode (the context, the chain's positions and theta, the displacement, heat and history
    so far, the start, and the generator ``np_random``'s state); ``set_state(d)`` restores it:
    the same actions then give the same steps bit for bit. Both act on this unwrapped env (the
    ``TimeLimit`` wrapper's step count is not included: a planner counts its own steps).
    ``copy.deepcopy(env)`` also gives an independent copy, sharing only the read-only banks.
    Measured: ``get_state`` 40 us, ``set_state`` 90 us, ``copy.deepcopy`` 0.3 ms (a step that
    does not creep costs ~16 us, one that creeps ~1-15 ms).

    ## Vectorized environment

    ``gym.make_vec(id, num_envs=K)`` gives ``random_vector.RandomChainVectorEnv``: the K chains,
    each with its own context, advance in one compiled call (``physics.driving.run_batch`` with
    per-chain parameters PHYS[K, PH_SIZE]); observations, rewards, flags and infos (the context
    as a nested dict of arrays, as ``SyncVectorEnv`` builds it) equal ``SyncVectorEnv`` over
    this env bit for bit. ``slider_env.sb3.SB3VecEnv.from_id`` wraps it for stable-baselines3.

    ## Decisions, and why

    * Context = (tan_alpha, l0, mu_s, mu_d), N fixed: N sets the observation's size and the
      solver's tables. Ranges and mu_d = 0.5 fixed: see ``context`` (issue 12's measured ranges;
      a mu_d range would mostly repeat the tan_alpha one).
    * Hidden by default: the point of the task is to read or probe the chain; ``context_obs``
      gives the oracle view with the same layout plus five features.
    * Fixed tension bounds over the envelope rather than per context (no leak through the
      normalisation); features normalised by the *training* ranges, so extrapolation contexts
      show as features beyond +-1, as extrapolation should.
    * The extrapolation set lives in an envelope that the env also accepts for pinned contexts
      and over which every bound is proved, so its episodes stay inside the Box.
    * Banks of (context, state) pairs with per-entry entropy (any entry regenerates alone; the
      generation is embarrassingly parallel, on ``sweep.parallel``), the context kept across
      attempts (contexts stay uniform); set ids 10-12 so no entropy is shared with v0's banks.
    * Pinned contexts: an exact bank context reuses its entry (evaluations that pin the eval
      bank's contexts see the bank's states); otherwise a state made on the fly, seeded by the
      context's bits and ``state_seed`` (reproducible without a bank), cached.
    * two_amp_max 0.03 (see Action Space). v0's ids, banks and numbers are untouched.

    ## Version History

    * v0 (2026-12): contexts (tan_alpha, l0, mu_s, mu_d) from ranges, banks of (context, jammed
      state) pairs (``context_banks.CONTEXT_BANK_VERSION`` 1), hidden-context observations with
      fixed tension bounds, ``context_obs``, pinned contexts, ``get_state``/``set_state``.
    """

    def __init__(self, task: str = "unjam", *, n_sliders: int = 30,
                 tan_alpha_range=DEFAULT_RANGES["tan_alpha"], l0_range=DEFAULT_RANGES["l0"],
                 friction_gap_range=DEFAULT_RANGES["friction_gap"], mu_d_range=DEFAULT_RANGES["mu_d"],
                 extrap_margin: float = DEFAULT_EXTRAP_MARGIN, context_obs: bool = False,
                 solver: str = "exact", dt: float = 1e-3, target_distance: float | None = None,
                 delta: float = 1.0, two_amp_max: float = TWO_AMP_MAX_RANDOM, heat_unit: float = HEAT_UNIT,
                 progress_bonus: float = 10.0, success_bonus: float = 10.0, observation: str = "full",
                 history: int = 8, bank: str = "train", bank_file=None, render_mode: str | None = None):
        c = make_random_components(
            task=task, n_sliders=n_sliders, tan_alpha_range=tan_alpha_range, l0_range=l0_range,
            friction_gap_range=friction_gap_range, mu_d_range=mu_d_range, extrap_margin=extrap_margin,
            context_obs=context_obs, solver=solver, dt=dt, target_distance=target_distance, delta=delta,
            two_amp_max=two_amp_max, heat_unit=heat_unit, progress_bonus=progress_bonus,
            success_bonus=success_bonus, observation=observation, history=history, bank=bank,
            bank_file=bank_file)
        self._components = c
        self.space = c.space
        self.context = None
        self._ctx_info = None
        self._features = np.zeros(N_FEATURES)
        self._init_components(c, render_mode)

    # ------------------------------------------------------------------ reset, step
    def _draw_start(self, options):
        u, sc, bank, index, ctx = draw_context_start(lambda: self.np_random, self._components, options)
        p = self.params
        params = ctx.params(self.space.n_sliders, p.solver, p.dt)
        self.chain.set_params(params)
        self.params = params
        self.context = ctx
        self._ctx_info = context_info(params)
        self._features = self.space.features(ctx)
        return u, sc, bank, index

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        info["context"] = dict(self._ctx_info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["context"] = dict(self._ctx_info)
        return obs, reward, terminated, truncated, info

    def _observation(self) -> np.ndarray:
        return self.observer.build_one(self.chain._u, float(self.chain._sc[L.SC_THETA]), self._jump,
                                       self._x, self._hist[0], self.params.l0, self._features)

    # ------------------------------------------------------------------ state copies
    _EPISODE = ("_xg0", "_x", "_heat_total", "_jump", "_steps", "_hist", "_p0", "_ready",
                "start_bank", "start_index", "_last")

    def get_state(self) -> dict:
        """A deep copy of everything that determines the episode's future (class docstring)."""
        if self.context is None:
            raise gym.error.ResetNeeded("Cannot call RandomChainEnv.get_state before calling reset()")
        st = self.chain.state
        d = {"context": self.context, "u": st.u, "theta": st.theta, "offset": st.offset,
             "np_random": copy.deepcopy(self.np_random.bit_generator.state)}
        for k in self._EPISODE:
            d[k] = copy.deepcopy(getattr(self, k, None))
        return d

    def set_state(self, state: dict) -> None:
        """Restore a ``get_state`` dict (the env then continues exactly as it did from there)."""
        if not isinstance(state, dict) or set(state) != {"context", "u", "theta", "offset", "np_random",
                                                         *self._EPISODE}:
            raise ValueError("set_state needs a dict returned by get_state")
        ctx = state["context"]
        params = ctx.params(self.space.n_sliders, self.params.solver, self.params.dt)
        self.chain.set_params(params)
        self.params = params
        self.context = ctx
        self._ctx_info = context_info(params)
        self._features = self.space.features(ctx)
        self.chain.set_state(ChainState(np.array(state["u"], dtype=np.float64), float(state["theta"]),
                                        float(state["offset"])), validate=False)
        self.np_random.bit_generator.state = copy.deepcopy(state["np_random"])
        for k in self._EPISODE:
            setattr(self, k, copy.deepcopy(state[k]))

    def __deepcopy__(self, memo):
        # the banks (read-only arrays, possibly thousands of entries) and their index are shared
        memo[id(self.banks)] = self.banks
        memo[id(self._components.banks)] = self._components.banks
        memo[id(self._components.bank_index)] = self._components.bank_index
        cls = type(self)
        new = cls.__new__(cls)
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            setattr(new, k, copy.deepcopy(v, memo))
        return new

