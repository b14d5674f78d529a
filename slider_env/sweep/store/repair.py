"""Repair: a damaged run rewound to its last verified resume point or re-created, misplaced run
directories put back where their identity says, legacy runs sealed; every step atomic.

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
* relocation is made of renames (see below), each atomic, the next call finishing the rest.

A damaged run that was not complete gets no marker: it is rewound, and its sweep continues it
as it would have (``repair`` does not run incomplete runs further than they were).

Only ``repair`` moves run directories (``_relocate``), by atomic renames in two passes: every
misplaced or ambiguous directory is first renamed to ``runs/.relocating-<name>`` (a name no run
id can have: this frees the names of swapped directories), then each is renamed to the name of
the run it records if that name is free, else moved to ``quarantine/`` (a duplicate of a run in
place, an ambiguous one). The run in place is never touched, nothing is deleted, and a
quarantined directory is reported by ``verify`` until the user deletes it. Decision: when
several directories hold the same run and none of them is in place, the one with the most
committed half-cycles is put in place (ties: the one named like a run id, i.e. renamed or
swapped, before a copy with a suffix such as ``.bak``).

The first writer that prepares a legacy run (a resumed or extended sweep, ``simulate --store``,
``reproduce``, ``sweep --repair``) *seals* it: after the checks of a legacy run pass it writes a
manifest of the stored content (first, then the identity copy), which protects it from then on
(its arrays keep their codecs; the manifest records ``chunk_codec: null``); a legacy run that
fails them is re-created and recomputed.
"""

from __future__ import annotations

import copy
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..grid import RunSpec
from .format import (MANIFEST, PENDING, QUARANTINE, RUNS, SPRINGS, STAGING, STATE, Damage, IntegrityError,
                     StoreError, StoreWarning, _create_arrays, _read_json, _recorded, _remove_partials,
                     _run_attrs, _springs_cols, _write_group_json)
from .identity import _RUN_ID, _placement
from .integrity import _count_chunks, _empty_manifest, crc32c
from .reading import _Run, _RunGroups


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


def _unique_path(p: Path) -> Path:
    """``p``, or ``p.1``, ``p.2``, ... : the first of them that does not exist."""
    k, q = 0, p
    while q.exists():
        k += 1
        q = p.with_name(f"{p.name}.{k}")
    return q


class _StoreRepairs(_RunGroups):
    """The repairs of a ``SweepStore``, which derives from this class (they use its ``path``,
    ``run_ids`` and root group): ``SweepStore.repair`` runs ``_relocate``, then ``_repair_runs``;
    ``SweepStore.prepare`` fixes the run it opens with ``_fix``."""

    def _repair_runs(self) -> list[RepairAction]:
        """Check every run in full and fix what is damaged; seal legacy runs and upgrade format-1
        manifests (``SweepStore.repair``, after ``_relocate``)."""
        actions = []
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
                    lst[-1] = crc32c(vals, r.crc_seed(name, r.chunk_key(name, (nk - 1,))))
                else:
                    lst[-1] = [crc32c(vals[:, b[1]:b[2]], r.crc_seed(name, r.chunk_key(name, (nk - 1, b[0]))))
                               for b in r.column_blocks(name)]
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
        attrs = _run_attrs(spec, (r.attrs or {}).get("created"))
        attrs.update({"done": 0, "state_slot": -1, "complete": False,
                      MANIFEST: _empty_manifest(spec, cols)})
        if pending is not None:
            attrs[PENDING] = pending
        _write_group_json(r.dir, attrs)
        _create_arrays(self._group(r.rid), spec)
