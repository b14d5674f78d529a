"""Sweeps and their store: equality with ``simulate``, resumption after SIGKILL, Ray vs local.

Small chains (N = 8, l0 = 100: 2A* ~ 0.0194) keep every run well under a second of compute.
"""

from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from slider_env.params import ChainParams
from slider_env.simulate import simulate
from slider_env.sweep import (RunSpec, StoreError, StoreWarning, Sweep, SweepError, SweepStore,
                              list_runs, load_run, load_state, parse_values, run_sweep,
                              run_to_store, select_runs)
from slider_env.physics.layout import RECORD_FIELDS
from slider_env.sweep.store import STATE, next_segment

SMALL = dict(n_sliders=8, l0=100.0)
AMPS = [0.021, 0.025]           # around 2A* ~ 0.0194 of the small chain


def small_sweep(**kw) -> Sweep:
    args = dict(two_amp=AMPS, seeds=[1, 2], half_cycles=200, warmup=30, chunk=50, **SMALL)
    args.update(kw)
    return Sweep.grid(args.pop("two_amp"), **args)


def reference(spec: RunSpec):
    """The same run done by ``simulate`` in one go (the default chunk: chunking is irrelevant)."""
    return simulate(spec.params, spec.two_amp, spec.half_cycles, warmup=spec.warmup,
                    seed=spec.seed, record_springs=spec.record_springs, progress=False).records


def assert_same(records, ref):
    assert records.params == ref.params
    assert records.data.shape == ref.data.shape
    assert np.array_equal(records.data, ref.data)          # bit for bit (no NaN in records)
    assert records.springs.shape == ref.springs.shape
    assert np.array_equal(records.springs, ref.springs)


def assert_store_matches_simulate(path, sweep):
    infos = {i.run_id: i for i in list_runs(path)}
    assert set(infos) == set(sweep.run_ids)
    for spec in sweep:
        assert infos[spec.run_id].complete
        assert_same(load_run(path, spec.run_id), reference(spec))


# ---------------------------------------------------------------------------- grid
def test_grid_product_ids_and_parsing():
    sw = small_sweep()
    assert len(sw) == 4
    assert [(r.two_amp, r.seed) for r in sw] == [(0.021, 1), (0.021, 2), (0.025, 1), (0.025, 2)]
    # ids: stable, independent of chunk / half_cycles / record_springs, sensitive to the physics
    r = sw[0]
    assert r.run_id == small_sweep(chunk=7, half_cycles=999, record_springs=False)[0].run_id
    assert r.run_id != r.replace(warmup=31).run_id
    assert r.run_id != r.replace(params=r.params.replace(mu_d=0.49)).run_id
    assert RunSpec.from_dict(json.loads(json.dumps(r.to_dict()))) == r
    # decimal ranges give the floats one would type, STOP inclusive
    assert parse_values("0.0070:0.0080:0.0002", float) == [0.007, 0.0072, 0.0074, 0.0076, 0.0078, 0.008]
    assert parse_values("0.0074,0.0076", float) == [0.0074, 0.0076]
    assert parse_values("1:3:1,7", int) == [1, 2, 3, 7]
    a = Sweep.grid(parse_values("0.0073:0.0073:0.0001", float), half_cycles=10)[0]
    assert a.run_id == Sweep.grid(0.0073, half_cycles=10)[0].run_id
    ex = Sweep.from_runs([{"two_amp": 0.02, "seed": 3}, {"two_amp": 0.03, "seed": 3, "mu_s": 0.55}],
                         half_cycles=10, **SMALL)
    assert [r.params.mu_s for r in ex] == [0.6, 0.55]


@pytest.mark.parametrize("kw, match", [
    (dict(mu_s=[0.6, 0.4]), "mu_d must not exceed mu_s"),
    (dict(tan_alpha=0.6), "tan_alpha"),
    (dict(n_sliders=[8, 1]), "n_sliders"),
    (dict(l0=-1.0), "l0"),
    (dict(two_amp=[0.02, -0.1]), "two_amp"),
    (dict(two_amp=2.5), "two_amp"),
    (dict(seeds=[-1]), "seed"),
    (dict(half_cycles=0), "half_cycles"),
    (dict(chunk=0), "chunk"),
    (dict(warmup=1.5), "warmup"),
    (dict(solver="rk4"), "solver"),
    (dict(dt=1.0, solver="verlet"), "dt"),
    (dict(seeds=[1, 1]), "duplicate run"),
    (dict(two_amp=[]), "empty"),
])
def test_invalid_grid_values(kw, match):
    with pytest.raises(ValueError, match=match):
        small_sweep(**kw)


