"""Sweeps of fixed-amplitude runs into a resumable, compressed zarr store.

- ``grid``: ``RunSpec`` (one run, with a stable ``run_id``) and ``Sweep`` (a product grid over
  (2A, mu_s, N, l0, seed) or an explicit list of runs).
- ``store`` (a package, one module per concern): the on-disk layout, its crash-safe commit
  protocol and its checksums (codec and manifest); ``load_run``, ``list_runs``, ``select_runs``,
  ``load_state`` read results back without rerunning, checking what they read;
  ``verify_store`` / ``SweepStore.repair``.
- ``engines``: ``run_sweep`` (local process pool, or Ray) and ``run_to_store`` (one resumable
  long run).
- ``cli``: ``slider-chain sweep``.

Example::

    from slider_env.sweep import Sweep, run_sweep, list_runs, load_run
    sweep = Sweep.grid([0.0074, 0.0076], mu_s=0.6, seeds=[1, 2], half_cycles=10_000, warmup=400)
    run_sweep(sweep, "sweep.zarr")              # rerun the same call to resume
    records = load_run("sweep.zarr", sweep[0].run_id)
"""

from .engines import SweepError, SweepReport, iter_segments, run_sweep, run_to_store
from .grid import DEFAULT_CHUNK, RunSpec, Sweep, parse_values
from .store import (IntegrityError, RunInfo, StoreError, StoreWarning, SweepStore, list_runs,
                    load_run, load_state, select_runs, verify_store)

__all__ = ["RunSpec", "Sweep", "parse_values", "DEFAULT_CHUNK", "SweepStore", "RunInfo",
           "StoreError", "IntegrityError", "StoreWarning", "verify_store", "load_run",
           "load_state", "list_runs", "select_runs", "run_sweep", "run_to_store",
           "iter_segments", "SweepError", "SweepReport"]
