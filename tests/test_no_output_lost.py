"""No output lost, caches that cannot lie, and the env's remaining checks.

* Every writing command (imitate, tune, leak, fit-model, train-grid) refuses another command's
  output without ``--force`` (one line, exit 2, the files left bit for bit) and replaces it with
  ``--force``; a directory another process holds (``outputs.DirectoryLock``) is refused naming
  that process's pid, and the lock dies with its process; ``train-grid`` refuses a seed given
  twice.
* A full disk (a 64 KiB tmpfs where this machine lets the test mount one, and ENOSPC injected
  into the write otherwise) leaves one line, exit 2, and the old file whole: no truncated file.
* A cached per-state result carries a checksum of its record and its key: a tampered heat, a
  record of another key, a truncated file and the earlier format are recomputed with one
  warning, and the result is the one computed afresh.
* ``set_state`` refuses a garbage last-step record, an absurd step count, an unknown start set
  and a negative start index (naming the field; ``render`` then still works); the vector env
  bounds ``num_envs``; ``evaluate --curves`` refuses ``--policy``, and replaces
  learning curves only with ``--force``.

The commands run in this process (``inprocess_cli``) on tiny budgets; the expensive inner
parts that a test does not exercise (training in ``tune``, the R² fits of ``leak``, the tuning
episodes of ``fit-model``) are replaced by stand-ins, so that the tests check what is written
and refused.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from inprocess_cli import run

from slider_chain_agents import outputs as O

ROOT = Path(__file__).resolve().parent.parent
TASK = "random_unjam_v1"
SAC_RUN = ROOT / "agents" / "models" / "random_unjam_v1_sac_full_s1"  # a trained SAC run directory


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))


def digests(d: Path) -> dict:
    """{relative path: sha256} of every file under ``d``."""
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*"))
            if p.is_file()}


def one_line_error(rc: int, err: str, *words) -> None:
    lines = [x for x in err.splitlines() if x.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert str(w) in lines[0], (w, lines[0])


# ---------------------------------------------------------------------------------- imitate
IMITATE = ["imitate", "--task", TASK, "--n-states", "1", "--dagger", "0", "--epochs", "1", "--workers", "1",
           "--quiet"]


def test_imitate_refuses_a_training_run_directory_unless_forced(tmp_path):
    d = tmp_path / "sac"
    shutil.copytree(SAC_RUN, d)
    before = digests(d)
    rc, _, err = run(IMITATE + ["--out", d])
    one_line_error(rc, err, "--out", str(d), "not an imitation", "--force")
    assert digests(d) == before                       # model.zip, vecnormalize.json, run.json untouched
    rc, out, err = run(IMITATE + ["--out", d, "--force"])
    assert rc == 0, err
    run_json = json.loads((d / "run.json").read_text())
    assert run_json["imitation"]["expert"] == "planner" and run_json["completed"] is True
    assert not (d / "vecnormalize.json").exists() and not (d / "eval").exists()  # the SAC run's files went first
    # the same imitation again replaces its own output; one of other arguments is refused
    rc, _, err = run(IMITATE + ["--out", d])
    assert rc == 0, err
    mine = digests(d)
    rc, _, err = run(IMITATE + ["--out", d, "--seed", "7"])
    one_line_error(rc, err, "another imitation", "seed")
    assert digests(d) == mine


# ---------------------------------------------------------------------------------- tune
def _fake_train(calls):
    def train(args):
        calls.append(args)
        return {"last_eval": {"mean_heat": 0.01 * (1 + len(calls)), "success_rate": 1.0}, "wall_s": 0.0}
    return train


def test_tune_refuses_a_second_study_unless_forced(tmp_path, monkeypatch):
    from slider_chain_agents import train as T

    calls = []
    monkeypatch.setattr(T, "train", _fake_train(calls))
    d = tmp_path / "tune"
    argv = ["tune", "--algo", "ppo", "--task", TASK, "--observation", "partial", "--trials", "2", "--timesteps", "100",
            "--out", d]
    rc, out, err = run(argv)
    assert rc == 0 and len(calls) == 2, err
    before = digests(d)
    rc, _, err = run(argv + ["--seed", "3"])
    one_line_error(rc, err, "--out", str(d), "study", "--force")
    assert digests(d) == before and len(calls) == 2   # refused before any trial
    (d / "trial9").mkdir()
    (d / "trial9" / "config.json").write_text("{}")  # a trial of a longer earlier study
    rc, _, err = run(argv + ["--seed", "3", "--force"])
    assert rc == 0 and len(calls) == 4, err
    assert not (d / "trial9").exists() and [r["trial"] for r in json.loads((d / "study.json").read_text())] == [0, 1]


# ---------------------------------------------------------------------------------- leak
def _fake_leak(calls):
    from slider_chain_agents import leak as Lk

    def leak_report(task, n_train=2048, which=Lk.TARGETS, workers=None, use_cache=True, progress=False):
        calls.append(task)
        return {"task": task, "env_id": "x", "n_train": n_train, "r2": {t: {v: 0.5 for v in Lk.VIEWS} for t in which},
                "constant": {v: False for v in Lk.VIEWS}}
    return leak_report


def test_leak_refuses_a_report_of_other_measurements_unless_forced(tmp_path, monkeypatch):
    from slider_chain_agents import leak as Lk

    calls = []
    monkeypatch.setattr(Lk, "leak_report", _fake_leak(calls))
    d = tmp_path / "leak"
    rc, _, err = run(["leak", "--task", TASK, "--n-train", "10", "--out", d, "--quiet"])
    assert rc == 0 and sorted(p.name for p in d.iterdir()) == ["leak.json", "leak.md"], err
    before = digests(d)
    for other in (["--task", "random_position_v1", "--n-train", "10"], ["--task", TASK, "--n-train", "20"]):
        rc, _, err = run(["leak", *other, "--out", d, "--quiet"])
        one_line_error(rc, err, "--out", str(d), "other measurements", "--force")
        assert digests(d) == before
    assert calls == [TASK]                                          # refused before measuring
    rc, _, err = run(["leak", "--task", TASK, "--n-train", "10", "--out", d, "--quiet"])  # the same: replaced
    assert rc == 0, err
    rc, _, err = run(["leak", "--task", "random_position_v1", "--n-train", "10", "--out", d, "--quiet", "--force"])
    assert rc == 0 and json.loads((d / "leak.json").read_text())[0]["task"] == "random_position_v1", err
    (d / "leak.json").unlink()                                      # a table that does not say what it measured
    rc, _, err = run(["leak", "--task", TASK, "--n-train", "10", "--out", d, "--quiet"])
    one_line_error(rc, err, "leak.md", "do not say what they measured")


# ---------------------------------------------------------------------------------- fit-model
def _fake_outcomes(requests_seen):
    from slider_chain_agents import rollouts

    real = rollouts.state_results

    def state_results(job, task, requests, *a, **k):
        if job != "outcomes":
            return real(job, task, requests, *a, **k)
        requests_seen.append(len(requests))
        n = len(requests[0][2])
        return [{"success": [True] * n, "heat": [0.01 + 1e-3 * j for j in range(n)], "steps": [1] * n}
                for _ in requests]
    return state_results


def test_fit_model_honours_its_sizes_and_refuses_a_model_file_without_its_record(tmp_path, monkeypatch):
    from slider_chain_agents import rollouts

    seen = []
    monkeypatch.setattr(rollouts, "state_results", _fake_outcomes(seen))
    argv = ["fit-model", "--task", TASK, "--n-states", "10", "--episodes", "1", "--workers", "1", "--quiet"]
    rc, out, err = run(argv)
    assert rc == 0 and seen == [10] and "on 10 train entries" in out, err   # tuned on its 10 states, not 128
    rc, out, err = run(argv + ["--n-tune", "3"])
    assert rc == 0 and seen == [10, 3], err
    one_line_error(*run(argv + ["--n-tune", "11"])[::2], "--n-tune")
    model_dir = tmp_path / "cache" / "model"
    pkl = next(model_dir.glob("*.npz"))
    meta = pkl.with_suffix(".json")
    record = json.loads(meta.read_text())
    assert record["sha256"] == hashlib.sha256(pkl.read_bytes()).hexdigest()
    data, stamp = pkl.read_bytes(), pkl.stat().st_mtime_ns
    rc, _, err = run(argv)                                            # a complete cached model: reused
    assert rc == 0 and pkl.stat().st_mtime_ns == stamp, err
    pkl.write_bytes(b"someone else's model")                          # bytes its record does not name
    one_line_error(*run(argv)[::2], str(pkl), "--force")
    assert pkl.read_bytes() == b"someone else's model"
    meta.unlink()                                                     # no record at all
    one_line_error(*run(argv)[::2], str(pkl), "--force")
    rc, _, err = run(argv + ["--force"])
    assert rc == 0 and pkl.read_bytes() == data and json.loads(meta.read_text())["sha256"] == record["sha256"], err
    assert not list(model_dir.glob("*.lock")) and not list(model_dir.glob("*.tmp"))


# ---------------------------------------------------------------------------------- train-grid
GRID_RUN = "random_unjam_v1_ppo_partial_s1"


def test_train_grid_refuses_duplicate_seeds(tmp_path):
    rc, _, err = run(["train-grid", "--out", tmp_path / "g", "--grid", "v1", "--seeds", "1", "1", "--workers", "1"])
    one_line_error(rc, err, "--seeds", "seed 1 is given twice")
    assert not (tmp_path / "g").exists()


def test_train_grid_refuses_another_run_and_another_model_unless_forced(tmp_path, monkeypatch):
    from slider_chain_agents import grid as G

    monkeypatch.setattr(G, "N_EVAL_EPISODES", 16)
    out, models = tmp_path / "g", tmp_path / "models"
    shutil.copytree(SAC_RUN, out / GRID_RUN)                 # another run (SAC full) in the PPO run's directory
    before = digests(out / GRID_RUN)
    argv = ["train-grid", "--out", out, "--grid", "v1", "--seeds", "1", "--only", GRID_RUN, "--workers", "1",
            "--timesteps", "64"]
    rc, _, err = run(argv)
    one_line_error(rc, err, str(out / GRID_RUN), "another run", "--force")
    assert digests(out / GRID_RUN) == before and not (out / "grid.json").exists()
    rc, _, err = run(argv + ["--force"])
    assert rc == 0, err
    run_json = json.loads((out / GRID_RUN / "run.json").read_text())
    assert run_json["args"]["algo"] == "ppo" and run_json["completed"] is True
    # --models: a copy of another model there is refused; this run's own copy is not
    shutil.copytree(SAC_RUN, models / GRID_RUN)
    theirs = digests(models / GRID_RUN)
    rc, _, err = run(argv + ["--models", models])
    one_line_error(rc, err, "--models", str(models / GRID_RUN), "another model")
    assert digests(models / GRID_RUN) == theirs
    shutil.rmtree(models / GRID_RUN)
    rc, _, err = run(argv + ["--models", models])
    assert rc == 0 and (models / GRID_RUN / "model.zip").is_file(), err
    rc, _, err = run(argv + ["--models", models])               # its own copy: nothing refused
    assert rc == 0, err


# ---------------------------------------------------------------------------------- the lock
HOLDER = ("import sys, time\nfrom slider_chain_agents.outputs import DirectoryLock\n"
          "DirectoryLock(sys.argv[1]).acquire()\nprint('held', flush=True)\ntime.sleep(600)\n")


@pytest.fixture
def holder(tmp_path):
    """A process that holds the lock of ``tmp_path / 'held'``; SIGKILLed at the end."""
    d = tmp_path / "held"
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(d)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        yield d, p
    finally:
        p.kill()
        p.wait()


@pytest.mark.parametrize("argv", [
    ["train", "--algo", "ppo", "--task", TASK, "--observation", "partial", "--timesteps", "64", "--num-envs", "2",
     "--eval-freq", "0", "--checkpoint-freq", "32", "--resume", "--no-progress-bar"],
    IMITATE,
    ["tune", "--algo", "ppo", "--task", TASK, "--trials", "1", "--timesteps", "100"],
    ["leak", "--task", TASK, "--n-train", "10", "--quiet"],
    ["train-grid", "--grid", "v1", "--seeds", "1", "--only", GRID_RUN, "--workers", "1", "--timesteps", "64"],
], ids=lambda a: a[0])
def test_a_directory_another_process_holds_is_refused(holder, argv):
    d, p = holder
    t0 = time.perf_counter()
    rc, _, err = run(argv + ["--out", d])
    one_line_error(rc, err, str(d), f"pid {p.pid}")
    assert time.perf_counter() - t0 < 20 and sorted(x.name for x in d.iterdir()) == [O.LOCK_NAME]


def test_the_lock_dies_with_its_process(holder):
    d, p = holder
    with pytest.raises(ValueError, match=f"pid {p.pid}"):
        O.DirectoryLock(d).acquire()
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert (d / O.LOCK_NAME).exists()                       # left behind, but held by nobody
    with O.DirectoryLock(d):
        assert (d / O.LOCK_NAME).read_text().strip() == str(os.getpid())
        with O.DirectoryLock(d):                            # re-entrant in its own process
            pass
        assert (d / O.LOCK_NAME).exists()
    assert d.is_dir() and list(d.iterdir()) == []           # released: its file removed
    fresh = d / "a" / "b"
    with O.DirectoryLock(fresh):
        assert fresh.is_dir()
    assert not (d / "a").exists()                           # the directories the lock made, removed empty


@pytest.mark.slow
def test_two_resumed_trainings_of_one_directory_do_not_both_run(tmp_path):
    """The literal case: a real ``train --resume`` in another process, then a second one."""
    d = tmp_path / "run"
    cmd = [sys.executable, "-m", "slider_chain_agents.cli", "train", "--algo", "ppo", "--task", TASK,
           "--observation", "partial", "--timesteps", "100000", "--num-envs", "2", "--eval-freq", "0",
           "--checkpoint-freq", "1024", "--resume", "--no-progress-bar", "--out", str(d)]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(600):
            if (d / O.LOCK_NAME).is_file() and (d / O.LOCK_NAME).read_text().strip() == str(p.pid):
                break
            time.sleep(0.1)
        else:
            pytest.fail("the first train never took its lock")
        rc, _, err = run(cmd[3:])
        one_line_error(rc, err, str(d), f"pid {p.pid}")
    finally:
        p.kill()
        p.wait()


# ---------------------------------------------------------------------------------- a full disk
@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs (needs root and a kernel that lets this process mount one; else skipped)."""
    d = tmp_path / "tmpfs"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({(r.stderr or r.stdout).strip() or 'mount failed'}); "
                    "the injected-ENOSPC test covers the same path")
    try:
        yield d
    finally:
        subprocess.run(["umount", str(d)], check=False)


