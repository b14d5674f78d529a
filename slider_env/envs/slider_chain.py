"""``SliderChainEnv``: one thermal half-cycle of the slider chain per step, for every id.

The env composes typed components (as gym-electric-motor does), each injectable as an instance:
the *context space* (``context``: the physics an episode may have, CARL style), the *start*
(``starts.BankStart``), the *task* (``tasks``: reward and termination), the *observation
builder* (``observations``) and the *action decoder* (``actions``). ``make_components`` builds and
validates them once; the single env and the native vector env (``vector``) share them.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from ..chain import Chain, ChainState, RearrangementError, validate_state
from ..params import ChainParams
from ..physics import layout as L
from ..physics.driving import centre_of_mass
from ..records import REST_THRESHOLD
from .actions import AmplitudeAction, action_for_two_amp, check_two_amp_max  # noqa: F401 (re-exported)
from .context import INFO_KEYS as CONTEXT_INFO_KEYS
from .context import Context, ContextPoint, ContextSpace, context_info
from .observations import ObservationBuilder
from .render import Frame, require_plot_extra
from .starts import BankStart
from .tasks import Task, make_task

#: Largest step count ``set_state`` accepts (far above any time limit: the registered ids' is 200).
MAX_STATE_STEPS = 10**6
#: Default largest peak-to-peak amplitude 2A_max of an action (the registrations of the
#: randomised ids set their own).
TWO_AMP_MAX_DEFAULT = 0.02
#: Info keys of every step and reset (plus "is_success", which every task defines, and "context"
#: when the context varies).
INFO_KEYS = ("jump", "heat", "work", "dissipation", "rearrangements", "theta", "two_amp",
             "displacement", "heat_total", "quiescent")
#: The keyword arguments of each constructor group (a flat keyword refines its group).
GROUPS = {
    "context": ("n_sliders", "l0", "tan_alpha", "mu_s", "mu_d", "tan_alpha_range", "l0_range",
                "friction_gap_range", "mu_d_range", "extrap_margin"),
    "solver": ("dt",),
    "task": ("target_distance", "delta", "heat_unit", "progress_bonus", "success_bonus"),
    "observation": ("history", "context_obs"),
    "action": ("two_amp_max",),
    "start": ("bank", "bank_file"),
}
POINT_KEYS = ("n_sliders", "l0", "tan_alpha", "mu_s", "mu_d")
BOX_KEYS = ("n_sliders", "tan_alpha_range", "l0_range", "friction_gap_range", "mu_d_range", "extrap_margin")
CONTEXTS = ("paper", "random")
#: Every keyword argument of ``SliderChainEnv`` and ``SliderChainVectorEnv`` besides render_mode.
ENV_KWARGS = ("task", "context", "solver", "observation", "action", "start") + tuple(
    k for g in GROUPS.values() for k in g)


@dataclass(frozen=True)
class Components:
    """The validated parts of an env: the context space, the nominal ``ChainParams`` (the space's
    centre with the env's solver), task, observation builder, action decoder and start."""

    space: object
    params: ChainParams
    task: Task
    observer: ObservationBuilder
    action: AmplitudeAction
    start: BankStart

    @property
    def varies(self) -> bool:
        return bool(self.space.varies)


def _space(context, kw: dict):
    if isinstance(context, (ContextPoint, ContextSpace)):
        if kw:
            raise ValueError(f"context is a {type(context).__name__} instance: give its parameters there, "
                             f"not as {sorted(kw)}")
        return context
    if context == "paper" or context is None:
        bad = set(kw) - set(POINT_KEYS)
        if bad:
            raise ValueError(f"{sorted(bad)} are ranges of context='random'; context='paper' takes "
                             f"{POINT_KEYS}")
        return ContextPoint(**kw)
    if context == "random":
        bad = set(kw) - set(BOX_KEYS)
        if bad:
            raise ValueError(f"{sorted(bad)} are parameters of context='paper'; context='random' takes "
                             f"{BOX_KEYS} (physical parameters are drawn per episode)")
        return ContextSpace(**kw)
    raise ValueError(f"context must be one of {CONTEXTS}, a ContextPoint or a ContextSpace, got {context!r}")


def make_components(task="unjam", *, context="paper", solver="exact", observation="full", action=None,
                    start="jammed", **kwargs) -> Components:
    """Validate the constructor arguments (groups and their flat keywords, ``GROUPS``) and build
    the components; ``ValueError`` naming the argument and its allowed values, ``TypeError`` for
    an unknown keyword."""
    known = {k for g in GROUPS.values() for k in g}
    unknown = set(kwargs) - known
    if unknown:
        raise TypeError(f"unexpected keyword argument(s) {sorted(unknown)}")
    group = {name: {k: kwargs[k] for k in keys if k in kwargs} for name, keys in GROUPS.items()}
    space = _space(context, group["context"])
    if not isinstance(solver, str):
        raise ValueError(f"solver must be a string, got {solver!r}")
    params = space.nominal(solver, group["solver"].get("dt", 1e-3))  # validates solver, dt and N for it
    if isinstance(task, Task):
        if group["task"]:
            raise ValueError(f"task is a Task instance: give {sorted(group['task'])} to it, not to the env")
        task_obj = task
    else:
        t = group["task"]
        task_obj = make_task(task, t.get("target_distance"), t.get("delta", 1.0), t.get("heat_unit", 0.01),
                             t.get("progress_bonus", 10.0), t.get("success_bonus", 10.0))
    if isinstance(action, AmplitudeAction):
        if group["action"]:
            raise ValueError("action is an AmplitudeAction instance: give two_amp_max to it")
        act = action
    elif action is None:
        act = AmplitudeAction(group["action"].get("two_amp_max", TWO_AMP_MAX_DEFAULT))
    else:
        raise ValueError(f"action must be None or an AmplitudeAction, got {action!r}")
    ctx_obs = group["observation"].get("context_obs", False)
    if not isinstance(ctx_obs, (bool, np.bool_)):
        raise ValueError(f"context_obs must be True or False, got {ctx_obs!r}")
    if not isinstance(observation, str):
        raise ValueError(f"observation must be 'full' or 'partial', got {observation!r}")
    observer = ObservationBuilder(observation, space.n_sliders, task_obj, act.two_amp_max,
                                  group["observation"].get("history", 8), space.tension_bounds(),
                                  space.feature_bounds() if ctx_obs else None)
    if isinstance(start, BankStart):
        if group["start"]:
            raise ValueError(f"start is a BankStart instance: give {sorted(group['start'])} to it")
        if start.space != space:
            raise ValueError("start was made for another context space than the env's")
        st = start
    elif isinstance(start, str):
        st = BankStart(space, params.solver, params.dt, start, **group["start"])
    else:
        raise ValueError(f"start must be 'jammed', 'settled' or a BankStart, got {start!r}")
    return Components(space, params, task_obj, observer, act, st)


def adopt(env, c: Components) -> None:
    """Give an env (single or vector) the components' parts as attributes: ``components``,
    ``space``, ``params`` (nominal), ``task``, ``observer``, ``action``, ``start``, ``two_amp_max``,
    ``banks`` and ``default_bank``."""
    env.components = c
    env.space, env.params, env.task, env.observer, env.action, env.start = (
        c.space, c.params, c.task, c.observer, c.action, c.start)
    env.two_amp_max = c.action.two_amp_max
    env.banks, env.default_bank = c.start.banks, c.start.default_bank


def _finite(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) \
        and math.isfinite(float(v))


def reset_info(theta: float, has_success: bool) -> dict:
    info = {"jump": 0.0, "heat": 0.0, "work": 0.0, "dissipation": 0.0, "rearrangements": 0,
            "theta": theta, "two_amp": 0.0, "displacement": 0.0, "heat_total": 0.0, "quiescent": True}
    if has_success:
        info["is_success"] = False
    return info


class SliderChainEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""A frictional slider chain on an incline; each step is one thermal half-cycle.

    ## Description

    N sliders joined by N - 1 springs rest on an incline (tan(alpha)) with static/dynamic
    friction mu_s >= mu_d (Eur. Phys. J. E 37:112 (2014)). A thermal dilation theta sets the
    springs' rest length l0 (1 + theta). Each step drives theta monotonically to the next target,
    quasi-statically, with the simulator's exact event-driven solver (``solver="exact"``, no time
    step): the sliders slip and stick, and the chain creeps downhill by ratcheting. One step is
    exactly one ``Chain.half_cycle``. The physics of an episode comes from the context space:
    the paper's chain (``context="paper"``: N = 30, l0 = 1000, tan_alpha = 0.25, mu_s = 0.6,
    mu_d = 0.5) or a box of contexts (``context="random"``), one drawn with each start and hidden
    unless ``context_obs=True``. Critical amplitude 2A* = (N / l0)(mu_d cos(alpha) - sin(alpha));
    far above it the creep per half-cycle is l0 (N / 2)(tan(alpha) / mu_d)(2A - 2A*) (eq. 11).

    ## Action Space

    ``Box(-1, 1, shape=(1,), float32)``: 2A = (a + 1) / 2 * two_amp_max (``actions``). The
    half-cycle drives theta to +A if the previous one was a contraction (theta <= 0) and to -A
    after a dilation. Invalid actions raise ``ValueError`` (no clipping).
    ``action_for_two_amp(2A)`` gives the action of an amplitude.

    ## Observation Space

    float32 ``Box`` with finite bounds that provably contain every observation
    (``observations``). Full view (default, dim N + 3): the N - 1 spring tensions over bounds
    that hold for every context of the space, theta / A_max, the phase (+1: the next half-cycle
    dilates), softsign(last jump / D) and softsign(progress) (unjam: x / D; position: (D - x) / D).
    Partial view (``observation="partial"``, dim H + 3): the last H jumps, theta / A_max, phase,
    progress. ``context_obs=True`` appends five context features (``context``).

    ## Rewards

    In units of one temperature swing of heat_unit = 0.01; heat_t = |theta_t - theta_{t-1}|,
    x_t the centre-of-mass displacement since reset (``tasks``):

    * unjam (D = 10, B = 10): r_t = -heat_t / heat_unit + B (min(x_t, D) - min(x_{t-1}, D)) / D;
    * position (D = 20, delta = 1, B = S = 10), phi(x) = min(x, D - delta) / (D - delta):
      r_t = -heat_t / heat_unit + B (phi(x_t) - phi(x_{t-1})) + S [D - delta <= x_t <= D + delta]
      - S [x_t > D + delta].

    A successful episode returns B - H / heat_unit (unjam) or B + S - H / heat_unit (position),
    H its total heat: among successes the least heat wins.

    ## Starting State

    A jammed chain from the env's banks (``banks``; ``starts`` lists the reset options): "train"
    (default), held-out "eval" and, for a box, "extrap" (contexts just outside the training
    ranges). ``start="jammed"`` leaves theta at +-A0 where the jamming protocol left it;
    ``start="settled"`` carries the chain by the physics to theta = 0 first.

    ## Episode End

    unjam terminates when x >= D (success); position on landing in [D - delta, D + delta]
    (success) or on passing beyond it (failure); ``info["is_success"]`` says which, for both.
    Truncation at 200 steps (``TimeLimit`` of the registration). ``info`` (Python types): jump,
    heat, work, dissipation, rearrangements, theta, two_amp, displacement, heat_total, quiescent,
    is_success and, when the context varies, context {tan_alpha, l0, mu_s, mu_d,
    two_amp_critical} (the episode's true parameters: for evaluation, not for the policy).

    ## Arguments

    Grouped (``GROUPS``; each group accepts an instance, and flat keywords refine it):
    ``task`` ("unjam" | "position" | a ``Task``; target_distance, delta, heat_unit,
    progress_bonus, success_bonus), ``context`` ("paper" | "random" | a ``ContextPoint`` or
    ``ContextSpace``; n_sliders, l0, tan_alpha, mu_s, mu_d or the ranges and extrap_margin),
    ``solver`` ("exact" | "verlet" | "plain"; dt), ``observation`` ("full" | "partial";
    history, context_obs), ``action`` (an ``AmplitudeAction``; two_amp_max), ``start``
    ("jammed" | "settled" | a ``BankStart``; bank, bank_file), ``render_mode`` ("human",
    "rgb_array", "ansi").

    ``get_state()`` / ``set_state(d)`` copy and restore everything that determines the
    episode's future (validated like a reset); ``copy.deepcopy(env)`` shares only the read-only
    banks.

    ## Vectorized environment

    ``gym.make_vec(id, num_envs=K)`` gives ``vector.SliderChainVectorEnv``: the K chains advance
    in one compiled call; observations, rewards, flags and infos equal ``SyncVectorEnv`` over this
    env bit for bit. ``slider_env.sb3.SB3VecEnv`` adapts it for stable-baselines3.

    ## Version History

    * v1 (``SliderChainRandom-v1``, ``SliderChainRandomPosition-v1``): the randomised tasks with
      settled starts (theta = 0 at reset, whatever the context; the shipped bank
      ``context_banks_settled.npz``): nothing at reset but the tensions depends on the context.
      The benchmark of the randomised tasks.
    * v0: tasks unjam and position on the paper's chain; the randomised ids with jammed starts
      (theta = +-A0 at reset, and 2A0 is 0.962-1.017 x the context's 2A*: theta reveals 2A* of
      the hidden context to every observation; kept bit for bit, superseded by v1).
    * Every id: ``info["is_success"]`` on every task (unjam: x >= D), added to the infos without
      changing an observation, reward or flag (the golden episodes re-recorded for that key and
      the ``ansi`` frame's "success" alone).
    """

    metadata = {"render_modes": ["human", "rgb_array", "ansi"], "render_fps": 4}

    def __init__(self, task="unjam", *, context="paper", solver="exact", observation="full", action=None,
                 start="jammed", render_mode: str | None = None, **kwargs):
        c = make_components(task, context=context, solver=solver, observation=observation, action=action,
                            start=start, **kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        require_plot_extra(render_mode)
        adopt(self, c)
        self.render_mode = render_mode
        self.action_space = c.action.space
        self.observation_space = c.observer.space
        self.chain = Chain(self.params, seed=0)
        self.context: Context | None = None
        self._ctx_info = None
        self._features = np.zeros(5)
        self._hist = np.zeros((1, c.observer.history))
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
        self._p0 = None

    def _set_context(self, ctx: Context, params: ChainParams) -> None:
        if params != self.params:
            self.chain.set_params(params)
            self.params = params
        self.context = ctx
        if self.space.varies:
            self._ctx_info = context_info(params)
            self._features = self.space.features(ctx)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        d = self.start.draw(lambda: self.np_random, options)
        self._set_context(d.context, d.params)
        u, sc = d.u, d.sc
        self.chain.set_state(ChainState(u, float(sc[L.SC_THETA]), float(sc[L.SC_OFFSET])), validate=False)
        self._clear_episode()
        self._xg0 = float(centre_of_mass(u, sc, self.params.l0))
        self._p0 = u + sc[L.SC_OFFSET]
        self.start_bank, self.start_index = d.bank, d.index
        self._ready = True
        info = reset_info(float(sc[L.SC_THETA]), self.task.has_success)
        self._add_context(info)
        self._last = (None, 0.0, info)
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def _add_context(self, info: dict) -> None:
        if self.space.varies:
            info["context"] = dict(self._ctx_info)

    def step(self, action):
        if not self._ready:
            raise gym.error.ResetNeeded("Cannot call SliderChainEnv.step before calling reset()")
        two_amp = self.action.decode(action)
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
        self._add_context(info)
        reward = float(reward)
        self._last = (rec, reward, info)
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, bool(terminated), False, info

    def _observation(self) -> np.ndarray:
        return self.observer.build_one(self.chain.u_view, self.chain.theta, self._jump, self._x, self._hist[0],
                                       self.params.l0, self._features)

    def observation(self) -> np.ndarray:
        """The current observation (what the last ``reset`` or ``step`` returned)."""
        if not self._ready:
            raise gym.error.ResetNeeded("Cannot observe SliderChainEnv before calling reset()")
        return self._observation()

    def action_for_two_amp(self, two_amp: float) -> np.ndarray:
        """The action (float32, shape (1,)) whose amplitude is (the float32 rounding of) 2A."""
        return self.action.encode(two_amp)

    # ------------------------------------------------------------------ state copies
    _EPISODE = ("_xg0", "_x", "_heat_total", "_jump", "_steps", "_hist", "_p0", "_ready", "start_bank",
                "start_index", "_last")
    _STATE_KEYS = frozenset(("context", "u", "theta", "offset", "np_random") + _EPISODE)

    def get_state(self) -> dict:
        """A deep copy of everything that determines the episode's future: the context, the
        chain's state, the episode's counters, the start and the generator's state."""
        if self.context is None:
            raise gym.error.ResetNeeded("Cannot call SliderChainEnv.get_state before calling reset()")
        st = self.chain.state
        d = {"context": self.context, "u": st.u, "theta": st.theta, "offset": st.offset,
             "np_random": copy.deepcopy(self.np_random.bit_generator.state)}
        for k in self._EPISODE:
            d[k] = copy.deepcopy(getattr(self, k))
        return d

    def set_state(self, state: dict) -> None:
        """Restore a ``get_state`` dict: the env then continues exactly as it did from there.

        Everything is validated before anything changes, with the rules of ``reset``: the keys,
        the context (in the space), the chain's state (shape (N,), finite, -1 < theta < 1, at
        rest for the context's physics, within the position range), the displacement (equal to
        the chain's centre of mass minus the reset's, to 1e-6), the counters (0 <= steps <=
        ``MAX_STATE_STEPS``, heat >= 0, finite), the history's shape, the start (a set of the
        env's banks with an index in it, "pinned" with a seed >= 0 where the context varies, or
        "state" with index -1), the last step's record (``_last``: the half-cycle's record, or None
        as a reset leaves it, always None at step 0; a finite reward; the info with the keys and
        types every step returns) and the generator's state; one-line ``ValueError`` naming the
        field otherwise.
        """
        if not isinstance(state, dict) or set(state) != self._STATE_KEYS:
            raise ValueError("set_state needs a dict returned by get_state (keys "
                             f"{sorted(self._STATE_KEYS)})")
        ctx = self.space.validate_context(state["context"], "state['context']")
        params = self.start.params_of(ctx)
        for k in ("theta", "offset", "_xg0", "_x", "_heat_total", "_jump"):
            v = state[k]
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(float(v)):
                raise ValueError(f"state[{k!r}] must be a finite real number, got {v!r}")
        st = validate_state(ChainState(state["u"], float(state["theta"]), float(state["offset"])), params,
                            name="state")
        if state["_heat_total"] < 0:
            raise ValueError(f"state['_heat_total'] must be >= 0, got {state['_heat_total']!r}")
        steps = state["_steps"]
        if isinstance(steps, (bool, np.bool_)) or not isinstance(steps, (int, np.integer)) or \
                not 0 <= steps <= MAX_STATE_STEPS:
            raise ValueError(f"state['_steps'] must be an integer with 0 <= _steps <= {MAX_STATE_STEPS}, got {steps!r}")
        hist = np.asarray(state["_hist"])
        if hist.shape != self._hist.shape or hist.dtype.kind != "f" or not np.all(np.isfinite(hist)):
            raise ValueError(f"state['_hist'] must be a finite float array of shape {self._hist.shape}")
        p0 = np.asarray(state["_p0"])
        if p0.shape != (params.n_sliders,) or p0.dtype.kind != "f" or not np.all(np.isfinite(p0)):
            raise ValueError(f"state['_p0'] must be a finite float array of shape ({params.n_sliders},)")
        sc = np.zeros(L.SC_SIZE)
        sc[L.SC_THETA], sc[L.SC_OFFSET] = st.theta, st.offset
        x = float(centre_of_mass(st.u, sc, params.l0)) - float(state["_xg0"])
        if not abs(x - float(state["_x"])) <= 1e-6 * max(1.0, abs(x)):
            raise ValueError(f"state['_x'] = {state['_x']!r} is not the displacement of the state "
                             f"({x!r}: its centre of mass minus state['_xg0'])")
        self._check_start(state["start_bank"], state["start_index"])
        if not isinstance(state["_ready"], (bool, np.bool_)):
            raise ValueError(f"state['_ready'] must be True or False, got {state['_ready']!r}")
        self._check_last(state["_last"], int(steps))
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = copy.deepcopy(state["np_random"])
        except (TypeError, ValueError, KeyError) as e:
            raise ValueError(f"state['np_random'] is not a generator state ({e})") from None
        # validated: apply
        self._set_context(ctx, params)
        self.chain.set_state(st, validate=False)
        self.np_random.bit_generator.state = rng.bit_generator.state
        for k in self._EPISODE:
            setattr(self, k, copy.deepcopy(state[k]))
        self._hist = np.array(self._hist, dtype=np.float64)

    def _check_start(self, bank, index) -> None:
        """``start_bank`` / ``start_index`` of a state (``set_state``'s docstring)."""
        if not (isinstance(bank, str) and (bank in self.banks or bank == "state"
                                           or (bank == "pinned" and self.space.varies))):
            names = tuple(self.banks) + (("pinned",) if self.space.varies else ()) + ("state",)
            raise ValueError(f"state['start_bank'] must be one of {names}, got {bank!r}")
        if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)):
            raise ValueError(f"state['start_index'] must be an integer, got {index!r}")
        if bank == "state":
            ok, rng = index == -1, "-1 (a given state)"
        elif bank == "pinned":
            ok, rng = 0 <= index < 2**63, "a state seed with 0 <= start_index < 2**63"
        else:
            ok, rng = 0 <= index < len(self.banks[bank]), f"0 <= start_index < {len(self.banks[bank])} (set {bank!r})"
        if not ok:
            raise ValueError(f"state['start_index'] must be {rng}, got {index!r}")

    def _check_last(self, last, steps: int) -> None:
        """``_last`` of a state: (record, reward, info) as ``reset`` (None, 0.0, info) or ``step``
        leaves it (a state composed from a reset's copy, as a planner's snapshot, keeps None)."""
        if not (isinstance(last, tuple) and len(last) == 3):
            raise ValueError("state['_last'] must be the (record, reward, info) tuple of get_state")
        rec, reward, info = last
        if steps == 0 and rec is not None:
            raise ValueError("state['_last'] record must be None at step 0 (a reset)")
        if rec is not None and not (isinstance(rec, dict) and set(rec) == set(L.RECORD_FIELDS)
                                    and all(map(_finite, rec.values()))):
            raise ValueError(f"state['_last'] record must be a half-cycle's record (finite {', '.join(L.RECORD_FIELDS)})")
        if not _finite(reward):
            raise ValueError(f"state['_last'] reward must be a finite real number, got {reward!r}")
        keys = set(INFO_KEYS) | ({"is_success"} if self.task.has_success else set()) | \
            ({"context"} if self.space.varies else set())
        if not (isinstance(info, dict) and set(info) == keys):
            raise ValueError(f"state['_last'] info must be a dict of the keys {sorted(keys)}")
        flags = {"quiescent", "is_success"}
        bad = [k for k in INFO_KEYS if k not in flags and not _finite(info[k])]
        bad += [k for k in flags & keys if not isinstance(info[k], (bool, np.bool_))]
        if "rearrangements" not in bad and not (isinstance(info["rearrangements"], (int, np.integer))
                                                and info["rearrangements"] >= 0):
            bad.append("rearrangements")
        if "context" in keys and not (isinstance(info["context"], dict) and set(info["context"]) == set(CONTEXT_INFO_KEYS)
                                      and all(map(_finite, info["context"].values()))):
            bad.append("context")
        if bad:
            raise ValueError(f"state['_last'] info: {', '.join(bad)} not of the type a step returns")

    def __deepcopy__(self, memo):
        # the components (read-only: banks of possibly thousands of entries, spaces, task) are shared
        memo[id(self.components)] = self.components
        for part in (self.space, self.start, self.banks, self.task, self.observer, self.action):
            memo[id(part)] = part
        cls = type(self)
        new = cls.__new__(cls)
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            setattr(new, k, copy.deepcopy(v, memo))
        return new

    # ------------------------------------------------------------------ rendering
    def frame_data(self) -> Frame:
        """What the renderers draw (``render.Frame``)."""
        if not self._ready:
            raise gym.error.ResetNeeded("Cannot render SliderChainEnv before calling reset()")
        st = self.chain.state
        rec, reward, info = self._last
        return Frame(step=self._steps, u=st.u, offset=st.offset, theta=st.theta, p0=self._p0,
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


__all__ = ["SliderChainEnv", "Components", "make_components", "adopt", "reset_info", "action_for_two_amp",
           "INFO_KEYS", "CONTEXT_INFO_KEYS", "GROUPS", "ENV_KWARGS", "MAX_STATE_STEPS"]
