"""The on-disk format of a sweep store: a zarr (v3) directory, one group per run, crash-safe and
checksummed. This module holds the format's specification (below), its names and versions, its
errors (``StoreError``, ``IntegrityError``, ``StoreWarning``), a run's commit record
(``RunInfo``), the code that lays a run out (its attributes and arrays) and the atomic writes of
its files.

The rest of the contract is stated by the module that keeps it: ``integrity`` (the checksums and
the manifest), ``identity`` (which run a directory holds), ``reading`` (what every read checks),
``repair`` (repairs, relocation, sealing), ``writer`` (the commit protocol) and ``sweep_store``
(creating and opening a store; its one writer).

Layout
------
::

    PATH/                                  root group; attrs {"slider_chain_store": {format, version}}
      runs/                                group of runs
        <run_id>/                          one group per run (``RunSpec.run_id``)
          attrs: run_id, spec (RunSpec.to_dict(): params, two_amp, seed, warmup, half_cycles,
                 record_springs, chunk), schema, protocol, created, slider_chain_version,
                 fields (the record columns), and the commit record:
                 done (half-cycles committed, warm-up included), state_slot, complete, manifest,
                 and repair_pending while a repair has yet to complete the run (see Repair)
          jump, xg, theta, heat, ...       one float64 [half_cycles] array per
                                           ``layout.RECORD_FIELDS`` column, chunks of ``chunk``
          springs                          float64 [half_cycles, N-1] (absent with --no-springs)
          resume_state                     float64 [2, N+2]: two slots of (u_0..u_{N-1}, theta,
                                           offset), the ``ChainState`` at a commit; its attrs keep
                                           a copy of run_id and spec (the run's identity copy: to
                                           rebuild a lost zarr.json, and to tell whose it is)
      quarantine/                          run directories ``repair`` set aside (only if any)

Arrays are Blosc/zstd compressed with byte shuffle, followed by zarr's ``crc32c`` codec (a
CRC-32C of every stored chunk, checked by zarr on every read), and filled with NaN where nothing
was written. Record arrays are chunked along the half-cycle axis with the run's ``chunk``, so a
segment of the simulation fills exactly one store chunk and never touches another one. (One
exception: after extending a run whose length was not a multiple of ``chunk``, the first new
segment completes the last, partly committed chunk: a read-modify-write of that key, which the
atomic key writes below make safe.)

Store formats
-------------
Version 3 (this code): manifests of version 2 (bound checksums). Version 2: manifests of version
1. Version 1: no manifest and no ``crc32c`` codec. Every version remains readable, and opening
an older store for writing marks it version 3, so that older slider-chain versions refuse to
write to it.

A run without a manifest is *legacy* (see Reading and verification), and the first writer seals
it (see Repair).
"""

from __future__ import annotations

import datetime
import glob
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...physics.layout import RECORD_FIELDS
from ..grid import PROTOCOL, SCHEMA, RunSpec

FORMAT = "slider-chain-sweep-store"
#: 3: manifests of format 2 (checksums bound to run, field and chunk); 2: manifests of format 1
#: and crc32c-coded arrays; 1: neither. Every older format stays readable (see above).
FORMAT_VERSION = 3
#: 2: every checksum is seeded with its run_id, field and chunk key (``binding``); 1: unseeded.
MANIFEST_VERSION = 2
#: What a format-2 manifest's checksums are bound to (its ``binding`` entry).
BINDING = "run_id/field/chunk"
RUNS = "runs"
SPRINGS = "springs"
STATE = "resume_state"
MANIFEST = "manifest"
#: Run attribute written before a repair discards the committed rows of a complete run, cleared
#: by the commit that completes it again: ``{"done": half-cycles committed before, "why": ...}``.
PENDING = "repair_pending"
#: Directory of the store where ``repair`` moves run directories it must not keep in ``runs/``.
QUARANTINE = "quarantine"
#: Name prefix of a run directory being moved by ``repair`` (never the prefix of a run id).
STAGING = ".relocating-"
#: Store chunks of the spring array hold at most this many bytes (split along the springs if
#: a run's ``chunk`` x (N - 1) would exceed it; rows are still aligned with segments).
_MAX_CHUNK_BYTES = 64 * 2**20


class StoreError(ValueError):
    """The store cannot be used as asked (wrong format, busy, unknown run, conflicting spec)."""


class StoreWarning(UserWarning):
    """Something in a store was repaired, or cannot be fully verified (legacy runs)."""


