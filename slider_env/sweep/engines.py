"""Running sweeps: a local process pool by default, Ray tasks on request; resumable.

``run_sweep(sweep, store)`` prepares one group per run in the store (``store.SweepStore``),
skips complete runs, and simulates the others from their last commit:

- ``engine="local"`` (default): a ``concurrent.futures.ProcessPoolExecutor`` (spawn context) of
  ``workers`` processes, one run per task; ``workers=1`` runs in the calling process.
- ``engine="ray"``: the same runs as Ray tasks (``num_cpus=1`` each), on a private local Ray
  instance by default, or on the cluster at ``address`` (``"auto"``: the one started with
  ``ray start``; ``"HOST:PORT"`` or ``"ray://HOST:PORT"``). If Ray is already initialised in
  this process, that instance is used as is.

Data flow: a worker computes a run segment by segment (``iter_segments``: the same code for
both engines, and the same chunking as ``simulate``) and sends each segment (its records,
spring lengths and the chain state at its end) to the driver: through a bounded
``multiprocessing`` queue for the pool, as the streamed results of a Ray generator task for
Ray. The driver is the only process that writes the store: it commits each segment as it
arrives (see ``store`` for the protocol) and advances a progress bar over the whole sweep
(half-cycles done, half-cycles per second, time left; runs complete in the postfix; one-line
records every 30 s instead when stderr is not a terminal: ``parallel.progress_bar``). So the
store only has to live on the driver's disk, even on a cluster, zarr's one-writer-per-group
rule holds trivially, and workers orphaned by a killed driver cannot write anything (pool
workers also die with the driver: ``PR_SET_PDEATHSIG`` on Linux, and they check their parent
before each send; Ray ends a driver's tasks when it exits).

Both engines run the identical worker code on identical inputs, and the dynamics is
deterministic given the state at rest, so they give bit-for-bit identical stores, equal to
``simulate`` with the same arguments. (On a heterogeneous cluster this assumes the numba
kernels round identically on every node's CPU; they use no fast-math.)

A run that fails (e.g. ``RearrangementError``) keeps its committed segments; the other runs go
on, and ``run_sweep`` raises ``SweepError`` at the end, listing the failures.
"""

from __future__ import annotations

import os
import queue as queue_mod
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..parallel import die_with_parent, progress_bar
from .grid import DEFAULT_CHUNK, RunSpec, Sweep
from .store import RunInfo, SweepStore, _state_vector, next_segment

ENGINES = ("local", "ray")


class SweepError(RuntimeError):
    """Some runs of a sweep failed; ``report`` (``SweepReport``) says which and why."""

    def __init__(self, report: "SweepReport"):
        self.report = report
        lines = [f"{len(report.failed)} of {len(report.run_ids)} run(s) failed "
                 "(their committed half-cycles are kept; rerun to retry):"]
        lines += [f"  {rid}: {msg}" for rid, msg in report.failed.items()]
        super().__init__("\n".join(lines))


@dataclass
class SweepReport:
    store: str
    engine: str
    run_ids: list
    skipped: list = field(default_factory=list)    # complete before this call
    completed: list = field(default_factory=list)  # completed by this call
    failed: dict = field(default_factory=dict)     # run_id -> message
    half_cycles: int = 0                           # simulated by this call (warm-up included)
    wall_s: float = 0.0

    @property
    def half_cycles_per_s(self) -> float:
        return self.half_cycles / self.wall_s if self.wall_s > 0 else 0.0

    def summary(self) -> str:
        return (f"{len(self.run_ids)} run(s) in {self.store}: {len(self.completed)} completed now, "
                f"{len(self.skipped)} already complete, {len(self.failed)} failed; "
                f"{self.half_cycles} half-cycles in {self.wall_s:.1f} s "
                f"({self.half_cycles_per_s:.0f}/s, engine {self.engine})")


