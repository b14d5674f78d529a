"""The on-disk store of sweep results: a zarr (v3) directory, one group per run, crash-safe and
checksummed.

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

Integrity: codec checksums and the manifest
-------------------------------------------
Two independent checks guard every committed value:

* the ``crc32c`` codec of every array detects a chunk whose bytes changed (a flipped bit, a
  truncated file) when zarr decodes it;
* the run's **manifest** (attribute ``manifest``, written in the same single attribute write as
  ``done``, i.e. at every commit) lists, per array, the chunks written and a CRC-32C of their
  committed content (the little-endian float64 values, C order, of the chunk's committed rows
  only, so that completing a partial chunk keeps the committed rows' checksum), their ``count``,
  the ``rows`` committed, and for each resume-state slot the ``done`` it was written at and the
  CRC-32C of its N + 2 values. A deleted chunk (which zarr would silently read as its NaN fill
  value), a chunk replaced by another valid one, or an altered resume state therefore fail the
  manifest just as a damaged chunk fails the codec.

Each manifest checksum is *bound* to where its values belong: it starts from the CRC-32C of the
label ``slider-chain/<run_id>/<field>/<chunk key>`` (``chunk_seed``; the resume slots are the
chunks ``c/0/0``, ``c/1/0`` of ``resume_state``), so a chunk moved to another position of its
field, or copied from another run (even together with its manifest entry), fails. The manifest
says so itself: ``version: 2, binding: "run_id/field/chunk"``. Manifests of version 1 (written
before, unbound checksums) are still read, checked and continued in their own format; the next
writer that finds such a run sound (``prepare``, ``repair``) rewrites its manifest in version 2
from the checked content. Editing a version-2 manifest's ``version`` to 1 makes its checksums
fail, it does not turn the checks off.

Every read verifies what it reads: ``load`` (``load_run``, ``simulate --store``, ``reproduce``)
checks each chunk it returns; ``runs``/``list_runs`` and ``sweep --list`` check the structure
(every run's metadata readable and consistent, every committed chunk present);
``load_state`` and resumption check the resume state's checksum and that it is at rest
(``chain.validate_state``). A failed check raises ``IntegrityError``: one line naming the store,
the run, the field and the chunk (and its rows). ``SweepStore.verify`` (``slider-chain sweep
--verify STORE``) checks every run in full and lists every problem, including a run marked
``complete`` without all its rows (``done < total``) and a run with a pending repair.

Identity
--------
Decision: a run directory is identified by the run it *records*, never by its name: the
``run_id`` of its zarr.json (accepted only if it is the id of the recorded spec) and that of the
identity copy in its resume_state attributes. A directory recording another run than its name
(a ``cp -r`` beside the original, a rename, two directories swapped) is *misplaced*; one whose
two records name two other runs is *ambiguous*. Both are reported by every check (``verify``
names the run they hold and what ``--repair`` will do), ``load`` of that name refuses them, and
no writer ever writes into them: ``prepare`` raises ``IntegrityError``, repairs never recompute
over them. If only one of the two records names another run while the other names the
directory's own run, the directory is this run's, damaged (e.g. a zarr.json copied from
another run): it is repaired in place from the record that names it.

Only ``repair`` moves run directories (``_relocate``), by atomic renames in two passes: every
misplaced or ambiguous directory is first renamed to ``runs/.relocating-<name>`` (a name no run
id can have: this frees the names of swapped directories), then each is renamed to the name of
the run it records if that name is free, else moved to ``quarantine/`` (a duplicate of a run in
place, an ambiguous one). The run in place is never touched, nothing is deleted, and a
quarantined directory is reported by ``verify`` until the user deletes it. Decision: when
several directories hold the same run and none of them is in place, the one with the most
committed half-cycles is put in place (ties: the one named like a run id, i.e. renamed or
swapped, before a copy with a suffix such as ``.bak``).

Repair
------
``prepare`` (every resume: ``run_sweep``, ``run_to_store``, ``simulate --store``,
``reproduce``) checks the run in full before continuing it and, if anything committed is wrong,
rewinds it to its last verified resume point: the latest resume slot whose state passes its
checksum and ``validate_state`` and that lies before the first damaged chunk (with two slots, a
damaged current slot falls back to the other one); with none, the run restarts from its seed. A
run whose structure is broken (its zarr.json unreadable or of another run, an array deleted or
its metadata unreadable, a manifest missing or inconsistent with ``done``, a commit record
missing although data was written) is re-created and restarts. Each repair is announced by a
``StoreWarning`` naming what was damaged; nothing wrong is kept, and because the dynamics is
deterministic the recomputed rows equal the lost ones bit for bit. ``SweepStore.repair``
(``slider-chain sweep --repair STORE``) relocates misplaced directories (see Identity), then
does the same for every run without needing the sweep's grid (specs are read from the store, or
from the identity copy when a zarr.json is lost), and ``sweep --repair`` recomputes every run
that was complete to completion again.

Decision: repair is crash-safe and idempotent by making the store its own journal, with no step
that is not atomic and no state that is not visible to the checks:

* a rewind is one attribute write (the commit record moved back);
* a re-creation never deletes the run directory: it first writes the run's zarr.json whole (its
  spec, ``done = 0``, an empty manifest) in one atomic write, then re-creates each array; from
  the first write on, nothing of the old content is trusted, and a kill before the arrays are
  all re-created leaves a run at 0 whose arrays fail the checks, re-created again next time;
* before discarding rows of a run that was complete, the same single write sets its repair
  marker ``repair_pending: {done: <committed before>, why}``; the marker is removed only by
  the commit that completes the run again (``done == total``, same write). So a kill at any
  later moment leaves a run that ``verify`` reports ("repair pending", exit status 1), that
  ``repair`` recomputes again (``RepairAction.recompute``), and that the next resume of its
  sweep completes;
* relocation is made of renames (see Identity), each atomic, the next call finishing the rest.

A damaged run that was not complete gets no marker: it is rewound, and its sweep continues it
as it would have (``repair`` does not run incomplete runs further than they were).

The inactive resume slot is only a fallback: after a kill between writing it and the commit it
holds a newer, uncommitted state, so a mismatch there is expected and never reported as damage;
it only stops that slot from being used as a fallback.

Store formats
-------------
Version 3 (this code): manifests of version 2 (bound checksums). Version 2: manifests of version
1. Version 1: no manifest and no ``crc32c`` codec. Every version remains readable, and opening
an older store for writing marks it version 3, so that older slider-chain versions refuse to
write to it.

Decision: a run without a manifest is *legacy* (written before checksums) only if nothing else
says it was written with them: a run whose arrays' metadata lists the ``crc32c`` codec, or whose
resume_state records its identity copy (written only by code that writes manifests, including
sealing), is damaged, not legacy (its manifest was removed: nothing in it can be verified, it is
re-created). The evidence lives in other files than the manifest (each array's zarr.json), so
one edit cannot make a checksummed run pass for a legacy one. Legacy runs are checked for
everything that can be checked without a checksum (every committed chunk present and decodable,
every committed value finite, the resume state at rest) and a ``StoreWarning`` says once per store
and process that a changed value cannot be detected in them. The first writer that prepares such
a run (a resumed or extended sweep, ``simulate --store``, ``reproduce``, ``sweep --repair``)
*seals* it: after those checks pass it writes a manifest of the stored content (first, then the
identity copy), which protects it from then on (its arrays keep their codecs; the manifest
records ``chunk_codec: null``); a legacy run that fails them is re-created and recomputed.

Commit protocol (one writer per store, the driver process)
----------------------------------------------------------
A run is simulated in *segments*: warm-up segments of ``chunk`` half-cycles, then recorded ones
that end on multiples of ``chunk`` (``next_segment``). With ``done`` half-cycles committed, the
driver receives the next segment from a worker and commits it in this order:

1. its records (each column) and spring lengths into rows ``done - warmup ...`` (warm-up
   segments write no data);
2. the chain state at its end into ``resume_state[slot']`` with ``slot' != state_slot``: the
   slot the current commit points to is never overwritten (double buffering);
3. last, one update of the run group's attributes: ``done += n``, ``state_slot = slot'``,
   ``complete`` and the updated ``manifest`` (and the removal of a repair marker when the run is
   complete), written together in a single ``zarr.json`` write (``Group.update_attributes``;
   note that ``group.attrs.update(d)`` would write the file once per key, and a kill between
   those writes would pair the new ``done`` with the old ``state_slot``). This is the commit
   point.

On restart only the attributes are trusted: the run resumes from ``resume_state[state_slot]``
after ``done`` half-cycles (``state_slot = -1``: nothing committed, start from the seed), once
that state has passed its checksum and ``validate_state``. A kill at any moment loses at most the
segment in flight; data written beyond ``done`` is ignored by readers and rewritten, identically,
by the resumed run. Because the dynamics is deterministic given the state at rest, the resumed
run's data equals an uninterrupted run bit for bit.

Why this is safe: every zarr key (a chunk, a ``zarr.json``) is written by zarr's ``LocalStore``
to a temporary file then renamed over its key (zarr >= 3.1.3, checked when a store is opened),
so a reader sees either the old or the new content of a key, never a torn one; the run
zarr.json files this module writes itself (creation, re-creation) are written the same way.
Steps 1-3 are separate keys, written in order (each write has returned, i.e. reached the
operating system, before the next starts; ``test_commit_order_and_single_counter_write`` checks
the sequence). The protection is against the death of processes (SIGKILL, OOM killer, Ctrl-C),
not against power loss or a kernel crash (no fsync); damage of the files themselves is what the
checksums detect. A killed write leaves a ``*.partial`` temporary file; the writer removes those
of a run before resuming it.

Run creation follows the same rule: the group is created with its spec but without ``done``,
then the arrays, then ``done = 0`` is set; a group without ``done`` and without any chunk file
is re-initialised (one without ``done`` but with chunks is damage: something was committed).
Extending a run (a larger ``half_cycles`` than stored) resizes its arrays first and then updates
``spec.half_cycles`` and ``complete`` in one write; a kill in between leaves longer arrays
than the spec says, which the next ``prepare`` resizes back. A stored run never shrinks:
asked for fewer half-cycles than stored, a run still goes on to its stored length.

Concurrency: the writer (``SweepStore(path, mode="a")``) holds an exclusive ``flock`` on the
store directory for its lifetime (released by the kernel when the process dies, so a restarted
sweep can take it at once); a second writer gets a clear error. Workers never touch the store:
they send segments to the driver, which is therefore the only writer of every group, and orphan
workers of a killed driver cannot write anything. Readers (``load_run``, ``list_runs``) need no
lock: they read the committed attributes first, then only committed rows, which are never
rewritten with different content.

Stores are local directories (on a cluster, the driver's disk: results travel back through Ray).
"""

