"""Registration of the environments with Gymnasium (1.x has no plugin entry points).

``register_envs()`` registers every id once per process (calling it again is a no-op), each
with ``entry_point`` ``SliderChainEnv`` (``gym.make``: the single env in ``TimeLimit`` /
``OrderEnforcing`` / ``PassiveEnvChecker``), ``vector_entry_point`` ``SliderChainVectorEnv``
(``gym.make_vec``: the native vector env) and ``max_episode_steps=200``. An id is a set of
constructor arguments (``ENV_IDS``): one env class, configured by its components.
``import slider_env`` calls it.
"""

from __future__ import annotations

import gymnasium as gym

ENTRY_POINT = "slider_env.envs.slider_chain:SliderChainEnv"
VECTOR_ENTRY_POINT = "slider_env.envs.vector:SliderChainVectorEnv"
MAX_EPISODE_STEPS = 200
#: The ids and their constructor arguments.
ENV_IDS = {
    "SliderChain-v0": {"task": "unjam"},
    "SliderChainPosition-v0": {"task": "position"},
    "SliderChainRandom-v0": {"task": "unjam", "context": "random", "two_amp_max": 0.03},
    "SliderChainRandomPosition-v0": {"task": "position", "context": "random", "two_amp_max": 0.03},
    "SliderChainRandom-v1": {"task": "unjam", "context": "random", "start": "settled", "two_amp_max": 0.03},
    "SliderChainRandomPosition-v1": {"task": "position", "context": "random", "start": "settled",
                                     "two_amp_max": 0.03},
}


def register_envs() -> None:
    """Register every id of ``ENV_IDS`` (idempotent)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                     max_episode_steps=MAX_EPISODE_STEPS, kwargs=dict(kwargs))
