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

Fixed-order starts (evaluation): ``start_order=BankOrder(bank, start, size, K)`` makes sub-env i
play bank entries start + i, start + i + K, ... (mod the bank's size) in order, restarting at
every ``reset()``: SB3's ``evaluate_policy`` with n_eval_episodes = m K then plays entries
start .. start + m K - 1 exactly once each.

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

from .envs.vector import SliderChainVectorEnv


def _split_infos(info: dict, num_envs: int) -> list[dict]:
    """Gymnasium's dict of arrays (with ``_key`` masks) -> one dict of Python values per sub-env
    (a nested dict, e.g. ``info["context"]``, is split the same way)."""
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


class BankOrder:
    """Reset options that play the entries of one bank in a fixed order (module docstring)."""

    def __init__(self, bank: str, start: int, size: int, num_envs: int):
        if not (0 <= int(start) < int(size)):
            raise ValueError(f"the first entry must be in 0..{int(size) - 1}, got {start!r}")
        self.bank, self.start, self.size, self.num_envs = bank, int(start), int(size), int(num_envs)
        self.restart()

    def restart(self) -> None:
        self._next = np.arange(self.num_envs)

    def __call__(self, i: int) -> dict:
        idx = int((self.start + self._next[i]) % self.size)
        self._next[i] += self.num_envs
        return {"bank": self.bank, "index": idx}


class SB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``SliderChainVectorEnv`` (see the module docstring).

    Args: ``num_envs``, ``max_episode_steps`` (default 200, as the registration's ``TimeLimit``),
    ``render_mode`` ("rgb_array" | "ansi" | None), ``start_order`` (None, or a ``BankOrder``
    giving every episode's reset options) and every keyword argument of ``SliderChainEnv``
    (``from_id`` takes them from a registered id).
    """

    def __init__(self, num_envs: int = 1, max_episode_steps: int = 200, render_mode: str | None = None,
                 start_order: BankOrder | None = None, **env_kwargs):
        self.venv = SliderChainVectorEnv(num_envs=num_envs, max_episode_steps=max_episode_steps,
                                         autoreset_mode=AutoresetMode.DISABLED, render_mode=render_mode,
                                         **env_kwargs)
        super().__init__(self.venv.num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions = None
        self.start_order = start_order

    @classmethod
    def from_id(cls, env_id: str = "SliderChain-v0", num_envs: int = 1, **kwargs) -> "SB3VecEnv":
        """The adapter for a registered id (its kwargs and max_episode_steps), e.g. SliderChainPosition-v0."""
        import gymnasium as gym

        from .envs.registration import VECTOR_ENTRY_POINT, register_envs

        register_envs()
        spec = gym.spec(env_id)
        if spec.vector_entry_point != VECTOR_ENTRY_POINT:
            raise ValueError(f"{env_id!r} is not a slider-chain environment")
        kw = dict(spec.kwargs)
        kw.update(kwargs)
        kw.setdefault("max_episode_steps", spec.max_episode_steps or 200)
        return cls(num_envs=num_envs, **kw)

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        K = self.num_envs
        options = [o if o else None for o in self._options]
        if self.start_order is not None:
            self.start_order.restart()
            options = [self.start_order(i) for i in range(K)]
        obs, info = self.venv.reset_rows(np.arange(K), list(self._seeds), options)
        self.reset_infos = _split_infos(info, K)
        self._reset_seeds()
        self._reset_options()
        return obs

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
            if self.start_order is None:
                obs, rinfo = self.venv.reset(options={"reset_mask": done})
            else:
                obs, rinfo = self.venv.reset_rows(rows, None, [self.start_order(int(i)) for i in rows])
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