from __future__ import annotations

import copy
import datetime
import glob
import json
import math
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..physics.layout import RECORD_FIELDS, R_SIZE
from ..records import HalfCycleRecords
from .grid import PROTOCOL, SCHEMA, RunSpec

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
#: Values read per block while verifying (bounds the memory of a check).
_VERIFY_BLOCK_VALUES = 2**22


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
        raise StoreError(f"the sweep store needs zarr >= {need} (pip install 'zarr>={need}')") from None
    import re

    version = tuple(int(x) for x in re.findall(r"\d+", zarr.__version__)[:3])
    if version < ZARR_MIN:  # pragma: no cover
        raise StoreError(f"the sweep store needs zarr >= {need} (atomic writes in LocalStore), "
                         f"found {zarr.__version__}")
    return zarr


def _compressors():
    """Blosc/zstd, then a CRC-32C of the compressed bytes (zarr checks it on every read)."""
    from zarr.codecs import BloscCodec, Crc32cCodec

    return (BloscCodec(cname="zstd", clevel=5, shuffle="shuffle"), Crc32cCodec())


def crc32c(values, crc: int = 0) -> int:
    """CRC-32C of the little-endian float64 bytes (C order) of ``values``, continuing ``crc``."""
    import google_crc32c

    b = np.ascontiguousarray(values, dtype="<f8")
    return int(google_crc32c.extend(crc, memoryview(b).cast("B")))


def chunk_seed(run_id: str, name: str, key: str) -> int:
    """The CRC-32C a format-2 manifest starts a chunk's checksum from: that of the label
    ``slider-chain/<run_id>/<name>/<key>`` (``key``: the chunk key, ``"c/3"``, ``"c/3/0"``), so
    that the same values stored at another run, field or chunk have another checksum."""
    import google_crc32c

    return int(google_crc32c.value(f"slider-chain/{run_id}/{name}/{key}".encode()))


def _manifest_binds(m) -> bool:
    """Whether a (consistent) manifest's checksums are seeded with ``chunk_seed``."""
    return isinstance(m, dict) and int(m.get("version", 1)) >= 2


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


def _empty_manifest(spec: RunSpec, springs_cols: int | None, codec: str | None = "crc32c") -> dict:
    chunks = {name: [] for name in RECORD_FIELDS}
    if spec.record_springs:
        chunks[SPRINGS] = []
    return {"version": MANIFEST_VERSION, "checksum": "crc32c-float64le", "binding": BINDING,
            "chunk_codec": codec, "chunk_rows": spec.chunk, "springs_cols": springs_cols,
            "rows": 0, "count": 0, "chunks": chunks, "state": [None, None]}


