"""A generic, ordered, deterministic parallel map: a local process pool (default) or Ray.

``parallel_map(fn, items)`` returns ``[fn(item) for item in items]``, computed in parallel,
results in input order whatever order they finish in. ``parallel_imap`` is the lazy version: it
yields the results in input order as soon as each prefix is complete, submits at most ``window``
items ahead (``items`` may be an endless iterator) and cancels the rest when the consumer stops
(closes the generator). Both run the same worker code on the same inputs, so the results do not
depend on the engine or the number of workers, only on ``fn`` and the items (``fn`` must be a
deterministic function of its argument for that).

Requirements on ``fn`` and the items: ``fn`` a picklable top-level function (``module.name``,
importable by the workers; no lambdas, no closures), items and results picklable. With the
local engine the workers are started with the ``spawn`` method (safe next to threads: numba's,
torch's, zarr's), so a script that calls ``parallel_map`` at its top level must guard it with
``if __name__ == "__main__":`` as for any ``multiprocessing`` program.

Engines:

* ``"local"``: ``concurrent.futures.ProcessPoolExecutor`` (spawn) with ``workers`` processes
  (default: the CPU count, at most one per item); ``workers=1`` runs in the calling process
  (no pool: no start-up cost, the same results). A daemonic process (e.g. a worker of another
  pool) cannot have children; there the map runs in-process as with ``workers=1``. Pool workers
  die with the driver (``PR_SET_PDEATHSIG`` on Linux), so a killed driver leaves no orphans.
* ``"ray"``: one Ray task per item (``num_cpus=1``), at most ``workers`` in flight (default: all
  of ``window``), on a private local Ray instance by default or on the cluster at ``address``
  (``"auto"``: the one started with ``ray start``; ``"HOST:PORT"``, ``"ray://HOST:PORT"``). If Ray
  is already initialised in this process, that instance is used as it is and left running.

Errors are reported per item: an item whose ``fn`` raises (or whose worker dies) does not stop
the others. ``parallel_map`` then raises ``ParallelMapError`` at the end; its ``errors`` lists
one ``ItemError`` (index, item, exception type, message, worker traceback) per failed item and
its ``results`` holds every result in input order, with the ``ItemError`` in place of the
failed ones (``errors="return"`` returns that list instead of raising). ``parallel_imap`` yields
``ItemError`` objects in place with ``errors="return"``, and raises ``ParallelMapError`` at the
first failed item in order otherwise. ``on_result(index, result)`` is called in the driver
process as each item finishes (completion order, failures included as ``ItemError``): a hook
for checkpointing or logging, e.g. of a resumable grid of training runs. Ctrl-C stops the
workers at once.

Progress (``progress_bar``): on a terminal, a tqdm bar over the items (rate and time left);
when stderr is not a terminal (a log file, a pipe), one-line records ``LogProgress`` instead,
at least every ``LOG_INTERVAL`` (30) seconds while the work runs, each with the count, the rate
and the time left (``desc: 12/40 chunks (30 %), 0.85 chunks/s, ETA 33 s, elapsed 14 s``), and a
last one when the work ends. The rate and the ETA of a record are those of the recent items
(``RATE_SMOOTHING``, as the terminal bar's), not the average since the start, so that they
hold after a phase that ran at another pace (the first items paying the kernels' compilation, a
run of fast or cached items, then slower ones). ``progress=None`` (default) shows either; ``progress=True`` also
writes the last record of a short run (under ``LOG_INTERVAL``) to a log; ``False`` hides both.

    >>> from slider_env.parallel import parallel_map
    >>> parallel_map(abs, [-3, 2, -1], workers=1)
    [3, 2, 1]
"""

from __future__ import annotations

import collections
import math
import multiprocessing as mp
import os
import sys
import threading
import time
import traceback
from dataclasses import dataclass

ENGINES = ("local", "ray")
ERROR_MODES = ("raise", "return")


@dataclass(frozen=True)
class ItemError:
    """The failure of one item: its index in the input, the item, and what went wrong."""

    index: int
    item: object
    type: str
    message: str
    traceback: str = ""

    def __str__(self) -> str:
        return f"item {self.index} ({self.item!r}): {self.type}: {self.message}"