def _fill(d: Path) -> None:
    fd = os.open(d / "filler", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    try:
        while True:
            os.write(fd, b"\0" * 4096)
    except OSError as e:
        assert e.errno == errno.ENOSPC
    finally:
        os.close(fd)


def test_leak_on_a_full_disk_leaves_one_line_and_the_old_report(small_tmpfs, monkeypatch):
    from slider_chain_agents import leak as Lk

    monkeypatch.setattr(Lk, "leak_report", _fake_leak([]))
    d = small_tmpfs / "leak"
    argv = ["leak", "--task", TASK, "--n-train", "10", "--out", d, "--quiet"]
    assert run(argv)[0] == 0
    before = digests(d)
    _fill(small_tmpfs)
    rc, _, err = run(argv)
    one_line_error(rc, err, "leak.json", "No space left on device")
    assert digests(d) == before and sorted(p.name for p in d.iterdir()) == ["leak.json", "leak.md"]
    (small_tmpfs / "filler").unlink()          # into an empty folder on a full disk: no file at all
    shutil.rmtree(d)
    d.mkdir()
    _fill(small_tmpfs)
    rc, _, err = run(argv)
    one_line_error(rc, err, "leak.json", "No space left on device")
    assert list(d.iterdir()) == []


def test_enospc_leaves_one_line_and_no_truncated_file(tmp_path, monkeypatch):
    """The same without a small disk: ENOSPC injected where the data reaches the disk."""
    from slider_chain_agents import leak as Lk

    monkeypatch.setattr(Lk, "leak_report", _fake_leak([]))
    d = tmp_path / "leak"
    argv = ["leak", "--task", TASK, "--n-train", "10", "--out", d, "--quiet"]
    assert run(argv)[0] == 0
    before = digests(d)

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    rc, _, err = run(argv)
    one_line_error(rc, err, str(d / "leak.json"), "No space left on device", "left as it was")
    assert digests(d) == before and sorted(p.name for p in d.iterdir()) == ["leak.json", "leak.md"]
    with pytest.raises(ValueError, match="cannot write"):
        O.write_file(tmp_path / "new.json", "{}")
    assert not list(tmp_path.glob("*new.json*"))


# ---------------------------------------------------------------------------------- the per-state cache
def test_a_tampered_cached_record_is_recomputed_with_a_warning(recwarn):
    from slider_chain_agents import rollouts as R

    req = [("train", 0, [{"policy": "fixed", "two_amp": 0.02}], {}), ("train", 1, [{"policy": "fixed", "two_amp": 0.02}], {})]
    first = R.state_results("outcomes", TASK, req, workers=1)
    files = sorted((R.cache_dir() / "outcomes").glob("*.json"))
    assert len(files) == 2 and not [w for w in recwarn if issubclass(w.category, R.AgentCacheWarning)]
    sealed = {f: json.loads(f.read_text()) for f in files}
    for f, d in sealed.items():
        assert d["key"] == f.stem and set(d) == {"key", "sha256", "record"}
    assert R.state_results("outcomes", TASK, req, workers=1) == first  # read back, no warning
    assert not recwarn.list

    def tamper(f, d):
        d = json.loads(json.dumps(d))
        d["record"]["heat"] = [h / 2 for h in d["record"]["heat"]]   # a plausible wrong value, old checksum
        f.write_text(json.dumps(d))

    a, b = files
    cases = {"checksum": lambda: tamper(a, sealed[a]),
             "another key": lambda: a.write_text(b.read_text()),          # a record copied from another state
             "earlier format": lambda: a.write_text(json.dumps(sealed[a]["record"])),
             "truncated": lambda: a.write_text(a.read_text()[:25])}
    for name, damage in cases.items():
        damage()
        with pytest.warns(R.AgentCacheWarning, match=r"1 cached outcomes result\(s\) .* recomputing") as w:
            assert R.state_results("outcomes", TASK, req, workers=1) == first, name
        assert len(w) == 1 and "\n" not in str(w[0].message)
        assert json.loads(a.read_text()) == sealed[a], name              # sealed again with the true record


# ---------------------------------------------------------------------------------- set_state
@pytest.fixture
def stepped():
    from slider_env.envs.slider_chain import SliderChainEnv

    env = SliderChainEnv("unjam", render_mode="ansi")
    env.reset(seed=0)
    env.step(env.action_for_two_amp(0.004))
    return env


@pytest.mark.parametrize("field, value, match", [
    ("_last", ({"x": 1.0}, 0.0, {}), "record"),
    ("_last", (None, 0.0, {}), "info"),
    ("_last", "a record at step 0", "record must be None at step 0"),
    ("_last", "garbage", "_last"),
    ("_last", "info", "info"),                 # the info without its heat
    ("_last", "reward", "reward"),
    ("_steps", 10**9, "_steps"),
    ("start_bank", "nowhere", "start_bank"),
    ("start_bank", None, "start_bank"),
    ("start_index", -1, "start_index"),
    ("start_index", 10**9, "start_index"),
    ("start_index", "3", "start_index"),
])
def test_set_state_checks_every_field(stepped, field, value, match):
    d = stepped.get_state()
    if value == "info":
        rec, rew, info = d["_last"]
        value = (rec, rew, {k: v for k, v in info.items() if k != "heat"})
    elif value == "reward":
        value = (d["_last"][0], float("nan"), d["_last"][2])
    elif value == "a record at step 0":
        value, d["_steps"] = d["_last"], 0
    d[field] = value
    frame = stepped.render()
    with pytest.raises(ValueError, match=match) as e:
        stepped.set_state(d)
    assert field in str(e.value) and "\n" not in str(e.value)
    assert stepped.render() == frame                    # nothing changed, render still works
    stepped.set_state(stepped.get_state())              # a true copy passes


def test_set_state_accepts_every_start_the_env_makes(context_bank_file):
    from slider_env.envs.slider_chain import SliderChainEnv

    env = SliderChainEnv("unjam", context="random", two_amp_max=0.03, bank_file=context_bank_file)
    env.reset(seed=0)
    s = env.get_state()
    c = s["context"]
    ctx = {"tan_alpha": c.tan_alpha, "l0": c.l0, "mu_s": c.mu_s, "mu_d": c.mu_d}
    given = {"u": s["u"], "theta": s["theta"], "offset": s["offset"]}
    for options, start in (({"bank": "eval", "index": 3}, ("eval", 3)), ({"context": ctx}, ("train", s["start_index"])),
                           ({"context": ctx, "state": given}, ("state", -1))):
        env.reset(options=options)
        d = env.get_state()
        assert (d["start_bank"], d["start_index"]) == start
        env.set_state(d)
        env.step(env.action_for_two_amp(0.004))
        env.set_state(env.get_state())
    d = env.get_state()
    d["start_bank"], d["start_index"] = "pinned", 5   # a pinned start: a state seed >= 0
    env.set_state(d)
    d["start_index"] = -2
    with pytest.raises(ValueError, match="start_index"):
        env.set_state(d)


# ---------------------------------------------------------------------------------- num_envs, --curves
def test_the_vector_env_bounds_num_envs():
    import gymnasium as gym

    import slider_env  # noqa: F401  (registers the ids)
    from slider_env.envs.vector import MAX_NUM_ENVS, SliderChainVectorEnv

    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=f"num_envs <= {MAX_NUM_ENVS}"):
        gym.make_vec("SliderChain-v0", num_envs=10**7)
    with pytest.raises(ValueError, match="num_envs"):
        SliderChainVectorEnv(num_envs=MAX_NUM_ENVS + 1)
    assert time.perf_counter() - t0 < 5
    env = gym.make_vec("SliderChain-v0", num_envs=3)
    assert env.num_envs == 3
    env.close()
    one_line_error(*run(["train", "--num-envs", str(MAX_NUM_ENVS + 1)])[::2], "--num-envs", str(MAX_NUM_ENVS))


