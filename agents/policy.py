"""The policy interface of the agents: ``BaselinePolicy`` (SB3's ``predict`` around a
``two_amps`` of physical amplitudes, the benchmark's contract: ``slider_env.benchmark.policies``)
and ``ObservationDecoder`` (the physical quantities of an observation, beside its builder in
``slider_env.envs.observations``), with the helpers the agents share."""

from __future__ import annotations

import hashlib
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
