"""Identity and placement: which run a run directory holds, told by what it records.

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

This module reads those records (``_identity``) and says where a directory belongs
(``_placement``), and what else a directory shows of its past: chunks written (``_has_chunks``),
arrays written with checksums (``_has_crc32c_codec``). Only ``repair`` moves run directories
(see Repair).
"""

from __future__ import annotations

import glob
import os
import re
from pathlib import Path

from ..grid import RunSpec
from .format import STATE, _read_json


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