def test_curves_with_a_policy_is_refused(tmp_path):
    rc, _, err = run(["evaluate", "--curves", str(tmp_path / "*"), "--policy", "fixed:0.02", "--out", tmp_path])
    one_line_error(rc, err, "--curves", "--policy")
    assert np.all([not p.name.startswith("learning_curves") for p in tmp_path.iterdir()])


def test_curves_refuse_to_replace_curves_without_force(tmp_path):
    """``evaluate --curves`` into a folder that holds that task's learning curves: refused in one
    line, the files unchanged; ``--force`` replaces them."""
    src = tmp_path / "random_unjam_v1_sac_probe_s1"
    shutil.copytree(ROOT / "agents/models/random_unjam_v1_sac_probe_s1", src)
    args = ["evaluate", "--task", "random_unjam_v1", "--curves", str(src), "--out", tmp_path / "res"]
    rc, _, err = run(args)
    assert rc == 0, err
    png = tmp_path / "res/learning_curves_random_unjam_v1.png"
    (tmp_path / "res/learning_curves_random_unjam_v1.json").write_text("[]")
    before = png.read_bytes()
    rc, _, err = run(args)
    one_line_error(rc, err, "--out", "--force", "learning_curves_random_unjam_v1")
    assert png.read_bytes() == before and (tmp_path / "res/learning_curves_random_unjam_v1.json").read_text() == "[]"
    rc, _, err = run([*args, "--force"])
    assert rc == 0, err
    assert json.loads((tmp_path / "res/learning_curves_random_unjam_v1.json").read_text())[0]["timesteps"]