@pytest.mark.parametrize("text, kind, match", [
    ("abc", float, "not a number"), ("1.5", int, "not an integer"), ("0.1:0.2", float, "START:STOP:STEP"),
    ("0.2:0.1:0.01", float, "below"), ("0:1:0", float, "STEP"), ("0.1,,0.2", float, "empty"),
    ("0:1:1e-9", float, "expands to"), ("nan", float, "finite"),
])
def test_invalid_value_lists(text, kind, match):
    with pytest.raises(ValueError, match=match):
        parse_values(text, kind, "--x")


def test_segments_schedule():
    # warm-up in chunks, then recorded segments ending on multiples of chunk
    segs, done = [], 0
    while True:
        n, rec = next_segment(done, 70, 120, 50)
        if n == 0:
            break
        segs.append((done, n, rec))
        done += n
    assert segs == [(0, 50, False), (50, 20, False), (70, 50, True), (120, 50, True), (170, 20, True)]
    assert next_segment(70 + 30, 70, 200, 50) == (20, True)  # after an extension from 30 rows


# ---------------------------------------------------------------------------- store
@pytest.fixture(scope="module")
def local_store(tmp_path_factory):
    """small_sweep() run by the local engine with a pool of two processes."""
    path = tmp_path_factory.mktemp("local") / "s.zarr"
    rep = run_sweep(small_sweep(), path, workers=2, progress=False)
    return path, rep


def test_local_sweep_equals_simulate_and_resume_is_a_noop(local_store):
    path, rep = local_store
    sw = small_sweep()
    assert sorted(rep.completed) == sorted(sw.run_ids) and not rep.failed
    assert rep.half_cycles == sum(r.total for r in sw)
    assert_store_matches_simulate(path, sw)
    rep2 = run_sweep(sw, path, workers=2, progress=False)    # same command again: nothing to do
    assert sorted(rep2.skipped) == sorted(sw.run_ids) and rep2.half_cycles == 0
    # readers: listing with params and completion, selection, final state
    rows = [i.to_dict() for i in list_runs(path)]
    assert {r["two_amp"] for r in rows} == set(AMPS) and all(r["complete"] for r in rows)
    assert all(r["n_sliders"] == 8 and r["recorded"] == 200 for r in rows)
    sel = select_runs(path, two_amp=0.025, seed=2)
    assert [i.run_id for i in sel] == [sw[3].run_id]
    light = load_run(path, sw[3].run_id, springs=False)
    assert light.springs.shape == (0, 1) and np.array_equal(light.data, load_run(path, sw[3].run_id).data)
    st = load_state(path, sw[3].run_id)
    ref = simulate(sw[3].params, 0.025, 200, warmup=30, seed=2, progress=False)
    assert np.array_equal(st.u, ref.final_state.u) and st.theta == ref.final_state.theta
    assert st.offset == ref.final_state.offset