@dataclass(frozen=True)
class Damage:
    """One problem found in a stored run.

    ``field`` is a record field, ``"springs"``, ``"resume_state"``, ``"manifest"`` or
    ``"zarr.json"`` (the run's attributes); ``chunk`` the zarr chunk key (``"c/3"``, ``"c/3/0"``)
    or None for a whole array or file; ``rows`` the recorded rows [first, last] it covers.
    """

    run_id: str
    field: str
    chunk: str | None
    what: str
    rows: tuple | None = None

    def describe(self) -> str:
        where = self.field if self.field in ("zarr.json", "manifest", "directory", "repair pending") \
            else f"field {self.field}"
        if self.chunk is not None:
            where += f", chunk {self.chunk}"
        if self.rows is not None:
            where += f" (rows {self.rows[0]}-{self.rows[1]})"
        return f"{where}: {self.what}"

    def line(self, store) -> str:
        return f"store {str(store)!r}, run {self.run_id}, {self.describe()}"


class IntegrityError(StoreError):
    """Stored data failed a check (missing or damaged chunk, unreadable metadata, altered resume
    state). The message is one line naming the store, run, field and chunk; ``damage`` lists
    every problem found (``Damage``)."""

    def __init__(self, store, damage: list):
        self.store = str(store)
        self.damage = list(damage)
        msg = self.damage[0].line(store)
        if len(self.damage) > 1:
            msg += f" (and {len(self.damage) - 1} more problem(s))"
        msg += f"; 'slider-chain sweep --verify {store}' lists them, '--repair' repairs them"
        super().__init__(msg)


#: Oldest zarr whose LocalStore writes every key atomically (temp file + rename,
#: https://github.com/zarr-developers/zarr-python/pull/3412), which the commit protocol relies on.
ZARR_MIN = (3, 1, 3)


def _zarr():
    need = ".".join(map(str, ZARR_MIN))
    try:
        import zarr
    except ModuleNotFoundError:  # pragma: no cover - zarr is a dependency of the store extra
        raise StoreError(f"the sweep store needs zarr >= {need}, of the store extra: "
                         "pip install 'slider-chain[store]'") from None
    import re

    version = tuple(int(x) for x in re.findall(r"\d+", zarr.__version__)[:3])
    if version < ZARR_MIN:  # pragma: no cover
        raise StoreError(f"the sweep store needs zarr >= {need} (atomic writes in LocalStore), "
                         f"found {zarr.__version__}: pip install 'slider-chain[store]' upgrades it")
    return zarr


def _compressors():
    """Blosc/zstd, then a CRC-32C of the compressed bytes (zarr checks it on every read)."""
    from zarr.codecs import BloscCodec, Crc32cCodec

    return (BloscCodec(cname="zstd", clevel=5, shuffle="shuffle"), Crc32cCodec())


def next_segment(done: int, warmup: int, half_cycles: int, chunk: int) -> tuple[int, bool]:
    """(length, recorded) of the segment after ``done`` half-cycles; (0, True) when finished.

    Warm-up segments are ``chunk`` long (the last one shorter); recorded segments end on the
    next multiple of ``chunk`` of the recorded index (or at ``half_cycles``), so each fills one
    store chunk. Results do not depend on this schedule (see ``grid``), only the store layout.
    """
    if done < warmup:
        return min(chunk, warmup - done), False
    i = done - warmup
    if i >= half_cycles:
        return 0, True
    return min(chunk - i % chunk, half_cycles - i), True


def _state_vector(u, theta, offset) -> np.ndarray:
    return np.concatenate([np.asarray(u, dtype=np.float64), [float(theta), float(offset)]])


@dataclass(frozen=True)
class RunInfo:
    """What the store knows about one run (a snapshot of its committed attributes)."""

    run_id: str
    spec: RunSpec
    done: int
    state_slot: int
    created: str = ""
    version: str = ""

    @property
    def total(self) -> int:
        return self.spec.total

    @property
    def recorded(self) -> int:
        """Committed recorded half-cycles (rows of the arrays that may be read)."""
        return _recorded(self.spec, self.done)

    @property
    def complete(self) -> bool:
        return self.done >= self.total

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 1.0

    def to_dict(self) -> dict:
        """Flat, JSON-serialisable row (spec, params and completion)."""
        d = {"run_id": self.run_id, "two_amp": self.spec.two_amp, "seed": self.spec.seed,
             "warmup": self.spec.warmup, "half_cycles": self.spec.half_cycles,
             "record_springs": self.spec.record_springs, "chunk": self.spec.chunk,
             "done": self.done, "total": self.total, "recorded": self.recorded,
             "complete": self.complete, "created": self.created, "version": self.version}
        d.update(self.spec.params.to_dict())
        return d


