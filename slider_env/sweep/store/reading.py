"""Reading and verification of one run: ``_Run`` opens a run directory, checks what it reads
against the codecs and the manifest, and collects every problem as a ``Damage``.

Every read verifies what it reads: ``load`` (``load_run``, ``simulate --store``, ``reproduce``)
checks each chunk it returns; ``runs``/``list_runs`` and ``sweep --list`` check the structure
(every run's metadata readable and consistent, every committed chunk present);
``load_state`` and resumption check the resume state's checksum and that it is at rest
(``chain.validate_state``). A failed check raises ``IntegrityError``: one line naming the store,
the run, the field and the chunk (and its rows). ``SweepStore.verify`` (``slider-chain sweep
--verify STORE``) checks every run in full and lists every problem, including a run marked
``complete`` without all its rows (``done < total``) and a run with a pending repair.

Decision: a run without a manifest is *legacy* (written before checksums) only if nothing else
says it was written with them: a run whose arrays' metadata lists the ``crc32c`` codec, or whose
resume_state records its identity copy (written only by code that writes manifests, including
sealing), is damaged, not legacy (its manifest was removed: nothing in it can be verified, it is
re-created). The evidence lives in other files than the manifest (each array's zarr.json), so
one edit cannot make a checksummed run pass for a legacy one. Legacy runs are checked for
everything that can be checked without a checksum (every committed chunk present and decodable,
every committed value finite, the resume state at rest) and a ``StoreWarning`` says once per store
and process that a changed value cannot be detected in them.

The inactive resume slot is only a fallback: after a kill between writing it and the commit it
holds a newer, uncommitted state, so a mismatch there is expected and never reported as damage;
it only stops that slot from being used as a fallback.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from ...physics.layout import RECORD_FIELDS
from ..grid import RunSpec
from .format import (MANIFEST, PENDING, QUARANTINE, RUNS, SPRINGS, STATE, Damage, RunInfo, StoreWarning,
                     _info_from_attrs, _short, _springs_cols)
from .identity import _has_chunks, _has_crc32c_codec, _identity, _placement
from .integrity import _check_manifest_consistency, _manifest_binds, chunk_seed, crc32c

#: Values read per block while verifying (bounds the memory of a check).
_VERIFY_BLOCK_VALUES = 2**22

_LEGACY_WARNED: set = set()


class _RunGroups:
    """How a ``_Run`` opens its run's zarr group: ``SweepStore`` derives from this class and sets
    ``_root``, the store's root group, when it opens the store."""

    def _group(self, run_id: str):
        """The zarr group of ``runs/<run_id>`` (its zarr.json parsed, nothing checked)."""
        return self._root[RUNS][run_id]


# ---------------------------------------------------------------------------- one run's check
class _Run:
    """One run of a store, opened for checking and reading (see this module's docstring).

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

    def crc_seed(self, name, key) -> int:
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
            self.group = self.store._group(self.rid)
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
        try:
            _check_manifest_consistency(m, self.spec, self.info, self.field_names())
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

    def chunk_key(self, name, coords) -> str:
        return self.arrays[name].metadata.encode_chunk_key(tuple(coords))

    def column_blocks(self, name):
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
                for b in self.column_blocks(name):
                    coords = (k,) if b is None else (k, b[0])
                    key = self.chunk_key(name, coords)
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
                    key = self.chunk_key(name, (k,) if arr.ndim == 1 else (k, 0))
                    self._bad(name, key, what, rows, row0=a)
                    good = False
                    continue
                crcs = []
                for blk in self.column_blocks(name):
                    vals = out[a:b] if blk is None else out[a:b, blk[1]:blk[2]]
                    key = self.chunk_key(name, (k,) if blk is None else (k, blk[0]))
                    c = crc32c(vals, self.crc_seed(name, key))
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
        from ...chain import ChainState, validate_state

        arr = self.arrays.get(STATE)
        if arr is None:
            return None, "the resume_state array is unusable"
        if not (self.dir / STATE / self.chunk_key(STATE, (slot, 0))).is_file():
            return None, "missing (its chunk file was deleted)"
        try:
            v = np.asarray(arr[slot], dtype=np.float64)
        except Exception as e:  # noqa: BLE001
            what = "checksum mismatch" if "checksum" in str(e).lower() else f"unreadable ({_short(e)})"
            return None, what
        key = self.chunk_key(STATE, (slot, 0))
        c = crc32c(v, self.crc_seed(STATE, key))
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
            key = self.chunk_key(STATE, (cur, 0))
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
