"""``RandomChainVectorEnv``: K randomised chains, each with its own context, in one compiled call.

The native vector env of ``SliderChainRandom-v0`` / ``SliderChainRandomPosition-v0``: the
batched arrays and the step of ``vector.SliderChainVectorEnv`` (NEXT_STEP or DISABLED autoreset,
seeds as ``SyncVectorEnv``, masked resets), with per-chain physics: row i of PHYS [K, PH_SIZE]
holds chain i's parameters (``chain.kernel_params`` of its context) and ``run_batch`` advances
every chain with its own. Each sub-env draws its start (entry and context) from its own
generator exactly as ``RandomChainEnv.reset`` does, observations use the same compiled row
functions with each chain's l0, and ``info["context"]`` is a nested dict of arrays with masks,
as ``SyncVectorEnv`` builds it from the single envs' dicts; so everything equals
``SyncVectorEnv`` over ``RandomChainEnv`` bit for bit (``tests/test_context_env.py``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from gymnasium.vector import AutoresetMode

from ..chain import ChainState, RearrangementError, kernel_params
from ..physics import layout as L
from ..physics.driving import centre_of_mass
from .context import INFO_KEYS, context_info
from .random_chain import N_FEATURES, RANDOM_ENV_KWARGS, draw_context_start, make_random_components
from .vector import SliderChainVectorEnv


class RandomChainVectorEnv(SliderChainVectorEnv):
    """K independent ``RandomChainEnv`` chains in batched arrays (module docstring).

    Args: those of ``SliderChainVectorEnv`` (``num_envs``, ``max_episode_steps``,
    ``autoreset_mode``, ``render_mode``) and every keyword argument of ``RandomChainEnv``.
    ``context_of(i)`` / ``params_of(i)``: sub-env i's current context and ``ChainParams``.
    """

    @staticmethod
    def _env_kwarg_names() -> tuple:
        return RANDOM_ENV_KWARGS

    @staticmethod
    def _make_components(task: str, env_kwargs: dict):
        return make_random_components(task=task, **env_kwargs)

    def __init__(self, num_envs: int = 1, max_episode_steps: int = 200,
                 autoreset_mode=AutoresetMode.NEXT_STEP, render_mode: str | None = None,
                 task: str = "unjam", **env_kwargs):
        super().__init__(num_envs=num_envs, max_episode_steps=max_episode_steps,
                         autoreset_mode=autoreset_mode, render_mode=render_mode, task=task, **env_kwargs)
        K = self.num_envs
        self.space = self._components.space
        self._L0 = np.zeros(K)
        self._FEAT = np.zeros((K, N_FEATURES))
        self._CINFO = np.zeros((K, len(INFO_KEYS)))
        self._contexts: list = [None] * K
        self._params: list = [None] * K

    # ------------------------------------------------------------------ rows
    def context_of(self, i: int):
        return self._contexts[i]

    def params_of(self, i: int):
        return self._params[i]

    def _draw_row_start(self, i: int, options):
        u, sc, bank, index, ctx = draw_context_start(lambda i=i: self._rng(i), self._components, options)
        p = self.params
        params = ctx.params(p.n_sliders, p.solver, p.dt)
        self._PHYS[i] = kernel_params(params)
        self._L0[i] = params.l0
        self._FEAT[i] = self._components.space.features(ctx)
        self._CINFO[i] = [context_info(params)[k] for k in INFO_KEYS]
        self._contexts[i] = ctx
        self._params[i] = params
        return u, sc, bank, index

    def _reset_rows(self, rows, seeds, options) -> None:
        super()._reset_rows(rows, seeds, options)
        for i in rows:
            i = int(i)
            # the base class took the nominal l0; the chain's own (as RandomChainEnv.reset does)
            self._xg0[i] = centre_of_mass(self._U[i], self._SC[i], self._L0[i])

    def _context_arrays(self, mask) -> dict:
        out = {}
        for j, k in enumerate(INFO_KEYS):
            out[k] = np.where(mask, self._CINFO[:, j], 0.0)
            out["_" + k] = mask.copy()
        return out

    def _reset_infos(self, mask) -> dict:
        info = super()._reset_infos(mask)
        info["context"] = self._context_arrays(mask)
        info["_context"] = mask.copy()
        return info

    def step(self, actions):
        obs, reward, terminated, truncated, info = super().step(actions)
        ones = np.ones(self.num_envs, dtype=bool)
        info["context"] = self._context_arrays(ones)
        info["_context"] = ones
        return obs, reward, terminated, truncated, info

    def _observations(self) -> np.ndarray:
        return self.observer.build(self._U, self._SC[:, L.SC_THETA], self._jump, self._x, self._hist,
                                   self._L0, self._FEAT)

    def _raise(self, targets):
        e = int(np.flatnonzero(self._STATUS)[0])
        st = ChainState(self._U[e].copy(), float(self._SC[e, L.SC_THETA]), float(self._SC[e, L.SC_OFFSET]))
        raise RearrangementError(self._STATUS[e], st, self._WF[e, L.WF_V].copy(),
                                 self._WI[e, L.WI_ST].copy(), float(targets[e]), self._params[e])

    def frame_data(self, i: int) -> SimpleNamespace:
        fd = super().frame_data(i)
        fd.params = self._params[i]
        fd.tensions = np.diff(fd.u) - self._params[i].l0 * fd.theta
        return fd

    def __repr__(self) -> str:
        return f"RandomChainVectorEnv({self.task.name}, num_envs={self.num_envs})"
