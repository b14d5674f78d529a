"""The policy contract of the benchmark, and the adapters that bring any agent to it.

A benchmark policy maps a batch of observations to a batch of actions:

    actions = policy(obs, episode_start)      obs [n, obs_dim] float32, episode_start [n] bool
                                              -> actions [n, 1] (or [n]) in the action space [-1, 1]

Row i of every call is the same chain until ``episode_start[i]`` says that a new episode starts
in that row (its first observation, the reset one): a recurrent or probing agent resets its
memory of that row there. Rows are stepped together (the native vector env); a row whose
episode has ended and that has no episode left to run keeps being passed (its action is then
ignored). Actions are cast to float32 (the action space's dtype) and must be finite and lie in
[-1, 1]: nothing is clipped (``ValueError`` otherwise), as in the env itself.

``as_policy(obj)`` accepts:

* a callable ``f(obs)`` or ``f(obs, episode_start)`` (a second parameter, or a keyword
  ``episode_start``, receives the mask), returning a numpy array (or anything ``np.asarray``
  takes);
* a ``torch.nn.Module`` (called on ``torch.as_tensor(obs)`` under ``torch.no_grad()``; torch is
  imported only if a module is given);
* anything with SB3's ``predict(obs, state=None, episode_start=None, deterministic=True) ->
  (actions, state)``: a stable-baselines3 model or the project's policies; the state is carried
  from call to call, deterministic actions.
"""

from __future__ import annotations

import inspect

import numpy as np


class PolicyError(ValueError):
    """A policy returned something that is not a batch of valid actions."""


def _accepts_episode_start(f) -> bool:
    try:
        sig = inspect.signature(f)
    except (TypeError, ValueError):
        return False
    ps = list(sig.parameters.values())
    if any(p.name == "episode_start" for p in ps):
        return True
    positional = [p for p in ps if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(positional) >= 2 or any(p.kind == p.VAR_POSITIONAL for p in ps)


def _is_torch_module(obj) -> bool:
    return any(c.__module__.startswith("torch.nn") and c.__name__ == "Module" for c in type(obj).__mro__)


class BatchPolicy:
    """A policy brought to the contract (module docstring); ``reset()`` forgets carried state."""

    def __init__(self, obj):
        if isinstance(obj, BatchPolicy):
            obj = obj.obj
        self.obj = obj
        self.kind = ("predict" if hasattr(obj, "predict") and callable(obj.predict) and not _is_torch_module(obj)
                     else "torch" if _is_torch_module(obj) else "callable" if callable(obj) else None)
        if self.kind is None:
            raise TypeError(f"policy must be a callable, a torch.nn.Module or have SB3's predict(); got "
                            f"{type(obj).__name__}")
        self._with_start = self.kind == "callable" and _accepts_episode_start(obj)
        self.state = None

    def reset(self) -> None:
        self.state = None

    def __call__(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        n = obs.shape[0]
        if self.kind == "predict":
            a, self.state = self.obj.predict(obs, state=self.state, episode_start=episode_start, deterministic=True)
        elif self.kind == "torch":
            import torch

            with torch.no_grad():
                a = self.obj(torch.as_tensor(obs))
            a = a.detach().cpu().numpy() if hasattr(a, "detach") else a
        else:
            a = self.obj(obs, episode_start) if self._with_start else self.obj(obs)
        return check_actions(a, n)


def check_actions(a, n: int) -> np.ndarray:
    """Actions [n] as float32 values in [-1, 1], else ``PolicyError`` (nothing is clipped)."""
    try:
        arr = np.asarray(a)
    except (TypeError, ValueError):
        raise PolicyError(f"the policy returned {type(a).__name__}, not an array of actions") from None
    if arr.dtype.kind not in "fiu":
        raise PolicyError(f"the policy's actions must be real numbers, got dtype {arr.dtype}")
    if arr.shape not in ((n, 1), (n,)):
        raise PolicyError(f"the policy must return actions of shape ({n}, 1) for a batch of {n} observations, "
                          f"got {arr.shape}")
    arr = arr.reshape(n).astype(np.float32)
    bad = ~np.isfinite(arr) | (arr < -1.0) | (arr > 1.0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise PolicyError(f"the policy's action of row {i} is {arr[i]!r}: actions must be finite and lie in the "
                          "action space [-1, 1] (nothing is clipped)")
    return arr


def as_policy(obj) -> BatchPolicy:
    """Any supported agent (module docstring) as a ``BatchPolicy``."""
    return obj if isinstance(obj, BatchPolicy) else BatchPolicy(obj)