def test_run_to_store_resumes_from_the_counter_only(tmp_path):
    """Crash simulation, deterministic: a committed prefix, plus garbage written where the
    segment in flight and the free state slot would be; resuming trusts only the counter."""
    path = tmp_path / "one.zarr"
    params = ChainParams(**SMALL, mu_s=0.6)
    spec = RunSpec(params, 0.023, seed=5, half_cycles=230, warmup=40, chunk=60)
    with SweepStore(path, mode="a") as st:
        w = st.prepare(spec)
        from slider_env.sweep import iter_segments
        for seg in iter_segments(w.spec):
            w.commit(seg["start"], seg["n"], seg["rec"], seg["springs"], seg["state"])
            if w.done >= 40 + 60:      # the warm-up and one recorded segment are committed
                break
        g = st._root["runs"][w.run_id]
        g["jump"][60:120] = 1e9        # the in-flight segment, half written ...
        g["springs"][60:120] = -1.0
        g[STATE][1 - w.state_slot] = 7.0   # ... and its state, but no counter update
        open(os.path.join(path, "runs", w.run_id, "zarr.deadbeef.partial"), "w").close()
    info = list_runs(path)[0]
    assert (info.done, info.recorded, info.complete) == (100, 60, False)
    part = load_run(path, info.run_id)                 # readers see the committed rows only
    ref = reference(spec)
    assert len(part) == 60 and np.array_equal(part.data, ref.data[:60])
    info = run_to_store(path, params, 0.023, 230, warmup=40, seed=5, chunk=60, progress=False)
    assert info.complete and info.run_id == spec.run_id
    assert not glob.glob(os.path.join(path, "runs", info.run_id, "*.partial"))
    assert_same(load_run(path, info.run_id, require_complete=True), ref)
    # extension: more half-cycles continue the same run (230 is not a multiple of the chunk)
    info = run_to_store(path, params, 0.023, 300, warmup=40, seed=5, chunk=60, progress=False)
    assert info.recorded == 300
    assert_same(load_run(path, info.run_id), reference(spec.replace(half_cycles=300)))
    # a caller needing fewer rows than stored reads a prefix
    assert_same(load_run(path, info.run_id, require_complete=True, half_cycles=230), ref)
    with pytest.raises(StoreError, match="not complete"):
        load_run(path, info.run_id, require_complete=True, half_cycles=301)


def test_commit_order_and_single_counter_write(tmp_path, monkeypatch):
    """The commit protocol, key by key: data, then the free state slot, then the attributes
    (done, state_slot, complete) in exactly one write of the group's zarr.json, last."""
    import zarr.storage

    spec = small_sweep(half_cycles=40, warmup=10, chunk=20)[0]
    with SweepStore(tmp_path / "o.zarr", mode="a") as st:
        w = st.prepare(spec)
        from slider_env.sweep import iter_segments
        segs = list(iter_segments(w.spec))
        w.commit(**{k: segs[0][k] for k in ("start", "n")}, rec=None, springs=None,
                 state=segs[0]["state"])
        keys = []
        orig = zarr.storage.LocalStore.set

        async def spy(self, key, value):
            keys.append(key)
            return await orig(self, key, value)

        monkeypatch.setattr(zarr.storage.LocalStore, "set", spy)
        s1 = segs[1]
        w.commit(s1["start"], s1["n"], s1["rec"], s1["springs"], s1["state"])
    pre = f"runs/{w.run_id}/"
    assert keys[-1] == pre + "zarr.json" and keys.count(pre + "zarr.json") == 1
    assert keys[-2] == pre + "resume_state/c/1/0"          # slot 1: the commit before used 0
    assert sorted(keys[:-2]) == sorted([pre + f"{f}/c/0" for f in RECORD_FIELDS]
                                       + [pre + "springs/c/0/0"])


def test_store_guards(tmp_path):
    path = tmp_path / "g.zarr"
    with SweepStore(path, mode="a"):
        with pytest.raises(StoreError, match="another process"):
            SweepStore(path, mode="a")
    with SweepStore(path, mode="a"):  # the lock was released
        pass
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "file.txt").write_text("x")
    with pytest.raises(StoreError, match="not a sweep store"):
        SweepStore(tmp_path / "junk", mode="a")
    (tmp_path / "killed").mkdir()                 # killed while writing the root zarr.json
    (tmp_path / "killed" / "zarr.0123abcd.partial").write_text("{")
    with SweepStore(tmp_path / "killed", mode="a"):
        pass
    assert list_runs(tmp_path / "killed") == []
    assert not list((tmp_path / "killed").glob("*.partial"))
    with pytest.raises(StoreError, match="no sweep store"):
        list_runs(tmp_path / "missing")
    with pytest.raises(StoreError, match="no run"):
        load_run(path, "nope")
    spec = small_sweep(half_cycles=20, chunk=10)[0]
    run_sweep(spec.replace(record_springs=False), path, progress=False)
    assert load_run(path, spec.run_id).springs.shape == (0, 1)
    with pytest.raises(StoreError, match="without spring lengths"):
        run_sweep(spec, path, progress=False)


