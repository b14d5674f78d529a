"""Integrity: the checksums that guard every committed value (CRC-32C, bound to run, field and
chunk) and the run's manifest that lists them.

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

``crc32c`` and ``chunk_seed`` compute the checksums; ``_empty_manifest`` is a run's manifest
before its first commit, and ``_check_manifest_consistency`` checks a manifest against the run's
commit record.
"""

from __future__ import annotations

import math

import numpy as np

from ...physics.layout import RECORD_FIELDS
from ..grid import RunSpec
from .format import BINDING, MANIFEST_VERSION, SPRINGS, RunInfo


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


def _empty_manifest(spec: RunSpec, springs_cols: int | None, codec: str | None = "crc32c") -> dict:
    chunks = {name: [] for name in RECORD_FIELDS}
    if spec.record_springs:
        chunks[SPRINGS] = []
    return {"version": MANIFEST_VERSION, "checksum": "crc32c-float64le", "binding": BINDING,
            "chunk_codec": codec, "chunk_rows": spec.chunk, "springs_cols": springs_cols,
            "rows": 0, "count": 0, "chunks": chunks, "state": [None, None]}


def _count_chunks(chunks: dict) -> int:
    n = 0
    for name, lst in chunks.items():
        for e in lst:
            n += len(e) if isinstance(e, list) else 1
    return n


def _check_manifest_consistency(m, spec: RunSpec, info: RunInfo, names: list[str]) -> None:
    """Raise (``ValueError``, ``KeyError`` or ``TypeError``) unless the manifest ``m`` fits the
    run's commit record ``info``: a known format and binding, the spec's chunk, the committed rows,
    every committed chunk of the arrays ``names`` listed, and the resume slot of ``done``."""
    if not isinstance(m, dict) or int(m.get("version", 0)) > MANIFEST_VERSION:
        raise ValueError("unknown manifest format")
    if int(m.get("version", 0)) >= 2 and m.get("binding") != BINDING:
        raise ValueError(f"unknown checksum binding {m.get('binding')!r}")
    if m["chunk_rows"] != spec.chunk:
        raise ValueError(f"chunk_rows {m['chunk_rows']} != the spec's chunk {spec.chunk}")
    if m["rows"] != info.recorded:
        raise ValueError(f"rows {m['rows']} != {info.recorded} committed")
    need = math.ceil(info.recorded / spec.chunk)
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
