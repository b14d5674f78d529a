"""The store: ``SweepStore`` creates or opens a store (its format checked), lists, checks and
loads its runs, prepares a run for its ``RunWriter`` and repairs the store; ``load_run``,
``load_state``, ``list_runs``, ``select_runs`` and ``verify_store`` read a store given by its path.

Run creation follows the rule of the commit protocol (see the writer): the group is created with
its spec but without ``done``, then the arrays, then ``done = 0`` is set; a group without
``done`` and without any chunk file is re-initialised (one without ``done`` but with chunks is
damage: something was committed). Extending a run (a larger ``half_cycles`` than stored) resizes
its arrays first and then updates ``spec.half_cycles`` and ``complete`` in one write; a kill in
between leaves longer arrays than the spec says, which the next ``prepare`` resizes back. A
stored run never shrinks: asked for fewer half-cycles than stored, a run still goes on to its
stored length.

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

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...physics.layout import RECORD_FIELDS, R_SIZE
from ...records import HalfCycleRecords
from ..grid import RunSpec
from .format import (FORMAT, FORMAT_VERSION, MANIFEST, PENDING, QUARANTINE, RUNS, SPRINGS, STATE, Damage,
                     IntegrityError, RunInfo, StoreError, _create_arrays, _info_from_attrs, _remove_partials,
                     _run_attrs, _short, _write_group_json, _zarr, check_writable_dir)
from .identity import _identity
from .integrity import _empty_manifest
from .reading import _Run, _warn_legacy
from .repair import RepairAction, _StoreRepairs
from .writer import RunWriter


# ---------------------------------------------------------------------------- the store
class SweepStore(_StoreRepairs):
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
        from ...chain import ChainState

        r = self._run(run_id)
        if r.info.state_slot < 0:
            return None
        r.open_arrays([STATE])
        if r.damage:
            raise IntegrityError(self.path, r.damage)
        v, problem = r.read_slot(r.info.state_slot)
        if problem is not None:
            key = r.chunk_key(STATE, (r.info.state_slot, 0))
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
        legacy run is sealed (see the ``reading`` and ``repair`` modules). A run directory that
        holds another run (copied, renamed or swapped directories) raises ``IntegrityError``:
        only ``repair`` moves run directories."""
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
        after a kill at any moment finishes the work (see the ``repair`` module)."""
        self._require_writer()
        return self._relocate() + self._repair_runs()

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

    def _create(self, spec: RunSpec) -> "RunWriter":
        """A new run (or one whose creation was killed: nothing committed): the group with its
        spec but no commit record, then its arrays, then ``done = 0``."""
        rid = spec.run_id
        _write_group_json(self.path / RUNS / rid, _run_attrs(spec))
        g = self._group(rid)
        cols = _create_arrays(g, spec)
        m = _empty_manifest(spec, cols)
        g.update_attributes({"done": 0, "state_slot": -1, "complete": False, MANIFEST: m})
        return RunWriter(self, g, _info_from_attrs(dict(g.attrs)), m)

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
