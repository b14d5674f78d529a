"""Stable-Baselines3 adapter: ``SB3VecEnv``, SB3's ``VecEnv`` interface over the native batch.

SB3 does not accept Gymnasium vector envs; its ``VecEnv`` resets a finished sub-env *within the
same step*: ``step_wait`` returns the reset observation, ``done = terminated or truncated``,
``info["terminal_observation"]`` (the last observation of the finished episode) and, at every
step, ``info["TimeLimit.truncated"] = truncated and not terminated``. ``SB3VecEnv`` owns a native
``SliderChainVectorEnv`` with ``autoreset_mode=DISABLED`` and, in ``step_wait``, steps all chains
in one compiled call and then resets the finished ones through the native env's masked reset
(``options={"reset_mask": done}``), each from its own generator. This reproduces SB3's
``DummyVecEnv`` over ``gym.make(env_id)`` (``SliderChainEnv`` in ``TimeLimit``) exactly:
observations, rewards (float32), dones, infos (Python types), ``terminal_observation``,
``TimeLimit.truncated``, ``reset_infos`` and seeds (``seed(s)``: sub-env i gets s + i at the
next ``reset()``; ``set_options`` likewise, used once) - see ``tests/test_sb3_adapter.py``.

    >>> from slider_env.sb3 import SB3VecEnv                      # doctest: +SKIP
    >>> venv = SB3VecEnv.from_id("SliderChain-v0", num_envs=8)    # doctest: +SKIP
    >>> model = stable_baselines3.PPO("MlpPolicy", venv)          # doctest: +SKIP

``get_attr`` / ``set_attr`` / ``env_method`` act on the native vector env (one object for all
sub-envs: ``get_attr`` repeats its attribute per index, ``env_method`` calls the method once and
repeats the result); ``env_is_wrapped`` is False for every wrapper (wrap the adapter in
``VecMonitor`` for episode statistics).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from .envs.slider_chain import draw_start
from .envs.vector import SliderChainVectorEnv


def _split_infos(info: dict, num_envs: int) -> list[dict]:
    """Gymnasium's dict of arrays (with ``_key`` masks) -> one dict of Python values per sub-env
    (a nested dict, e.g. the randomised envs' ``info["context"]``, is split the same way)."""
    out = [{} for _ in range(num_envs)]
    for k, arr in info.items():
        if k.startswith("_"):
            continue
        mask = info.get("_" + k)
        values = _split_infos(arr, num_envs) if isinstance(arr, dict) else arr.tolist()
        for i in range(num_envs):
            if mask is None or mask[i]:
                out[i][k] = values[i]
    return out


def _vector_classes() -> tuple:
    """The native vector envs the adapter drives (v0's and the randomised envs')."""
    from .envs.random_vector import RandomChainVectorEnv

    return (SliderChainVectorEnv, RandomChainVectorEnv)


class SB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``SliderChainVectorEnv`` (see the module docstring).

    Args: ``num_envs``, ``task`` ("unjam" | "position"), ``max_episode_steps`` (default 200, as the
    registration's ``TimeLimit``), ``render_mode`` ("rgb_array" | "ansi" | None), ``vector_class``
    (``SliderChainVectorEnv``, default, or ``random_vector.RandomChainVectorEnv`` for the
    randomised ids; ``from_id`` picks it from the registration) and every keyword argument of the
    matching single env.
    """

    def __init__(self, num_envs: int = 1, task: str = "unjam", max_episode_steps: int = 200,
                 render_mode: str | None = None, vector_class=SliderChainVectorEnv, **env_kwargs):
        if vector_class not in _vector_classes():
            raise ValueError(f"vector_class must be one of {_vector_classes()}, got {vector_class!r}")
        self.venv = vector_class(num_envs=num_envs, max_episode_steps=max_episode_steps,
                                 autoreset_mode=AutoresetMode.DISABLED, render_mode=render_mode,
                                 task=task, **env_kwargs)
        super().__init__(self.venv.num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions = None

    @classmethod
    def from_id(cls, env_id: str = "SliderChain-v0", num_envs: int = 1, **kwargs) -> "SB3VecEnv":
        """The adapter for a registered id (its kwargs and max_episode_steps), e.g. SliderChainPosition-v0."""
        import gymnasium as gym

        from .envs.registration import register_envs

        register_envs()
        spec = gym.spec(env_id)
        classes = {f"{c.__module__}:{c.__name__}": c for c in _vector_classes()}
        if spec.vector_entry_point not in classes:
            raise ValueError(f"{env_id!r} is not a slider-chain environment")
        kw = dict(spec.kwargs)
        kw["vector_class"] = classes[spec.vector_entry_point]
        kw.update(kwargs)
        kw.setdefault("max_episode_steps", spec.max_episode_steps or 200)
        return cls(num_envs=num_envs, **kw)

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        K = self.num_envs
        v = self.venv
        options = [o if o else None for o in self._options]
        self._check_reset_arguments(list(self._seeds), options)
        v._reset_rows(np.arange(K), list(self._seeds), options)
        v._ready = True
        self.reset_infos = _split_infos(v._reset_infos(np.ones(K, dtype=bool)), K)
        self._reset_seeds()
        self._reset_options()
        return v._observations()

    def _check_reset_arguments(self, seeds, options) -> None:
        """Validate every sub-env's seed and reset options before any sub-env is re-drawn, so
        that a bad one raises ``ValueError`` and leaves every sub-env as it was."""
        v = self.venv
        for i, s in enumerate(seeds):
            if s is not None and (isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0):
                raise ValueError(f"seed of sub-env {i} must be None or an integer >= 0, got {s!r}")
        for i, o in enumerate(options):
            if o is None:
                continue
            try:  # the same validation as the reset itself, on a throw-away generator
                if hasattr(v, "context_of"):  # randomised chains: their own options ("context", ...)
                    from .envs.random_chain import draw_context_start

                    draw_context_start(lambda: np.random.default_rng(0), v._components, o)
                else:
                    draw_start(lambda: np.random.default_rng(0), v.banks, v.default_bank, o, v.params)
            except ValueError as e:
                raise ValueError(f"reset options of sub-env {i}: {e}") from None

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        K = self.num_envs
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        done = term | trunc
        infos = _split_infos(info, K)
        tl = (trunc & ~term).tolist()
        for i in range(K):
            infos[i]["TimeLimit.truncated"] = tl[i]
        if done.any():
            rows = np.flatnonzero(done)
            for i in rows:
                infos[i]["terminal_observation"] = obs[i].copy()
            obs, rinfo = self.venv.reset(options={"reset_mask": done})
            rsplit = _split_infos(rinfo, K)
            for i in rows:
                self.reset_infos[i] = rsplit[i]
        return obs, rew.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            import warnings

            warnings.warn(f"The render mode is {self.render_mode}, but this method assumes it is "
                          "`rgb_array` to obtain images.")
            return [None] * self.num_envs
        return list(self.venv.render())

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        idx = list(self._get_indices(indices))
        if sorted(idx) != list(range(self.num_envs)):
            raise ValueError("SB3VecEnv.set_attr sets an attribute of the native vector env, i.e. of all "
                             "sub-envs at once; pass indices=None")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
