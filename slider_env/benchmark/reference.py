"""The shipped reference rows: per-state outcomes of every committed row of the tables.

Layout (``REFERENCE_DIR/<env_id>/``, in the wheel):

* ``index.json``: the id, ``protocol_version``, the ``fingerprint`` the data was made on, the
  sets, and per row its label, spec, kind, what it reads, its env kwargs, seeds, replicas, its
  file and that file's SHA-256, its statistics per set (``summary``, ``gap``, ``vs_ref``, as
  ``stats`` computes them from the file) and the command that reproduces it;
* ``<digest>.npz``: one row's outcomes, arrays ``<set>/<field>`` of shape [seeds, replicas,
  states] (``stats.FIELDS``), named by the digest of their content, written byte for byte the
  same for the same content (fixed zip timestamps), so re-saving a table adds no file that is
  not new and a row that did not change costs nothing in the repository's history.

Reading is data only: ``numpy.load(allow_pickle=False)``, every array's name, dtype and shape
checked, and the file's SHA-256 against the index (``ReferenceError`` in one line otherwise).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import protocol
from .stats import FIELDS

REFERENCE_DIR = Path(__file__).resolve().parent / "reference"
INDEX = "index.json"


class ReferenceError(ValueError):
    """Reference data that is missing, damaged or made for another version of the protocol."""


@dataclass
class ReferenceRow:
    """One committed row: what it is and its per-state outcomes ``{set: {field: array}}``."""

    label: str
    spec: str
    kind: str
    env_kwargs: dict
    outcomes: dict
    summary: dict = field(default_factory=dict)
    gap: dict | None = None
    vs_ref: dict | None = None
    command: str = ""
    reads: str = ""
    policies: list = field(default_factory=list)

    @property
    def n_seeds(self) -> int:
        return int(next(iter(next(iter(self.outcomes.values())).values())).shape[0])


def content_digest(arrays: dict) -> str:
    """SHA-256 of named arrays (names, dtypes, shapes and bytes, in name order)."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(json.dumps([k, a.dtype.str, list(a.shape)]).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def outcomes_to_arrays(outcomes: dict) -> dict:
    """``{set: {field: array}}`` -> flat ``{"set/field": array}`` in the stored dtypes, checked."""
    flat = {}
    for b, per in outcomes.items():
        shape = None
        for k, dt in FIELDS.items():
            if k not in per:
                raise ReferenceError(f"outcomes of set {b!r} lack the field {k!r}")
            a = np.asarray(per[k])
            if shape is None:
                shape = a.shape
            if a.ndim != 3 or a.shape != shape:
                raise ReferenceError(f"outcomes {b}/{k} must have one shape [seeds, replicas, states], got {a.shape}")
            c = a.astype(dt)
            if not np.array_equal(c, a):
                raise ReferenceError(f"outcomes {b}/{k} do not fit the stored dtype {np.dtype(dt).name}")
            flat[f"{b}/{k}"] = c
    return flat


def write_npz(path, arrays: dict) -> str:
    """Write arrays as an uncompressed-name, deflated ``.npz`` with fixed timestamps (the same
    bytes for the same content), atomically; returns the file's SHA-256."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for k in sorted(arrays):
            info = zipfile.ZipInfo(f"{k}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            b = io.BytesIO()
            np.lib.format.write_array(b, np.ascontiguousarray(arrays[k]), allow_pickle=False)
            z.writestr(info, b.getvalue(), compresslevel=9)
    data = buf.getvalue()
    atomic_write(path, data)
    return hashlib.sha256(data).hexdigest()


def atomic_write(path, data: bytes) -> None:
    """``data`` to ``path`` through a temporary file in the same folder renamed over it (a full
    disk leaves the old file, or none, and no truncated one)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_outcomes(folder, outcomes: dict) -> tuple[str, str]:
    """A row's outcomes into ``folder`` as ``<digest>.npz``; (file name, file SHA-256)."""
    arrays = outcomes_to_arrays(outcomes)
    name = f"{content_digest(arrays)[:20]}.npz"
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return name, write_npz(folder / name, arrays)


