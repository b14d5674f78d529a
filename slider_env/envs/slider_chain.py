"""``SliderChainEnv``: one thermal half-cycle of the slider chain per step.

Registered as ``SliderChain-v0`` (task "unjam") and ``SliderChainPosition-v0`` (task
"position") by ``slider_env.envs.registration.register_envs``.
"""

from __future__ import annotations

import math
import os
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..chain import Chain, ChainState, RearrangementError
from ..params import TWO_AMP_MAX, ChainParams
from ..physics import layout as L
from ..physics.driving import centre_of_mass, recentre
from ..records import REST_THRESHOLD
from .banks import BANK_NAMES, get_banks, validate_start_state
from .observations import ObservationBuilder
from .tasks import HEAT_UNIT, make_task

#: Default largest peak-to-peak amplitude 2A_max of an action.
TWO_AMP_MAX_DEFAULT = 0.02
#: Smallest 2A_max accepted: the observation bound of theta / A_max is 1 / A_max (float32).
TWO_AMP_MAX_MIN = 1e-6
#: Keys ``reset`` accepts in ``options``.
RESET_OPTIONS = ("bank", "index", "state")
#: Info keys of every step and reset (plus "is_success" for "position").
INFO_KEYS = ("jump", "heat", "work", "dissipation", "rearrangements", "theta", "two_amp",
             "displacement", "heat_total", "quiescent")