class ParallelMapError(RuntimeError):
    """Some items failed. ``errors``: their ``ItemError``; ``results``: every result in input
    order with the ``ItemError`` in place of the failed ones (None from ``parallel_imap``)."""

    def __init__(self, errors: list, results: list | None, n_items: int | None):
        self.errors = list(errors)
        self.results = results
        total = f" of {n_items}" if n_items is not None else ""
        lines = [f"{len(self.errors)}{total} item(s) failed:"]
        lines += [f"  {e}" for e in self.errors[:20]]
        if len(self.errors) > 20:
            lines.append(f"  ... and {len(self.errors) - 20} more")
        super().__init__("\n".join(lines))


# ---------------------------------------------------------------------------- worker side
def _call(fn, item):
    """Run fn(item) in a worker; an exception is returned as text (exceptions need not pickle)."""
    try:
        return True, fn(item)
    except Exception as e:  # noqa: BLE001 - reported per item
        return False, (type(e).__name__, str(e), traceback.format_exc())


def _init_worker(parent_pid: int) -> None:
    die_with_parent(parent_pid)


def die_with_parent(parent_pid: int) -> None:
    """In a worker process: be killed when the driver ``parent_pid`` dies, whatever kills it
    (``PR_SET_PDEATHSIG`` on Linux), and exit at once if it is gone already."""
    if sys.platform.startswith("linux"):
        try:  # die with the driver, whatever kills it
            import ctypes
            import signal

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except Exception:  # pragma: no cover
            pass
    if os.getppid() != parent_pid:  # the driver died before prctl took effect
        os._exit(1)


# ---------------------------------------------------------------------------- checks
def _check_workers(workers):
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1 or None, got {workers!r}")
    return int(workers)


def _check_common(fn, engine, workers, address, errors):
    if not callable(fn):
        raise ValueError(f"fn must be callable, got {fn!r}")
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if address is not None and engine != "ray":
        raise ValueError("address is only used with engine 'ray'")
    if errors not in ERROR_MODES:
        raise ValueError(f"errors must be one of {ERROR_MODES}, got {errors!r}")
    return _check_workers(workers)


def _in_bootstrap() -> bool:
    """True while a spawned child imports its parent's main module (multiprocessing's own test)."""
    return bool(getattr(mp.current_process(), "_inheriting", False))


#: Seconds between two progress records when stderr is not a terminal (``LogProgress``).
LOG_INTERVAL = 30.0
#: When the last progress record (or ``log_line``) was written by this process: any running
#: ``LogProgress`` writes one ``interval`` after it (besides its own every ``interval``), so
#: phases that follow one another leave no longer silence in a log than one interval.
_LAST_LINE = [time.monotonic()]
_WRITE_LOCK = threading.Lock()


def log_line(msg: str) -> None:
    """Write one line to stderr (flushed) and count it as a progress record (``LogProgress``)."""
    with _WRITE_LOCK:
        sys.stderr.write(msg.rstrip("\n") + "\n")
        sys.stderr.flush()
        _LAST_LINE[0] = time.monotonic()


def format_duration(s: float) -> str:
    """'45 s', '1.6 min', '2.3 h'."""
    if not math.isfinite(s):
        return "?"
    if s < 10:
        return f"{s:.1f} s"
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def _count(x, scale: bool) -> str:
    x = int(x)
    if not scale or abs(x) < 10_000:
        return f"{x:,}"
    for div, suf in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.3g}{suf}"
    return str(x)  # pragma: no cover


def _rate(r: float, unit: str) -> str:
    if r >= 10_000:
        return f"{_count(r, True)} {unit}/s"
    if r >= 1 or r == 0:
        return f"{r:.3g} {unit}/s"
    if r * 60 >= 1:
        return f"{r * 60:.3g} {unit}/min"
    return f"{r * 3600:.3g} {unit}/h"


#: ``LogProgress``'s rate and ETA are those of the last ``RATE_WINDOW`` updates.
RATE_WINDOW = 16


