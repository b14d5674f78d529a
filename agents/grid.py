"""The training grid of the randomised tasks: algorithm x task x observation x seed, one command,
resumable, on ``slider_env.parallel.parallel_map`` (local pool or Ray).

    slider-chain train-grid --out runs/random --workers 2                  # the whole grid
    slider-chain train-grid --out runs/random --engine ray --address auto  # on a Ray cluster
    slider-chain train-grid --out runs/random --list                       # status of every run

* ``GRID`` x ``SEEDS``, longest runs first; ``--pairs`` adds ``PAIRS_GRID`` x ``PAIRS_SEEDS``
  (trained on the first n train entries only: ``subset_bank_file``, the shipped eval and extrap
  sets). Hyperparameters: ``agents/hyperparams/<algo>_<task>[_partial].yml``.
* One run = one item = one core: numba and torch on one thread (``NUMBA_NUM_THREADS=1`` for the
  pool's workers), so ``workers`` runs use ``workers`` cores.
* Every run is ``train.train`` with ``resume=True`` (checkpoints every ``CHECKPOINT_FREQ`` steps):
  a stopped command loses at most the steps since each run's last checkpoint; running it again
  skips the completed runs without starting a worker and continues the others. The pool's
  workers die with the driver.
* Learning curves every ``EVAL_FREQ`` steps on eval entries 384-511 (``EVAL_START``, 128
  episodes), never on the reported entries 0-383.
* ``--models DIR`` copies each completed run's model.zip, vecnormalize.json, run.json and
  eval/*.npz to ``DIR/<run name>/``.
* ``<out>/grid.json``: every run's status, the sum of their wall times over all invocations (one
  core each: core-hours when nothing else shares the cores) and of their CPU times (written
  atomically).
* Nothing is lost: ``<out>`` is locked while the grid runs (``outputs.DirectoryLock``: a second
  ``train-grid`` into it is refused; each run's directory is locked by its ``train``); a seed
  given twice is refused (one directory would be trained twice at once); before any run starts,
  a run directory that holds another run, or a ``--models`` copy of another model, is refused
  unless ``force`` (then replaced).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from slider_env.checks import check_int, check_output_dir, check_seed
from slider_env.envs import banks as B
from slider_env.parallel import parallel_map

from .config import (
    EVAL_START_VARYING,
    OUT_ROOT,
    RUN_FILES,
    Args,
    check_run_dir,
    is_complete,
    latest_checkpoint,
    recorded,
)
from .outputs import DirectoryLock, refusal, write_file

#: (task, algo, observation) of the grid.
GRID = (
    ("random_unjam", "sac", "full"),
    ("random_position", "sac", "full"),
    ("random_unjam", "ppo_lstm", "partial"),
    ("random_unjam", "ppo", "full"),
    ("random_unjam", "ppo", "partial"),
    ("random_position", "ppo", "full"),
    ("random_unjam", "sac", "partial"),
)
#: The grid of the v1 ids (settled starts: the benchmark), hyperparameters from
#: agents/hyperparams/*_v1*.yml (SAC's and PPO's tuned with ``slider-chain tune``), about 1.7 CPU
#: core-hours. The partial view of v1 is the same for every episode at reset, so its agents read
#: the jump history (a stacked view): PPO and SAC (the full view's tuned settings), both of which
#: find the best first swing; RecurrentPPO, -61 % of the gap on v0, is not in the grid.
GRID_V1 = (
    ("random_unjam_v1", "sac", "full"),
    ("random_position_v1", "sac", "full"),
    ("random_unjam_v1", "ppo", "partial"),
    ("random_unjam_v1", "sac", "partial"),
)
GRIDS = {"v0": GRID, "v1": GRID_V1}
SEEDS = (1, 2, 3)
#: The pairs experiment (``--pairs``): (task, algo, observation, training pairs), trained on the
#: first n entries of the shipped train bank only (``subset_bank_file``).
PAIRS_GRID = (("random_unjam", "sac", "full", 512),)
PAIRS_SEEDS = (1, 2)
EVAL_FREQ = 10_000
EVAL_START = EVAL_START_VARYING
N_EVAL_EPISODES = 128
CHECKPOINT_FREQ = 10_000


def run_name(task: str, algo: str, observation: str, seed: int) -> str:
    return f"{task}_{algo}_{observation}_s{seed}"


def subset_bank_file(n_train: int, path: str | Path) -> Path:
    """A context bank file with the first ``n_train`` entries of the shipped train set and the
    shipped eval and extrap sets (same space and start kind, so the env accepts it as ``bank_file``)."""
    path = Path(path)
    banks, space, meta = B.load_banks(B.CONTEXT_SHIPPED_PATH)
    if not 1 <= n_train <= len(banks["train"]):
        raise ValueError(f"n_train must be in 1..{len(banks['train'])}, got {n_train}")
    if not path.is_file():
        t = banks["train"]
        sub = replace(t, **{f.name: np.asarray(getattr(t, f.name))[:n_train].copy() for f in fields(t) if f.name != "name"})
        path.parent.mkdir(parents=True, exist_ok=True)
        B.save_banks(path, {**banks, "train": sub}, space, meta["seed"], B.file_start(meta))
    return path


def _item(out, name, task, algo, obs, seed, timesteps, env_kwargs=None, force: bool = False) -> dict:
    return {"name": name, "args": {
        "algo": algo, "task": task, "observation": obs, "seed": int(seed), "out": str(Path(out) / name),
        "total_timesteps": timesteps, "env_kwargs": dict(env_kwargs or {}), "eval_freq": EVAL_FREQ, "eval_envs": 16,
        "n_eval_episodes": N_EVAL_EPISODES, "eval_bank": "eval", "eval_start": EVAL_START,
        "checkpoint_freq": CHECKPOINT_FREQ, "resume": True, "force": bool(force), "progress_bar": False,
        "torch_threads": 1, "numba_threads": 1}}


def check_seeds(seeds, flag: str = "--seeds") -> None:
    """Each seed once (a seed is a run directory: given twice, one directory would be trained by two
    processes at once)."""
    seen = set()
    for s in seeds:
        if s in seen:
            raise ValueError(f"{flag}: seed {s} is given twice (each seed is one run directory)")
        seen.add(s)


def grid_items(out: str, seeds=SEEDS, only=(), timesteps: int | None = None, grid=GRID, pairs: bool = False,
               force: bool = False) -> list[dict]:
    """The grid's runs as picklable dicts (``config.Args`` fields), longest first; with
    ``pairs`` the runs of ``PAIRS_GRID`` (seeds ``PAIRS_SEEDS``) after them; ``force``: each run
    replaces another run its directory holds."""
    check_seeds(seeds, "seeds")
    items = []
    for task, algo, obs in grid:
        for seed in seeds:
            name = run_name(task, algo, obs, seed)
            if not only or any(o in name for o in only):
                items.append(_item(out, name, task, algo, obs, seed, timesteps, force=force))
    if pairs:
        for task, algo, obs, n in PAIRS_GRID:
            for seed in PAIRS_SEEDS:
                name = f"{task}_{algo}_{obs}_pairs{n}_s{seed}"
                if not only or any(o in name for o in only):
                    bank = str(Path(out) / "banks" / f"train{n}.npz")
                    items.append(_item(out, name, task, algo, obs, seed, timesteps, {"bank_file": bank}, force))
    return items


@contextlib.contextmanager
def _environ(**values: str):
    """Set environment variables for the duration of the block, then restore them."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_item(item: dict) -> dict:
    """Worker body (top-level, picklable): train (or resume, or skip) one run of the grid."""
    from .train import train  # in the worker; one numba thread: the item's args carry numba_threads=1

    t0 = time.perf_counter()
    s = train(Args(**item["args"]))
    return {"name": item["name"], "completed": bool(s.get("completed")), "skipped": bool(s.get("skipped")),
            "num_timesteps": int(s.get("num_timesteps", 0)), "total_timesteps": int(s.get("total_timesteps", 0)),
            "wall_s": float(s.get("wall_s", 0.0)), "this_invocation_s": time.perf_counter() - t0,
            "last_eval": s.get("last_eval")}


