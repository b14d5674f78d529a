"""The writer's commit: ``RunWriter`` commits the segments of one run in an order that a kill at
any moment cannot break (the driver process is the one writer of a store).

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
zarr.json files the store writes itself (creation, re-creation) are written the same way.
Steps 1-3 are separate keys, written in order (each write has returned, i.e. reached the
operating system, before the next starts; ``test_commit_order_and_single_counter_write`` checks
the sequence). The protection is against the death of processes (SIGKILL, OOM killer, Ctrl-C),
not against power loss or a kernel crash (no fsync); damage of the files themselves is what the
checksums detect. A killed write leaves a ``*.partial`` temporary file; the writer removes those
of a run before resuming it.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from ...physics.layout import RECORD_FIELDS, R_SIZE
from .format import MANIFEST, PENDING, SPRINGS, STATE, Damage, IntegrityError, RunInfo, next_segment
from .integrity import _count_chunks, _manifest_binds, chunk_seed, crc32c


class RunWriter:
    """Commits the segments of one run in order (see the commit protocol, this module's docstring)."""

    def __init__(self, store: "SweepStore", group, info: RunInfo, manifest: dict,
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