def _recorded(spec: RunSpec, done: int) -> int:
    return max(0, min(done - spec.warmup, spec.half_cycles))


def _info_from_attrs(attrs: dict) -> RunInfo:
    spec = RunSpec.from_dict(attrs["spec"])
    info = RunInfo(run_id=attrs["run_id"], spec=spec, done=int(attrs["done"]),
                   state_slot=int(attrs["state_slot"]), created=attrs.get("created", ""),
                   version=attrs.get("slider_chain_version", ""))
    if not (0 <= info.done <= spec.total) or info.state_slot not in (-1, 0, 1) \
            or (info.state_slot < 0) != (info.done == 0):
        raise ValueError(f"inconsistent commit record (done={info.done}, "
                         f"state_slot={info.state_slot}, total={spec.total})")
    if info.run_id != spec.run_id:
        raise ValueError(f"run_id {info.run_id!r} does not match its spec ({spec.run_id})")
    return info


def _remove_partials(directory: Path, deep: bool = False) -> int:
    """Delete zarr's temporary ``*.partial`` files left by a killed write; returns the count."""
    pats = ["*.partial"]
    if deep:
        pats += ["*/*.partial", "*/c/*.partial", "*/c/*/*.partial"]
    n = 0
    for pat in pats:
        for f in glob.glob(os.path.join(glob.escape(str(directory)), pat)):
            try:
                os.unlink(f)
                n += 1
            except FileNotFoundError:
                pass
    return n


def _short(e: BaseException) -> str:
    text = " ".join(str(e).split())
    if len(text) > 160:
        text = text[:157] + "..."
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _springs_cols(n_sliders: int, chunk: int) -> int:
    """Springs per store chunk of the spring array (all of them unless a chunk would be large)."""
    return max(1, min(n_sliders - 1, _MAX_CHUNK_BYTES // (8 * chunk)))


def _read_json(path: Path):
    """The parsed JSON file, or None if it is missing or unreadable."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _write_group_json(directory: Path, attrs: dict) -> None:
    """Write the zarr.json of a group with ``attrs``, atomically (a temporary file renamed over
    it, as zarr writes keys), creating the directory if needed; the group's arrays are kept."""
    import uuid

    directory.mkdir(parents=True, exist_ok=True)
    doc = {"attributes": attrs, "zarr_format": 3, "node_type": "group"}
    tmp = directory / f"zarr.json.{uuid.uuid4().hex}.partial"
    try:
        with open(tmp, "w") as f:
            f.write(json.dumps(doc, indent=2))
        os.replace(tmp, directory / "zarr.json")
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _run_attrs(spec: RunSpec, created: str | None = None) -> dict:
    """The attributes of a new run group: its identity, spec and provenance (no commit
    record yet); ``created`` keeps the date of a run re-created in place."""
    from ...version import __version__

    return {"run_id": spec.run_id, "spec": spec.to_dict(), "schema": SCHEMA,
            "protocol": PROTOCOL, "fields": list(RECORD_FIELDS),
            "created": created if isinstance(created, str) and created else
            datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "slider_chain_version": __version__}


def _create_arrays(g, spec: RunSpec) -> int | None:
    """(Re-)create every array of a run, empty; returns the springs' columns per chunk."""
    rid = spec.run_id
    comp = _compressors()
    H, C, N = spec.half_cycles, spec.chunk, spec.params.n_sliders
    for name in RECORD_FIELDS:
        g.create_array(name, shape=(H,), chunks=(C,), dtype="float64",
                       fill_value=math.nan, compressors=comp, overwrite=True)
    cols = None
    if spec.record_springs:
        cols = _springs_cols(N, C)
        g.create_array(SPRINGS, shape=(H, N - 1), chunks=(C, cols), dtype="float64",
                       fill_value=math.nan, compressors=comp, overwrite=True,
                       dimension_names=("half_cycle", "spring"))
    g.create_array(STATE, shape=(2, N + 2), chunks=(1, N + 2), dtype="float64",
                   fill_value=math.nan, compressors=comp, overwrite=True,
                   attributes={"run_id": rid, "spec": spec.to_dict()})
    return cols


def check_writable_dir(path) -> None:
    """Raise ``OSError`` unless a file can be created in the directory ``path`` (a real probe:
    permissions, read-only file systems)."""
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=".slider-chain-probe-", dir=str(path))
    os.close(fd)
    os.unlink(tmp)
