"""Agents of the randomised chains: decoding, every baseline's ``predict``, the searches, the
probing rule, the per-state bound and the planner on a few states, resumable training of each
algorithm (stop and resume, and a real SIGKILL), the grid and the evaluation CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

from slider_chain_agents import baselines as B  # noqa: E402
from slider_chain_agents import make_env, task_spec  # noqa: E402

RANDOM_TASKS = ("random_unjam", "random_position")

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("SLIDER_CHAIN_AGENT_WORKERS", raising=False)


# ---------------------------------------------------------------------------------- decoding
@pytest.mark.parametrize("task", RANDOM_TASKS)
def test_decoder_reads_context_jump_and_progress(task):
    env = make_env(task, context_obs=True)
    dec = B.ObservationDecoder.from_env(env)
    obs, info = env.reset(options={"bank": "extrap", "index": 3})
    ctx = dec.context(obs[None])
    for k in ("tan_alpha", "l0", "mu_s", "mu_d", "two_amp_critical"):
        assert ctx[k][0] == pytest.approx(info["context"][k], rel=2e-6), k
    p = env.unwrapped.params
    assert ctx["eq11_slope"][0] == pytest.approx(p.eq11_slope, rel=2e-6)
    obs, _, _, _, info = env.step(env.unwrapped.action_for_two_amp(1.2 * info["context"]["two_amp_critical"]))
    assert dec.jump(obs[None])[0] == pytest.approx(info["jump"], rel=1e-5, abs=1e-6)
    assert dec.displacement(obs[None])[0] == pytest.approx(info["displacement"], rel=1e-5, abs=1e-6)
    assert dec.theta(obs[None])[0] == pytest.approx(info["theta"], rel=1e-6)
    # hidden context: no features, and the rules that need them refuse the decoder
    hid = B.ObservationDecoder.for_task(task)
    assert hid.params is None  # the context varies: no known parameters
    with pytest.raises(ValueError, match="context_obs=True"):
        hid.context(np.zeros((1, hid.dim), np.float32))
    for rule in (B.ContextOracle, B.Eq11Feedback):
        with pytest.raises(ValueError, match="context_obs=True"):
            rule(hid, 1.4)
    with pytest.raises(ValueError, match="one-point context"):
        B.TensionHeuristic(B.ObservationDecoder.for_task(task, context_obs=True))
    # partial view: the jump is the newest entry of the history
    envp = make_env(task, observation="partial")
    decp = B.ObservationDecoder.from_env(envp)
    envp.reset(options={"bank": "eval", "index": 0})
    o, _, _, _, inf = envp.step(envp.unwrapped.action_for_two_amp(0.012))
    assert decp.jump(o[None])[0] == pytest.approx(inf["jump"], rel=1e-5, abs=1e-6)
    env.close()
    envp.close()


def test_sb3_adapter_accepts_context_options():
    """The adapter validates reset options with the randomised env's own rules (a pinned context
    is accepted, a bad one refused naming the key)."""
    from slider_env.sb3 import SB3VecEnv

    v = SB3VecEnv.from_id("SliderChainRandom-v0", num_envs=2)
    ctx = dict(zip(("tan_alpha", "l0", "mu_s", "mu_d"), v.venv.banks["eval"].context[7].tolist()))
    v.set_options([{"context": ctx}, None])
    v.reset()
    assert v.venv.context_of(0).as_tuple() == tuple(ctx.values())
    v.set_options([{"context": dict(ctx, l0=5.0)}, None])
    with pytest.raises(ValueError, match="l0"):
        v.reset()


# ---------------------------------------------------------------------------------- baselines
@pytest.mark.parametrize("task", RANDOM_TASKS)
def test_every_baseline_predicts_and_runs(task):
    envc = make_env(task, context_obs=True)
    envp = make_env(task, observation="partial")
    decc, decp = B.ObservationDecoder.from_env(envc), B.ObservationDecoder.from_env(envp)
    C = B.train_C(task, 16)
    assert 51.7 < C < 54.7  # slope x 2A* over the training box
    pols = [(B.FixedAmplitude(0.013, 0.03), make_env(task)), (B.ContextOracle(decc, 1.4), envc),
            (B.Eq11Feedback(decc, 0.9), envc), (B.ProbingRule(decp, 0.007, 0.9, C=C), envp),
            (B.StartThetaRule(decp, 0.9, 1.0, C), envp)]
    for pol, env in pols:
        eps = B.run_bank(pol, task, "eval", [0, 1], env=env)
        assert all(e.steps >= 1 and e.heat > 0 and len(e.two_amp) == e.steps for e in eps)
        obs, _ = env.reset(options={"bank": "eval", "index": 2})
        a, st = pol.predict(obs)
        assert a.shape == (1,) and a.dtype == np.float32 and -1 <= a[0] <= 1
        a, st = pol.predict(np.stack([obs, obs]), episode_start=np.ones(2, bool))
        assert a.shape == (2, 1) and a[0, 0] == a[1, 0]
    # the oracle's amplitude is c x 2A* of the true context; eq. 11's first swing its formula
    obs, info = envc.reset(options={"bank": "eval", "index": 5})
    c = info["context"]
    a, _ = B.ContextOracle(decc, 1.37).predict(obs)
    assert (a[0] + 1) / 2 * 0.03 == pytest.approx(1.37 * c["two_amp_critical"], rel=1e-5)
    s = B.Eq11Feedback(decc, 0.9).swing(obs[None])[0]
    d = envc.unwrapped.task.target_distance
    assert s == pytest.approx(c["two_amp_critical"] + 0.9 * d / envc.unwrapped.params.eq11_slope, rel=1e-5)
    for bad in (dict(first_swing=None, start_k=None), dict(first_swing=0.01, start_k=1.0), dict(first_swing=-1.0)):
        with pytest.raises(ValueError):
            B.ProbingRule(decp, **bad)
    for e in (envc, envp):
        e.close()


def test_probing_rule_probes_then_inverts_eq11():
    task = "random_unjam"
    env = make_env(task, observation="partial")
    dec = B.ObservationDecoder.from_env(env)
    C = 53.8
    rule = B.ProbingRule(dec, first_swing=0.002, safety=1.0, growth=1.15, C=C)  # far below every 2A*
    obs, info = env.reset(options={"bank": "eval", "index": 0})
    state, start = None, np.ones(1, bool)
    swings, jumps = [], []
    theta = info["theta"]
    for _ in range(40):
        a, state = rule.predict(obs, state=state, episode_start=start)
        start = np.zeros(1, bool)
        obs, _, term, trunc, inf = env.step(a)
        swings.append(abs(inf["theta"] - theta))
        jumps.append(inf["jump"])
        theta = inf["theta"]
        if term or trunc:
            break
    assert term  # it unjams
    # the first swing cannot be smaller than |theta_0| (2A = 0 takes theta to 0)
    assert swings[0] == pytest.approx(max(0.002, abs(info["theta"])), rel=1e-5)
    k = next(i for i, j in enumerate(jumps) if j > B.ONSET_JUMP)  # first creep
    for i in range(1, k + 1):  # probing: x growth while nothing creeps
        assert swings[i] == pytest.approx(1.15 * swings[i - 1], rel=1e-4)
    # after the first creep: 2A*_est = s C / (C + j), next swing 2A*_est (1 + d / C)
    est = swings[k] * C / (C + jumps[k])
    d = 10.0 - sum(jumps[: k + 1])
    assert swings[k + 1] == pytest.approx(est * (1 + d / C), rel=1e-4)
    env.close()


def _grids(monkeypatch, task, **kw):
    key = ("box", task_spec(task).env_task)
    monkeypatch.setitem(B.GRIDS, key, replace(B.GRIDS[key], **kw))


def test_searches_select_on_their_tables(monkeypatch):
    task = "random_unjam"
    _grids(monkeypatch, task, n_train=4, n_rules=4, fixed=(0.0110, 0.0130, 0.0150), fixed_refine=1e-3)
    res = B.best_fixed(task)
    assert res.n_states == 4 and res.best in res.grid
    j = res.grid.index(res.best)
    ok = [g for g, s in zip(res.grid, res.success_rate) if s == max(res.success_rate)]
    assert res.best_success_rate == max(res.success_rate)
    assert res.mean_heat[j] == min(h for g, h in zip(res.grid, res.mean_heat) if g in ok)
    again = B.best_fixed(task)  # from the cache: the same numbers
    assert again.mean_heat == res.mean_heat
    assert len(list((Path(os.environ["SLIDER_CHAIN_AGENTS_CACHE"]) / "outcomes").glob("*.json"))) == 2 * 4
    _grids(monkeypatch, task, oracle=(1.30, 1.40, 1.50))
    orc = B.tune_oracle(task)
    assert orc.best in (1.30, 1.40, 1.50) and orc.best_success_rate == 1.0
    # a best c on the grid's lower edge extends the search below it (oracle_below)
    _grids(monkeypatch, task, oracle=(1.60, 1.70), oracle_below=(1.40, 1.50))
    low = B.tune_oracle(task)
    assert low.grid == [1.40, 1.50, 1.60, 1.70] and low.best in (1.40, 1.50) and low.best_success_rate == 1.0
    _grids(monkeypatch, task, eq11=(0.8, 1.2))
    eq = B.tune_rule(task, "eq11")
    assert eq.best["safety"] in (0.8, 1.2) and eq.n_states == 4 and eq.extra["env_kwargs"] == {"context_obs": True}
    j = eq.grid.index(eq.best)
    assert eq.success_rate[j] == max(eq.success_rate)
    _grids(monkeypatch, task, probe_first=(0.007, 0.011), probe_safety=(1.0,), probe_growth=(1.05, 1.15))
    pr = B.tune_rule(task, "probe")
    assert [(g["first_swing"], g["growth"]) for g in pr.grid] == [(0.007, 1.05), (0.007, 1.15), (0.011, 1.05),
                                                                  (0.011, 1.15)]
    assert pr.best["first_swing"] in (0.007, 0.011) and pr.best["growth"] in (1.05, 1.15)
    assert pr.best_mean_heat == min(pr.mean_heat) or pr.best_success_rate == max(pr.success_rate)
    with pytest.raises(ValueError, match="known physical parameters"):
        B.tune_rule(task, "tension")


@pytest.mark.parametrize("task", RANDOM_TASKS)
def test_per_state_bound_and_planner_on_two_states(task, monkeypatch):
    _grids(monkeypatch, task, per_state=tuple(np.round(np.arange(1.10, 1.61, 0.05), 4)), per_state_refine=0.01)
    ch = B.per_state_bound(task, "eval", [0, 1])
    assert len(ch["two_amp"]) == 2 and (all(ch["success"]) or task == "random_position")
    env = make_env(task)
    eps = B.run_bank(B.FixedAmplitude(ch["two_amp"][0], 0.03), task, "eval", [0], env=env)
    eps += B.run_bank(B.FixedAmplitude(ch["two_amp"][1], 0.03), task, "eval", [1], env=env)
    assert [e.heat for e in eps] == ch["heat"]  # the bound replays its table
    planner = B.SimulatorPlanner()
    obs, _ = env.reset(options={"bank": "eval", "index": 0})
    with pytest.raises(ValueError, match="not bound"):
        planner.predict(obs)
    planner.bind(env)
    with pytest.raises(ValueError, match="current one"):
        planner.predict(np.zeros_like(obs))
    peps = B.run_bank(planner, task, "eval", [0, 1], env=env)
    assert all(e.success for e in peps)
    # a ceiling: no worse than the (coarse) per-state bound where that succeeded
    for p, e in zip(peps, eps):
        assert p.heat <= e.heat * (1 + 1e-3) or not e.success
    assert planner.n_plans >= 2 and planner.n_sims > 50
    env.close()


# ---------------------------------------------------------------------------------- training
def _args(tmp_path, algo, task, obs, **kw):
    from slider_chain_agents.config import Args

    ov = {"learning_starts": 40, "batch_size": 32, "gradient_steps": 1} if algo == "sac" else \
        {"n_steps": 16, "batch_size": 64, "n_epochs": 2}
    return Args(algo=algo, task=task, observation=obs, total_timesteps=192, num_envs=4, seed=2,
                out=str(tmp_path / f"{algo}_{task}_{obs}"), overrides=ov, eval_freq=64, eval_envs=2,
                n_eval_episodes=2, eval_start=384, checkpoint_freq=64, progress_bar=False, resume=True,
                numba_threads=1, **kw)


@pytest.mark.parametrize("algo,task,obs", [("ppo", "random_unjam", "full"), ("sac", "random_position", "full"),
                                           ("ppo", "random_unjam", "partial"),
                                           ("ppo_lstm", "random_unjam", "partial")])
def test_train_stop_resume_and_evaluate(tmp_path, algo, task, obs):
    from slider_chain_agents.train import latest_checkpoint, load_sb3_policy, train

    a = _args(tmp_path, algo, task, obs, stop_after=70)
    s = train(a)
    out = Path(a.out)
    assert not s["completed"] and not (out / "run.json").exists()
    ck = latest_checkpoint(out)
    steps = json.loads((ck / "state.json").read_text())["num_timesteps"]
    assert 70 <= steps < 192 and (ck / "model.zip").is_file() and (ck / "vecnormalize.json").is_file()
    assert (ck / "replay_buffer.npz").is_file() == (algo == "sac") and not list(out.rglob("*.pkl"))
    a.stop_after = None
    s = train(a)  # continues from the checkpoint to the budget
    assert s["completed"] and s["resumed_from"] == steps and s["num_timesteps"] == 192
    assert [x["start_steps"] for x in s["sessions"]] == [0, steps]
    z = np.load(out / "eval" / "heat.npz")
    assert list(z["timesteps"]) == [64, 128, 192]  # by step count: the same points as an unbroken run
    assert train(a).get("skipped")  # completed: not trained again
    pol = load_sb3_policy(str(out / "model.zip"))
    assert type(pol.model).__name__ == {"ppo": "PPO", "sac": "SAC", "ppo_lstm": "RecurrentPPO"}[algo]
    from slider_chain_agents.evaluate import evaluate

    res = evaluate(task, [str(out / "model.zip")], out=None, n_states=2, n_extrap=1, n_boot=200)
    assert res["rows"][0]["summary"]["eval"]["n_states"] == 2 and res["sets"] == {"eval": 2, "extrap": 1}
    if algo == "ppo":  # a larger budget continues the completed run from its final checkpoint
        a.total_timesteps = 256
        s = train(a)
        assert s["completed"] and s["resumed_from"] == 192 and s["num_timesteps"] == 256
        assert (out / "run.192.json").is_file()
        assert list(np.load(out / "eval" / "heat.npz")["timesteps"]) == [64, 128, 192, 256]


def test_train_resumes_after_sigkill(tmp_path):
    """A real kill: the CLI run is SIGKILLed after its first checkpoint, the same command then
    finishes with the budget's number of steps, from that checkpoint."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "slider_chain_agents.cli", "train", "--algo", "ppo", "--task", "random_unjam",
           "--timesteps", "2048", "--num-envs", "4", "--seed", "1", "--out", str(out), "--eval-freq", "0",
           "--checkpoint-freq", "64", "--resume", "--no-progress-bar", "--numba-threads", "1",
           "--set", "n_steps=16", "--set", "batch_size=64", "--set", "n_epochs=1"]
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while not (out / "resume" / "state.json").is_file():
        assert p.poll() is None and time.time() - t0 < 120, "no checkpoint before the run ended"
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    from slider_chain_agents.train import latest_checkpoint

    steps = json.loads((latest_checkpoint(out) / "state.json").read_text())["num_timesteps"]
    assert 0 < steps < 2048 and not (out / "run.json").exists()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["completed"] and run["num_timesteps"] == 2048 and run["resumed_from"] == steps


