"""Gymnasium environments of the slider chain.

* ``SliderChainEnv`` (``slider_chain``): one thermal half-cycle per step; tasks "unjam" and
  "position" (``tasks``), full or partial observations (``observations``), jammed start states
  from banks (``banks``), rendering (``render``).
* ``SliderChainVectorEnv`` (``vector``): the native batched vector env (one compiled call per
  step for all chains, NEXT_STEP autoreset).
* ``RandomChainEnv`` (``random_chain``), ``RandomChainVectorEnv`` (``random_vector``): the
  randomised chains (physical parameters per episode, hidden), with ``context`` (ranges,
  ``ContextSpace``) and ``context_banks`` (banks of (context, jammed state) pairs).
* ``register_envs`` (``registration``): ``SliderChain-v0``, ``SliderChainPosition-v0``,
  ``SliderChainRandom-v0`` and ``SliderChainRandomPosition-v0``.
* The SB3 adapter is ``slider_env.sb3.SB3VecEnv``.

The names are imported lazily, so ``import slider_env`` (which registers the ids) does not load
the environment modules until they are used.
"""

from .registration import register_envs

_LAZY = {
    "SliderChainEnv": "slider_chain", "SliderChainVectorEnv": "vector", "HEAT_UNIT": "tasks",
    "UnjamTask": "tasks", "PositionTask": "tasks", "make_task": "tasks",
    "ObservationBuilder": "observations", "tension_bounds": "observations",
    "RandomChainEnv": "random_chain", "RandomChainVectorEnv": "random_vector",
    "ContextSpace": "context", "Context": "context",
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