def status(items: list[dict]) -> list[dict]:
    """Per run: "completed" | "partial (<steps> steps)" | "not started", with its wall time so far."""
    rows = []
    for it in items:
        out = Path(it["args"]["out"])
        if is_complete(out):
            r = json.loads((out / "run.json").read_text())
            rows.append({"name": it["name"], "status": "completed", "steps": r.get("num_timesteps"),
                         "wall_s": r.get("wall_s", 0.0), "cpu_s": r.get("cpu_s", 0.0),
                         "sessions": len(r.get("sessions", []))})
            continue
        ck = latest_checkpoint(out)
        if ck is not None:
            st = json.loads((ck / "state.json").read_text())
            rows.append({"name": it["name"], "status": "partial", "steps": st["num_timesteps"],
                         "wall_s": st.get("wall_s", 0.0), "cpu_s": st.get("cpu_s", 0.0),
                         "sessions": len(st.get("sessions", []))})
        else:
            rows.append({"name": it["name"], "status": "not started", "steps": 0, "wall_s": 0.0, "cpu_s": 0.0,
                         "sessions": 0})
    return rows


#: The files ``copy_model`` copies (besides eval/*.npz).
MODEL_FILES = ("model.zip", "vecnormalize.json", "run.json")


def check_outputs(items: list[dict], models: str | None = None, force: bool = False) -> set:
    """Before any run starts: each run directory that holds run files holds this run
    (``config.check_run_dir``), and each ``models/<run name>/`` that holds model files holds a copy
    of this run; else one-line ``ValueError``, unless ``force``. Returns the names of the runs
    whose directories ``force`` replaces."""
    from .train import planned_record

    replaced = set()
    for it in items:
        out = Path(it["args"]["out"])
        dst = Path(models) / it["name"] if models else None
        theirs = dst is not None and any((dst / f).exists() for f in MODEL_FILES)
        if not (theirs or any((out / f).exists() for f in RUN_FILES)):
            continue
        record = planned_record(Args(**it["args"]))
        if check_run_dir(out, record, True, force):
            replaced.add(it["name"])
        if theirs and not force and recorded(dst) != record:
            raise ValueError(refusal("--models", dst, "the files of another model"))
    return replaced


