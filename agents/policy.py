"""The policy interface of the agents: ``BaselinePolicy`` (SB3's ``predict`` around a
``two_amps`` of physical amplitudes, the benchmark's contract: ``slider_env.benchmark.policies``)
and ``ObservationDecoder`` (the physical quantities of an observation, beside its builder in
``slider_env.envs.observations``), with the helpers the agents share."""

from __future__ import annotations

import hashlib
import math
from io import BytesIO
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


def bytes_digest(data: bytes) -> str:
    """The first 20 hex digits of the SHA-256 of ``data`` (a saved model's identity in a policy spec)."""
    return hashlib.sha256(data).hexdigest()[:20]


def file_digest(path) -> str:
    """``bytes_digest`` of a file's bytes."""
    return bytes_digest(Path(path).read_bytes())


def load_regressor_file(path, names, digest: str | None, what: str, n_features: int, inputs: str) -> dict:
    """The ensembles ``names`` (or a callable from the names the file holds to those, which may
    refuse them with ``ValueError``) of the file ``path`` (``load_ensembles``) after
    its bytes are checked against ``digest`` (``bytes_digest`` of the bytes that are then parsed;
    None: unchecked), each reading ``n_features`` inputs (``inputs`` says
    which, for the error): the model file of a learned baseline's spec. A pickle (an earlier
    version's ``.pkl`` cache) is refused in one line, never read: unpickling runs any code the file
    names."""
    from .trees import ensemble_names, load_ensembles

    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ValueError(f"the {what} {str(path)!r} cannot be read ({e.strerror})") from None
    if digest is not None and bytes_digest(data) != digest:
        raise ValueError(f"the {what} {str(path)!r} is not the one its spec names (digest)")
    if path.suffix == ".pkl" or not data.startswith(b"PK"):
        raise ValueError(f"the {what} {str(path)!r} is not a file of arrays (.npz): a pickle (an earlier version's "
                         "cache) is never read, since unpickling runs any code it names; fit it again to write arrays")
    if callable(names):
        names = names(ensemble_names(BytesIO(data), shown=path))
    out = load_ensembles(BytesIO(data), names, shown=path)
    for e in out.values():
        if e.n_features != n_features:
            raise ValueError(f"the {what} {str(path)!r} reads {e.n_features} features, {inputs} are {n_features}")
    return out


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
