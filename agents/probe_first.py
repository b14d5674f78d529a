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

**The probe as an action** (``probe=None``; ``train --pair-view``, the run.json's
``"pair_view"``): the same observation, and nothing forced. The agent's first swing is its own
from (o_0, o_0): a small one is a probe whose response it reads in (o_0, o_1), a large one a swing
from the reset view alone; whether, when and how much to probe is its choice, paid for only
through the task's heat (``probe_sizes`` reports what it chose). With ``log_start`` (``train
--pair-view --log-start``) the episode's first action is read on a log scale,

    2A = 2A_lo (2A_max / 2A_lo)^((a + 1) / 2),   2A_lo = ``LOG_START_LO`` = 1e-6,

so that swings far below every threshold are as reachable as large ones (2A < 5e-4 is 60 % of
the action range, against 3 % on the env's affine scale): the episode-start phase in which a
swing may be small. Later half-cycles keep the env's affine action.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from slider_env.envs.actions import action_for_two_amp

from .probe_policies import check_probe

#: Smallest 2A of a log-scaled episode-start action (``log_start``).
LOG_START_LO = 1e-6


def log_start_actions(a, two_amp_max: float) -> np.ndarray:
    """The env's (affine) actions of episode-start actions ``a`` read on the log scale (module
    docstring), float32. An action outside [-1, 1] maps beyond [0, two_amp_max] and the env
    refuses it; inside, only the rounding at the ends is clipped."""
    a = np.asarray(a, dtype=np.float64)
    lo = math.log(LOG_START_LO)
    two_amp = np.exp(lo + 0.5 * (a + 1.0) * (math.log(two_amp_max) - lo))
    aff = 2.0 * two_amp / two_amp_max - 1.0
    inside = np.abs(a) <= 1.0
    aff[inside] = np.clip(aff[inside], -1.0, 1.0)
    return aff.astype(np.float32)


def _first_action(probe, two_amp_max: float, log_start: bool) -> tuple:
    """(the probe checked or None, its action value or None, log_start) of an episode's first
    half-cycle: a forced probe, or the agent's own action (on the log scale with ``log_start``)."""
    if probe is None:
        return None, None, bool(log_start)
    if log_start:
        raise ValueError("log_start: the episode's first action is the agent's, not a forced probe's")
    p = check_probe(probe, two_amp_max)
    return p, action_for_two_amp(p, two_amp_max)[0], False


def _pair(prev: np.ndarray, obs: np.ndarray) -> np.ndarray:
    return np.concatenate([prev, obs], axis=-1).astype(np.float32)


class ProbeFirstVecEnv(VecEnvWrapper):
    """An SB3 ``VecEnv`` of the slider chain whose episodes start with a forced probe (``probe``
    None: nothing forced) and whose observation is the last two views (module docstring).
    ``two_amp_max``: the env's."""

    def __init__(self, venv, probe: float | None, two_amp_max: float, log_start: bool = False):
        self.probe, self.action_value, self.log_start = _first_action(probe, two_amp_max, log_start)
        self.two_amp_max = float(two_amp_max)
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
        if self.action_value is not None:
            a[self.fresh] = self.action_value
        elif self.log_start and self.fresh.any():
            a[self.fresh] = log_start_actions(a[self.fresh], self.two_amp_max)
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
    episode's start (``probe`` None: the model on (o_0, o_0), its action read on the log scale
    with ``log_start``), then the model on the pair
    (previous view, view), normalised by the saved statistics (training off), deterministic.
    SB3 ``state`` per row: the previous raw view [K, dim]; ``episode_start`` starts a row's
    episode again."""

    def __init__(self, model, vecnormalize, probe: float | None, two_amp_max: float, path: str = "",
                 log_start: bool = False):
        self.model, self.vecnormalize, self.path = model, vecnormalize, path
        self.name = type(model).__name__.lower()
        self.probe, self.action_value, self.log_start = _first_action(probe, two_amp_max, log_start)
        self.two_amp_max = float(two_amp_max)

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        o = np.asarray(obs, dtype=np.float32)
        single = o.ndim == 1
        ob = o[None, :] if single else o
        K = ob.shape[0]
        starts = np.ones(K, bool) if state is None or episode_start is None else \
            np.asarray(episode_start, dtype=bool).reshape(K)
        prev = ob.copy() if state is None else np.array(state, dtype=np.float32).reshape(ob.shape)
        free = self.action_value is None
        act = np.full((K, 1), 0.0 if free else self.action_value, dtype=np.float32)
        go = np.ones(K, dtype=bool) if free else ~starts
        if free:
            prev[starts] = ob[starts]  # (o_0, o_0) at an episode's start, as the wrapper's reset
        if go.any():
            pair = _pair(prev[go], ob[go])
            if self.vecnormalize is not None:
                pair = self.vecnormalize.normalize_obs(pair).astype(np.float32)
            act[go] = np.asarray(self.model.predict(pair, deterministic=deterministic)[0],
                                 dtype=np.float32).reshape(-1, 1)
        if self.log_start and starts.any():
            act[starts] = log_start_actions(act[starts], self.two_amp_max)
        return (act[0] if single else act), ob.copy()
