"""Run (or resume) the reproduction: simulate every planned run into the store, then draw."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..parallel import progress_bar
from ..sweep.engines import run_sweep
from ..sweep.grid import Sweep
from ..sweep.store import SweepStore, load_run
from .figures import FIGURE_FUNCTIONS
from .plan import FIGURES, build_plan
from .report import StoreBefore, write_report


@dataclass(frozen=True)
class Pending:
    """A figure not drawn because some of its runs are not (yet) complete in the store."""

    number: int
    runs_complete: int
    runs: int
    half_cycles_done: int
    half_cycles: int


def figure_status(plan, store) -> tuple[list[int], list[Pending]]:
    """Split ``plan.figures`` into those whose runs are all complete in ``store`` and the rest.

    A run counts as complete when the store holds at least the planned number of half-cycles
    (warm-up included) for it.
    """
    done = {i.run_id: i.done for i in store.runs()}
    ready, pending = [], []
    for f in plan.figures:
        specs = list(plan.runs[f].values())
        have = [min(done.get(s.run_id, 0), s.total) for s in specs]
        n_ok = sum(h >= s.total for h, s in zip(have, specs))
        if n_ok == len(specs):
            ready.append(f)
        else:
            pending.append(Pending(f, n_ok, len(specs), sum(have), sum(s.total for s in specs)))
    return ready, pending


def store_before(store_path, runs) -> StoreBefore | None:
    """How many of ``runs`` the store at ``store_path`` holds complete, begun, or not at all
    (None if it exists but cannot be read: the simulation's repair may still mend it)."""
    done = {}
    if (Path(store_path) / "zarr.json").is_file():
        try:
            with SweepStore(store_path, mode="r") as st:
                done = {i.run_id: i.done for i in st.runs()}
        except Exception:  # noqa: BLE001 - a damaged store: run_sweep repairs it, the header says less
            return None
    have = [done.get(s.run_id, 0) for s in runs]
    complete = sum(h >= s.total for h, s in zip(have, runs))
    partial = sum(0 < h < s.total for h, s in zip(have, runs))
    return StoreBefore(complete, partial, len(runs) - complete - partial)


def run_reproduction(mode: str = "quick", figures=FIGURES, out_dir="reproduction",
                     engine: str = "local", address=None, workers=None, progress=None,
                     command: str | None = None, simulate: bool = True):
    """Simulate (resumably) and draw the requested figures; returns the REPRODUCTION.md path.

    With ``simulate=False`` nothing is simulated: the figures whose runs are complete in the
    store are drawn, and the others are listed in REPRODUCTION.md as pending with their
    progress (for a long ``--full`` reproduction that is still under way, or was stopped).
    ``progress``: the simulation's and the drawing's progress (None: a bar on a terminal,
    one-line records every 30 s otherwise, labelled ``reproduce --MODE: ...``; False: none).
    """
    from ..checks import check_output_dir

    plan = build_plan(mode, figures)
    out = Path(out_dir)
    store_path = out / "store.zarr"
    if not simulate and not (store_path / "zarr.json").is_file():
        raise ValueError(f"--draw-only needs an existing store, and {str(store_path)!r} "
                         f"{'is not a sweep store' if store_path.exists() else 'does not exist'}: "
                         "run the reproduction without --draw-only first")
    check_output_dir("--out", out)  # before any simulation: figures and the report go there
    runs = plan.all_runs()
    label = f"reproduce --{mode}"
    t0 = time.perf_counter()
    before = store_before(store_path, runs) if simulate else None
    if simulate:
        run_sweep(Sweep(tuple(runs)), store_path, engine=engine, address=address, workers=workers,
                  progress=progress, desc=f"{label}: figure runs")
    cache = {}
    # Reading checks the store: figure_status the structure of every run (IntegrityError if a
    # run's metadata is unreadable or a committed chunk is missing), load_run every chunk it
    # reads (codec and manifest checksums); either fails with one line naming store, run,
    # field and chunk (after a simulation, run_sweep has already repaired what it found).
    with SweepStore(store_path, mode="r") as st:
        def load(spec):
            if spec.run_id not in cache:
                cache[spec.run_id] = load_run(st, spec.run_id, require_complete=True)
            return cache[spec.run_id]

        ready, pending = figure_status(plan, st)
        results = []
        bar = progress_bar(len(ready), progress, f"{label}: analysing and drawing figures", "figures")
        try:
            for f in ready:
                bar.set_postfix_str(f"fig. {f}")
                results.append(FIGURE_FUNCTIONS[f](plan.runs[f], load, out))
                bar.update(1)
        finally:
            bar.close()
    wall = time.perf_counter() - t0
    cmd = command or "slider-chain reproduce " + " ".join(sys.argv[2:])
    return write_report(out, results, mode, wall, cmd, len(runs), sum(r.total for r in runs),
                        pending=pending, simulated=simulate, before=before)
