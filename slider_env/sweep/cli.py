"""``slider-chain sweep``: run a grid of fixed-amplitude runs into a resumable store.

    slider-chain sweep --store sweep.zarr --two-amp-range 0.0072:0.0080:0.0002 --mu-s 0.55,0.6 \\
        --seeds 1,2 --half-cycles 100000 --warmup 400 [--engine ray [--address auto]]
    slider-chain sweep --store sweep.zarr --list
    slider-chain sweep --verify sweep.zarr        # check every chunk and resume state
    slider-chain sweep --repair sweep.zarr        # recompute what is damaged

Rerunning the same command resumes: complete runs are skipped, interrupted ones continue from
their last committed chunk (after checking the run: a damaged run is recomputed from its last
verified resume point or from its start). A larger ``--half-cycles`` extends stored runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .grid import DEFAULT_CHUNK, Sweep, parse_values

_EPILOG = """\
value lists: comma-separated values and/or START:STOP:STEP ranges (STOP inclusive, decimal
arithmetic), e.g. --two-amp 0.0074,0.0076 or --two-amp-range 0.0070:0.0080:0.0001 or
--seeds 1:10:1. The runs are the Cartesian product of the lists.

identity: a run is found again by (chain parameters, 2A, seed, warm-up); --chunk and
--no-springs are fixed when a run is first stored; a larger --half-cycles extends stored runs
(a smaller one never shrinks them).

engines: 'local' (default) is a process pool of --workers processes (default: the CPU count;
1 runs in this process). 'ray' runs one Ray task per run: without --address on a private local
Ray instance (loopback only); --address auto joins the cluster started by 'ray start' on this
machine; --address HOST:PORT the cluster whose head is there. slider-chain must be installed
on every node; results stream back to this process, which alone writes the store, so the
store need not be on a shared file system.

