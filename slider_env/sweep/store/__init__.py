"""The on-disk store of sweep results: a zarr (v3) directory, one group per run, crash-safe and
checksummed, one module per concern, each stating in its docstring the contract it keeps:

- ``format``: the format's specification, its names and versions, the errors, a run's layout
  (attributes, arrays, commit record) and the atomic writes of its files;
- ``integrity``: the checksums (CRC-32C bound to run, field and chunk) and the manifest;
- ``identity``: which run a run directory holds (identity and placement);
- ``reading``: one run read and verified, every problem collected as a ``Damage``;
- ``repair``: rewinding, re-creating, relocating and sealing runs, each step atomic;
- ``writer``: the commit protocol (``RunWriter``);
- ``sweep_store``: ``SweepStore`` (creating, opening, listing, checking, loading, preparing and
  repairing) and the readers of a store given by its path (``load_run``, ``list_runs``, ...).

Import from here: ``from slider_env.sweep.store import SweepStore, load_run``.
"""

# (``_short``, ``_state_vector`` and ``_Run`` are private helpers of the sweep's other modules and
# of the store's tests)
from .format import (BINDING, FORMAT, FORMAT_VERSION, MANIFEST, MANIFEST_VERSION, PENDING, QUARANTINE,
                     RUNS, SPRINGS, STAGING, STATE, ZARR_MIN, Damage, IntegrityError, RunInfo, StoreError,
                     StoreWarning, _short, _state_vector, check_writable_dir, next_segment)
from .integrity import chunk_seed, crc32c
from .reading import _Run
from .repair import RepairAction
from .sweep_store import (RunCheck, SweepStore, list_runs, load_run, load_state, select_runs,
                          verify_store)
from .writer import RunWriter

__all__ = ["FORMAT", "FORMAT_VERSION", "MANIFEST_VERSION", "BINDING", "RUNS", "SPRINGS", "STATE", "MANIFEST",
           "PENDING", "QUARANTINE", "STAGING", "ZARR_MIN", "StoreError", "StoreWarning", "Damage",
           "IntegrityError", "crc32c", "chunk_seed", "next_segment", "RunInfo", "SweepStore", "RunCheck",
           "RepairAction", "RunWriter", "check_writable_dir", "load_run", "load_state", "list_runs",
           "verify_store", "select_runs"]
