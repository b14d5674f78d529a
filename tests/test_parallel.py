"""slider_env.parallel: the ordered, deterministic parallel map (local pool, in-process, Ray)."""

import itertools
import math
import os
import time

import pytest

from slider_env.parallel import ItemError, ParallelMapError, parallel_imap, parallel_map


def slow_square(x):
    """Later items finish first, so the results arrive out of order."""
    time.sleep(0.02 * (5 - x % 5))
    return x * x


def fail_on_three(x):
    if x == 3:
        raise ValueError(f"bad item {x}")
    return -x


def pid_of(_):
    return os.getpid()


def die(x):
    if x == 1:
        os._exit(7)  # a worker that dies hard
    return x


@pytest.mark.parametrize("workers", [1, 2])
def test_results_in_input_order(workers):
    items = list(range(10))
    seen = []
    out = parallel_map(slow_square, items, workers=workers, progress=False,
                       on_result=lambda i, r: seen.append((i, r)))
    assert out == [x * x for x in items]
    assert sorted(seen) == [(i, i * i) for i in items]
    if workers == 1:
        assert seen == [(i, i * i) for i in items]  # in-process: completion order = input order


def test_pool_uses_other_processes_and_in_process_does_not():
    assert set(parallel_map(pid_of, range(4), workers=1, progress=False)) == {os.getpid()}
    pids = set(parallel_map(pid_of, range(4), workers=2, progress=False))
    assert os.getpid() not in pids and 1 <= len(pids) <= 2


@pytest.mark.parametrize("workers", [1, 2])
def test_errors_are_reported_per_item(workers):
    with pytest.raises(ParallelMapError, match=r"1 of 6 item\(s\) failed:\n  item 3 \(3\): ValueError: bad item 3") as e:
        parallel_map(fail_on_three, range(6), workers=workers, progress=False)
    assert e.value.results[:3] == [0, -1, -2] and e.value.results[4:] == [-4, -5]
    err = e.value.results[3]
    assert isinstance(err, ItemError) and err.index == 3 and err.item == 3 and err.type == "ValueError"
    assert "fail_on_three" in err.traceback
    out = parallel_map(fail_on_three, range(5), workers=workers, progress=False, errors="return")
    assert out[:3] == [0, -1, -2] and isinstance(out[3], ItemError) and out[4] == -4


def test_a_dead_worker_is_an_item_error():
    out = parallel_map(die, range(3), workers=2, progress=False, errors="return")
    assert any(isinstance(r, ItemError) for r in out)
    assert isinstance(out[1], ItemError) and "BrokenProcessPool" in out[1].type


def test_unpicklable_function_fails_per_item_in_a_pool():
    out = parallel_map(lambda x: x, [1, 2], workers=2, progress=False, errors="return")
    assert all(isinstance(r, ItemError) for r in out)
    assert parallel_map(lambda x: x + 1, [1, 2], workers=1, progress=False) == [2, 3]


@pytest.mark.parametrize("workers", [1, 2])
def test_imap_is_lazy_ordered_and_stops_early(workers):
    g = parallel_imap(math.factorial, itertools.count(), workers=workers, window=3, progress=False)
    out = []
    for x in g:
        out.append(x)
        if len(out) == 7:
            break
    g.close()
    assert out == [math.factorial(i) for i in range(7)]
    with pytest.raises(ParallelMapError, match="item 3"):
        list(parallel_imap(fail_on_three, range(6), workers=workers, progress=False))
    res = list(parallel_imap(fail_on_three, range(5), workers=workers, progress=False, errors="return"))
    assert res[:3] == [0, -1, -2] and isinstance(res[3], ItemError) and res[4] == -4


@pytest.mark.parametrize("kwargs, match", [
    ({"engine": "dask"}, "engine"), ({"workers": 0}, "workers"), ({"workers": True}, "workers"),
    ({"address": "auto"}, "address"), ({"errors": "ignore"}, "errors"),
])
def test_invalid_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        parallel_map(abs, [1], **kwargs)
    with pytest.raises(ValueError, match="window"):
        parallel_imap(abs, [1], window=0)


def test_progress_bar_goes_to_stderr(capsys):
    parallel_map(abs, [-1, 2], workers=1, progress=True, desc="squares", unit="sq")
    err = capsys.readouterr().err
    assert "squares" in err and "2/2" in err


def test_ray_engine_agrees_with_local():
    """Ray workers import fn by name: functions of installed modules (math) rather than of this
    test file, which they cannot import."""
    ray = pytest.importorskip("ray")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if ray.is_initialized():
        ray.shutdown()
    items = [4.0, 9.0, -1.0, 16.0, 0.25]
    try:
        out = parallel_map(math.sqrt, items, engine="ray", workers=2, progress=False, errors="return")
        local = parallel_map(math.sqrt, items, workers=2, progress=False, errors="return")
        assert out[:2] == local[:2] == [2.0, 3.0] and out[3:] == local[3:] == [4.0, 0.5]
        assert isinstance(out[2], ItemError) and out[2].type == local[2].type == "ValueError"
        assert out[2].message == local[2].message
        assert list(parallel_imap(math.factorial, range(8), engine="ray", workers=2, progress=False)) == \
            [math.factorial(x) for x in range(8)]
        assert not ray.is_initialized()  # a private instance is shut down afterwards
    finally:
        if ray.is_initialized():
            ray.shutdown()