def _springs_cols(n_sliders: int, chunk: int) -> int:
    """Springs per store chunk of the spring array (all of them unless a chunk would be large)."""
    return max(1, min(n_sliders - 1, _MAX_CHUNK_BYTES // (8 * chunk)))


def _count_chunks(chunks: dict) -> int:
    n = 0
    for name, lst in chunks.items():
        for e in lst:
            n += len(e) if isinstance(e, list) else 1
    return n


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


def _attrs_run_id(attrs) -> str | None:
    """The run_id recorded in run attributes, if it is the id of the recorded spec."""
    try:
        rid = attrs["run_id"]
        if isinstance(rid, str) and RunSpec.from_dict(attrs["spec"]).run_id == rid:
            return rid
    except Exception:  # noqa: BLE001 - unreadable or invalid: no identity
        pass
    return None


def _identity(directory: Path) -> tuple[str | None, str | None, RunSpec | None]:
    """(attrs_id, backup_id, backup_spec): the run_id recorded in a run directory's zarr.json
    and the one of the copy in its resume_state attributes (each None if absent, unreadable or
    inconsistent with its spec), and that copy's spec."""
    doc = _read_json(directory / "zarr.json")
    attrs_id = _attrs_run_id(doc.get("attributes", {})) if isinstance(doc, dict) else None
    doc = _read_json(directory / STATE / "zarr.json")
    backup_id, backup_spec = None, None
    if isinstance(doc, dict) and isinstance(doc.get("attributes"), dict):
        backup_id = _attrs_run_id(doc["attributes"])
        if backup_id is not None:
            backup_spec = RunSpec.from_dict(doc["attributes"]["spec"])
    return attrs_id, backup_id, backup_spec


def _placement(directory: Path) -> tuple[str, str | None]:
    """Where a run directory belongs by its recorded identity: ("in place", name) if it holds
    the run its name says (or records no identity at all), ("misplaced", run_id) if it holds
    another run, ("ambiguous", None) if its zarr.json and its resume_state name two other runs."""
    attrs_id, backup_id, _ = _identity(directory)
    ids = {i for i in (attrs_id, backup_id) if i is not None}
    if not ids or directory.name in ids:
        return "in place", directory.name
    if len(ids) == 1:
        return "misplaced", ids.pop()
    return "ambiguous", None


#: The form of ``RunSpec.run_id`` (a readable summary, then 12 hex digits of its hash).
_RUN_ID = re.compile(r"2A\S+-[0-9a-f]{12}")


def _has_chunks(directory: Path) -> bool:
    """Whether any array of a run directory has a chunk file (data was written once)."""
    for c in glob.glob(os.path.join(glob.escape(str(directory)), "*", "c")):
        for _root, _dirs, files in os.walk(c):
            if any(not f.endswith(".partial") for f in files):
                return True
    return False


def _has_crc32c_codec(directory: Path, names) -> bool:
    """Whether the metadata of any of the arrays ``names`` of a run lists zarr's crc32c codec."""
    for name in names:
        doc = _read_json(directory / name / "zarr.json")
        if isinstance(doc, dict) and any(isinstance(c, dict) and c.get("name") == "crc32c"
                                         for c in doc.get("codecs", [])):
            return True
    return False


def _unique_path(p: Path) -> Path:
    """``p``, or ``p.1``, ``p.2``, ... : the first of them that does not exist."""
    k, q = 0, p
    while q.exists():
        k += 1
        q = p.with_name(f"{p.name}.{k}")
    return q


_LEGACY_WARNED: set = set()


# ---------------------------------------------------------------------------- one run's check
class _Run:
    """One run of a store, opened for checking and reading (see the module's Integrity section).

    ``damage`` collects problems; ``structural`` is set when the run cannot be continued at all
    (re-create it); ``first_bad_row`` is the first recorded row of the first damaged data chunk;
    ``resume_points`` maps the resume slots that passed their checks to their ``done``.
    ``misplaced`` is the run_id recorded in a directory that holds another run than its name
    says (``ambiguous``: it records two other runs); such a directory is never written to.
    ``pending`` is the repair marker of a run whose rows a repair discarded (see Repair).
    """

    def __init__(self, store: "SweepStore", run_id: str):
        self.store = store
        self.rid = run_id
        self.dir = store.path / RUNS / run_id
        self.damage: list[Damage] = []
        self.structural = False
        self.uninitialised = False
        self.group = None
        self.attrs: dict | None = None
        self.info: RunInfo | None = None
        self.spec: RunSpec | None = None
        self.manifest: dict | None = None
        self.legacy = False
        self.upgrade = False          # a manifest of format 1 (unbound checksums)
        self.misplaced: str | None = None
        self.ambiguous = False
        self.pending: dict | None = None
        self.backup_id: str | None = None
        self.arrays: dict = {}
        self.first_bad_row: int | None = None
        self.resume_points: dict[int, int] = {}
        self.computed: dict = {}      # legacy and format-1 runs: bound checksums of what was read
        self.state_crcs: dict = {}    # ... and of the resume slots

    # -------------------------------------------------------------- helpers
    def _bad(self, fld, chunk, what, rows=None, structural=False, row0=None):
        self.damage.append(Damage(self.rid, fld, chunk, what, rows))
        if structural:
            self.structural = True
        if row0 is not None:
            self.first_bad_row = row0 if self.first_bad_row is None else min(self.first_bad_row, row0)

    @property
    def ok(self) -> bool:
        return not self.damage

    @property
    def recorded(self) -> int:
        return self.info.recorded if self.info is not None else 0

    @property
    def bound(self) -> bool:
        """Whether the manifest's checksums are bound to (run, field, chunk)."""
        return _manifest_binds(self.manifest)

    @property
    def collect(self) -> bool:
        """Whether reading collects bound checksums (to seal a legacy run or upgrade a manifest)."""
        return self.legacy or self.upgrade

    def _seed(self, name, key) -> int:
        """The seed of a chunk's checksum in this run's manifest (0: format 1)."""
        return chunk_seed(self.rid, name, key) if self.bound else 0

    @property
    def was_complete(self) -> bool:
        """Whether the run was complete before its damage (True when that cannot be known)."""
        if self.pending is not None:
            return True
        if self.info is not None:
            return self.info.complete or (self.attrs or {}).get("complete") is True
        if isinstance(self.attrs, dict) and isinstance(self.attrs.get("complete"), bool):
            return self.attrs["complete"]
        return True

    def field_names(self, springs: bool = True) -> list[str]:
        names = list(RECORD_FIELDS)
        if springs and self.spec is not None and self.spec.record_springs:
            names.append(SPRINGS)
        return names

    # -------------------------------------------------------------- attributes
    def open(self) -> "_Run":
        meta = self.dir / "zarr.json"
        others = [p for p in self.dir.iterdir() if not p.name.endswith(".partial")] \
            if self.dir.is_dir() else []
        if not others:    # killed while creating the group: nothing was committed
            self.uninitialised = True
            return self
        # identity: the run_id the directory records, never its name
        attrs_id, self.backup_id, backup_spec = _identity(self.dir)
        ids = {i for i in (attrs_id, self.backup_id) if i is not None}
        if ids and self.rid not in ids:
            self._misplaced_or_ambiguous(attrs_id, self.backup_id)
            return self
        own_backup = backup_spec if self.backup_id == self.rid else None
        if not meta.is_file():   # arrays without their group's metadata: the zarr.json was lost
            self._bad("zarr.json", None, "missing (the run's attributes are lost)", structural=True)
            self.spec = own_backup
            return self
        try:
            self.group = self.store._root[RUNS][self.rid]
            self.attrs = dict(self.group.attrs)
        except Exception as e:  # noqa: BLE001 - any parse error of a damaged file
            self._bad("zarr.json", None, f"unreadable ({_short(e)})", structural=True)
            self.spec = own_backup
            return self
        if attrs_id is not None and attrs_id != self.rid:   # the resume_state names this run
            self._bad("zarr.json", None, f"holds the attributes of run {attrs_id} (copied from "
                      "another run), not those of this directory's arrays", structural=True)
            self.spec = own_backup
            return self
        if self.backup_id is not None and self.backup_id != self.rid:
            self._bad(STATE, None, f"its attributes name run {self.backup_id} (the array was "
                      "copied from another run)", structural=True)
        if "done" not in self.attrs:
            if not self.damage and not _has_chunks(self.dir):
                self.uninitialised = True   # killed between creating the group and done = 0
                return self
            if not self.damage:
                self._bad("zarr.json", None, "commit record (done, state_slot) missing although "
                          "data was written", structural=True)
            self.spec = RunSpec.from_dict(self.attrs["spec"]) if attrs_id == self.rid else own_backup
            return self
        try:
            self.info = _info_from_attrs(self.attrs)
        except Exception as e:  # noqa: BLE001
            self._bad("zarr.json", None, f"invalid run record ({_short(e)})", structural=True)
            self.spec = own_backup
            return self
        self.spec = self.info.spec
        if self.rid != self.info.run_id:   # (covered by the identity check above)
            self._bad("zarr.json", None, f"belongs to run {self.info.run_id}, not to its directory",
                      structural=True)
            return self
        if self.structural:
            return self
        pend = self.attrs.get(PENDING)
        if isinstance(pend, dict) and not self.info.complete:
            self.pending = pend
        m = self.attrs.get(MANIFEST)
        if m is None:
            # Decision: a run is legacy (written before checksums) only if nothing says it was
            # written with them: neither its arrays' codecs nor the identity copy in its
            # resume_state attributes, which only manifest-writing code records.
            if self.backup_id is not None or _has_crc32c_codec(self.dir, self.field_names() + [STATE]):
                self._bad("manifest", None, "missing, although the run was written with checksums "
                          "(its arrays carry crc32c codecs or its resume_state records its "
                          "identity): the manifest was removed, nothing in the run can be verified",
                          structural=True)
                return self
            self.legacy = True
        else:
            self._check_manifest(m)
            if self.structural:
                return self
        if self.attrs.get("complete") is True and not self.info.complete and self.pending is None:
            self._bad("zarr.json", None, f"marked complete, but only {self.info.done} of its "
                      f"{self.info.total} half-cycles are committed")
        return self

    def _misplaced_or_ambiguous(self, attrs_id, backup_id) -> None:
        runs = self.store.path / RUNS
        if attrs_id is not None and backup_id is not None and attrs_id != backup_id:
            self.ambiguous = True
            self._bad("directory", None, f"its zarr.json records run {attrs_id}, its resume_state "
                      f"run {backup_id}, neither of them {self.rid}: '--repair' moves it to "
                      f"{QUARANTINE}/")
            return
        rid = attrs_id if attrs_id is not None else backup_id
        self.misplaced = rid
        if (runs / rid).is_dir() and _placement(runs / rid) == ("in place", rid):
            todo = f"a duplicate of runs/{rid}: '--repair' moves it to {QUARANTINE}/ (runs/{rid} " \
                   "is kept as it is)"
        else:
            todo = f"a renamed or swapped run directory: '--repair' moves it back to runs/{rid}"
        self._bad("directory", None, f"holds run {rid} (its recorded run_id), not {self.rid}: {todo}")

    def _check_manifest(self, m) -> None:
        spec, info = self.spec, self.info
        try:
            if not isinstance(m, dict) or int(m.get("version", 0)) > MANIFEST_VERSION:
                raise ValueError("unknown manifest format")
            if int(m.get("version", 0)) >= 2 and m.get("binding") != BINDING:
                raise ValueError(f"unknown checksum binding {m.get('binding')!r}")
            if m["chunk_rows"] != spec.chunk:
                raise ValueError(f"chunk_rows {m['chunk_rows']} != the spec's chunk {spec.chunk}")
            if m["rows"] != info.recorded:
                raise ValueError(f"rows {m['rows']} != {info.recorded} committed")
            need = math.ceil(info.recorded / spec.chunk)
            names = self.field_names()
            if sorted(m["chunks"]) != sorted(names):
                raise ValueError("wrong set of arrays")
            for name in names:
                if len(m["chunks"][name]) != need:
                    raise ValueError(f"{len(m['chunks'][name])} chunk(s) of {name} listed, "
                                     f"{need} committed")
            if m["count"] != _count_chunks(m["chunks"]):
                raise ValueError("count differs from the chunks listed")
            st = m["state"]
            if len(st) != 2:
                raise ValueError("state must list two slots")
            if info.state_slot >= 0:
                cur = st[info.state_slot]
                if not cur or int(cur["done"]) != info.done:
                    raise ValueError(f"resume slot {info.state_slot} is not the one of done={info.done}")
        except (KeyError, TypeError, ValueError) as e:
            self._bad("manifest", None, f"inconsistent with the commit record ({_short(e)})",
                      structural=True)
            return
        self.manifest = m
        self.upgrade = not _manifest_binds(m)

    # -------------------------------------------------------------- arrays
    def open_arrays(self, names=None) -> None:
        """Open the arrays (metadata checks); names: the fields to open (default all + state)."""
        if self.group is None or self.info is None:
            return
        spec = self.spec
        N = spec.params.n_sliders
        names = (self.field_names() + [STATE]) if names is None else names
        for name in names:
            if name in self.arrays:
                continue
            if not (self.dir / name / "zarr.json").is_file():
                what = "array missing (its directory was deleted)" if not (self.dir / name).exists() \
                    else "array metadata (zarr.json) missing"
                self._bad(name, None, what, structural=True)
                continue
            try:
                arr = self.group[name]
                shape, chunks, dtype = tuple(arr.shape), tuple(arr.chunks), arr.dtype
                codecs = [c.to_dict().get("name") for c in arr.metadata.codecs]
            except Exception as e:  # noqa: BLE001
                self._bad(name, None, f"array metadata unreadable ({_short(e)})", structural=True)
                continue
            if name == STATE:
                ok = shape == (2, N + 2) and chunks == (1, N + 2)
            elif name == SPRINGS:
                ok = (len(shape) == 2 and shape[0] >= spec.half_cycles and shape[1] == N - 1
                      and chunks[0] == spec.chunk)
            else:
                ok = len(shape) == 1 and shape[0] >= spec.half_cycles and chunks == (spec.chunk,)
            if not ok or dtype != np.float64:
                self._bad(name, None, f"array of shape {shape}, chunks {chunks}, dtype {dtype} does "
                          "not match the run's spec", structural=True)
                continue
            if self.manifest is not None and self.manifest.get("chunk_codec") == "crc32c" \
                    and "crc32c" not in codecs:
                self._bad(name, None, "array metadata lost its crc32c codec", structural=True)
                continue
            if name == SPRINGS and self.manifest is not None \
                    and self.manifest.get("springs_cols") not in (None, chunks[1]):
                self._bad(name, None, "column chunking differs from the manifest's", structural=True)
                continue
            self.arrays[name] = arr

    def _key(self, name, coords) -> str:
        return self.arrays[name].metadata.encode_chunk_key(tuple(coords))

    def _blocks(self, name):
        """Column blocks of an array (1 for the 1-D record arrays)."""
        arr = self.arrays[name]
        if arr.ndim == 1:
            return [None]
        cols = arr.chunks[1]
        return [(j, j * cols, min((j + 1) * cols, arr.shape[1])) for j in range(math.ceil(arr.shape[1] / cols))]

    def check_presence(self, names=None, upto: int | None = None) -> set:
        """Every committed chunk of ``names`` (rows < upto, default all committed) is a file;
        returns the set of (name, k) found missing."""
        missing = set()
        if self.info is None:
            return missing
        C = self.spec.chunk
        upto = self.recorded if upto is None else upto
        for name in (self.field_names() if names is None else names):
            if name not in self.arrays:
                continue
            for k in range(math.ceil(upto / C)):
                for b in self._blocks(name):
                    coords = (k,) if b is None else (k, b[0])
                    key = self._key(name, coords)
                    if not (self.dir / name / key).is_file():
                        rows = (k * C, min((k + 1) * C, self.recorded) - 1)
                        self._bad(name, key, "missing", rows, row0=k * C)
                        missing.add((name, k))
        return missing

    def read_field(self, name, upto: int | None = None, missing=frozenset()):
        """Rows [0, upto) of an array (upto: a multiple of the chunk or the committed rows),
        each chunk checked; returns the array, or None if anything in it is damaged."""
        arr = self.arrays.get(name)
        if arr is None:
            return None
        C = self.spec.chunk
        rec = self.recorded
        upto = rec if upto is None else upto
        nk = math.ceil(upto / C)
        width = 1 if arr.ndim == 1 else arr.shape[1]
        out = np.empty((upto,) if arr.ndim == 1 else (upto, width))
        per_block = max(1, _VERIFY_BLOCK_VALUES // (C * width))
        good = True
        listed = self.manifest["chunks"][name] if self.manifest is not None else None
        if self.collect:
            self.computed.setdefault(name, [])
        for k0 in range(0, nk, per_block):
            k1 = min(nk, k0 + per_block)
            lo, hi = k0 * C, min(k1 * C, upto)
            try:
                out[lo:hi] = arr[lo:hi]
                unreadable = {}
            except Exception:  # noqa: BLE001 - locate the damaged chunk(s) one by one
                unreadable = {}
                for k in range(k0, k1):
                    a, b = k * C, min((k + 1) * C, upto)
                    try:
                        out[a:b] = arr[a:b]
                    except Exception as e:  # noqa: BLE001
                        unreadable[k] = e
            for k in range(k0, k1):
                a, b = k * C, min((k + 1) * C, rec)
                rows = (a, b - 1)
                if (name, k) in missing:
                    good = False
                    continue
                if k in unreadable:
                    e = unreadable[k]
                    what = ("checksum mismatch (the chunk's bytes changed: a flipped bit or a "
                            "truncated file)" if "checksum" in str(e).lower()
                            else f"unreadable ({_short(e)})")
                    key = self._key(name, (k,) if arr.ndim == 1 else (k, 0))
                    self._bad(name, key, what, rows, row0=a)
                    good = False
                    continue
                crcs = []
                for blk in self._blocks(name):
                    vals = out[a:b] if blk is None else out[a:b, blk[1]:blk[2]]
                    key = self._key(name, (k,) if blk is None else (k, blk[0]))
                    c = crc32c(vals, self._seed(name, key))
                    if self.collect:
                        crcs.append(c if self.bound else crc32c(vals, chunk_seed(self.rid, name, key)))
                    if listed is not None:
                        want = listed[k] if blk is None else listed[k][blk[0]]
                        if c != want:
                            self._bad(name, key, "content differs from the manifest's checksum "
                                      "(a chunk replaced, moved, copied from elsewhere or "
                                      "rewritten)", rows, row0=a)
                            good = False
                    elif not np.all(np.isfinite(vals)):
                        self._bad(name, key, "non-finite values in committed rows (a lost or "
                                  "damaged chunk)", rows, row0=a)
                        good = False
                if self.collect:
                    self.computed[name].append(crcs[0] if arr.ndim == 1 else crcs)
        return out if good else None

    def read_slot(self, slot: int):
        """(vector, problem): the resume slot's state if it passes its checksum and validate_state."""
        from ..chain import ChainState, validate_state

        arr = self.arrays.get(STATE)
        if arr is None:
            return None, "the resume_state array is unusable"
        try:
            v = np.asarray(arr[slot], dtype=np.float64)
        except Exception as e:  # noqa: BLE001
            what = "checksum mismatch" if "checksum" in str(e).lower() else f"unreadable ({_short(e)})"
            return None, what
        key = self._key(STATE, (slot, 0))
        c = crc32c(v, self._seed(STATE, key))
        self.state_crcs[slot] = c if self.bound else crc32c(v, chunk_seed(self.rid, STATE, key))
        if self.manifest is not None:
            entry = self.manifest["state"][slot]
            if not entry:
                return None, "not listed in the manifest"
            if c != int(entry["crc"]):
                return None, "content differs from the manifest's checksum (the state was altered)"
        try:
            validate_state(ChainState(v[:-2].copy(), float(v[-2]), float(v[-1])), self.spec.params,
                           name="resume state")
        except ValueError as e:
            return None, f"refused by validate_state ({e})"
        return v, None

    def check_slots(self) -> None:
        """The current slot must pass (else damage); the other one is a fallback if it passes."""
        info = self.info
        if info is None or info.state_slot < 0 or STATE not in self.arrays:
            return
        cur = info.state_slot
        _, problem = self.read_slot(cur)
        if problem is None:
            self.resume_points[cur] = info.done
        else:
            key = self._key(STATE, (cur, 0))
            self._bad(STATE, key, f"slot {cur} (after {info.done} half-cycles): {problem}")
        other = 1 - cur
        if self.manifest is not None and self.manifest["state"][other]:
            done_o = int(self.manifest["state"][other]["done"])
            if done_o < info.done:
                _, p = self.read_slot(other)
                if p is None:
                    self.resume_points[other] = done_o

    def check(self, level: str = "full") -> "_Run":
        """``"structure"``: metadata and chunk presence; ``"full"``: also every chunk's content
        and the resume slots."""
        self.open()
        if self.uninitialised or self.structural or self.info is None \
                or self.misplaced is not None or self.ambiguous:
            return self
        if level == "structure":
            # cheap: no array is opened; chunk files by their default keys
            C = self.spec.chunk
            for name in self.field_names() + [STATE]:
                if not (self.dir / name / "zarr.json").is_file():
                    what = "array missing (its directory was deleted)" if not (self.dir / name).exists() \
                        else "array metadata (zarr.json) missing"
                    self._bad(name, None, what, structural=True)
            if self.structural:
                return self
            N = self.spec.params.n_sliders
            cols = (self.manifest or {}).get("springs_cols") or _springs_cols(N, C)
            keys = {name: [] for name in self.field_names()}
            for k in range(math.ceil(self.recorded / C)):
                for name in RECORD_FIELDS:
                    keys[name].append((k, f"c/{k}"))
                if SPRINGS in keys:
                    keys[SPRINGS] += [(k, f"c/{k}/{j}") for j in range(math.ceil((N - 1) / cols))]
            for name, lst in keys.items():
                for k, key in lst:
                    if not (self.dir / name / key).is_file():
                        rows = (k * C, min((k + 1) * C, self.recorded) - 1)
                        self._bad(name, key, "missing", rows, row0=k * C)
            slot = self.info.state_slot
            if slot >= 0 and not (self.dir / STATE / f"c/{slot}/0").is_file():
                self._bad(STATE, f"c/{slot}/0", f"slot {slot} (after {self.info.done} "
                          "half-cycles): missing")
            return self
        self.open_arrays()
        if self.structural:
            return self
        if self.legacy:
            _warn_legacy(self.store.path)
        missing = self.check_presence()
        for name in self.field_names():
            self.read_field(name, missing=missing)
        self.check_slots()
        return self


def _warn_legacy(path) -> None:
    key = os.path.realpath(str(path))
    if key in _LEGACY_WARNED:
        return
    _LEGACY_WARNED.add(key)
    warnings.warn(
        f"store {str(path)!r} has runs written before checksums (no manifest): checked for missing, "
        "unreadable and non-finite chunks and for a resume state at rest only, so a changed value "
        f"cannot be detected in them; the next writer (a resumed sweep, or 'slider-chain sweep --repair "
        f"{path}') seals them (adds manifests)",
        StoreWarning, stacklevel=3)


# ---------------------------------------------------------------------------- the store
class SweepStore:
    """A sweep store at ``path``: ``mode="r"`` to read, ``"a"`` to create/write (exclusive).

    Use as a context manager, or call ``close()`` to release the writer's lock.
    """

    def __init__(self, path, mode: str = "r"):
        if mode not in ("r", "a"):
            raise ValueError(f"mode must be 'r' or 'a', got {mode!r}")
        zarr = _zarr()
        self.path = Path(path)
        self.mode = mode
        self._lock_fd = None
        if mode == "r":
            if not (self.path / "zarr.json").is_file():
                raise StoreError(f"no sweep store at {str(self.path)!r}")
            self._root = self._open_root(zarr, "r")
            self._check_format()
            return
        if self.path.exists() and not self.path.is_dir():
            raise StoreError(f"store path {str(self.path)!r} exists and is not a directory")
        if (self.path.is_dir() and not (self.path / "zarr.json").is_file()
                and any(not f.name.endswith(".partial") for f in self.path.iterdir())):
            raise StoreError(f"{str(self.path)!r} is a non-empty directory that is not a sweep "
                             "store; give a new or empty path")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            check_writable_dir(self.path)
        except OSError as e:
            raise StoreError(f"cannot write the store {str(self.path)!r}: "
                             f"{e.strerror or _short(e)}") from None
        self._lock()
        try:
            _remove_partials(self.path)
            if not (self.path / "zarr.json").is_file():
                zarr.open_group(str(self.path), mode="a", attributes={
                    "slider_chain_store": {"format": FORMAT, "version": FORMAT_VERSION}})
            self._root = self._open_root(zarr, "a")
            version = self._check_format()
            if version < FORMAT_VERSION:  # see "Store formats"
                self._root.update_attributes(
                    {"slider_chain_store": {"format": FORMAT, "version": FORMAT_VERSION}})
            if RUNS not in self._root:
                self._root.create_group(RUNS)
            _remove_partials(self.path / RUNS)
        except BaseException:
            self.close()
            raise

    def _open_root(self, zarr, mode):
        try:
            return zarr.open_group(str(self.path), mode=mode)
        except Exception as e:  # not a zarr group at all
            raise StoreError(f"{str(self.path)!r} is not a sweep store (its zarr.json: {_short(e)})") from None

    def _check_format(self) -> int:
        fmt = dict(self._root.attrs).get("slider_chain_store")
        if not isinstance(fmt, dict) or fmt.get("format") != FORMAT:
            raise StoreError(f"{str(self.path)!r} is a zarr store but not a slider-chain sweep store")
        try:
            version = int(fmt.get("version", 0))
        except (TypeError, ValueError):
            raise StoreError(f"{str(self.path)!r}: unreadable store format version "
                             f"{fmt.get('version')!r}") from None
        if version > FORMAT_VERSION:
            raise StoreError(f"{str(self.path)!r} has store format version {fmt.get('version')}, "
                             f"newer than this code's {FORMAT_VERSION}; upgrade slider-chain")
        return version

    def _lock(self):
        import fcntl

        fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreError(f"store {str(self.path)!r} is being written by another process "
                             "(another sweep on the same store is running); wait for it to "
                             "finish or use another store") from None
        self._lock_fd = fd

    def close(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ reading
    def run_ids(self) -> list[str]:
        """Every run directory of the store (whether or not its metadata is readable)."""
        d = self.path / RUNS
        if not d.is_dir():
            return []
        return sorted(p.name for p in d.iterdir() if p.is_dir())

    def _run(self, run_id: str) -> _Run:
        """The run, its attributes checked (IntegrityError if unreadable; StoreError if absent)."""
        if not isinstance(run_id, str) or not run_id or "/" in run_id or run_id.startswith(".") \
                or not (self.path / RUNS / run_id).is_dir():
            raise StoreError(f"no run {run_id!r} in the store {str(self.path)!r}")
        r = _Run(self, run_id).open()
        if r.uninitialised:
            raise StoreError(f"no run {run_id!r} in the store {str(self.path)!r}")
        if r.damage:
            raise IntegrityError(self.path, r.damage)
        return r

    def info(self, run_id: str) -> RunInfo:
        return self._run(run_id).info

    def runs(self) -> list[RunInfo]:
        """Every initialised run of the store, sorted by chain parameters, then 2A, then seed.

        Checks every run's structure (readable metadata, every committed chunk present); raises
        ``IntegrityError`` on the first damaged run."""
        out = []
        for rid in self.run_ids():
            r = _Run(self, rid).check("structure")
            if r.uninitialised:
                continue
            if r.damage:
                raise IntegrityError(self.path, r.damage)
            out.append(r.info)
        return _sorted_infos(out)

    def verify(self, run_ids=None, level: str = "full") -> list["RunCheck"]:
        """Check every run (or ``run_ids``): ``level="full"`` its metadata, every committed
        chunk's presence, codec checksum and manifest checksum, and its resume state;
        ``"structure"`` only the metadata and the presence of the committed chunks (no data
        read: what ``sweep --list`` shows). Never raises for damage: returns one ``RunCheck``
        per run (uninitialised runs left out)."""
        if level not in ("full", "structure"):
            raise ValueError(f"level must be 'full' or 'structure', got {level!r}")
        out = []
        for rid in (self.run_ids() if run_ids is None else run_ids):
            r = _Run(self, rid).check(level)
            if not r.uninitialised:
                out.append(RunCheck.of(r))
        # the order of runs(): chain parameters, 2A, seed; runs without readable metadata last
        order = {i.run_id: k for k, i in enumerate(_sorted_infos([c.info for c in out if c.info]))}
        return sorted(out, key=lambda c: (c.info is None, order.get(c.run_id, 0), c.run_id))

    def load(self, run_id: str, require_complete: bool = False, springs: bool = True,
             half_cycles: int | None = None) -> HalfCycleRecords:
        """The committed records of a run (all of them once it is complete); ``springs=False``
        skips reading the spring lengths (an empty [0, 1] array, as for runs without them);
        ``half_cycles`` reads at most that many (the first ones: a prefix of a longer run).
        Every chunk read is checked; ``IntegrityError`` names the first damaged one.
        ``half_cycles`` must be None or an integer >= 1 (``ValueError`` otherwise)."""
        if half_cycles is not None and (isinstance(half_cycles, (bool, np.bool_))
                                        or not isinstance(half_cycles, (int, np.integer))
                                        or half_cycles < 1):
            raise ValueError(f"half_cycles must be None or an integer >= 1, got {half_cycles!r}")
        r = self._run(run_id)
        info = r.info
        want = info.spec.half_cycles if half_cycles is None else int(half_cycles)
        if require_complete and info.recorded < want:
            raise StoreError(f"run {run_id!r} is not complete ({info.recorded}/{want} recorded "
                             f"half-cycles committed)")
        n = min(info.recorded, want)
        C = info.spec.chunk
        upto = min(info.recorded, math.ceil(n / C) * C)
        with_springs = info.spec.record_springs and springs
        names = list(RECORD_FIELDS) + ([SPRINGS] if with_springs else [])
        if r.legacy:
            _warn_legacy(self.path)
        r.open_arrays(names)
        if r.damage:
            raise IntegrityError(self.path, r.damage)
        data = np.empty((n, R_SIZE))
        spr = np.zeros((0, 1))
        if n:
            missing = r.check_presence(names, upto)
            cols = {}
            for name in names:
                cols[name] = r.read_field(name, upto, missing)
            if r.damage:
                raise IntegrityError(self.path, r.damage)
            for k, name in enumerate(RECORD_FIELDS):
                data[:, k] = cols[name][:n]
            if with_springs:
                spr = np.array(cols[SPRINGS][:n])
        elif with_springs:
            spr = np.zeros((0, info.spec.params.n_sliders - 1))
        meta = {"two_amp": info.spec.two_amp, "seed": info.spec.seed, "warmup": info.spec.warmup,
                "half_cycles": n, "start_theta": 0.0, "run_id": run_id,
                "complete": info.complete, "stored_half_cycles": info.spec.half_cycles,
                "store": str(self.path)}
        return HalfCycleRecords(data, spr, info.spec.params, meta)

    def load_state(self, run_id: str):
        """The ``ChainState`` after the last committed half-cycle (None if nothing committed),
        checked (checksum, at rest)."""
        from ..chain import ChainState

        r = self._run(run_id)
        if r.info.state_slot < 0:
            return None
        r.open_arrays([STATE])
        if r.damage:
            raise IntegrityError(self.path, r.damage)
        v, problem = r.read_slot(r.info.state_slot)
        if problem is not None:
            key = r._key(STATE, (r.info.state_slot, 0))
            raise IntegrityError(self.path, [Damage(run_id, STATE, key, f"slot {r.info.state_slot} "
                                                    f"(after {r.info.done} half-cycles): {problem}")])
        return ChainState(v[:-2].copy(), float(v[-2]), float(v[-1]))

    # ------------------------------------------------------------------ writing
    def _require_writer(self):
        if self.mode != "a" or self._lock_fd is None:
            raise StoreError("the store is open read-only (or closed); open it with mode='a'")

    def prepare(self, spec: RunSpec) -> "RunWriter":
        """Create the run's group (or open the stored one, extending it if ``spec`` asks for
        more half-cycles) and return its writer. The stored ``chunk`` and ``record_springs``
        win over ``spec``'s, except that springs cannot be added to a run stored without them.

        A stored run is checked in full first; if anything committed is damaged it is rewound to
        its last verified resume point or re-created (a ``StoreWarning`` says which), and a
        legacy run is sealed (see the module's Integrity section). A run directory that holds
        another run (copied, renamed or swapped directories) raises ``IntegrityError``: only
        ``repair`` moves run directories."""
        self._require_writer()
        rid = spec.run_id
        d = self.path / RUNS / rid
        if not d.is_dir():
            return self._create(spec)
        _remove_partials(d, deep=True)
        r = _Run(self, rid).check("full")
        if r.uninitialised:
            return self._create(spec)
        if r.misplaced is not None or r.ambiguous:
            raise IntegrityError(self.path, r.damage)
        if r.info is not None:
            stored = r.info.spec
            if stored.identity() != spec.identity():  # a hash collision or a hand-edited store
                raise StoreError(f"run {rid!r} in the store has a different specification")
            if spec.record_springs and not stored.record_springs:
                raise StoreError(f"run {rid} ({spec.describe()}) is stored without spring lengths; "
                                 "rerun with --no-springs (record_springs=False) or use another store")
        if r.damage or r.legacy or r.upgrade:
            r = self._fix(r, fallback_spec=spec)
        self._ensure_backup(r)
        stored = r.info.spec
        g = r.group
        target = max(stored.half_cycles, spec.half_cycles)  # a stored run never shrinks
        self._resize(g, stored, target)  # also repairs an interrupted extension
        if target != stored.half_cycles:
            stored = stored.replace(half_cycles=target)
            g[STATE].update_attributes({"run_id": rid, "spec": stored.to_dict()})
            g.update_attributes({"spec": stored.to_dict(),
                                 "complete": r.info.done >= stored.total})
        attrs = dict(g.attrs)
        return RunWriter(self, g, _info_from_attrs(attrs), attrs[MANIFEST],
                         pending=isinstance(attrs.get(PENDING), dict))

    def repair(self) -> list["RepairAction"]:
        """Put every run directory where its recorded identity says (``_relocate``), then check
        every run in full and fix what is damaged (rewind to the last verified resume point, or
        re-create in place); seal legacy runs and upgrade format-1 manifests. Returns what was
        done per directory. Recomputing is the caller's: ``sweep --repair`` runs every action
        with ``recompute`` (the runs marked repair-pending, including those of an earlier,
        interrupted repair) to completion again. Every step is atomic and repeating the call
        after a kill at any moment finishes the work (see the module's Repair section)."""
        self._require_writer()
        actions = self._relocate()
        for rid in self.run_ids():
            _remove_partials(self.path / RUNS / rid, deep=True)
            r = _Run(self, rid).check("full")
            if r.uninitialised:
                continue
            if r.misplaced is not None or r.ambiguous:   # only if a move failed just now
                actions.append(RepairAction(rid, list(r.damage), None, "left in place (it holds "
                                            "another run); move it out of runs/ by hand", None,
                                            False, ok=False))
                continue
            if r.ok and not r.legacy and not r.upgrade:
                self._ensure_backup(r)
                if r.pending is not None:
                    actions.append(RepairAction(
                        rid, [], r.spec, f"repair pending (an earlier repair was interrupted at "
                        f"{r.info.done} of {r.info.total} half-cycles): recomputing it to completion",
                        r.info.done, True))
                continue
            damage = list(r.damage)
            if r.spec is None:
                actions.append(RepairAction(rid, damage, None, "cannot be repaired: its spec is "
                                            "lost with its zarr.json (a run written before "
                                            "manifests); rerun the sweep command that made it to "
                                            "recompute it", None, False, ok=False))
                continue
            fixed = self._fix(r, fallback_spec=r.spec, warn=False)
            self._ensure_backup(fixed)
            if fixed.info is None or not fixed.ok:
                actions.append(RepairAction(rid, damage, None, "could not be repaired: "
                                            + "; ".join(d.describe() for d in fixed.damage[:2]),
                                            None, False, ok=False))
                continue
            if not damage:
                what = ("no manifest: sealed (manifest added to a run written before checksums)"
                        if r.legacy else "manifest of format 1: checksums bound to run, field "
                        "and chunk (manifest format 2)")
            elif fixed.info.done == 0:
                what = "re-created: recomputed from its start"
            else:
                what = f"rewound to its verified resume point after {fixed.info.done} half-cycles"
            if damage and fixed.pending is None:
                what += " (it was not complete: its sweep continues it)"
            actions.append(RepairAction(rid, damage, fixed.info.spec, what, fixed.info.done,
                                        fixed.pending is not None))
        return actions

    def quarantined(self) -> list[tuple[str, str | None]]:
        """(name, recorded run_id or None) of every directory ``repair`` moved to quarantine/."""
        q = self.path / QUARANTINE
        if not q.is_dir():
            return []
        out = []
        for p in sorted(q.iterdir()):
            if p.is_dir():
                a, b, _ = _identity(p)
                out.append((p.name, a or b))
        return out

    def _relocate(self) -> list["RepairAction"]:
        """Move every run directory that holds another run than its name says to the name of
        its recorded run_id, or to quarantine/ when that name holds that run already (a
        duplicate) or its identity is ambiguous. The run in place is never touched.

        Two passes of atomic renames: first every such directory is renamed to ``STAGING +
        name`` (a name no run has), which frees the names of swapped directories; then each
        staged one is renamed to its run's name, if free, or into quarantine/. A kill between
        renames leaves directories that are still misplaced (or staged): the next call finishes.

        Decision: when several staged directories hold the same run, the one with the most
        committed half-cycles goes in place (ties: one named like a run, i.e. renamed or
        swapped, before a copy with a suffix such as ``.bak``); the others go to quarantine/."""
        runs = self.path / RUNS
        for name in self.run_ids():
            if not name.startswith(STAGING) and _placement(runs / name)[0] != "in place":
                os.rename(runs / name, _unique_path(runs / (STAGING + name)))

        def rank(name):
            done = (_read_json(runs / name / "zarr.json") or {}).get("attributes", {}).get("done")
            named_like_a_run = _RUN_ID.fullmatch(name[len(STAGING):]) is not None
            return (-done if isinstance(done, int) else 1, not named_like_a_run, name)

        actions = []
        for name in sorted((n for n in self.run_ids() if n.startswith(STAGING)), key=rank):
            src, orig = runs / name, name[len(STAGING):]
            kind, rid = _placement(src)
            if kind == "misplaced" and not (runs / rid).exists():
                os.rename(src, runs / rid)
                actions.append(RepairAction(orig, [Damage(orig, "directory", None, f"holds run {rid}")],
                                            None, f"moved to runs/{rid} (its recorded run_id)",
                                            None, False))
                continue
            (self.path / QUARANTINE).mkdir(exist_ok=True)
            dest = _unique_path(self.path / QUARANTINE / orig)
            os.rename(src, dest)
            if kind == "misplaced":
                why = (f"holds run {rid}, and runs/{rid} holds that run already: a duplicate; "
                       f"runs/{rid} is kept as it is")
            elif kind == "ambiguous":
                why = "its zarr.json and its resume_state record two other runs"
            else:
                why = "its recorded identity is unreadable"
            actions.append(RepairAction(orig, [Damage(orig, "directory", None, why)], None,
                                        f"moved to {QUARANTINE}/{dest.name}; check it and delete it",
                                        None, False))
        return actions

    def _fix(self, r: _Run, fallback_spec: RunSpec, warn: bool = True) -> _Run:
        """Rewind or re-create a damaged run; seal a sound legacy run or upgrade a sound format-1
        manifest. Returns the run reopened. A run that was complete gets the repair marker
        (``PENDING``) in the same write that discards its rows."""
        rid = r.rid
        if r.misplaced is not None or r.ambiguous:   # never write over another run
            raise IntegrityError(self.path, r.damage)
        if r.ok and (r.legacy or r.upgrade):
            self._seal(r)
            return _Run(self, rid).open()
        spec = r.spec if r.spec is not None else fallback_spec
        if spec.run_id != rid:
            raise StoreError(f"store {str(self.path)!r}: refusing to write run {spec.run_id} into "
                             f"the directory of run {rid}")
        if r.info is not None:
            spec = spec.replace(half_cycles=max(spec.half_cycles, r.info.spec.half_cycles))
        pending = None
        if r.was_complete:
            before = (r.pending or {}).get("done")
            if before is None:
                before = r.info.done if r.info is not None else spec.total
            pending = {"done": int(before), "why": "; ".join(d.describe() for d in r.damage[:2])}
        point = None
        if not r.structural and not r.legacy:
            bad = r.first_bad_row if r.first_bad_row is not None else math.inf
            cands = [(done_s, s) for s, done_s in r.resume_points.items()
                     if _recorded(r.spec, done_s) <= bad]
            if cands:
                point = max(cands)
        if point is None:
            action = "re-creating the run: it is recomputed from its start"
        else:
            action = f"recomputing from its verified resume state after {point[0]} half-cycles"
        if warn:
            head = "; ".join(d.describe() for d in r.damage[:3])
            more = f" (and {len(r.damage) - 3} more)" if len(r.damage) > 3 else ""
            warnings.warn(f"store {str(self.path)!r}, run {rid}: {head}{more}; {action}",
                          StoreWarning, stacklevel=3)
        if point is None:
            self._reset(r, spec, pending)
        else:
            self._rewind(r, *point, pending=pending)
        return _Run(self, rid).open()

    def _rewind(self, r: _Run, done: int, slot: int, pending: dict | None = None) -> None:
        """Move the commit point back to ``done`` (resume slot ``slot``), in one attribute write
        (with the repair marker ``pending``, if given)."""
        spec, C = r.spec, r.spec.chunk
        rows = _recorded(spec, done)
        nk = math.ceil(rows / C)
        m = copy.deepcopy(r.manifest)
        for name in r.field_names():
            lst = m["chunks"][name][:nk]
            if rows % C:   # the last chunk is only partly committed now: checksum its prefix
                a = (nk - 1) * C
                vals = np.asarray(r.arrays[name][a:rows])
                if vals.ndim == 1:
                    lst[-1] = crc32c(vals, r._seed(name, r._key(name, (nk - 1,))))
                else:
                    lst[-1] = [crc32c(vals[:, b[1]:b[2]], r._seed(name, r._key(name, (nk - 1, b[0]))))
                               for b in r._blocks(name)]
            m["chunks"][name] = lst
        m["rows"] = rows
        m["count"] = _count_chunks(m["chunks"])
        m["state"] = [m["state"][s] if s == slot else None for s in (0, 1)]
        upd = {"done": done, "state_slot": slot, "complete": False, MANIFEST: m}
        if pending is not None:
            upd[PENDING] = pending
        r.group.update_attributes(upd)

    def _seal(self, r: _Run) -> None:
        """Write the manifest of a legacy run, or the format-2 manifest of a run with a format-1
        one, from the bound checksums of its (checked) content; the resume slots that passed
        their checks are listed, the others not (they are fallbacks only)."""
        cols = r.arrays[SPRINGS].chunks[1] if SPRINGS in r.arrays else None
        codec = r.manifest.get("chunk_codec") if r.manifest is not None else None
        m = _empty_manifest(r.spec, cols, codec=codec)
        for name in r.field_names():
            m["chunks"][name] = list(r.computed.get(name, []))
        m["rows"] = r.recorded
        m["count"] = _count_chunks(m["chunks"])
        for slot, done_s in r.resume_points.items():
            m["state"][slot] = {"done": done_s, "crc": r.state_crcs[slot]}
        # the manifest first: a kill before the identity copy leaves a sealed run, never a run
        # that looks checksummed without a manifest (which would be recomputed)
        r.group.update_attributes({MANIFEST: m})
        self._ensure_backup(_Run(self, r.rid).open())

    def _ensure_backup(self, r: _Run) -> None:
        """Write the identity copy (run_id, spec) into the resume_state attributes if missing."""
        if r.group is None or r.info is None or r.manifest is None or r.backup_id == r.rid:
            return
        r.group[STATE].update_attributes({"run_id": r.rid, "spec": r.info.spec.to_dict()})

    def _run_attrs(self, spec: RunSpec, created: str | None = None) -> dict:
        from ..version import __version__

        return {"run_id": spec.run_id, "spec": spec.to_dict(), "schema": SCHEMA,
                "protocol": PROTOCOL, "fields": list(RECORD_FIELDS),
                "created": created if isinstance(created, str) and created else
                datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                "slider_chain_version": __version__}

    def _create_arrays(self, g, spec: RunSpec) -> int | None:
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

    def _create(self, spec: RunSpec) -> "RunWriter":
        """A new run (or one whose creation was killed: nothing committed): the group with its
        spec but no commit record, then its arrays, then ``done = 0``."""
        rid = spec.run_id
        _write_group_json(self.path / RUNS / rid, self._run_attrs(spec))
        g = self._root[RUNS][rid]
        cols = self._create_arrays(g, spec)
        m = _empty_manifest(spec, cols)
        g.update_attributes({"done": 0, "state_slot": -1, "complete": False, MANIFEST: m})
        return RunWriter(self, g, _info_from_attrs(dict(g.attrs)), m)

    def _reset(self, r: _Run, spec: RunSpec, pending: dict | None) -> None:
        """Re-create a damaged run in its directory, which is never deleted: first its zarr.json
        is written whole (spec, ``done = 0``, an empty manifest and the repair marker) in one
        atomic write, from which on nothing committed is trusted; then every array is created
        anew. A kill in between leaves a run at 0 whose arrays fail the checks, re-created
        again by the next writer, with its marker."""
        if spec.run_id != r.rid:
            raise StoreError(f"refusing to re-create run {spec.run_id} in the directory of {r.rid}")
        N, C = spec.params.n_sliders, spec.chunk
        cols = _springs_cols(N, C) if spec.record_springs else None
        attrs = self._run_attrs(spec, (r.attrs or {}).get("created"))
        attrs.update({"done": 0, "state_slot": -1, "complete": False,
                      MANIFEST: _empty_manifest(spec, cols)})
        if pending is not None:
            attrs[PENDING] = pending
        _write_group_json(r.dir, attrs)
        self._create_arrays(self._root[RUNS][r.rid], spec)

    @staticmethod
    def _resize(g, stored: RunSpec, H: int) -> None:
        N = stored.params.n_sliders
        for name in RECORD_FIELDS:
            if g[name].shape != (H,):
                g[name].resize((H,))
        if stored.record_springs and g[SPRINGS].shape != (H, N - 1):
            g[SPRINGS].resize((H, N - 1))


def _sorted_infos(infos: list[RunInfo]) -> list[RunInfo]:
    def key(i: RunInfo):
        p = i.spec.params
        return (p.solver, p.n_sliders, p.l0, p.tan_alpha, p.mu_d, p.mu_s, p.dt,
                i.spec.two_amp, i.spec.seed, i.spec.warmup, i.run_id)

    return sorted(infos, key=key)


@dataclass
class RunCheck:
    """The result of checking one run directory (``SweepStore.verify``). ``damage`` includes a
    pending repair (a run whose rows a killed repair discarded) and a misplaced directory."""

    run_id: str
    info: RunInfo | None
    damage: list = field(default_factory=list)
    legacy: bool = False
    resume_points: dict = field(default_factory=dict)
    pending: dict | None = None
    upgrade: bool = False          # a sound run whose manifest has format 1

    @property
    def ok(self) -> bool:
        return not self.damage

    @classmethod
    def of(cls, r: _Run) -> "RunCheck":
        damage = list(r.damage)
        if r.pending is not None:
            done = r.pending.get("done", "?")
            damage.append(Damage(r.rid, "repair pending", None, (
                f"{r.info.done} of {r.info.total} half-cycles committed: a repair discarded "
                f"damaged rows of this complete run ({done} committed before) and was stopped "
                "before it recomputed them; rerun 'slider-chain sweep --repair' (or its sweep) "
                "to complete it")))
        return cls(r.rid, None if r.misplaced or r.ambiguous else r.info, damage, r.legacy,
                   dict(r.resume_points), r.pending, r.upgrade and r.ok)


@dataclass
class RepairAction:
    """What ``SweepStore.repair`` did to one run directory."""

    run_id: str         # the directory's name (a moved directory: its old name)
    damage: list
    spec: RunSpec | None
    action: str
    done: int | None
    recompute: bool     # the run was complete before the damage: run it to completion again
    ok: bool = True     # False: it could not be repaired (``action`` says what to do)


class RunWriter:
    """Commits the segments of one run in order (see the module's commit protocol)."""

    def __init__(self, store: SweepStore, group, info: RunInfo, manifest: dict,
                 pending: bool = False):
        self._store = store
        self._g = group
        self.run_id = info.run_id
        self.spec = info.spec
        self.done = info.done
        self.state_slot = info.state_slot
        self._manifest = copy.deepcopy(manifest)
        self._bound = _manifest_binds(manifest)
        self._pending = pending
        self._fields = [group[name] for name in RECORD_FIELDS]
        self._springs = group[SPRINGS] if self.spec.record_springs else None
        self._state = group[STATE]

    @property
    def total(self) -> int:
        return self.spec.total

    @property
    def complete(self) -> bool:
        return self.done >= self.total

    def next_segment(self) -> tuple[int, bool]:
        s = self.spec
        return next_segment(self.done, s.warmup, s.half_cycles, s.chunk)

    def _seed(self, name: str, key: str) -> int:
        return chunk_seed(self.run_id, name, key) if self._bound else 0

    def resume_state(self) -> np.ndarray | None:
        """The committed state vector (u, theta, offset), or None to start from the seed; its
        checksum is checked against the manifest (``IntegrityError`` if it changed)."""
        if self.state_slot < 0:
            return None
        v = np.asarray(self._state[self.state_slot])
        entry = self._manifest["state"][self.state_slot]
        key = self._state.metadata.encode_chunk_key((self.state_slot, 0))
        if not entry or crc32c(v, self._seed(STATE, key)) != int(entry["crc"]):
            raise IntegrityError(self._store.path, [Damage(
                self.run_id, STATE, key, f"slot {self.state_slot} (after {self.done} half-cycles): "
                "content differs from the manifest's checksum (the state was altered)")])
        return v

    def _update_chunk_crc(self, m: dict, name: str, i: int, vals: np.ndarray) -> None:
        C = self.spec.chunk
        k = i // C
        lst = m["chunks"][name]
        if vals.ndim == 1:
            key = self._fields[0].metadata.encode_chunk_key((k,))
            new = [crc32c(vals, self._seed(name, key))]
            old = [lst[k]] if i % C else None
        else:
            cols = self._springs.chunks[1]
            blocks = range(math.ceil(vals.shape[1] / cols))
            enc = self._springs.metadata.encode_chunk_key
            new = [crc32c(vals[:, j * cols:(j + 1) * cols], self._seed(name, enc((k, j))))
                   for j in blocks]
            old = lst[k] if i % C else None
        if i % C == 0:
            if len(lst) != k:
                raise RuntimeError(f"run {self.run_id}: manifest of {name} lists {len(lst)} chunks "
                                   f"before chunk {k}")
            lst.append(new[0] if vals.ndim == 1 else new)
        else:   # completing a partly committed chunk: extend its checksum
            if len(lst) != k + 1:
                raise RuntimeError(f"run {self.run_id}: manifest of {name} lacks chunk {k}")
            if vals.ndim == 1:
                lst[k] = crc32c(vals, old[0])
            else:
                cols = self._springs.chunks[1]
                lst[k] = [crc32c(vals[:, j * cols:(j + 1) * cols], old[j]) for j in range(len(old))]

    def commit(self, start: int, n: int, rec, springs, state) -> bool:
        """Commit the segment [start, start + n). Returns False for a segment already committed
        (a replayed task), raises ``RuntimeError`` for one out of order."""
        if start < self.done and start + n <= self.done:
            return False
        n_exp, recorded = self.next_segment()
        if start != self.done or n != n_exp:
            raise RuntimeError(f"run {self.run_id}: got segment [{start}, {start + n}), expected "
                               f"[{self.done}, {self.done + n_exp})")
        m = copy.deepcopy(self._manifest)
        if recorded:
            i = start - self.spec.warmup
            rec = np.asarray(rec)
            if rec.shape != (n, R_SIZE):
                raise RuntimeError(f"run {self.run_id}: records of shape {rec.shape}, expected "
                                   f"{(n, R_SIZE)}")
            rec = rec.astype(np.float64, copy=False)
            for k, arr in enumerate(self._fields):
                col = np.ascontiguousarray(rec[:, k])
                arr[i:i + n] = col
                self._update_chunk_crc(m, RECORD_FIELDS[k], i, col)
            if self._springs is not None:
                spr = np.ascontiguousarray(springs, dtype=np.float64)
                self._springs[i:i + n] = spr
                self._update_chunk_crc(m, SPRINGS, i, spr)
            m["rows"] = i + n
            m["count"] = _count_chunks(m["chunks"])
        slot = 1 if self.state_slot == 0 else 0
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.spec.params.n_sliders + 2,) or not np.all(np.isfinite(state)):
            raise RuntimeError(f"run {self.run_id}: invalid resume state")
        self._state[slot] = state
        key = self._state.metadata.encode_chunk_key((slot, 0))
        m["state"][slot] = {"done": start + n, "crc": crc32c(state, self._seed(STATE, key))}
        upd = {"done": start + n, "state_slot": slot, "complete": start + n >= self.total,
               MANIFEST: m}
        if self._pending and start + n >= self.total:
            upd[PENDING] = None     # complete again: the repair is done (same write)
        self._g.update_attributes(upd)
        self._manifest = m
        if PENDING in upd:
            self._pending = False
        self.done = start + n
        self.state_slot = slot
        return True


# ---------------------------------------------------------------------------- readers
def check_writable_dir(path) -> None:
    """Raise ``OSError`` unless a file can be created in the directory ``path`` (a real probe:
    permissions, read-only file systems)."""
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=".slider-chain-probe-", dir=str(path))
    os.close(fd)
    os.unlink(tmp)


def _as_store(store) -> tuple[SweepStore, bool]:
    if isinstance(store, SweepStore):
        return store, False
    return SweepStore(store, mode="r"), True


def load_run(store, run_id: str, require_complete: bool = False, springs: bool = True,
             half_cycles: int | None = None) -> HalfCycleRecords:
    """The committed records of ``run_id`` in ``store`` (a path or ``SweepStore``), checked
    chunk by chunk (``IntegrityError`` names the first damaged chunk).

    ``meta`` holds two_amp, seed, warmup, half_cycles (rows returned), run_id, complete and
    stored_half_cycles. ``half_cycles`` returns at most that many (the first ones; a stored run
    may be longer than a caller needs, since asking for more extends a run). With
    ``require_complete``, fewer committed rows than asked for (default: the stored length) raise
    ``StoreError``. ``springs=False`` leaves the spring lengths out (8 (N-1) bytes per row).
    """
    s, own = _as_store(store)
    try:
        return s.load(run_id, require_complete=require_complete, springs=springs,
                      half_cycles=half_cycles)
    finally:
        if own:
            s.close()


def load_state(store, run_id: str):
    """The ``ChainState`` after the last committed half-cycle of a run (None if none), checked."""
    s, own = _as_store(store)
    try:
        return s.load_state(run_id)
    finally:
        if own:
            s.close()


def list_runs(store) -> list[RunInfo]:
    """Every run of ``store`` with its spec (params, 2A, seed, ...) and completion (structure
    checked: ``IntegrityError`` on a run with unreadable metadata or a missing chunk)."""
    s, own = _as_store(store)
    try:
        return s.runs()
    finally:
        if own:
            s.close()


def verify_store(store) -> list[RunCheck]:
    """``SweepStore.verify`` of a path or store: one ``RunCheck`` per run."""
    s, own = _as_store(store)
    try:
        return s.verify()
    finally:
        if own:
            s.close()


def select_runs(store, complete: bool | None = None, **criteria) -> list[RunInfo]:
    """Runs whose spec or params equal every ``criteria`` value, e.g.
    ``select_runs(path, mu_s=0.6, n_sliders=30)``; ``complete=True`` keeps finished runs only."""
    out = []
    for info in list_runs(store):
        row = info.to_dict()
        unknown = [k for k in criteria if k not in row]
        if unknown:
            raise ValueError(f"unknown run field(s) {unknown}; known: {sorted(row)}")
        if all(row[k] == v for k, v in criteria.items()) and (complete is None or info.complete == complete):
            out.append(info)
    return out


def _status(i: RunInfo) -> str:
    return "complete" if i.complete else (f"{100 * i.fraction:5.1f}%" if i.done else "pending")


def format_runs(infos: list) -> str:
    """A text table of runs and their completion (``slider-chain sweep --list``); ``infos`` may
    hold ``RunCheck`` objects, whose damaged runs show as DAMAGED."""
    if not infos:
        return "(no runs)"
    head = f"{'run id':<56} {'2A':>9} {'mu_s':>6} {'N':>5} {'l0':>8} {'seed':>5} {'warmup':>7} " \
           f"{'recorded':>19} status"
    checks = [x if isinstance(x, RunCheck) else RunCheck(x.run_id, x) for x in infos]
    known = [c for c in checks if c.info is not None]
    lines = [head]
    for c in known:
        i, s = c.info, c.info.spec
        status = "DAMAGED" if not c.ok else _status(i) + (" (no manifest)" if c.legacy else "")
        lines.append(f"{i.run_id:<56} {s.two_amp:>9.6g} {s.params.mu_s:>6.4g} "
                     f"{s.params.n_sliders:>5d} {s.params.l0:>8.6g} {s.seed:>5d} {s.warmup:>7d} "
                     f"{i.recorded:>9d}/{s.half_cycles:<9d} {status}")
    for c in checks:
        if c.info is None:
            lines.append(f"{c.run_id:<56} {'?':>9} {'?':>6} {'?':>5} {'?':>8} {'?':>5} {'?':>7} "
                         f"{'?':>19} DAMAGED")
    n_c = sum(c.info.complete and c.ok for c in known)
    n_d = sum(not c.ok for c in checks)
    lines.append(f"{len(checks)} run(s), {n_c} complete" + (f", {n_d} DAMAGED" if n_d else ""))
    return "\n".join(lines)


def _json_default(o):  # pragma: no cover - used by the CLI only
    if isinstance(o, (np.integer, np.floating)):
        return o.item()
    raise TypeError(type(o).__name__)


def runs_json(infos: list) -> str:
    rows = []
    for x in infos:
        if isinstance(x, RunCheck):
            d = x.info.to_dict() if x.info is not None else {"run_id": x.run_id}
            d["damage"] = [dm.describe() for dm in x.damage]
            d["legacy"] = x.legacy
        else:
            d = x.to_dict()
        rows.append(d)
    return json.dumps(rows, default=_json_default)
