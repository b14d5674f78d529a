"""Gymnasium environments of the slider chain: one env class configured by its components.

* ``SliderChainEnv`` (``slider_chain``): one thermal half-cycle per step, composed of a context
  space (``context``: ``ContextPoint`` for the paper's chain, ``ContextSpace`` for a box of
  hidden contexts), a start (``starts``: banks of jammed states, ``banks``), a task (``tasks``),
  an observation builder (``observations``) and an action decoder (``actions``); rendering
  (``render``).
* ``SliderChainVectorEnv`` (``vector``): the native batched vector env (one compiled call per
  step for all chains, NEXT_STEP autoreset).
* ``register_envs`` (``registration``): the registered ids.
* The SB3 adapter is ``slider_env.sb3.SB3VecEnv``.

The names are imported lazily, so ``import slider_env`` (which registers the ids) does not load
the environment modules until they are used.
"""

from .registration import register_envs

_LAZY = {
    "SliderChainEnv": "slider_chain", "SliderChainVectorEnv": "vector", "make_components": "slider_chain",
    "Components": "slider_chain", "HEAT_UNIT": "tasks", "UnjamTask": "tasks", "PositionTask": "tasks",
    "make_task": "tasks", "ObservationBuilder": "observations", "tension_bounds": "context",
    "ContextSpace": "context", "ContextPoint": "context", "Context": "context", "BankStart": "starts",
    "AmplitudeAction": "actions", "Bank": "banks", "get_banks": "banks",
}

__all__ = ["register_envs", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
