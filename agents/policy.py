"""The policy interface of the agents: ``BaselinePolicy`` (SB3's ``predict`` around a
``two_amps`` of physical amplitudes, the benchmark's contract: ``slider_env.benchmark.policies``)
and ``ObservationDecoder`` (the physical quantities of an observation, beside its builder in
``slider_env.envs.observations``), with the helpers the agents share."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

from slider_env.benchmark.policies import BaselinePolicy, positive, row_state  # noqa: F401  (the agents' interface)
from slider_env.envs.observations import ObservationDecoder as _Decoder

from . import components


class ObservationDecoder(_Decoder):
    """``slider_env.envs.observations.ObservationDecoder`` with the agents' task names."""

    @classmethod
    def for_task(cls, task: str, **env_kwargs) -> "ObservationDecoder":
        c = components(task, env_kwargs)
        return cls(c.observer, c.space, c.params, c.action.two_amp_max)


def one_thread():
    """scikit-learn's OpenMP on one thread: a policy predicts a few rows per step, where thread
    start-up and spinning cost more than the work (and the pool's processes share the cores)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


def file_digest(path) -> str:
    """The first 20 hex digits of a file's SHA-256 (a saved model's identity in a policy spec)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:20]


def log_margin(name: str, v) -> float:
    """A log margin in [-1, 1] (``ValueError`` naming ``name`` otherwise)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and -1.0 <= v <= 1.0):
        raise ValueError(f"{name} must be a log margin in [-1, 1], got {v!r}")
    return float(v)


def checked_module(what: str, path, digest, load):
    """``load(path)`` of a fitted module's file after its digest check (``digest`` None: none);
    ``ValueError`` naming ``what`` when ``path`` is not a path or the file is not the one named."""
    if not isinstance(path, str):
        raise ValueError(f"give the {what} or the path of its file")
    if digest is not None and file_digest(path) != digest:
        raise ValueError(f"the {what} {path!r} is not the one its spec names (digest)")
    return load(path)