def _describe(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


# ---------------------------------------------------------------------------- worker side
def iter_segments(spec: RunSpec, done: int = 0, state=None):
    """Simulate ``spec`` from ``done`` committed half-cycles and chain state ``state`` (a vector
    (u, theta, offset), None for the seeded initial state) and yield one dict per segment:
    run_id, start, n, rec [n, R_SIZE] (None in the warm-up), springs (None if not recorded or in
    the warm-up) and state (the vector at the segment's end)."""
    from ..chain import Chain, ChainState, fixed_amplitude_targets
    from ..simulate import next_target_sign

    chain = Chain(spec.params, seed=spec.seed)
    if state is not None:
        v = np.array(state, dtype=np.float64)
        if v.shape != (spec.params.n_sliders + 2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"run {spec.run_id}: invalid resume state of shape {v.shape}")
        # The store checked the state's checksum; it must also be at rest (validate_state's
        # tolerance covers the rounding of every state the kernels produce).
        chain.set_state(ChainState(v[:-2].copy(), float(v[-2]), float(v[-1])))
    elif done:
        raise ValueError(f"run {spec.run_id}: resuming after {done} half-cycles needs a state")
    while True:
        n, recorded = next_segment(done, spec.warmup, spec.half_cycles, spec.chunk)
        if n == 0:
            return
        targets = fixed_amplitude_targets(spec.two_amp, n, next_target_sign(chain.state))
        rec = springs = None
        if recorded:
            rec, springs = chain.run(targets, record_springs=spec.record_springs)
            if not spec.record_springs:
                springs = None
        else:
            chain.run(targets, record_springs=False)
        st = chain.state
        yield {"run_id": spec.run_id, "start": done, "n": n, "rec": rec, "springs": springs,
               "state": _state_vector(st.u, st.theta, st.offset)}
        done += n


_WORKER: dict = {}


def _init_pool_worker(q, stop, parent_pid):
    _WORKER.update(queue=q, stop=stop, parent=parent_pid)
    # A worker that stops (Ctrl-C, driver gone) must not wait at exit for its unsent segments
    # to be flushed into a queue that nobody reads any more.
    q.cancel_join_thread()
    die_with_parent(parent_pid)


def _send(msg) -> None:
    q = _WORKER["queue"]
    while True:
        if _WORKER["stop"].is_set() or os.getppid() != _WORKER["parent"]:
            os._exit(1)  # the driver is gone or gave up: nothing may be sent, nothing written
        try:
            q.put(msg, timeout=0.5)
            return
        except queue_mod.Full:
            continue


def _pool_task(spec_dict: dict, done: int, state) -> None:
    spec = RunSpec.from_dict(spec_dict)
    try:
        for seg in iter_segments(spec, done, state):
            _send(("seg", seg))
    except Exception as e:
        _send(("end", spec.run_id, _describe(e)))
        return
    _send(("end", spec.run_id, None))


def _ray_task(spec_dict: dict, done: int, state):
    """Body of the Ray generator task (wrapped by ``ray.remote`` in ``_run_ray``)."""
    spec = RunSpec.from_dict(spec_dict)
    try:
        for seg in iter_segments(spec, done, state):
            yield ("seg", seg)
    except Exception as e:
        yield ("end", spec.run_id, _describe(e))
        return
    yield ("end", spec.run_id, None)


# ---------------------------------------------------------------------------- driver side
class _Driver:
    """Commits incoming segments and keeps the progress bar and the report."""

    def __init__(self, writers, report: SweepReport, progress, on_commit, desc: str = "sweep"):
        self.writers = {w.run_id: w for w in writers}
        self.report = report
        self.on_commit = on_commit
        self.ended: dict[str, str | None] = {}
        total = sum(w.total for w in writers)
        initial = sum(w.done for w in writers)
        self.n_complete = sum(w.complete for w in writers)
        # a tqdm bar on a terminal, one-line records every 30 s in a log (parallel.progress_bar)
        self.bar = progress_bar(total, progress, desc, "hc", initial=initial, unit_scale=True)
        self._postfix()

    def _postfix(self):
        self.bar.set_postfix_str(f"runs {self.n_complete}/{len(self.writers)}", refresh=False)

    def segment(self, seg) -> None:
        w = self.writers[seg["run_id"]]
        if not w.commit(seg["start"], seg["n"], seg["rec"], seg["springs"], seg["state"]):
            return
        self.report.half_cycles += seg["n"]
        if w.complete:
            self.n_complete += 1
            self.report.completed.append(w.run_id)
            self._postfix()
        self.bar.update(seg["n"])
        if self.on_commit is not None:
            self.on_commit(w.run_id, w.done, w.total)

    def end(self, run_id: str, error) -> None:
        if run_id in self.ended:
            return
        w = self.writers[run_id]
        if error is None and not w.complete:
            error = f"the worker stopped after {w.done}/{w.total} half-cycles without an error"
        self.ended[run_id] = error
        if error is not None:
            self.report.failed[run_id] = error

    def handle(self, msg) -> None:
        if msg[0] == "seg":
            self.segment(msg[1])
        else:
            self.end(msg[1], msg[2])

    def close(self):
        self.bar.close()


def _run_inprocess(todo, driver: _Driver) -> None:
    for w in todo:
        try:
            for seg in iter_segments(w.spec, w.done, w.resume_state()):
                driver.segment(seg)
        except Exception as e:
            driver.end(w.run_id, _describe(e))
        else:
            driver.end(w.run_id, None)


def _run_pool(todo, driver: _Driver, workers: int) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")  # the driver runs zarr's I/O thread: never fork it
    q = ctx.Queue(maxsize=2 * workers + 2)
    stop = ctx.Event()
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_pool_worker,
                             initargs=(q, stop, os.getpid()))
    finished = False
    try:
        futures = {ex.submit(_pool_task, w.spec.to_dict(), w.done, w.resume_state()): w.run_id
                   for w in todo}
        while len(driver.ended) < len(todo):
            try:
                msg = q.get(timeout=0.2)
            except queue_mod.Empty:
                # A worker that died hard (segfault, OOM kill) never reports: its future fails.
                for f, rid in futures.items():
                    if rid not in driver.ended and f.done() and f.exception() is not None:
                        driver.end(rid, _describe(f.exception()))
                continue
            driver.handle(msg)
        finished = True
    finally:
        stop.set()
        if not finished:
            # Interrupted (Ctrl-C, an I/O error): stop the workers now rather than after their
            # current segment; nothing of theirs is committed any more anyway.
            for p in list(getattr(ex, "_processes", {}).values()):
                try:
                    p.terminate()
                except Exception:
                    pass
        ex.shutdown(wait=finished, cancel_futures=True)