def test_failed_run_is_reported_and_others_complete(tmp_path):
    path = tmp_path / "f.zarr"
    bad = small_sweep(seeds=[1], two_amp=[0.025], half_cycles=60, max_rearrangements=1)
    good = small_sweep(seeds=[1], two_amp=[0.021], half_cycles=60)
    sw = Sweep(bad.runs + good.runs)
    with pytest.raises(SweepError, match="RearrangementError") as e:
        run_sweep(sw, path, workers=1, progress=False)
    assert e.value.report.completed == [good[0].run_id]
    assert list(e.value.report.failed) == [bad[0].run_id]


def test_cli_errors_and_list(tmp_path, capsys, monkeypatch):
    import slider_env.cli as cli

    def main(argv):
        return cli.main(argv)

    path = str(tmp_path / "c.zarr")
    base = ["sweep", "--store", path, "--n-sliders", "8", "--l0", "100", "--half-cycles", "20",
            "--warmup", "0", "--chunk", "10", "--quiet"]
    assert main(base + ["--two-amp", "0.02", "--mu-s", "0.4"]) == 2
    assert "mu_d must not exceed mu_s" in capsys.readouterr().err
    assert main(base + ["--two-amp-range", "0.02:0.01:0.001"]) == 2
    assert "below its START" in capsys.readouterr().err
    assert main(["sweep", "--store", path, "--two-amp", "0.02"]) == 2
    assert "--half-cycles and --warmup are required" in capsys.readouterr().err
    assert main(["sweep", "--store", path, "--list"]) == 2          # nothing there yet
    assert main(base + ["--two-amp", "0.02,0.021", "--workers", "1"]) == 0
    capsys.readouterr()
    assert main(["sweep", "--store", path, "--list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["two_amp"] for r in rows] == [0.02, 0.021] and all(r["complete"] for r in rows)
    assert main(["sweep", "--store", path, "--list"]) == 0
    assert "2 run(s), 2 complete" in capsys.readouterr().out


# ---------------------------------------------------------------------------- kill and resume
def _children(pid: int) -> list[int]:
    out = []
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            with open(stat) as f:
                fields = f.read().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                out.append(int(stat.split("/")[2]))
        except (OSError, IndexError, ValueError):
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _progress(path) -> dict:
    out = {}
    for f in glob.glob(os.path.join(path, "runs", "*", "zarr.json")):
        try:
            with open(f) as fh:
                a = json.load(fh)["attributes"]
        except (OSError, ValueError, KeyError):
            continue
        if "done" in a:
            out[a["run_id"]] = (a["done"], a["spec"]["warmup"] + a["spec"]["half_cycles"])
    return out


def _kill_and_resume(path, thresholds):
    """Start the sweep CLI, SIGKILL it once a run has committed ``threshold`` half-cycles (for
    each threshold in turn, each time restarting the same command), then let the same command
    finish; the store must equal uninterrupted ``simulate`` runs bit for bit."""
    cmd = [sys.executable, "-m", "slider_env.cli", "sweep", "--store", path,
           "--two-amp", "0.021,0.025", "--n-sliders", "8", "--l0", "100", "--seeds", "3",
           "--half-cycles", "1500", "--warmup", "20", "--chunk", "50", "--workers", "2", "--quiet"]
    for threshold in thresholds:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        t0 = time.monotonic()
        while True:
            prog = _progress(path)
            if threshold < 0 and os.path.exists(os.path.join(path, "zarr.json")):
                break  # "at once": while the runs are being created
            if any(threshold <= done < total for done, total in prog.values()):
                break
            if proc.poll() is not None or time.monotonic() - t0 > 120:
                proc.kill()
                pytest.fail(f"sweep ended before it could be killed: {proc.stderr.read()!r}")
            time.sleep(0.005)
        workers = _children(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
        prog = _progress(path)
        assert threshold < 0 or any(d < t for d, t in prog.values())  # really killed mid-run
        # the pool's workers die with the driver (PR_SET_PDEATHSIG): no orphan keeps computing
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in workers)
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    sw = Sweep.grid([0.021, 0.025], seeds=3, half_cycles=1500, warmup=20, chunk=50, **SMALL)
    assert_store_matches_simulate(path, sw)


def test_sigkill_mid_sweep_then_rerun_is_bit_identical(tmp_path):
    # killed as soon as one recorded chunk of a run is committed
    _kill_and_resume(str(tmp_path / "k.zarr"), [20 + 50])


def test_ctrl_c_stops_promptly_and_keeps_committed_chunks(tmp_path):
    path = str(tmp_path / "i.zarr")
    cmd = [sys.executable, "-m", "slider_env.cli", "sweep", "--store", path, "--two-amp", "0.021",
           "--n-sliders", "8", "--l0", "100", "--seeds", "1,2", "--half-cycles", "30000",
           "--warmup", "0", "--chunk", "50", "--workers", "2", "--quiet"]
    # 30000 half-cycles per run (seconds of work): the sweep cannot finish between the first
    # committed chunk and the signal. SIGINT is reset to its default in the child: a test run
    # started in the background (`make test &`, some CI runners) inherits SIGINT *ignored*, and
    # Python then installs no KeyboardInterrupt handler, unlike a sweep started at a terminal.
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.monotonic()
    while not any(50 <= d < t for d, t in _progress(path).values()):
        if proc.poll() is not None or time.monotonic() - t0 > 120:
            proc.kill()
            pytest.fail(f"sweep ended before it could be interrupted: {proc.stderr.read()!r}")
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGINT)      # what Ctrl-C in a terminal does
    try:
        rc = proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("the sweep did not stop within 15 s of SIGINT")
    assert rc == 130, proc.stderr.read()
    proc.stderr.close()
    for info in list_runs(path):        # what was committed is an exact prefix
        part = load_run(path, info.run_id)
        if len(part):
            assert_same(part, reference(info.spec.replace(half_cycles=len(part))))


@pytest.mark.slow
def test_repeated_sigkills_at_random_moments(tmp_path):
    rng = np.random.default_rng()
    thresholds = [-1] + sorted(int(t) for t in rng.integers(20, 1400, size=3))
    _kill_and_resume(str(tmp_path / "k.zarr"), thresholds)


# ---------------------------------------------------------------------------- Ray
@pytest.fixture
def local_ray():
    ray = pytest.importorskip("ray")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if ray.is_initialized():
        ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False,
             _node_ip_address="127.0.0.1", log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_and_local_engines_agree(tmp_path, local_ray, local_store):
    sw = small_sweep()
    rep = run_sweep(sw, tmp_path / "ray.zarr", engine="ray", progress=False)
    assert sorted(rep.completed) == sorted(sw.run_ids) and rep.engine == "ray"
    for spec in sw:
        a = load_run(tmp_path / "ray.zarr", spec.run_id)
        b = load_run(local_store[0], spec.run_id)
        assert_same(a, b)
        assert_same(a, reference(spec))
    # resuming with Ray: damage the last commit's resume state (done = 230, slot 0; the commit
    # before, done = 180, is in slot 1): the run falls back to slot 1 and Ray recomputes the
    # last segment
    rid = sw[1].run_id
    with SweepStore(tmp_path / "ray.zarr", mode="a") as st:
        g = st._root["runs"][rid]
        assert (g.attrs["done"], g.attrs["state_slot"]) == (230, 0)
        g[STATE][0] = 7.0
    with pytest.warns(StoreWarning, match="resume state after 180 half-cycles"):
        rep = run_sweep(sw, tmp_path / "ray.zarr", engine="ray", progress=False)
    assert rep.completed == [rid] and rep.half_cycles == 50
    assert_same(load_run(tmp_path / "ray.zarr", rid), reference(sw[1]))


@pytest.mark.slow
def test_cli_ray_engine_starts_its_own_instance(tmp_path):
    path = str(tmp_path / "r.zarr")
    cmd = [sys.executable, "-m", "slider_env.cli", "sweep", "--store", path, "--two-amp",
           "0.021,0.025", "--n-sliders", "8", "--l0", "100", "--half-cycles", "100",
           "--warmup", "10", "--chunk", "30", "--engine", "ray", "--workers", "2", "--quiet"]
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    sw = Sweep.grid([0.021, 0.025], seeds=1, half_cycles=100, warmup=10, chunk=30, **SMALL)
    assert_store_matches_simulate(path, sw)