def test_evaluate_out_on_a_full_disk_is_one_line_and_leaves_no_truncated_file(tmp_path, monkeypatch):
    """A full disk while evaluate writes its result: one ValueError naming the file, the earlier
    table kept whole (every file is written through a temporary file renamed over it)."""
    import errno

    from slider_chain_agents import evaluate as E

    out = tmp_path / "res"
    kw = dict(n_states=2, n_extrap=0, plots=False, n_boot=50)
    E.evaluate("random_unjam_v1", ["fixed:0.0138"], out=str(out), **kw)
    before = (out / "random_unjam_v1_table.md").read_bytes()

    def full(path, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(E, "atomic_write", full)
    with pytest.raises(ValueError, match="No space left on device") as e:
        E.evaluate("random_unjam_v1", ["fixed:0.0139"], out=str(out), **kw)
    assert len(str(e.value).splitlines()) == 1 and "random_unjam_v1_table.md" in str(e.value)
    assert (out / "random_unjam_v1_table.md").read_bytes() == before
    assert not list(out.glob(".*.tmp"))


def test_evaluate_rows_dir_removes_only_the_rows_it_wrote_before(tmp_path):
    """Saving a table's rows removes the files of rows its earlier index named and no longer
    has, never another file of the folder (``--rows-dir`` may name a folder of the user's)."""
    from slider_chain_agents import evaluate as E

    rows = tmp_path / "rows"
    rows.mkdir()
    (rows / "mine.npz").write_bytes(b"not the evaluation's")
    kw = dict(n_states=2, n_extrap=0, plots=False, n_boot=50, rows_dir=str(rows))
    E.evaluate("random_unjam_v1", ["fixed:0.0138", "fixed:0.0139"], out=str(tmp_path / "a"), **kw)
    first = {p.name for p in rows.glob("*.npz")}
    E.evaluate("random_unjam_v1", ["fixed:0.0138"], out=str(tmp_path / "a"), **kw)
    left = {p.name for p in rows.glob("*.npz")}
    assert "mine.npz" in left and len(first) == 3 and len(left) == 2