def test_grid_runs_skips_and_copies(tmp_path, monkeypatch, capsys):
    from slider_chain_agents import grid as G
    from slider_chain_agents.cli import main

    monkeypatch.setattr(G, "CHECKPOINT_FREQ", 512)
    only = ["random_unjam_ppo_partial_s1"]
    env_before = os.environ.get("NUMBA_NUM_THREADS")
    s = G.run_grid(str(tmp_path / "runs"), seeds=(1,), only=only, workers=1, models=str(tmp_path / "models"),
                   timesteps=1024, log=lambda m: None)
    # the in-process grid leaves this process's environment alone (numba re-reads
    # NUMBA_NUM_THREADS at every compile and refuses a change after its threads launched)
    assert os.environ.get("NUMBA_NUM_THREADS") == env_before
    assert s["n_completed"] == 1 and s["n_runs"] == 1 and s["core_hours"] > 0
    dst = tmp_path / "models" / only[0]
    assert {p.name for p in dst.iterdir()} == {"model.zip", "vecnormalize.json", "run.json", "eval"}
    assert (dst / "eval" / "heat.npz").is_file()
    run = json.loads((dst / "run.json").read_text())
    assert run["env_kwargs"]["observation"] == "partial" and run["args"]["eval_start"] == 384
    t0 = time.perf_counter()
    s2 = G.run_grid(str(tmp_path / "runs"), seeds=(1,), only=only, workers=1, timesteps=1024, log=lambda m: None)
    assert s2["n_completed"] == 1 and time.perf_counter() - t0 < 5  # skipped, nothing trained
    assert main(["train-grid", "--out", str(tmp_path / "runs"), "--seeds", "1", "--only", only[0], "--list"]) == 0
    assert "completed" in capsys.readouterr().out
    assert main(["train-grid", "--out", str(tmp_path / "runs"), "--only", "nothing-matches"]) == 2
    assert "--only" in capsys.readouterr().err