def _run_ray(todo, driver: _Driver, address, workers) -> None:
    from ..parallel import init_ray

    ray, own = init_ray(address, workers)
    task = ray.remote(num_cpus=1)(_ray_task)
    pending = deque(todo)
    limit = workers or len(todo)
    gens: dict = {}
    try:
        while pending or gens:
            while pending and len(gens) < limit:
                w = pending.popleft()
                gens[task.remote(w.spec.to_dict(), w.done, w.resume_state())] = w.run_id
            ready, _ = ray.wait(list(gens), num_returns=1, timeout=1.0)
            for g in ready:
                rid = gens[g]
                try:
                    ref = next(g)
                except StopIteration:
                    del gens[g]
                    driver.end(rid, None)  # no-op if the task reported its end
                    continue
                try:
                    msg = ray.get(ref)
                except ray.exceptions.RayError as e:  # worker or node died
                    del gens[g]
                    driver.end(rid, _describe(e))
                    continue
                driver.handle(msg)
    finally:
        for g in gens:
            try:
                ray.cancel(g, force=True)
            except Exception:
                pass
        if own:
            ray.shutdown()


def _check_workers(workers):
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return int(workers)


def run_sweep(sweep, store, engine: str = "local", address: str | None = None,
              workers: int | None = None, progress: bool | None = None,
              on_commit=None, desc: str = "sweep") -> SweepReport:
    """Run every incomplete run of ``sweep`` (a ``Sweep``, or one ``RunSpec``) into ``store``.

    Args:
        sweep: the runs; runs already in the store continue from their last commit, complete
            ones are skipped, a larger ``half_cycles`` extends a stored run.
        store: path of the store (created if missing), or a ``SweepStore`` opened with mode "a".
        engine: "local" (process pool) or "ray".
        address: Ray cluster address (engine "ray" only); None starts a private local instance.
        workers: processes (local; default: CPU count, at most one per run; 1 = in this
            process), or the most Ray tasks in flight (default: all runs).
        progress: show the progress (default: a bar on a terminal, one-line records every
            30 s when stderr is not a terminal, as in a log file; False: none).
        on_commit: called as on_commit(run_id, done, total) after each committed segment.
        desc: the progress display's label (what runs, e.g. "reproduce --quick: figure runs").

    Returns a ``SweepReport``; raises ``SweepError`` (after finishing the other runs) if any
    run failed.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if address is not None and engine != "ray":
        raise ValueError("an address is only used with engine 'ray'")
    workers = _check_workers(workers)
    if isinstance(sweep, RunSpec):
        sweep = Sweep((sweep,))
    if not isinstance(sweep, Sweep):
        raise ValueError(f"sweep must be a Sweep or RunSpec, got {type(sweep).__name__}")
    own = not isinstance(store, SweepStore)
    st = SweepStore(store, mode="a") if own else store
    t0 = time.perf_counter()
    try:
        writers = [st.prepare(spec) for spec in sweep]
        todo = [w for w in writers if not w.complete]
        report = SweepReport(store=str(st.path), engine=engine, run_ids=[w.run_id for w in writers],
                             skipped=[w.run_id for w in writers if w.complete])
        driver = _Driver(writers, report, progress, on_commit, desc)
        try:
            if todo:
                if engine == "ray":
                    _run_ray(todo, driver, address, workers)
                else:
                    k = min(workers or (os.cpu_count() or 1), len(todo))
                    if k <= 1:
                        _run_inprocess(todo, driver)
                    else:
                        _run_pool(todo, driver, k)
        finally:
            driver.close()
    finally:
        if own:
            st.close()
    report.wall_s = time.perf_counter() - t0
    if report.failed:
        raise SweepError(report)
    return report


def run_to_store(store, params=None, two_amp: float = 0.0074, half_cycles: int = 2000,
                 warmup: int = 0, seed: int = 0, record_springs: bool = True,
                 chunk: int = DEFAULT_CHUNK, progress: bool | None = None) -> RunInfo:
    """One resumable long run: ``simulate``'s arguments, results committed to ``store``.

    Runs in this process; interrupted (even by SIGKILL) and called again with the same
    arguments it continues from its last commit; with a larger ``half_cycles`` it extends the
    stored run. Errors of the simulation (``RearrangementError``) propagate; the committed part
    stays. Returns the run's ``RunInfo``; read the data with
    ``load_run(store, info.run_id)`` (a ``HalfCycleRecords``, equal to ``simulate(...).records``).
    """
    from ..params import ChainParams

    spec = RunSpec(params=params if params is not None else ChainParams(), two_amp=two_amp,
                   seed=seed, half_cycles=half_cycles, warmup=warmup,
                   record_springs=record_springs, chunk=chunk)
    with SweepStore(store, mode="a") as st:
        w = st.prepare(spec)
        report = SweepReport(store=str(st.path), engine="inprocess", run_ids=[w.run_id])
        driver = _Driver([w], report, progress, None, "run_to_store")
        try:
            for seg in iter_segments(w.spec, w.done, w.resume_state()):
                driver.segment(seg)
        finally:
            driver.close()
        return st.info(w.run_id)