def copy_model(run_dir: str | Path, models_dir: str | Path) -> Path:
    """Copy a completed run's small files to ``models_dir/<run name>/``."""
    src, dst = Path(run_dir), Path(models_dir) / Path(run_dir).name
    (dst / "eval").mkdir(parents=True, exist_ok=True)
    for a, b in [(src / f, dst / f) for f in MODEL_FILES] + [(f, dst / "eval" / f.name) for f in (src / "eval").glob("*.npz")]:
        write_file(b, a.read_bytes())   # whole or not at all (a full disk)
        shutil.copystat(a, b)
    return dst


def run_grid(out: str, seeds=SEEDS, only=(), engine: str = "local", workers: int | None = 2,
             address: str | None = None, models: str | None = None, timesteps: int | None = None,
             progress: bool | None = None, log=print, pairs: bool = False, grid: str = "v0",
             force: bool = False) -> dict:
    """Run (or continue) every run of the grid (``GRIDS[grid]``) not completed yet; returns the
    grid summary (also written to ``<out>/grid.json``). ``out`` is locked meanwhile; a run
    directory (or a ``models`` copy) of another run is refused before anything runs, unless
    ``force`` (module docstring)."""
    items = grid_items(out, seeds, only, timesteps, GRIDS[grid], pairs=pairs, force=force)
    if not items:
        raise ValueError(f"no run of the grid matches --only {list(only)}")
    with DirectoryLock(out, "--out"):
        replaced = check_outputs(items, models, force)
        return _run(out, items, engine, workers, address, models, progress, log, replaced)


def _run(out, items, engine, workers, address, models, progress, log, replaced) -> dict:
    for it in items:  # the pairs experiment's bank files, made once here (deterministic subsets)
        bf = it["args"]["env_kwargs"].get("bank_file")
        if bf:
            subset_bank_file(int(Path(bf).stem.removeprefix("train")), bf)
    todo = [it for it in items if it["name"] in replaced or not is_complete(it["args"]["out"])]
    log(f"grid: {len(items)} runs, {len(items) - len(todo)} completed, {len(todo)} to run "
        f"(engine {engine}, workers {workers})")
    Path(out).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def on_result(i, r):
        if hasattr(r, "message"):
            log(f"  {todo[i]['name']}: FAILED {r.type}: {r.message}")
            return
        log(f"  {r['name']}: {'completed' if r['completed'] else 'stopped'} at {r['num_timesteps']} steps, "
            f"{r['wall_s'] / 60:.1f} min in all ({r['this_invocation_s'] / 60:.1f} now)"
            + (f", last eval success {100 * r['last_eval']['success_rate']:.1f} % heat "
               f"{1e3 * r['last_eval']['mean_heat']:.3f}e-3" if r.get("last_eval") else ""))
        if models and r["completed"]:
            copy_model(todo[i]["args"]["out"], models)

    # NUMBA_NUM_THREADS=1 is inherited by the spawned workers (one core per run) and restored
    # here afterwards: numba re-reads it at every compilation and refuses a value different from
    # the thread count it launched with, so leaving it set would break this process's next compile.
    # Not set at all when the runs go in this process (workers 1): numba_threads=1 does it there.
    in_process = engine == "local" and workers == 1
    with (contextlib.nullcontext() if in_process else _environ(NUMBA_NUM_THREADS="1")):
        results = parallel_map(run_item, todo, engine=engine, workers=workers, address=address,
                               progress=progress, desc="training grid", unit="run", errors="return",
                               on_result=on_result) if todo else []
    if models:
        for it in items:
            if is_complete(it["args"]["out"]):
                copy_model(it["args"]["out"], models)
    rows = status(items)
    summary = {"runs": rows, "n_completed": sum(r["status"] == "completed" for r in rows),
               "n_runs": len(rows), "core_hours": sum(r["wall_s"] or 0.0 for r in rows) / 3600.0,
               "cpu_core_hours": sum(r["cpu_s"] or 0.0 for r in rows) / 3600.0,
               "this_invocation_wall_s": time.perf_counter() - t0, "engine": engine, "workers": workers,
               "failed": [str(r) for r in results if hasattr(r, "message")]}
    write_file(Path(out) / "grid.json", json.dumps(summary, indent=2))
    return summary


