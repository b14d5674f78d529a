"""``SliderChainVectorEnv``: K slider chains stepped in one compiled call (native vector env).

Modelled on Gymnasium's ``CartPoleVectorEnv``: the K chains live in batched arrays (U [K, N],
SC [K, 2], the solver workspaces, and each chain's physical parameters PHYS [K, PH_SIZE], which
differ from row to row when the context varies) and one ``step`` advances all of them by one
half-cycle with a single call of ``physics.driving.run_batch`` (numba ``prange`` over the chains,
parallel across cores). Each row is advanced by exactly the code of ``Chain.half_cycle``, and
rewards, terminations and observations are computed by the same components (``Components``) as
the single env, so the results are bit-identical to ``SyncVectorEnv`` over ``SliderChainEnv``
(``tests/test_vector_env.py``, ``tests/test_context_env.py``).

Autoreset (``metadata["autoreset_mode"]``):

* ``AutoresetMode.NEXT_STEP`` (default, like ``CartPoleVectorEnv`` and ``SyncVectorEnv``): a
  sub-env that terminated or truncated is reset at the *next* ``step``, whose action for it is
  ignored; that step returns its reset observation, reward 0, terminated = truncated = False and
  its reset info.
* ``AutoresetMode.DISABLED``: nothing is reset automatically; stepping a finished sub-env raises
  ``RuntimeError``; reset finished ones with ``reset(options={"reset_mask": mask})`` (the SB3
  adapter ``slider_env.sb3.SB3VecEnv`` does this within the same step).

Seeds follow ``SyncVectorEnv``: ``reset(seed=s)`` seeds sub-env i with s + i (a list gives one
seed per sub-env, None leaves each sub-env's generator as it is or draws fresh entropy), and
each sub-env draws its start states from its own generator, also at autoresets. ``options`` are
those of ``SliderChainEnv.reset`` (the same for every sub-env) plus ``"reset_mask"``.

Public API beyond Gymnasium's, for adapters (``slider_env.sb3``): ``reset_rows(rows, seeds,
options)`` (a masked reset with one seed and one options dict per row, all validated before any
row changes), ``check_reset_options(options)``, ``context_of(i)``, ``params_of(i)``,
``observations()``.

``info`` is a dict of arrays with boolean masks ``_key`` as ``SyncVectorEnv`` builds it (every
step and reset of the single env return the same keys, so the masks are all True except for a
masked reset); the context, when it varies, is a nested dict of arrays with its own masks. ``truncated`` is set when a sub-env's step count reaches ``max_episode_steps``
(default 200, as ``TimeLimit`` does for the single env).

Threads: ``prefer_workqueue_threading`` (called by the constructor) selects numba's workqueue
threading layer unless ``NUMBA_THREADING_LAYER`` says otherwise; a step uses min(K, numba's
thread count) threads and hands the chains out one at a time (``parallel_chunksize(1)``: their
costs differ by two orders of magnitude with the amplitude).

A ``RearrangementError`` in any chain is raised after the batched call (the other chains have
then advanced); the env must be reset afterwards.
"""

from __future__ import annotations

import os

import numba
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..chain import ChainState, RearrangementError, kernel_params, mode_tables
from ..physics import layout as L
from ..physics.driving import centre_of_mass, run_batch
from ..records import REST_THRESHOLD
from .context import INFO_KEYS as CONTEXT_INFO_KEYS
from .context import context_info
from .render import Frame, require_plot_extra
from .slider_chain import ENV_KWARGS, adopt, make_components, reset_info


#: Most chains of one vector env (its arrays grow as K N^2 with the exact solver: 4096 chains of
#: 30 sliders hold ~0.1 GB); ``slider-chain train`` has the same bound.
MAX_NUM_ENVS = 4096


def prefer_workqueue_threading() -> str:
    """Select numba's "workqueue" threading layer unless the user chose one (or one is running).

    ``run_batch`` is the project's only parallel kernel. GNU OpenMP, numba's first choice where
    available, spin-waits at the end of every parallel region (slow on a shared machine, see the
    design notes) and is not fork-safe; the workqueue layer is fork-safe but not thread-safe:
    step one native vector env at a time per process (the normal use); set
    NUMBA_THREADING_LAYER (e.g. "omp") to choose otherwise. Returns the layer that will be used
    ("default" if numba decides).
    """
    from numba.np.ufunc import parallel as _parallel

    if (numba.config.THREADING_LAYER == "default" and not os.environ.get("NUMBA_THREADING_LAYER")
            and not getattr(_parallel, "_is_initialized", True)):
        numba.config.THREADING_LAYER = "workqueue"
    return numba.config.THREADING_LAYER