def test_every_grid_run_has_its_hyperparameters(tmp_path):
    """Each run of the grid (and of the pairs experiment) finds its YAML file, whose env kwargs
    agree with the run's observation, and exactly the pairs runs name a bank file of their own."""
    from slider_chain_agents import grid as G
    from slider_chain_agents import task_spec
    from slider_chain_agents.config import hyperparams_path, load_hyperparams
    from slider_chain_agents.train import resolve_hyperparams

    items = G.grid_items(str(tmp_path), pairs=True)
    assert len(items) == len(G.GRID) * len(G.SEEDS) + len(G.PAIRS_GRID) * len(G.PAIRS_SEEDS)
    assert len({it["name"] for it in items}) == len(items)
    for it in items:
        a = it["args"]
        path = hyperparams_path(a["algo"], a["task"], a["observation"])
        assert path.is_file(), path
        run, _ = resolve_hyperparams(load_hyperparams(path, task_spec(a["task"]).env_id), a["algo"])
        assert run.get("env_kwargs", {}).get("observation", "full") == a["observation"], it["name"]
        assert ("pairs" in it["name"]) == ("bank_file" in a["env_kwargs"])


def test_cli_evaluate_random_two_states(tmp_path, capsys):
    from slider_chain_agents.cli import main

    rc = main(["evaluate", "--task", "random_position", "--policy", "fixed:0.012", "--policy", "oracle:1.35",
               "--policy", "eq11-true:0.9", "--policy", "probe:0.006:0.8", "--policy", "planner",
               "--n-states", "2", "--n-extrap", "2", "--out", str(tmp_path), "--quiet", "--n-boot", "200"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "**held-out**" in out and "**extrapolation**" in out and "simulator planner" in out
    from slider_chain_agents.evaluate import load_result

    res = load_result(tmp_path / "random_position_eval.json")
    assert not (tmp_path / "random_position_eval.json.gz").exists()
    assert [r["outcomes"]["extrap"]["heat"].shape for r in res["rows"]] == [(1, 1, 2)] * 5
    assert sorted(p.name for p in (tmp_path / "random_position_rows").iterdir())[-1] == "index.json"
    assert (tmp_path / "random_position_traces.png").is_file() and (tmp_path / "random_position_heat.png").is_file()
    # errors name the flag, before anything runs
    assert main(["evaluate", "--task", "random_unjam", "--policy", "oracle:-1", "--out", ""]) == 2
    assert "--policy" in capsys.readouterr().err
    assert main(["evaluate", "--task", "random_unjam", "--policy", "tension", "--out", ""]) == 2
    assert "known physical parameters" in capsys.readouterr().err
    assert main(["evaluate", "--task", "random_unjam", "--policy", "nonsense", "--out", ""]) == 2
    assert "unknown policy" in capsys.readouterr().err
    assert main(["evaluate", "--task", "unjam", "--policy", "fixed:0.01", "--n-extrap", "3", "--out", ""]) == 2
    assert "--n-extrap" in capsys.readouterr().err


def test_gap_closed_hand_made_and_undefined_without_a_gap():
    """(H_bf - H) / (H_bf - H_or) on hand-made heats; NaN (printed "—") when the oracle spends no
    less than the best fixed amplitude."""
    from slider_env.benchmark.report import markdown_table
    from slider_env.benchmark.stats import gap_closed

    from slider_chain_agents.baselines import Episode
    from slider_chain_agents.publish import outcomes_of

    def eps(heats):
        return outcomes_of([[asdict(Episode(i, True, h, 1, 0.0, 0.0, 10.0, False)) for i, h in enumerate(heats)]])

    best, oracle, pol = eps([10.0, 12.0]), eps([8.0, 8.0]), eps([9.0, 9.0])  # gap 3, closed 2
    g = gap_closed(pol, best, oracle, n_boot=200)
    assert g["gap"] == 3.0 and abs(g["gap_closed"] - 2.0 / 3.0) < 1e-12
    assert g["gap_closed_ci"][0] <= g["gap_closed"] <= g["gap_closed_ci"][1]
    none = gap_closed(pol, oracle, best, n_boot=200)  # "oracle" costlier than "best fixed"
    assert np.isnan(none["gap_closed"]) and none["gap"] == -3.0
    s = {"n_seeds": 1, "success_rate": 1.0, "success_rate_ci": [1.0, 1.0], "mean_heat": 9.0, "mean_heat_ci": [9.0, 9.0],
         "median_heat": 9.0, "median_heat_ci": [9.0, 9.0], "half_cycles": 1.0, "work": 0.0, "dissipation": 0.0}
    rows = [{"label": "a", "spec": "best-fixed", "summary": {"eval": s}, "vs_ref": None, "gap": {"eval": none}},
            {"label": "b", "spec": "oracle", "summary": {"eval": s}, "vs_ref": None, "gap": {"eval": g}}]
    table = markdown_table("random_unjam", "SliderChainRandom-v0", rows, {"eval": 2}, rows[0], "default")
    cells = [line.split(" | ") for line in table.splitlines() if line.startswith("| a ") or line.startswith("| b ")]
    assert cells[0][-3] == "—" and cells[1][-3].startswith("67 % [")  # the gap column, before work, dissipation


@pytest.mark.parametrize("task,obs,want", [("random_unjam_v1", "partial", 384), ("unjam", "full", 0)])
def test_monitoring_skips_the_reported_entries_by_default(tmp_path, task, obs, want):
    """Without eval_start the learning curve of a varying task starts at entry 384 (the reported
    held-out entries are 0-383); a fixed-context task starts at 0. The run records the value."""
    from dataclasses import replace

    from slider_chain_agents.train import train

    a = replace(_args(tmp_path, "ppo", task, obs), eval_start=None, eval_freq=64, resume=False,
                checkpoint_freq=0, total_timesteps=64)
    train(a)
    run = json.loads((Path(a.out) / "run.json").read_text())
    assert run["args"]["eval_start"] == want