def load_outcomes(path, sha256: str | None = None, sets: dict | None = None) -> dict:
    """A row's outcomes ``{set: {field: array}}`` from its file, checked (module docstring)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ReferenceError(f"{path}: cannot be read ({e.strerror or e})") from None
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise ReferenceError(f"{path}: its SHA-256 is not the index's: the file was changed or damaged")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any damage of the zip or an array is one refusal
        raise ReferenceError(f"{path}: not a readable outcome file ({type(e).__name__}: {e})") from None
    out: dict = {}
    for k, a in arrays.items():
        b, _, f = k.partition("/")
        if f not in FIELDS or a.dtype != np.dtype(FIELDS[f]) or a.ndim != 3:
            raise ReferenceError(f"{path}: unexpected array {k!r} ({a.dtype}, shape {a.shape})")
        a.setflags(write=False)  # shared by every caller of the process (``reference_rows``)
        out.setdefault(b, {})[f] = a
    for b, per in out.items():
        if set(per) != set(FIELDS) or len({a.shape for a in per.values()}) != 1:
            raise ReferenceError(f"{path}: set {b!r} lacks fields or has mixed shapes")
        if sets is not None and (b not in sets or per["heat"].shape[2] != sets[b]):
            raise ReferenceError(f"{path}: set {b!r} does not have the protocol's {sets.get(b)} entries")
        h = per["heat"]
        if not (np.isfinite(h).all() and (h >= 0).all() and (per["steps"] >= 1).all()):
            raise ReferenceError(f"{path}: set {b!r} holds impossible outcomes (heat < 0, NaN or no half-cycle)")
    if sets is not None and set(out) != set(sets):
        raise ReferenceError(f"{path}: sets {sorted(out)} are not the protocol's {sorted(sets)}")
    return out


def read_index(env_id: str, folder=None) -> dict:
    """The id's ``index.json``, checked against the protocol (version, fingerprint, sets)."""
    protocol.check_env_id(env_id)
    path = Path(folder or REFERENCE_DIR / env_id) / INDEX
    try:
        idx = json.loads(path.read_text())
    except OSError:
        raise ReferenceError(f"no reference data for {env_id} ({path} is missing)") from None
    except ValueError as e:
        raise ReferenceError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(idx, dict) or not isinstance(idx.get("rows"), list):
        raise ReferenceError(f"{path}: not a reference index (a dict with 'rows')")
    if idx.get("env_id") != env_id:
        raise ReferenceError(f"{path}: reference data of {idx.get('env_id')!r}, not of {env_id}")
    if idx.get("protocol_version") != protocol.PROTOCOL_VERSION:
        raise ReferenceError(f"{path}: protocol version {idx.get('protocol_version')!r}, this package's is "
                             f"{protocol.PROTOCOL_VERSION}")
    if idx.get("sets") != protocol.SETS[env_id]:
        raise ReferenceError(f"{path}: sets {idx.get('sets')} are not the protocol's {protocol.SETS[env_id]}")
    return idx


def check_fingerprint(env_id: str, idx: dict) -> None:
    """Refuse reference data made on other physics or banks than this install's."""
    fp = protocol.fingerprint(env_id)
    if idx.get("fingerprint") != fp:
        raise ReferenceError(f"the reference data of {env_id} was made on fingerprint {idx.get('fingerprint')!r}, "
                             f"this install's physics and banks give {fp!r}: the data needs a new version")


def reference_rows(env_id: str, folder=None, check: bool = True) -> list[ReferenceRow]:
    """Every shipped row of the id, in the tables' order, with its outcomes (the files are read
    and checked once per process and folder; the fingerprint is checked at every call)."""
    idx, rows = _load(env_id, str(Path(folder or REFERENCE_DIR / env_id).resolve()))
    if check:
        check_fingerprint(env_id, idx)
    return list(rows)


@lru_cache(maxsize=16)
def _load(env_id: str, folder: str) -> tuple[dict, tuple]:
    idx = read_index(env_id, folder)
    base = Path(folder)
    rows = []
    for r in idx["rows"]:
        out = load_outcomes(base / r["file"], r["sha256"], protocol.SETS[env_id])
        rows.append(ReferenceRow(label=r["label"], spec=r["spec"], kind=r["kind"], env_kwargs=r.get("env_kwargs", {}),
                                 outcomes=out, summary=r.get("summary", {}), gap=r.get("gap"), vs_ref=r.get("vs_ref"),
                                 command=r.get("command", ""), reads=r.get("reads", ""),
                                 policies=r.get("policies", [])))
    return idx, tuple(rows)


def reference_row(env_id: str, spec: str, folder=None) -> ReferenceRow:
    """The shipped row of ``spec`` (e.g. ``"best-fixed"``, ``"oracle"``) or its label."""
    rows = reference_rows(env_id, folder)
    for r in rows:
        if spec in (r.spec, r.label):
            return r
    raise ValueError(f"no reference row {spec!r} for {env_id}; it has: {', '.join(r.spec for r in rows)}")
