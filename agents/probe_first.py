"""RL that reads the chain's response to a probe: a forced probing half-cycle at the start of every
episode, and an observation of the last two views.

    slider-chain train --algo sac --task random_unjam_v1 --probe 5e-4 --seed 1 --out runs/sac_probe_s1

The probe-and-read agent (``reader``) learns the swing from the views before and after a small
first swing by regression; this gives the same information to an RL agent. In training,
``ProbeFirstVecEnv`` wraps the SB3 vector env:

* the first half-cycle of every episode plays 2A = ``probe`` whatever the agent asked (its heat
  is the episode's, its reward the step's: the agent pays for the probe, and the action it
  chose there has no effect, so its value there does not depend on it);
* the observation is the last two views, oldest first: (o_0, o_0) at reset, (o_0, o_1) after
  the probe, (o_{t-1}, o_t) after that (raw; ``VecNormalize`` normalises the pair outside).

In evaluation, ``ProbeFirstPolicy`` plays the same: the probe at an episode's start, then the
model on the normalised pair (the run.json's ``"probe"`` makes ``train.load_sb3_policy`` build
it), so a rollout of the plain env sees what training saw.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from slider_env.envs.actions import action_for_two_amp

from .probe_policies import check_probe


def _pair(prev: np.ndarray, obs: np.ndarray) -> np.ndarray:
    return np.concatenate([prev, obs], axis=-1).astype(np.float32)


class ProbeFirstVecEnv(VecEnvWrapper):
    """An SB3 ``VecEnv`` of the slider chain whose episodes start with a forced probe and whose
    observation is the last two views (module docstring). ``two_amp_max``: the env's."""

    def __init__(self, venv, probe: float, two_amp_max: float):
        self.probe = check_probe(probe, two_amp_max)
        self.action_value = action_for_two_amp(self.probe, two_amp_max)[0]
        box = venv.observation_space
        space = spaces.Box(np.concatenate([box.low, box.low]), np.concatenate([box.high, box.high]),
                           dtype=np.float32)
        super().__init__(venv, observation_space=space)
        self.prev = None
        self.fresh = np.ones(self.num_envs, dtype=bool)

    def reset(self):
        obs = self.venv.reset()
        self.prev, self.fresh = obs.copy(), np.ones(self.num_envs, dtype=bool)
        return _pair(obs, obs)

    def step_async(self, actions):
        a = np.array(actions, dtype=np.float32).reshape(self.num_envs, -1)
        a[self.fresh] = self.action_value
        self.venv.step_async(a)

    def step_wait(self):
        obs, rew, done, infos = self.venv.step_wait()
        out = _pair(self.prev, obs)
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = _pair(self.prev[i], infos[i]["terminal_observation"])
            out[i] = _pair(obs[i], obs[i])          # the next episode's reset
        self.prev = obs.copy()
        self.fresh = np.asarray(done, dtype=bool).copy()
        return out, rew, done, infos


class ProbeFirstPolicy:
    """A model trained in ``ProbeFirstVecEnv``, acting in the plain env: 2A = ``probe`` at an
    episode's start, then the model on the pair (previous view, view), normalised by the saved
    statistics (training off), deterministic. SB3 ``state`` per row: the previous raw view
    [K, dim]; ``episode_start`` starts a row's episode again."""

    def __init__(self, model, vecnormalize, probe: float, two_amp_max: float, path: str = ""):
        self.model, self.vecnormalize, self.path = model, vecnormalize, path
        self.name = type(model).__name__.lower()
        self.probe = check_probe(probe, two_amp_max)
        self.action_value = action_for_two_amp(self.probe, two_amp_max)[0]

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        o = np.asarray(obs, dtype=np.float32)
        single = o.ndim == 1
        ob = o[None, :] if single else o
        K = ob.shape[0]
        starts = np.ones(K, bool) if state is None or episode_start is None else \
            np.asarray(episode_start, dtype=bool).reshape(K)
        prev = ob.copy() if state is None else np.array(state, dtype=np.float32).reshape(ob.shape)
        act = np.full((K, 1), self.action_value, dtype=np.float32)
        go = ~starts
        if go.any():
            pair = _pair(prev[go], ob[go])
            if self.vecnormalize is not None:
                pair = self.vecnormalize.normalize_obs(pair).astype(np.float32)
            act[go] = np.asarray(self.model.predict(pair, deterministic=deterministic)[0],
                                 dtype=np.float32).reshape(-1, 1)
        return (act[0] if single else act), ob.copy()
