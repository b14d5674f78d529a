"""Registration of the environments with Gymnasium (1.x has no plugin entry points).

``register_envs()`` registers, once per process (calling it again is a no-op):

* ``SliderChain-v0``: ``SliderChainEnv(task="unjam")``;
* ``SliderChainPosition-v0``: ``SliderChainEnv(task="position")``;

each with ``entry_point`` (``gym.make``: the single env in ``TimeLimit``/``OrderEnforcing``/
``PassiveEnvChecker``), ``vector_entry_point`` (``gym.make_vec``: the native
``SliderChainVectorEnv``) and ``max_episode_steps=200``; and the randomised chains (physical
parameters drawn per episode, hidden from the agent: ``random_chain.RandomChainEnv``):

* ``SliderChainRandom-v0``: ``RandomChainEnv(task="unjam")``;
* ``SliderChainRandomPosition-v0``: ``RandomChainEnv(task="position")``;

with the native ``random_vector.RandomChainVectorEnv`` as vector entry point.
``import slider_env`` calls it.
"""

from __future__ import annotations

import gymnasium as gym

ENTRY_POINT = "slider_env.envs.slider_chain:SliderChainEnv"
VECTOR_ENTRY_POINT = "slider_env.envs.vector:SliderChainVectorEnv"
MAX_EPISODE_STEPS = 200
ENV_IDS = {"SliderChain-v0": "unjam", "SliderChainPosition-v0": "position"}
RANDOM_ENTRY_POINT = "slider_env.envs.random_chain:RandomChainEnv"
RANDOM_VECTOR_ENTRY_POINT = "slider_env.envs.random_vector:RandomChainVectorEnv"
RANDOM_ENV_IDS = {"SliderChainRandom-v0": "unjam", "SliderChainRandomPosition-v0": "position"}


def register_envs() -> None:
    """Register the v0 ids and the randomised ones (idempotent)."""
    for ids, entry, vector_entry in ((ENV_IDS, ENTRY_POINT, VECTOR_ENTRY_POINT),
                                     (RANDOM_ENV_IDS, RANDOM_ENTRY_POINT, RANDOM_VECTOR_ENTRY_POINT)):
        for env_id, task in ids.items():
            if env_id in gym.registry:
                continue
            gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry,
                         max_episode_steps=MAX_EPISODE_STEPS, kwargs={"task": task})
