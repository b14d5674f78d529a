"""Agents of the slider-chain environments (installed as ``slider_chain_agents``).

* ``baselines``: hand-made policies and ceilings with the SB3 ``predict`` interface, rollouts on
  bank entries, the per-state cached results and the searches that tune the policies;
* ``train``: PPO / SAC / RecurrentPPO (stable-baselines3) on the native batched vector env, the
  run directory it writes and the loader of its models;
* ``evaluate``: every policy on the held-out entries in fixed order, with bootstrap confidence
  intervals, a markdown table and plots; ``grid``: the training grid; ``demo``: ``slider-chain
  demo``; ``cli``: the ``slider-chain`` command (the physics commands and these).

The tasks (``TASKS``): a name and its registered env id. Everything else about a task is read
from the id's registration (``task_spec``): the env's own task ("unjam" | "position") and
whether its context varies (a box of hidden physical parameters drawn per episode), so a new id
is one line here.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache

import gymnasium as gym

from slider_env.envs.registration import ENV_IDS, register_envs
from slider_env.envs.slider_chain import make_components

#: The tasks: name -> registered env id.
TASKS = {
    "unjam": "SliderChain-v0",
    "position": "SliderChainPosition-v0",
    "random_unjam": "SliderChainRandom-v0",
    "random_position": "SliderChainRandomPosition-v0",
    "random_unjam_v1": "SliderChainRandom-v1",
    "random_position_v1": "SliderChainRandomPosition-v1",
}


@dataclass(frozen=True)
class TaskSpec:
    """A task: its env id, the id's registration kwargs, the env's own task and whether the
    context varies."""

    name: str
    env_id: str
    kwargs: dict
    env_task: str
    varies: bool

    @property
    def context_kwargs(self) -> dict:
        """Env kwargs of the policies that read 2A* (the context features when it varies)."""
        return {"context_obs": True} if self.varies else {}


def task_spec(task: str) -> TaskSpec:
    if task not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}, got {task!r}")
    kw = dict(ENV_IDS[TASKS[task]])
    return TaskSpec(task, TASKS[task], kw, kw.get("task", "unjam"), kw.get("context", "paper") != "paper")


def make_env(task: str, **env_kwargs):
    """``gym.make`` of the task's env id (TimeLimit 200, the registration's wrappers)."""
    register_envs()
    return gym.make(task_spec(task).env_id, **env_kwargs)


@lru_cache(maxsize=64)
def _components(task: str, kw_json: str):
    return make_components(**{**task_spec(task).kwargs, **json.loads(kw_json)})


def components(task: str, env_kwargs: dict | None = None):
    """The env's validated components (``make_components``) for the task and env kwargs."""
    return _components(task, json.dumps(env_kwargs or {}, sort_keys=True))


__all__ = ["TASKS", "TaskSpec", "task_spec", "make_env", "components"]