class SliderChainVectorEnv(VectorEnv):
    """K independent ``SliderChainEnv`` chains in batched arrays; see the module docstring.

    Args: ``num_envs`` (1 <= K <= ``MAX_NUM_ENVS``), ``max_episode_steps`` (>= 1, default 200), ``autoreset_mode``
    (``AutoresetMode.NEXT_STEP`` or ``DISABLED``, or their string values), ``render_mode``
    ("rgb_array" or "ansi": ``render()`` returns a tuple with one frame/line per sub-env), and
    every keyword argument of ``SliderChainEnv`` (its groups and their flat keywords).
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int = 200,
                 autoreset_mode=AutoresetMode.NEXT_STEP, render_mode: str | None = None,
                 task="unjam", **env_kwargs):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or \
                not 1 <= num_envs <= MAX_NUM_ENVS:
            raise ValueError(f"num_envs must be an integer with 1 <= num_envs <= {MAX_NUM_ENVS}, got {num_envs!r} "
                             "(more chains: several vector envs, e.g. one per process)")
        if (isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer))
                or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        if mode == AutoresetMode.SAME_STEP:
            raise ValueError("autoreset_mode SAME_STEP is not implemented; use NEXT_STEP (Gymnasium's "
                             "default) or DISABLED with reset(options={'reset_mask': ...}); SB3 users "
                             "take slider_env.sb3.SB3VecEnv")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        require_plot_extra(render_mode)
        unknown = set(env_kwargs) - set(ENV_KWARGS)
        if unknown:
            raise TypeError(f"unexpected keyword argument(s) {sorted(unknown)}")
        c = make_components(task, **env_kwargs)
        adopt(self, c)
        prefer_workqueue_threading()
        self.env_kwargs = dict(task=task, **env_kwargs)
        self.num_envs = K = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.autoreset_mode = mode
        self.metadata = dict(type(self).metadata, autoreset_mode=mode)
        self.render_mode = render_mode
        p = c.params
        self.single_action_space = c.action.space
        self.single_observation_space = c.observer.space
        self.action_space = batch_space(self.single_action_space, K)
        self.observation_space = batch_space(self.single_observation_space, K)
        N = p.n_sliders
        self._PHYS = np.tile(kernel_params(p), (K, 1))  # per-chain parameters of run_batch
        self._tables = mode_tables(p)
        exact = p.solver == "exact" and not p.quasistatic
        self._U = np.zeros((K, N))
        self._SC = np.zeros((K, L.SC_SIZE))
        self._WF = np.zeros((K, L.WF_SIZE, N))
        self._WI = np.zeros((K, L.WI_SIZE, N), dtype=np.int64)
        self._WQ = np.zeros((K, N, N) if exact else (K, 1, 1))
        self._REC = np.zeros((K, L.R_SIZE))
        self._STATUS = np.zeros(K, dtype=np.int64)
        self._P0 = np.zeros((K, N))
        self._L0 = np.full(K, p.l0)
        self._FEAT = np.zeros((K, 5))
        self._CINFO = np.zeros((K, len(CONTEXT_INFO_KEYS)))
        self._contexts: list = [None] * K
        self._params: list = [p] * K
        self._xg0 = np.zeros(K)
        self._x = np.zeros(K)
        self._heat_total = np.zeros(K)
        self._jump = np.zeros(K)
        self._two_amp = np.zeros(K)
        self._reward = np.zeros(K)
        self._success = np.zeros(K, dtype=bool)
        self._hist = np.zeros((K, self.observer.history))
        self._steps = np.zeros(K, dtype=np.int64)
        self._done = np.zeros(K, dtype=bool)
        self._fresh = np.ones(K, dtype=bool)  # no half-cycle since the last reset (rendering)
        self._rngs: list = [None] * K
        self.start_bank = [None] * K
        self.start_index = [None] * K
        self._ready = False

    # ------------------------------------------------------------------ rows
    def context_of(self, i: int):
        """Sub-env i's current context (None before its first reset)."""
        return self._contexts[i]

    def params_of(self, i: int):
        """Sub-env i's current ``ChainParams``."""
        return self._params[i]

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i] = seeding.np_random()[0]
        return self._rngs[i]

    def check_reset_options(self, options) -> None:
        """Validate one sub-env's reset options as its reset would (``ValueError``), drawing nothing."""
        self.start.check(options)

    @staticmethod
    def _check_seed(s, i) -> None:
        if s is not None and (isinstance(s, (bool, np.bool_)) or not isinstance(s, (int, np.integer)) or s < 0):
            raise ValueError(f"seed of sub-env {i} must be None or an integer >= 0, got {s!r}")

    def reset_rows(self, rows, seeds=None, options=None):
        """Reset the sub-envs ``rows``: ``seeds[j]`` (or None) and ``options`` (one dict or None
        for all, or a list with one per row) apply to ``rows[j]``. Every seed and options dict is
        validated before any row changes. Returns (observations of all sub-envs, the infos of
        the reset rows with their masks)."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        seeds = [None] * len(rows) if seeds is None else list(seeds)
        if len(seeds) != len(rows):
            raise ValueError(f"seeds must have one entry per row ({len(rows)}), got {len(seeds)}")
        if isinstance(options, list) and len(options) != len(rows):
            raise ValueError(f"options must have one entry per row ({len(rows)}), got {len(options)}")
        for j, i in enumerate(rows):
            self._check_seed(seeds[j], int(i))
            opt = options[j] if isinstance(options, list) else options
            if opt is not None:
                try:
                    self.check_reset_options(opt)
                except ValueError as e:
                    raise ValueError(f"reset options of sub-env {int(i)}: {e}") from None
        self._reset_rows(rows, seeds, options)
        self._ready = True
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[rows] = True
        return self.observations(), self._reset_infos(mask)

    def _reset_rows(self, rows, seeds, options) -> None:
        for j, i in enumerate(rows):
            i = int(i)
            s = seeds[j] if seeds is not None else None
            if s is not None:
                self._rngs[i] = seeding.np_random(s)[0]
            opt = options[j] if isinstance(options, list) else options
            d = self.start.draw(lambda i=i: self._rng(i), opt)
            params = d.params
            self._PHYS[i] = kernel_params(params)
            self._L0[i] = params.l0
            self._contexts[i] = d.context
            self._params[i] = params
            if self.space.varies:
                self._FEAT[i] = self.space.features(d.context)
                ci = context_info(params)
                self._CINFO[i] = [ci[k] for k in CONTEXT_INFO_KEYS]
            self._U[i] = d.u
            self._SC[i] = d.sc
            self._WF[i] = 0.0
            self._WI[i] = 0
            self._P0[i] = d.u + d.sc[L.SC_OFFSET]
            self._xg0[i] = centre_of_mass(self._U[i], self._SC[i], self._L0[i])
            self.start_bank[i], self.start_index[i] = d.bank, d.index
        self._x[rows] = 0.0
        self._heat_total[rows] = 0.0
        self._jump[rows] = 0.0
        self._two_amp[rows] = 0.0
        self._reward[rows] = 0.0
        self._success[rows] = False
        self._hist[rows] = 0.0
        self._steps[rows] = 0
        self._done[rows] = False
        self._fresh[rows] = True

    def reset(self, *, seed=None, options: dict | None = None):
        """Reset all sub-envs (or those of ``options["reset_mask"]``); see the module docstring."""
        K = self.num_envs
        if seed is None:
            seeds = [None] * K
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(K)]
        else:
            seeds = list(seed)
            if len(seeds) != K:
                raise ValueError(f"If seeds are passed as a list the length must match num_envs={K} "
                                 f"but got length={len(seeds)}.")
        opts = dict(options) if options else {}
        mask = opts.pop("reset_mask", None)
        if mask is not None:
            if not isinstance(mask, np.ndarray):
                raise TypeError(f"`options['reset_mask']` must be a numpy array, got {type(mask)}")
            if mask.shape != (K,):
                raise ValueError(f"`options['reset_mask']` must have shape `({K},)`, got {mask.shape}")
            if mask.dtype != np.bool_:
                raise TypeError(f"`options['reset_mask']` must have `dtype=np.bool_`, got {mask.dtype}")
            if not mask.any():
                raise ValueError("`options['reset_mask']` must contain a boolean array with at least one "
                                 f"True value, got reset_mask={mask}")
            if not self._ready:
                raise ResetNeeded("reset the whole vector env once before a masked reset")
            rows = np.flatnonzero(mask)
        else:
            rows = np.arange(K)
            mask = np.ones(K, dtype=bool)
        self._reset_rows(rows, [seeds[i] for i in rows], opts or None)
        self._ready = True
        return self.observations(), self._reset_infos(mask)

    def _context_arrays(self, mask) -> dict:
        out = {}
        for j, k in enumerate(CONTEXT_INFO_KEYS):
            out[k] = np.where(mask, self._CINFO[:, j], 0.0)
            out["_" + k] = mask.copy()
        return out

    def _reset_infos(self, mask) -> dict:
        K = self.num_envs
        info = {}
        theta = np.where(mask, self._SC[:, L.SC_THETA], 0.0)
        for k, v in reset_info(0.0, self.task.has_success).items():
            if k == "theta":
                arr = theta
            else:
                arr = np.zeros(K, dtype=type(v))
                if v:
                    arr[mask] = v
            info[k] = arr
            info["_" + k] = mask.copy()
        if self.space.varies:
            info["context"] = self._context_arrays(mask)
            info["_context"] = mask.copy()
        return info

    # ------------------------------------------------------------------ step
    def step(self, actions):
        if not self._ready:
            raise ResetNeeded("Cannot call SliderChainVectorEnv.step before calling reset()")
        K = self.num_envs
        two_amp = self.action.decode_batch(actions, K)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            resetting = self._done.copy()
        else:
            if self._done.any():
                raise RuntimeError(f"sub-env(s) {np.flatnonzero(self._done).tolist()} have terminated or "
                                   "truncated (autoreset_mode DISABLED): reset them with "
                                   "reset(options={'reset_mask': mask}) before stepping")
            resetting = np.zeros(K, dtype=bool)
        rows = np.flatnonzero(resetting)
        if rows.size:
            self._reset_rows(rows, None, None)
        amp = 0.5 * two_amp
        theta = self._SC[:, L.SC_THETA]
        targets = np.where(theta <= 0.0, amp, -amp)
        if rows.size:
            targets[rows] = theta[rows]  # a no-op half-cycle: the reset state stays as it is
        self._ready = False  # until the batch has succeeded
        # chunk size 1: the threads take the chains one by one (their costs differ by 100x); no
        # more threads than chains (an idle OpenMP thread spinning at the barrier can slow a
        # single chain down several times on a loaded machine)
        threads = numba.get_num_threads()
        use = min(K, threads)
        if use != threads:
            numba.set_num_threads(use)
        try:
            with numba.parallel_chunksize(1):
                run_batch(self._U, self._SC, targets, self._PHYS, self._WF, self._WI, self._WQ,
                          *self._tables, self._REC, self._STATUS)
        finally:
            if use != threads:
                numba.set_num_threads(threads)
        if self._STATUS.any():
            self._raise(targets)
        self._ready = True
        rec = self._REC
        x_new = rec[:, L.R_XG] - self._xg0
        heat = rec[:, L.R_HEAT].copy()
        reward, terminated, success = self.task.evaluate(self._x, x_new, heat)
        reward = np.array(reward, dtype=np.float64)
        terminated = np.array(terminated, dtype=bool)
        success = np.array(success, dtype=bool)
        jump = rec[:, L.R_JUMP].copy()
        work = rec[:, L.R_WORK].copy()
        diss = rec[:, L.R_DISS].copy()
        rearr = rec[:, L.R_NREARR].astype(np.int64)
        if rows.size:
            for arr in (reward, x_new, heat, jump, work, diss, two_amp):
                arr[rows] = 0.0
            terminated[rows] = False
            success[rows] = False
            rearr[rows] = 0
        # the env's state never aliases returned arrays (a later masked reset must not change them)
        self._x = x_new.copy()
        self._heat_total = self._heat_total + heat
        self._jump = jump.copy()
        self._two_amp = two_amp.copy()
        self._reward = reward.copy()
        self._success = success.copy()
        active = ~resetting
        if self.observer.mode == "partial" and active.any():
            h = self._hist[active]
            h[:, :-1] = h[:, 1:]
            h[:, -1] = jump[active]
            self._hist[active] = h
        self._steps[active] += 1
        self._fresh = resetting
        truncated = self._steps >= self.max_episode_steps
        truncated[rows] = False
        self._done = terminated | truncated
        info = {"jump": jump, "heat": heat, "work": work, "dissipation": diss, "rearrangements": rearr,
                "theta": rec[:, L.R_THETA].copy(), "two_amp": two_amp.copy(),
                "displacement": x_new.copy(), "heat_total": self._heat_total.copy(),
                "quiescent": np.abs(jump) < REST_THRESHOLD}
        if rows.size:
            info["theta"][rows] = theta[rows]
        if self.task.has_success:
            info["is_success"] = success.copy()
        full = {}
        for k, v in info.items():
            full[k] = v
            full["_" + k] = np.ones(K, dtype=bool)
        if self.space.varies:
            ones = np.ones(K, dtype=bool)
            full["context"] = self._context_arrays(ones)
            full["_context"] = ones
        return self.observations(), reward, terminated, truncated, full

    def _raise(self, targets):
        e = int(np.flatnonzero(self._STATUS)[0])
        st = ChainState(self._U[e].copy(), float(self._SC[e, L.SC_THETA]), float(self._SC[e, L.SC_OFFSET]))
        raise RearrangementError(self._STATUS[e], st, self._WF[e, L.WF_V].copy(),
                                 self._WI[e, L.WI_ST].copy(), float(targets[e]), self._params[e])

    def observations(self) -> np.ndarray:
        """The current observations of all sub-envs [K, dim]."""
        return self.observer.build(self._U, self._SC[:, L.SC_THETA], self._jump, self._x, self._hist, self._L0,
                                   self._FEAT)

    # ------------------------------------------------------------------ helpers, rendering
    def action_for_two_amp(self, two_amp: float) -> np.ndarray:
        """The action of one sub-env (float32, shape (1,)) whose amplitude is 2A."""
        return self.action.encode(two_amp)

    def frame_data(self, i: int) -> Frame:
        if not self._ready:
            raise ResetNeeded("Cannot render SliderChainVectorEnv before calling reset()")
        U = self._U[i].copy()
        theta = float(self._SC[i, L.SC_THETA])
        p = self._params[i]
        return Frame(
            step=int(self._steps[i]), u=U, offset=float(self._SC[i, L.SC_OFFSET]), theta=theta,
            p0=self._P0[i], tensions=np.diff(U) - p.l0 * theta, bounds=self.observer.bounds,
            params=p, task=self.task, two_amp_max=self.two_amp_max,
            displacement=float(self._x[i]), jump=float(self._jump[i]),
            heat=float(self._REC[i, L.R_HEAT]) if not self._fresh[i] else 0.0,
            heat_total=float(self._heat_total[i]), two_amp=float(self._two_amp[i]),
            rearrangements=int(self._REC[i, L.R_NREARR]) if not self._fresh[i] else 0,
            reward=float(self._reward[i]), reset=bool(self._fresh[i]),
            start=(self.start_bank[i], self.start_index[i]),
            is_success=bool(self._success[i]) if self.task.has_success else None,
            quiescent=bool(abs(self._jump[i]) < REST_THRESHOLD))

    def render(self):
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("You are calling render method without specifying any render mode. Pass "
                        'render_mode, e.g. gym.make_vec("SliderChain-v0", render_mode="rgb_array")')
            return None
        from . import render as R

        if self.render_mode == "ansi":
            return tuple(R.ansi_line(self.frame_data(i)) for i in range(self.num_envs))
        return tuple(R.draw_frame(self.frame_data(i)) for i in range(self.num_envs))

    def __repr__(self) -> str:
        return f"SliderChainVectorEnv({self.task.name}, num_envs={self.num_envs})"