class LogProgress:
    """Progress as one-line records for a log file: ``tqdm``'s ``update``, ``set_postfix_str``
    and ``close`` (and ``n``), printing ``desc: n/total unit (pct), rate, ETA, elapsed``.

    The rate of a record (and its ETA) is that of the last ``RATE_WINDOW`` updates, from the
    first update on: neither the wait for the first item (a pool's start, the kernels'
    compilation) nor a run of fast (e.g. cached) items long past sets it, and a wait since the
    last update longer than the window's pace slows it (one long item). Until two updates
    came, and in the last record, it is the mean rate since the start.

    A record is written every ``interval`` seconds, by ``update`` or, when no update comes (one
    long item), by a heartbeat thread, and also when no line at all was written in the process
    for ``interval`` seconds (``_LAST_LINE``): a running phase writes a line at least every
    ``interval`` seconds (unless a C call holds the GIL that long). ``close`` writes a
    last record when an earlier one was written or ``final`` is set. The rate is that of this
    session (``initial`` units were done before it and count towards ``n`` only)."""

    def __init__(self, total, desc: str, unit: str, interval: float | None = None, initial: int = 0,
                 unit_scale: bool = False, final: bool = False):
        self.total = None if total is None else int(total)
        self.desc, self.unit, self.unit_scale, self.final = desc, unit, bool(unit_scale), bool(final)
        self.interval = float(LOG_INTERVAL if interval is None else interval)
        self.n = self.initial = int(initial)
        self._window = collections.deque(maxlen=RATE_WINDOW + 1)  # (time, n) of the last updates
        self.postfix = ""
        self.records = 0
        self.t0 = time.monotonic()
        self._last = self.t0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._beat, name=f"progress {desc}", daemon=True)
        self._thread.start()

    # the part of tqdm's interface the package uses
    def update(self, n=1) -> None:
        with self._lock:
            n = int(n)
            self.n += n
            if n > 0:
                self._window.append((time.monotonic(), self.n))
            due = self._due()
        if due:
            self._record()

    def set_postfix_str(self, s="", refresh=False) -> None:
        with self._lock:
            self.postfix = str(s)

    def refresh(self) -> None:
        self._record()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        if self.records or self.final:
            self._record(last=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # records
    def _due(self) -> bool:
        now = time.monotonic()
        return now - self._last >= self.interval or now - _LAST_LINE[0] >= self.interval

    def _beat(self) -> None:
        tick = max(min(self.interval / 10.0, 1.0), 0.01)
        while not self._stop.wait(tick):
            with self._lock:
                due = self._due()
            if due and not self._stop.is_set():
                self._record()

    def line(self, last: bool = False) -> str:
        """The record's text (without the newline)."""
        with self._lock:
            n, post = self.n, self.postfix
            window = list(self._window)
        now = time.monotonic()
        el = now - self.t0
        done = n - self.initial
        c = lambda x: _count(x, self.unit_scale)  # noqa: E731
        head = f"{self.desc}: {c(n)}/{c(self.total)} {self.unit}" if self.total else f"{self.desc}: {c(n)} {self.unit}"
        if self.total:
            head += f" ({100.0 * n / self.total:.0f} %)"
        rate = done / el if el > 0 else 0.0
        if len(window) >= 2 and not last:
            (t_a, n_a), (t_b, n_b) = window[0], window[-1]
            per_update = (t_b - t_a) / (len(window) - 1)
            # the window's pace, slowed by a wait since its last update longer than that pace
            span = (t_b - t_a) + max(now - t_b - per_update, 0.0)
            if span > 0:
                rate = (n_b - n_a) / span
        if last:
            parts = [f"done in {format_duration(el)}"] + ([_rate(rate, self.unit)] if done > 0 else [])
        elif done > 0:
            parts = [_rate(rate, self.unit)]
            if self.total:
                parts.append(f"ETA {format_duration(max(self.total - n, 0) / rate) if rate > 0 else '?'}")
            parts.append(f"elapsed {format_duration(el)}")
        else:
            parts = [f"elapsed {format_duration(el)}, none done yet"]
        return head + ", " + ", ".join(parts) + (f"; {post}" if post else "")

    def _record(self, last: bool = False) -> None:
        text = self.line(last)
        with self._lock:
            self._last = time.monotonic()
            self.records += 1
        log_line(text)


def progress_bar(total, progress, desc, unit, *, initial: int = 0, unit_scale: bool = False,
                 interval: float | None = None):
    """The progress display of this package: shown when ``progress`` (None: always, False:
    never); on a terminal a tqdm bar (refreshed every 0.5 s), otherwise (a log file, a pipe) a
    ``LogProgress`` writing one-line records every ``interval`` (default ``LOG_INTERVAL``)
    seconds. ``progress=True`` also writes the last record of a run shorter than that."""
    from tqdm import tqdm

    tty = sys.stderr.isatty()
    if progress is not None and not progress:
        return tqdm(total=total, disable=True)
    if not tty:
        return LogProgress(total, desc, unit, interval=interval, initial=initial, unit_scale=unit_scale,
                           final=bool(progress))
    return tqdm(total=total, initial=initial, desc=desc, unit=unit, unit_scale=unit_scale, dynamic_ncols=True,
                mininterval=0.5, smoothing=0.1, file=sys.stderr)


# ---------------------------------------------------------------------------- engines
def _completions_inprocess(fn, it):
    for i, item in it:
        yield i, item, _call(fn, item)


def _completions_pool(fn, it, workers, window):
    """(index, item, (ok, value)) in completion order, at most ``window`` items in flight."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(os.getpid(),))
    pending: dict = {}
    finished = False
    try:
        exhausted = False
        while True:
            while not exhausted and len(pending) < window:
                try:
                    i, item = next(it)
                except StopIteration:
                    exhausted = True
                    break
                pending[ex.submit(_call, fn, item)] = (i, item)
            if not pending:
                break
            done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            for f in sorted(done, key=lambda f: pending[f][0]):
                i, item = pending.pop(f)
                try:
                    res = f.result()
                except BaseException as e:  # the worker died (BrokenProcessPool), or unpicklable result
                    if isinstance(e, KeyboardInterrupt):
                        raise
                    res = (False, (type(e).__name__, str(e) or repr(e), ""))
                yield i, item, res
        finished = True
    finally:
        if not finished:
            # stopped early (the consumer closed the generator, Ctrl-C, an error): stop the
            # workers now rather than after their current item
            for p in list((getattr(ex, "_processes", None) or {}).values()):
                try:
                    p.terminate()
                except Exception:  # pragma: no cover
                    pass
        ex.shutdown(wait=finished, cancel_futures=True)


def init_ray(address, workers):
    """Import Ray and connect: ``address`` None or "local" starts a private instance on this
    machine (loopback interface, ``workers`` CPUs, no dashboard, no usage reporting), any other
    address joins that cluster; an already initialised Ray is used as it is. Returns ``(ray,
    own)``, ``own`` True when this call initialised it (the caller shuts it down)."""
    try:
        import ray
    except ModuleNotFoundError:  # pragma: no cover
        raise ValueError("engine 'ray' needs Ray, of the cluster extra: pip install 'slider-chain[cluster]'") from None
    own = False
    if not ray.is_initialized():
        if address in (None, "local"):
            # a private instance on this machine, on the loopback interface, no usage reporting
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            ray.init(address="local", num_cpus=workers, include_dashboard=False,
                     _node_ip_address="127.0.0.1", log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        own = True
    return ray, own


def _completions_ray(fn, it, workers, window, address):
    ray, own = init_ray(address, workers)
    task = ray.remote(num_cpus=1)(_call)
    limit = min(workers or window, window)
    pending: dict = {}
    try:
        exhausted = False
        while True:
            while not exhausted and len(pending) < limit:
                try:
                    i, item = next(it)
                except StopIteration:
                    exhausted = True
                    break
                pending[task.remote(fn, item)] = (i, item)
            if not pending:
                break
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                i, item = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except ray.exceptions.RayError as e:  # the worker or its node died
                    res = (False, (type(e).__name__, str(e), ""))
                yield i, item, res
    finally:
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # pragma: no cover
                pass
        if own:
            ray.shutdown()


def _completions(fn, items, engine, workers, address, window, n_items):
    """Dispatch to an engine; yields (index, item, (ok, value)) in completion order."""
    it = enumerate(items)
    if engine == "ray":
        return _completions_ray(fn, it, workers, window, address)
    if _in_bootstrap():
        raise RuntimeError(
            "parallel_map was called while a spawned worker imports its parent's main module: "
            "guard the main script's top level with `if __name__ == '__main__':` (multiprocessing "
            "with the spawn start method requires it)")
    k = workers or (os.cpu_count() or 1)
    if n_items is not None:
        k = min(k, n_items)
    if k <= 1 or mp.current_process().daemon:
        return _completions_inprocess(fn, it)
    return _completions_pool(fn, it, k, max(window, k))


def _item_error(i, item, value) -> ItemError:
    t, msg, tb = value
    return ItemError(i, item, t, msg, tb)


# ---------------------------------------------------------------------------- API
def parallel_map(fn, items, *, engine: str = "local", workers: int | None = None,
                 address: str | None = None, progress: bool | None = None, desc: str = "map",
                 unit: str = "item", errors: str = "raise", on_result=None) -> list:
    """``[fn(x) for x in items]`` in parallel, in input order (see the module docstring).

    Args:
        fn: a picklable top-level function of one argument.
        items: an iterable of picklable arguments (consumed into a list).
        engine: "local" (process pool, default) or "ray".
        workers: processes (local; default the CPU count, at most one per item; 1 = in this
            process) or Ray tasks in flight (default: all items).
        address: Ray cluster address (engine "ray" only); None starts a private local instance.
        progress: progress over the items (``progress_bar``; default: a tqdm bar on a
            terminal, one-line records every ``LOG_INTERVAL`` s otherwise; False: none).
        desc, unit: the bar's label and unit.
        errors: "raise" (``ParallelMapError`` after every item has finished) or "return"
            (``ItemError`` objects in place of the failed items' results).
        on_result: called as ``on_result(index, result_or_ItemError)`` in this process as each
            item finishes (completion order).

    Returns the list of results in input order.
    """
    workers = _check_common(fn, engine, workers, address, errors)
    items = list(items)
    n = len(items)
    results: list = [None] * n
    failed: list = []
    bar = progress_bar(n, progress, desc, unit)
    try:
        for i, item, (ok, value) in _completions(fn, items, engine, workers, address,
                                                 window=max(n, 1), n_items=n):
            if not ok:
                value = _item_error(i, item, value)
                failed.append(value)
            results[i] = value
            bar.update(1)
            if failed:
                bar.set_postfix_str(f"{len(failed)} failed", refresh=False)
            if on_result is not None:
                on_result(i, value)
    finally:
        bar.close()
    if failed and errors == "raise":
        raise ParallelMapError(sorted(failed, key=lambda e: e.index), results, n)
    return results


def parallel_imap(fn, items, *, engine: str = "local", workers: int | None = None,
                  address: str | None = None, window: int | None = None,
                  progress: bool | None = None, total: int | None = None, desc: str = "map",
                  unit: str = "item", errors: str = "raise"):
    """Lazy, ordered ``fn(x) for x in items`` in parallel (see the module docstring).

    ``items`` may be endless (e.g. ``itertools.count()``); at most ``window`` items are in
    flight (default: 2 x workers, at least 2). Results are yielded in input order. Closing the
    generator (``break`` in a ``for`` loop, then ``close()`` or garbage collection; or use it in
    a ``with contextlib.closing(...)`` block) cancels what is still pending. ``total``: the
    bar's total (e.g. the number of results the consumer will take). Other arguments as
    ``parallel_map``.
    """
    workers = _check_common(fn, engine, workers, address, errors)
    if window is not None and (isinstance(window, bool) or not isinstance(window, int) or window < 1):
        raise ValueError(f"window must be an integer >= 1 or None, got {window!r}")
    return _imap(fn, items, engine, workers, address, window, progress, total, desc, unit, errors)


def _imap(fn, items, engine, workers, address, window, progress, total, desc, unit, errors):
    k = workers or (os.cpu_count() or 1)
    win = window or max(2, 2 * k)
    try:
        n_items = len(items)
    except TypeError:
        n_items = None
    bar = progress_bar(total if total is not None else n_items, progress, desc, unit)
    buffer: dict = {}
    nxt = 0
    gen = _completions(fn, items, engine, workers, address, win, n_items)
    try:
        for i, item, (ok, value) in gen:
            buffer[i] = (ok, item, value)
            while nxt in buffer:
                ok_, item_, value_ = buffer.pop(nxt)
                if not ok_:
                    err = _item_error(nxt, item_, value_)
                    if errors == "raise":
                        raise ParallelMapError([err], None, None)
                    value_ = err
                nxt += 1
                bar.update(1)
                yield value_
    finally:
        gen.close()
        bar.close()


__all__ = ["parallel_map", "parallel_imap", "progress_bar", "LogProgress", "log_line", "ItemError", "ParallelMapError", "ENGINES"]