integrity: every stored chunk carries a CRC-32C (zarr's crc32c codec) and every run a manifest
of its committed chunks and resume states, whose checksums are bound to the run, field and
chunk. --verify STORE checks all of it and lists every damaged run and what is damaged (exit
status 1 if anything is): damaged chunks, a run directory holding another run (copied,
renamed or swapped directories), a run whose repair was interrupted. --repair STORE moves
misplaced run directories back to the name of the run they hold (a duplicate of a run in place
goes to STORE/quarantine/, the run in place is kept), then recomputes damaged runs from their
last verified resume point (or their start); runs that were complete are completed again.
--repair is safe to interrupt: rerun it and it finishes. The next resume of a sweep repairs
its damaged runs too. --list checks every run's metadata and the presence of its committed
chunks and shows damaged runs as DAMAGED (exit status 2); only --verify reads every chunk.

exit status: 0 done, 1 --verify found damage (or --repair could not repair everything),
2 bad arguments or a damaged store read, 3 some runs failed (the others completed; rerun to retry).
A command that fails before committing anything removes the store directory it created.
"""


def register(subparsers) -> None:
    if "sweep" in subparsers.choices:  # main() may register the optional commands again
        return
    p = subparsers.add_parser(
        "sweep", help="run a grid of (2A, mu_s, N, l0, seed) runs in parallel into a resumable store",
        description="Run a grid of fixed-amplitude runs in parallel into a resumable, compressed "
                    "zarr store; rerunning the same command resumes where it stopped.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--store", help="store directory (zarr; created if missing)")
    p.add_argument("--list", action="store_true",
                   help="list the runs of the store and their completion (metadata and chunk "
                        "presence checked: damaged runs show as DAMAGED), run nothing")
    p.add_argument("--verify", metavar="STORE",
                   help="check every chunk and resume state of every run of STORE, list what is "
                        "damaged, run nothing (exit status 1 if anything is)")
    p.add_argument("--repair", metavar="STORE",
                   help="check STORE and recompute every damaged run from its last verified "
                        "resume point or its start (runs that were complete are completed again)")
    p.add_argument("--json", action="store_true", help="print JSON (with --list, or a final report)")
    g = p.add_argument_group("grid")
    amp = g.add_mutually_exclusive_group()
    amp.add_argument("--two-amp", help="values of the peak-to-peak dilation 2A")
    amp.add_argument("--two-amp-range", metavar="START:STOP:STEP",
                     help="2A from START to STOP (inclusive) by STEP")
    g.add_argument("--mu-s", default="0.6", help="static friction values (default 0.6)")
    g.add_argument("--n-sliders", default="30", help="values of N (default 30)")
    g.add_argument("--l0", default="1000", help="spring rest length values (default 1000)")
    g.add_argument("--seeds", default="1", help="seeds of the initial perturbation (default 1)")
    s = p.add_argument_group("shared by every run")
    s.add_argument("--mu-d", type=float, default=0.5, help="dynamic friction coefficient")
    s.add_argument("--tan-alpha", type=float, default=0.25, help="slope of the incline")
    s.add_argument("--solver", default="exact", choices=["exact", "verlet", "plain"],
                   help="rearrangement solver")
    s.add_argument("--dt", type=float, default=1e-3, help="Verlet time step (verlet/plain)")
    s.add_argument("--half-cycles", type=int, help="recorded half-cycles per run (required)")
    s.add_argument("--warmup", type=int, help="half-cycles run before recording (required)")
    s.add_argument("--chunk", type=int, default=DEFAULT_CHUNK,
                   help=f"half-cycles per compiled call and per store chunk (default "
                        f"{DEFAULT_CHUNK}); a stored run keeps its own")
    s.add_argument("--no-springs", action="store_true", help="do not store spring lengths")
    e = p.add_argument_group("execution")
    e.add_argument("--engine", default="local", choices=["local", "ray"])
    e.add_argument("--address", help="Ray cluster address (engine ray)")
    e.add_argument("--workers", type=int,
                   help="worker processes (local) / most Ray tasks in flight (ray)")
    e.add_argument("--dry-run", action="store_true",
                   help="print the runs of the grid and their stored status, run nothing")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)


def sweep_from_args(a) -> Sweep:
    if a.two_amp is None and a.two_amp_range is None:
        raise ValueError("give the amplitudes with --two-amp or --two-amp-range")
    if a.half_cycles is None or a.warmup is None:
        raise ValueError("--half-cycles and --warmup are required (they are part of a run's "
                         "identity: give them explicitly)")
    if a.two_amp_range is not None and ":" not in a.two_amp_range:
        raise ValueError("--two-amp-range must be START:STOP:STEP")
    two_amp = parse_values(a.two_amp if a.two_amp is not None else a.two_amp_range, float,
                           "--two-amp" if a.two_amp is not None else "--two-amp-range")
    from ..checks import check_int, check_seed

    seeds = parse_values(a.seeds, int, "--seeds")
    for s in seeds:
        check_seed("--seeds", s)
    for flag, v, lo in (("--half-cycles", a.half_cycles, 1), ("--warmup", a.warmup, 0),
                        ("--chunk", a.chunk, 1)):
        check_int(flag, v, lo)
    return Sweep.grid(two_amp, mu_s=parse_values(a.mu_s, float, "--mu-s"),
                      n_sliders=parse_values(a.n_sliders, int, "--n-sliders"),
                      l0=parse_values(a.l0, float, "--l0"),
                      seeds=seeds,
                      half_cycles=a.half_cycles, warmup=a.warmup, mu_d=a.mu_d,
                      tan_alpha=a.tan_alpha, solver=a.solver, dt=a.dt,
                      record_springs=not a.no_springs, chunk=a.chunk)


def _check_engine(a) -> None:
    if a.address is not None and a.engine != "ray":
        raise ValueError(f"--address {a.address!r} is only used with --engine ray")


def _connect_ray(a):
    """With --engine ray --address: join that cluster now, before any store is touched (a bad
    address is a one-line error); returns a function that disconnects again (or does nothing)."""
    if a.engine != "ray" or a.address is None:
        return lambda: None
    from ..parallel import init_ray
    from .store import _short

    try:
        ray, own = init_ray(a.address, a.workers)
    except ValueError as e:
        if "needs Ray" in str(e):
            raise
        raise ValueError(f"--address {a.address!r}: cannot join a Ray cluster ({_short(e)}); give "
                         "'auto' (the cluster started by 'ray start' on this machine) or the "
                         "head's HOST:PORT") from None
    except Exception as e:  # noqa: BLE001 - ConnectionError, RuntimeError, timeouts of ray.init
        raise ValueError(f"--address {a.address!r}: cannot join a Ray cluster ({_short(e)}); check "
                         "that it runs ('ray status') or give another address") from None
    return ray.shutdown if own else (lambda: None)


def _missing_dirs(path: Path) -> list[Path]:
    """``path`` and its ancestors that do not exist yet, deepest first."""
    out = []
    p = path.absolute()
    while not p.exists() and p != p.parent:
        out.append(p)
        p = p.parent
    return out


def _nothing_committed(store: Path) -> bool:
    """Whether no run of the store at ``store`` has committed anything (read without locking:
    called after the writer closed the store)."""
    runs = store / "runs"
    if not runs.is_dir():
        return True
    for d in runs.iterdir():
        if not d.is_dir():
            continue
        try:
            attrs = json.loads((d / "zarr.json").read_text()).get("attributes", {})
        except (OSError, ValueError):
            return False
        if attrs.get("done", 0) != 0:
            return False
    return True


def _remove_new_store(store: Path, created: list[Path], was_empty: bool) -> None:
    """Undo the creation of a store that committed nothing: remove the directories this command
    created (``created``, deepest first), or empty the directory that was empty before."""
    import shutil

    if not store.is_dir() or not _nothing_committed(store):
        return
    if created:
        shutil.rmtree(store, ignore_errors=True)
        for d in created[1:]:
            try:
                d.rmdir()
            except OSError:
                break
    elif was_empty:
        for p in store.iterdir():
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)


def _cmd_sweep(a) -> int:
    from ..checks import check_int, check_output_dir
    from .engines import SweepError, run_sweep
    from .store import SweepStore

    modes = [f for f, v in (("--store", a.store), ("--verify", a.verify), ("--repair", a.repair))
             if v is not None]
    if len(modes) != 1:
        raise ValueError("give exactly one of --store STORE, --verify STORE or --repair STORE"
                         + (f" (got {', '.join(modes)})" if modes else ""))
    if a.workers is not None:
        check_int("--workers", a.workers, 1)
    _check_engine(a)
    if a.verify is not None:
        return _cmd_verify(a)
    if a.repair is not None:
        return _cmd_repair(a)
    if a.list:
        with SweepStore(a.store, mode="r") as st:
            checks = st.verify(level="structure")   # metadata and chunk presence (no data read)
        print(runs_json(checks) if a.json else format_runs(checks))
        bad = [c for c in checks if not c.ok]
        for c in bad:
            print(f"slider-chain sweep: error: {c.damage[0].line(a.store)}"
                  + (f" (and {len(c.damage) - 1} more)" if len(c.damage) > 1 else ""), file=sys.stderr)
        return 2 if bad else 0
    sweep = sweep_from_args(a)
    if a.dry_run:
        known = {}
        if (Path(a.store) / "zarr.json").is_file():
            with SweepStore(a.store, mode="r") as st:
                known = {i.run_id: i for i in st.runs()}
        for r in sweep:
            i = known.get(r.run_id)
            status = "new" if i is None else ("complete" if i.complete and
                                               i.spec.half_cycles >= r.half_cycles
                                               else f"{i.done}/{max(i.total, r.total)}")
            print(f"{r.run_id}  {status}")
        print(f"{len(sweep)} run(s), {sweep.total_half_cycles} half-cycles in all")
        return 0
    store = Path(a.store)
    created = _missing_dirs(store)
    try:
        was_empty = store.is_dir() and not any(store.iterdir())
    except OSError:          # unreadable: check_output_dir says so
        was_empty = False
    disconnect = _connect_ray(a)
    try:
        try:
            check_output_dir("--store", a.store)
            report = run_sweep(sweep, a.store, engine=a.engine, address=a.address,
                               workers=a.workers, progress=False if a.quiet else None)
        except BaseException:
            # a failed command leaves no store it created without committing anything
            _remove_new_store(store, created, was_empty)
            raise
    except SweepError as e:
        if a.json:
            print(json.dumps(_report_dict(e.report)))
        print(f"slider-chain sweep: {e}", file=sys.stderr)
        return 3
    finally:
        disconnect()
    if a.json:
        print(json.dumps(_report_dict(report)))
    else:
        print(report.summary())
    return 0


def _cmd_verify(a) -> int:
    from .store import QUARANTINE, SweepStore

    with SweepStore(a.verify, mode="r") as st:
        checks = st.verify()
        quarantined = st.quarantined()
    bad = [c for c in checks if not c.ok]
    legacy = [c for c in checks if c.legacy]
    upgrade = [c for c in checks if c.upgrade]
    if a.json:
        print(json.dumps({"store": a.verify, "runs": len(checks),
                          "damaged": {c.run_id: [d.describe() for d in c.damage] for c in bad},
                          "legacy": [c.run_id for c in legacy],
                          "quarantine": [q[0] for q in quarantined]}))
    else:
        for c in bad:
            print(f"DAMAGED {c.run_id}")
            for d in c.damage:
                print(f"  {d.describe()}")
        if legacy:
            print(f"{len(legacy)} run(s) written before checksums (no manifest): checked for "
                  "missing, unreadable and non-finite chunks and for a resume state at rest only; "
                  f"'slider-chain sweep --repair {a.verify}' seals them")
        if upgrade:
            print(f"{len(upgrade)} run(s) with manifests of format 1 (checksums not bound to run, "
                  f"field and chunk): 'slider-chain sweep --repair {a.verify}' (or their next "
                  "resume) upgrades them")
        for name, rid in quarantined:
            print(f"{QUARANTINE}/{name}: set aside by --repair"
                  + (f" (a copy of run {rid}, which is in runs/)" if rid else "")
                  + f"; check it and delete it (rm -r {Path(a.verify) / QUARANTINE / name})")
        print(f"{len(checks)} run(s) checked in {a.verify}: "
              + (f"{len(bad)} damaged" if bad else "no damage found"))
    return 1 if bad else 0


def _cmd_repair(a) -> int:
    from .engines import SweepError, run_sweep
    from .grid import Sweep
    from .store import SweepStore

    if not (Path(a.repair) / "zarr.json").is_file():
        raise ValueError(f"--repair: no sweep store at {a.repair!r}")
    disconnect = _connect_ray(a)
    try:
        with SweepStore(a.repair, mode="a") as st:
            actions = st.repair()
            todo = [x.spec for x in actions if x.recompute]
            unrepaired = [x for x in actions if not x.ok]
            for x in actions:
                head = "; ".join(d.describe() for d in x.damage[:3])
                if len(x.damage) > 3:
                    head += f" (and {len(x.damage) - 3} more)"
                print(f"{x.run_id}: " + (f"{head}: " if head else "") + x.action)
            report = None
            if todo:
                try:
                    report = run_sweep(Sweep(tuple(todo)), st, engine=a.engine, address=a.address,
                                       workers=a.workers, progress=False if a.quiet else None)
                except SweepError as e:
                    print(f"slider-chain sweep: {e}", file=sys.stderr)
                    return 3
            checks = st.verify()
    finally:
        disconnect()
    bad = [c for c in checks if not c.ok]
    if report is not None:
        print(f"recomputed {len(todo)} run(s): {report.summary()}")
    print(f"{len(checks)} run(s) in {a.repair}: {len(actions)} repaired, moved or sealed, "
          + (f"{len(bad)} still damaged" if bad else "no damage left"))
    for x in unrepaired:
        print(f"slider-chain sweep: error: {x.run_id}: {x.action}", file=sys.stderr)
    for c in bad:
        print(f"slider-chain sweep: error: {c.damage[0].line(a.repair)}", file=sys.stderr)
    return 1 if bad or unrepaired else 0


# ---------------------------------------------------------------------------- output
def _status(i) -> str:
    return "complete" if i.complete else (f"{100 * i.fraction:5.1f}%" if i.done else "pending")


def format_runs(infos: list) -> str:
    """A text table of runs and their completion (``slider-chain sweep --list``); ``infos`` may
    hold ``RunCheck`` objects, whose damaged runs show as DAMAGED."""
    from .store import RunCheck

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


def _json_default(o):  # pragma: no cover - numpy scalars in a row
    import numpy as np

    if isinstance(o, (np.integer, np.floating)):
        return o.item()
    raise TypeError(type(o).__name__)


def runs_json(infos: list) -> str:
    """The runs as a JSON list of rows (``slider-chain sweep --list --json``); a ``RunCheck``'s row
    adds its damage and whether it is legacy."""
    from .store import RunCheck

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


def _report_dict(r) -> dict:
    return {"store": r.store, "engine": r.engine, "runs": r.run_ids, "skipped": r.skipped,
            "completed": r.completed, "failed": r.failed, "half_cycles": r.half_cycles,
            "wall_s": r.wall_s}