class SliderChainEnv(gym.Env[np.ndarray, np.ndarray]):
    """A frictional slider chain on an incline; each step is one thermal half-cycle.

    ## Description

    N sliders (default 30) joined by N - 1 springs rest on an incline (tan(alpha) = 0.25) with
    static/dynamic friction mu_s = 0.6, mu_d = 0.5 (Eur. Phys. J. E 37:112 (2014)). A thermal dilation theta sets the springs' rest length
    l0 (1 + theta). Each step drives theta monotonically to the next target, quasi-statically,
    with the simulator's exact event-driven solver (``solver="exact"``, no time step); the sliders
    slip and stick, and the chain creeps downhill by ratcheting. One step is exactly one
    ``Chain.half_cycle`` of the simulator.

    The environment composes three parts (as in gym-electric-motor): the *physical system*
    (``slider_env.chain.Chain``), the *task* (``tasks.UnjamTask`` / ``tasks.PositionTask``:
    reward and termination) and the *observation builder* (``observations.ObservationBuilder``).

    ## Action Space

    ``Box(-1, 1, shape=(1,), float32)``, mapped affinely to the peak-to-peak amplitude
    2A = (a + 1) / 2 * two_amp_max, 2A in [0, two_amp_max] (default two_amp_max = 0.02). The
    half-cycle drives theta to +A if the previous one was a contraction (theta <= 0, also at
    theta = 0) and to -A if it was a dilation (theta > 0): the same alternation as the
    fixed-amplitude protocol of ``simulate``. An action outside [-1, 1], NaN or infinite, or of
    a shape other than (1,), raises ``ValueError``: nothing is clipped. (SB3 clips its Box
    actions to the bounds itself.) ``action_for_two_amp(2A)`` gives the action of an amplitude.

    ## Observation Space

    A float32 ``Box`` of order-one entries with finite bounds that provably contain every
    observation; the layout and the proof are in ``slider_env.envs.observations``. In short,
    full view (default, dim N + 3 = 33): the N - 1 spring tensions over their exact at-rest
    bounds (in [-1, 1]), theta / A_max (bounded by 1 / A_max since |theta| < 1; at most 1 after
    the first step), the phase (+1: the next half-cycle dilates, -1: it
    contracts), softsign(last jump / D) and softsign(x / D) (unjam; x is the centre-of-mass
    displacement since reset) or softsign((D - x) / D) (position: the distance left to the
    window's centre), softsign(y) = y / (1 + |y|). ``observation="partial"`` (dim H + 3,
    ``history`` H = 8) shows only what an experimenter sees: the last H centre-of-mass jumps,
    theta / A_max, the phase and the displacement (distance left) feature.

    ## Rewards

    In units of one temperature swing of ``heat_unit`` = ``HEAT_UNIT`` = 0.01. The heat-like cost
    of a step is its swing heat_t = |theta_new - theta_old| (the first swing from the start
    state's theta = +-A0 costs A0 + A); x_t is the centre-of-mass displacement since reset.

    * "unjam" (``SliderChain-v0``; D = ``target_distance`` = 10, B = ``progress_bonus`` = 10)::

          r_t = -heat_t / heat_unit + B * (min(x_t, D) - min(x_{t-1}, D)) / D

      terminated when x_t >= D.
    * "position" (``SliderChainPosition-v0``; D = 20, delta = 1, B = 10,
      S = ``success_bonus`` = 10), phi(x) = min(x, D - delta) / (D - delta)::

          r_t = -heat_t / heat_unit + B * (phi(x_t) - phi(x_{t-1}))
                + S * [D - delta <= x_t <= D + delta] - S * [x_t > D + delta]

      terminated on landing in the window (success, ``info["is_success"] = True``) or on
      passing beyond it (failure).

    Both are ``truncated`` at ``max_episode_steps`` = 200 (``TimeLimit`` from the registration;
    the native vector env counts the steps itself).

    **Why the optimum is the task's objective.** x_0 = 0, and the progress terms are
    differences of a potential, so over an episode of T steps with total heat
    H = sum_t heat_t they telescope:

    * unjam: R = B min(x_T, D) / D - H / heat_unit. Every successful episode (x_T >= D) returns
      exactly B - H / heat_unit: among successful policies the return orders them by heat alone,
      and the optimum is the minimal-heat one. A failing episode returns
      B x_T / D - H / heat_unit: it forfeits B (1 - x_T / D). Doing nothing (a = -1 throughout)
      still pays the first swing A0 (theta goes from +-A0 to 0) and returns about -0.36, while
      one swing of 2A ~ 0.011 from a jammed state (heat A0 + A ~ 0.0092, 0.92 reward units)
      creeps about 7500 (0.0092 - 2A*) ~ 14 > D and returns ~ 9.1. Creep is cheap next to
      its bonus: eq. 11 (creep ~ 7500 (s - 2A*) for a swing s > 2A*) means heat per unit of creep
      ~ s / (7500 (s - 2A*)) ~ 0.04 reward units at s ~ 0.01, and a marginal 1 / 7500 per unit
      (0.013 reward units) vs the B / D = 1 reward unit each unit of creep earns up to D; so a
      near miss is always improved by a slightly larger swing, and stopping short of D is never
      optimal.
    * position: R = B phi(x_T) + S [landed] - S [beyond] - H / heat_unit. Success returns
      B + S - H / heat_unit = 20 - H / heat_unit; passing beyond returns B - S - H / heat_unit =
      -H / heat_unit (B = S by default): strictly worse than doing nothing, whose heat (A0) is
      smaller than any overshooting swing's (A0 + A). Truncation short of the window returns
      at most B - H / heat_unit. So success beats every failure by at least S minus the heat
      difference, among successes the least heat wins, and a reckless big swing (a = +1:
      swing ~ 0.0137, creep ~ 48 > D + delta) scores below doing nothing.
    * With a discount gamma < 1 (e.g. PPO's 0.99) the potential terms no longer telescope
      exactly (shaping would need gamma phi(x') - phi(x)); episodes last a few steps, so the
      bias is of order (1 - gamma) B, small next to the bonuses.

    ## Starting State

    A jammed chain drawn (with ``self.np_random``) from a bank of states shipped with the
    package (``slider_env/data/banks.npz``, see ``banks``): each entry was cycled at
    2A0 ~ U(0.0070, 0.0074) (jammed/intermittent; 2A* = 7.276e-3) for >= 400 half-cycles from a
    seeded initial state and then stayed quiescent (|jump| < 0.7) for 10 consecutive
    half-cycles; theta is left at +-A0. There are 256 "train" and 128 held-out "eval" entries
    with disjoint seeds. ``reset(options=...)``:

    * ``{"bank": "eval"}`` draws from the eval bank (default: the constructor's ``bank``,
      "train");
    * ``{"bank": "eval", "index": i}`` starts from entry i (no random draw);
    * ``{"state": s}`` starts from a given ``ChainState`` or dict (u, theta[, offset]),
      validated: shape (N,), finite, -1 < theta < 1, every slider at rest
      (|F_n| <= mu_s cos(alpha)); ``ValueError`` otherwise. Unknown keys raise ``ValueError``.

    For physical parameters other than the paper's a bank (64 + 32 entries) is generated on
    first use with the same procedure and cached on disk (``banks.get_banks``); ``bank_file``
    gives an explicit bank file.

    ## Episode End

    See Rewards. ``info`` (Python types) at every step: jump, heat, work (driving work),
    dissipation (friction), rearrangements, theta, two_amp (the action's 2A), displacement (x,
    cumulative), heat_total (cumulative), quiescent (|jump| < 0.7) and, for "position",
    is_success. ``reset`` returns the same keys (zeros; quiescent True; theta the start theta).
    Rewards are Python floats, ``terminated``/``truncated`` Python bools.

    ## What to expect

    Qualitatively, as reported by an independent simulator (this simulator's own numbers are
    measured by ``agents/evaluate.py``; they are not targets to tune the env to):

    * One swing s = |theta_new - theta_old| creeps about 7500 (s - 2A*) (eq. 11 with the swing in
      place of 2A) when s > 2A*, but in steps: from a given jammed state the first-swing
      displacement is a staircase in the amplitude whose steps differ from state to state.
    * unjam (D = 10): heat per unit of creep falls monotonically with the swing, so a single
      swing that reaches D is close to optimal; a fixed amplitude around 2A ~ 0.011 does it from
      the jammed states, and choosing the amplitude per state (the staircase's best step, a bound
      on any policy) saves only a few per cent of the heat.
    * position (D = 20, delta = 1): because of the staircase no fixed amplitude lands on much more
      than about two thirds of the jammed states; feedback that inverts eq. 11 (for the distance
      left d = D - x: swing s = 2A* + d / 7500, i.e. 2A = 2 (s - |theta|)) succeeds more often, at
      far less heat, but not always: doing better requires reading the spring profile (the full
      observation).

    Measured with this simulator (``make agents-evaluate``, exact solver version 2; 128 eval-bank
    states in fixed order, selections made on the 256 train states; heat = sum of swings per
    episode, failures counted with the heat they spent; 95 % bootstrap CIs in
    ``agents/results/``):

    * unjam: the best fixed amplitude is 2A = 0.01066 (the smallest that reaches D in one swing
      from almost every state): mean heat 9.02e-3, 1.01 half-cycles; the eq.-11 rule (safety
      1.18) 9.83e-3 (its median, 8.85e-3, is lower, but a few states need more swings); the
      tension heuristic 8.99e-3 (-0.3 %); the per-state best fixed amplitude (a bound: it has
      tried every amplitude on the state) 8.51e-3, i.e. 5.6 % below the best fixed amplitude. The
      per-state optimum (std 2.5e-4 in 2A) is barely predictable from the start observation:
      cross-validated R^2 <= 0.03 (``agents.evaluate.threshold_predictability``).
    * position: the fixed amplitude with the highest success rate is 2A = 0.00744 (80 % on the
      eval bank, by ~49 sub-critical half-cycles, heat 0.362); the cheapest fixed amplitude
      within 15 points of it, one well-aimed swing at 2A = 0.0126, lands 67 % of the states
      with heat 11.1e-3 (no fixed amplitude lands more than ~70 % in one swing); the eq.-11 rule
      (safety 0.93) lands 94 % with heat 18.6e-3 (it aims short and corrects); the tension
      heuristic 92 % with 17.1e-3; the per-state bound lands 100 % with 12.0e-3.
    * learned (PPO, SAC; 3 seeds each, README "Evaluation of the agents"): unjam SAC 8.97e-3
      (-0.5 %), PPO 9.13e-3 (+1.2 %); position SAC 94 % at 22.0e-3, PPO 88 % at 18.5e-3.

    ## Arguments

    ``task`` ("unjam" | "position"); physical parameters ``n_sliders``, ``l0``, ``tan_alpha``,
    ``mu_s``, ``mu_d`` (``ChainParams``; invalid values raise its ``ValueError``); ``solver``
    ("exact" default, "verlet", "plain") and ``dt`` (Verlet); ``target_distance`` (D; default 10
    for unjam, 20 for position), ``delta`` (window half-width, position only), ``two_amp_max``
    (0 < 2A_max < 2), ``heat_unit``, ``progress_bonus`` (B), ``success_bonus`` (S, position only);
    ``observation`` ("full" | "partial"), ``history`` (H, partial view); ``bank`` (default bank of
    reset, "train" | "eval"), ``bank_file`` (explicit bank file); ``render_mode``
    ("rgb_array", "ansi", "human": a matplotlib window, which needs a display; on a headless
    machine it raises ``render.DisplayUnavailableError`` at construction).

    ## Determinism, copies

    Same seed (and options), same episode, bit for bit. The env pickles (``SubprocVecEnv``,
    ``AsyncVectorEnv``) and ``copy.deepcopy`` gives an independent copy (no shared state).

    ## Vectorized environment

    ``gym.make_vec("SliderChain-v0", num_envs=K)`` (and ``"SliderChainPosition-v0"``) returns
    ``vector.SliderChainVectorEnv``: all K chains advance by one half-cycle in one compiled call
    (numba ``prange`` over the chains), ``NEXT_STEP`` autoreset (declared in its metadata, as
    Gymnasium's ``CartPoleVectorEnv``); observations, rewards and flags equal ``SyncVectorEnv``
    over this env bit for bit (``tests/test_vector_env.py``). ``slider_env.sb3.SB3VecEnv`` wraps
    it for stable-baselines3 (``terminal_observation``, ``TimeLimit.truncated``).

    ## Version History

    * v0: initial version (2026-12): tasks "unjam" and "position", exact event-driven solver,
      full and partial observations, train/eval banks of jammed states (bank version in
      ``banks.BANK_VERSION``).

    ## Decisions (lead)

    heat_unit 0.01; next target +A after a contraction (theta <= 0), -A after a dilation; rewards
    as above with B = S = 10; observation bounds by exact at-rest tension bounds; banks as above;
    the exact solver by default; NEXT_STEP autoreset in the native vector env
    (``vector.SliderChainVectorEnv``); SB3 adapter ``slider_env.sb3.SB3VecEnv``.
    """

    metadata = {"render_modes": ["human", "rgb_array", "ansi"], "render_fps": 4}

    def __init__(self, task: str = "unjam", *, n_sliders: int = 30, l0: float = 1000.0,
                 tan_alpha: float = 0.25, mu_s: float = 0.6, mu_d: float = 0.5, solver: str = "exact",
                 dt: float = 1e-3, target_distance: float | None = None, delta: float = 1.0,
                 two_amp_max: float = TWO_AMP_MAX_DEFAULT, heat_unit: float = HEAT_UNIT,
                 progress_bonus: float = 10.0, success_bonus: float = 10.0, observation: str = "full",
                 history: int = 8, bank: str = "train", bank_file=None, render_mode: str | None = None):
        c = make_components(task=task, n_sliders=n_sliders, l0=l0, tan_alpha=tan_alpha, mu_s=mu_s,
                            mu_d=mu_d, solver=solver, dt=dt, target_distance=target_distance,
                            delta=delta, two_amp_max=two_amp_max, heat_unit=heat_unit,
                            progress_bonus=progress_bonus, success_bonus=success_bonus,
                            observation=observation, history=history, bank=bank, bank_file=bank_file)
        self._init_components(c, render_mode)

    def _init_components(self, c: SimpleNamespace, render_mode) -> None:
        """Set the env up from validated components (``make_components``; subclasses pass their own)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.params: ChainParams = c.params
        self.task = c.task
        self.observer: ObservationBuilder = c.observer
        self.two_amp_max = c.two_amp_max
        self.banks = c.banks
        self.default_bank = c.default_bank
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = self.observer.space
        self.chain = Chain(self.params, seed=0)
        self._hist = np.zeros((1, self.observer.history))
        self._ready = False
        self._viewer = None
        self.start_bank = None
        self.start_index = None
        self._clear_episode()
        if render_mode == "human":
            from .render import HumanViewer

            self._viewer = HumanViewer(self.metadata["render_fps"])

    # ------------------------------------------------------------------ episode
    def _clear_episode(self):
        self._xg0 = 0.0
        self._x = 0.0
        self._heat_total = 0.0
        self._jump = 0.0
        self._steps = 0
        self._hist[:] = 0.0
        self._last = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        u, sc, bank, index = self._draw_start(options)
        self.chain.set_state(ChainState(u, float(sc[L.SC_THETA]), float(sc[L.SC_OFFSET])), validate=False)
        self._clear_episode()
        self._xg0 = float(centre_of_mass(u, sc, self.params.l0))
        self._p0 = u + sc[L.SC_OFFSET]
        self.start_bank, self.start_index = bank, index
        self._ready = True
        info = reset_info(float(sc[L.SC_THETA]), self.task.has_success)
        self._last = (None, 0.0, info)
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def _draw_start(self, options):
        """(u, sc, bank, index) of a reset (``draw_start``; a subclass may also change the physics)."""
        return draw_start(lambda: self.np_random, self.banks, self.default_bank, options, self.params)

    def step(self, action):
        if not self._ready:
            raise gym.error.ResetNeeded("Cannot call SliderChainEnv.step before calling reset()")
        a = _action_value(action)
        two_amp = (a + 1.0) * 0.5 * self.two_amp_max
        amp = 0.5 * two_amp
        target = amp if self.chain.theta <= 0.0 else -amp
        try:
            rec = self.chain.half_cycle(target)
        except RearrangementError:
            self._ready = False  # the chain stopped mid-rearrangement: reset before stepping on
            raise
        x_prev = self._x
        x_new = rec["xg"] - self._xg0
        heat = rec["heat"]
        reward, terminated, success = self.task.evaluate_one(x_prev, x_new, heat)
        self._x = x_new
        self._heat_total += heat
        self._jump = rec["jump"]
        self._steps += 1
        if self.observer.mode == "partial":
            self._hist[0, :-1] = self._hist[0, 1:]
            self._hist[0, -1] = self._jump
        info = {"jump": rec["jump"], "heat": heat, "work": rec["work"], "dissipation": rec["dissipation"],
                "rearrangements": int(rec["rearrangements"]), "theta": rec["theta"], "two_amp": two_amp,
                "displacement": x_new, "heat_total": self._heat_total,
                "quiescent": bool(abs(rec["jump"]) < REST_THRESHOLD)}
        if self.task.has_success:
            info["is_success"] = bool(success)
        reward = float(reward)
        self._last = (rec, reward, info)
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, bool(terminated), False, info

    def _observation(self) -> np.ndarray:
        # the chain's own arrays, read only (Chain.state would copy them: ~3 us per step)
        return self.observer.build_one(self.chain._u, float(self.chain._sc[L.SC_THETA]), self._jump,
                                       self._x, self._hist[0])

    # ------------------------------------------------------------------ helpers
    def action_for_two_amp(self, two_amp: float) -> np.ndarray:
        """The action (float32, shape (1,)) whose amplitude is (the float32 rounding of) 2A."""
        return action_for_two_amp(two_amp, self.two_amp_max)

    def frame_data(self) -> SimpleNamespace:
        """What the renderers draw (see ``render``)."""
        if not self._ready:
            raise gym.error.ResetNeeded("Cannot render SliderChainEnv before calling reset()")
        st = self.chain.state
        rec, reward, info = self._last
        return SimpleNamespace(
            step=self._steps, u=st.u, offset=st.offset, theta=st.theta, p0=self._p0,
            tensions=self.chain.tensions(), bounds=self.observer.bounds, params=self.params,
            task=self.task, two_amp_max=self.two_amp_max, displacement=self._x, jump=self._jump,
            heat=info["heat"], heat_total=self._heat_total, two_amp=info["two_amp"],
            rearrangements=info["rearrangements"], reward=reward, reset=rec is None,
            start=(self.start_bank, self.start_index), is_success=info.get("is_success"),
            quiescent=info["quiescent"])

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("You are calling render method without specifying any render mode. "
                            "Pass render_mode ('rgb_array', 'ansi' or 'human') to the constructor, e.g. "
                            'gym.make("SliderChain-v0", render_mode="rgb_array")')
            return None
        from . import render as R

        fd = self.frame_data()
        if self.render_mode == "ansi":
            return R.ansi_line(fd)
        frame = R.draw_frame(fd)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = R.HumanViewer(self.metadata["render_fps"])
        self._viewer.show(frame)
        return None

    def close(self):
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_viewer"] = None  # a window does not travel; it is reopened on the next render
        return d


# ---------------------------------------------------------------------- shared with the vector env
def check_two_amp_max(two_amp_max) -> float:
    """``two_amp_max`` as a float in [TWO_AMP_MAX_MIN, TWO_AMP_MAX), else ``ValueError``."""
    try:
        tam = float(two_amp_max)
    except (TypeError, ValueError):
        raise ValueError(f"two_amp_max must be a real number with {TWO_AMP_MAX_MIN} <= two_amp_max "
                         f"< {TWO_AMP_MAX}, got {two_amp_max!r}") from None
    if not (math.isfinite(tam) and TWO_AMP_MAX_MIN <= tam < TWO_AMP_MAX):
        raise ValueError(f"two_amp_max must satisfy {TWO_AMP_MAX_MIN} <= two_amp_max < {TWO_AMP_MAX} "
                         f"(below, 1 / A_max overflows the float32 observation bound), got {two_amp_max!r}")
    return tam


def check_bank_file(bank_file) -> None:
    if bank_file is not None and not isinstance(bank_file, (str, os.PathLike)):
        raise ValueError(f"bank_file must be None or a path (str or os.PathLike), got {bank_file!r}")


def make_components(*, task="unjam", n_sliders=30, l0=1000.0, tan_alpha=0.25, mu_s=0.6, mu_d=0.5,
                    solver="exact", dt=1e-3, target_distance=None, delta=1.0,
                    two_amp_max=TWO_AMP_MAX_DEFAULT, heat_unit=HEAT_UNIT, progress_bonus=10.0,
                    success_bonus=10.0, observation="full", history=8, bank="train",
                    bank_file=None) -> SimpleNamespace:
    """Validate the constructor arguments and build params, task, observer and banks."""
    params = ChainParams(n_sliders=n_sliders, l0=l0, tan_alpha=tan_alpha, mu_s=mu_s, mu_d=mu_d,
                         dt=dt, solver=solver)
    task_obj = make_task(task, target_distance, delta, heat_unit, progress_bonus, success_bonus)
    tam = check_two_amp_max(two_amp_max)
    observer = ObservationBuilder(observation, params, task_obj, tam, history)
    check_bank_file(bank_file)
    if bank not in BANK_NAMES:
        raise ValueError(f"bank must be one of {BANK_NAMES}, got {bank!r}")
    banks = get_banks(params, bank_file)
    return SimpleNamespace(params=params, task=task_obj, observer=observer, two_amp_max=tam,
                           banks=banks, default_bank=bank)


def draw_start(get_rng, banks: dict, default_bank: str, options, params: ChainParams):
    """The start state of a reset: (u, sc, bank name or "state", index or -1).

    The state is recentred (``driving.recentre``: an exact shift of u into the offset) so that
    the kernel's own recentring never changes it between the reset and the first half-cycle.
    """
    opts = {} if options is None else options
    if not isinstance(opts, dict):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = set(opts) - set(RESET_OPTIONS)
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: {RESET_OPTIONS}")
    if "state" in opts:
        if "bank" in opts or "index" in opts:
            raise ValueError("options['state'] excludes options['bank'] and options['index']")
        st = opts["state"]
        if isinstance(st, ChainState):   # (validate_start_state would call float() on them first)
            for k in ("theta", "offset"):
                v = getattr(st, k)
                if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                    raise ValueError(f"options['state'].{k} must be a real number, got {v!r}")
        st = validate_start_state(st, params)
        u, theta, offset, name, index = st.u, st.theta, st.offset, "state", -1
    else:
        name = opts.get("bank", default_bank)
        if not isinstance(name, str) or name not in banks:
            raise ValueError(f"options['bank'] must be one of {tuple(banks)}, got {name!r}")
        b = banks[name]
        if "index" in opts:
            index = opts["index"]
            if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not (0 <= index < len(b)):
                raise ValueError(f"options['index'] must be an integer with 0 <= index < {len(b)} "
                                 f"(bank {name!r}), got {index!r}")
            index = int(index)
        else:
            index = int(get_rng().integers(len(b)))
        u, theta, offset = b.u[index], float(b.theta[index]), float(b.offset[index])
    u = np.array(u, dtype=np.float64)
    sc = np.zeros(L.SC_SIZE)
    sc[L.SC_THETA] = theta
    sc[L.SC_OFFSET] = offset
    recentre(u, sc)
    return u, sc, name, index


def reset_info(theta: float, has_success: bool) -> dict:
    info = {"jump": 0.0, "heat": 0.0, "work": 0.0, "dissipation": 0.0, "rearrangements": 0,
            "theta": theta, "two_amp": 0.0, "displacement": 0.0, "heat_total": 0.0, "quiescent": True}
    if has_success:
        info["is_success"] = False
    return info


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
    try:
        x = float(two_amp)
    except (TypeError, ValueError):
        raise ValueError(f"2A must be a real number, got {two_amp!r}") from None
    if not (math.isfinite(x) and 0.0 <= x <= two_amp_max):
        raise ValueError(f"2A must satisfy 0 <= 2A <= two_amp_max = {two_amp_max!r}, got {two_amp!r}")
    return np.array([min(1.0, max(-1.0, 2.0 * x / two_amp_max - 1.0))], dtype=np.float32)