def register(sub) -> None:
    p = sub.add_parser("train-grid", help="train (or continue) the whole grid of agents of the randomised tasks",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description=__doc__.splitlines()[0])
    p.add_argument("--out", default=f"{OUT_ROOT}/grid", help="directory of the runs (one subdirectory per run)")
    p.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="seeds")
    p.add_argument("--only", nargs="+", default=[], metavar="SUBSTRING",
                   help="only the runs whose name contains one of these (e.g. random_unjam_ppo_full)")
    p.add_argument("--engine", default="local", choices=["local", "ray"], help="local process pool or Ray")
    p.add_argument("--workers", type=int, default=2, help="runs at once (one core each)")
    p.add_argument("--address", default=None, help="Ray cluster address (engine ray; default: a private instance)")
    p.add_argument("--models", default=None, help="copy each completed run's model files to this directory")
    p.add_argument("--timesteps", type=int, default=None, help="override every run's budget (pilots)")
    p.add_argument("--grid", choices=tuple(GRIDS), default="v0",
                   help="v0: the randomised v0 ids' grid; v1: the v1 ids' (settled starts, the benchmark)")
    p.add_argument("--pairs", action="store_true",
                   help="also the pairs experiment: SAC (full) on random_unjam trained on 512 training pairs only")
    p.add_argument("--list", action="store_true", help="print the status of every run and exit")
    p.add_argument("--force", action="store_true",
                   help="replace another run that a run directory holds, or another model's copy in --models")
    p.set_defaults(func=_cmd)


def _cmd(a) -> int:
    for s in a.seeds:
        check_seed("--seeds", s)
    check_seeds(a.seeds)
    check_int("--workers", a.workers, 1, 4096)
    if a.timesteps is not None:
        check_int("--timesteps", a.timesteps, 1, 10**12)
    items = grid_items(a.out, a.seeds, a.only, a.timesteps, GRIDS[a.grid], pairs=a.pairs)
    if not items:
        raise ValueError(f"--only {a.only}: no run of the grid matches")
    if a.list:
        rows = status(items)
        for r in rows:
            print(f"{r['name']:40s} {r['status']:12s} {r['steps']:>8} steps  {r['wall_s'] / 60:7.1f} min  "
                  f"{r['sessions']} session(s)")
        print(f"so far: {sum(r['wall_s'] for r in rows) / 3600:.2f} run-hours of wall time (one core each), "
              f"{sum(r['cpu_s'] for r in rows) / 3600:.2f} CPU core-hours")
        return 0
    check_output_dir("--out", a.out)
    if a.models:
        check_output_dir("--models", a.models)
    s = run_grid(a.out, a.seeds, a.only, a.engine, a.workers, a.address, a.models, a.timesteps, pairs=a.pairs,
                 grid=a.grid, force=a.force)
    print(f"grid: {s['n_completed']}/{s['n_runs']} runs completed, {s['core_hours']:.2f} run-hours of wall time "
          f"(one core each), {s['cpu_core_hours']:.2f} CPU core-hours in all; wrote {a.out}/grid.json")
    if s["failed"]:
        print("failed runs:\n  " + "\n  ".join(s["failed"]))
        return 1
    return 0
