"""Smoke and unit tests of ``agents``: searches, baselines, training, loading, evaluation, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from slider_chain_agents import baselines as B  # noqa: E402
from slider_chain_agents import make_env  # noqa: E402


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("SLIDER_CHAIN_AGENT_WORKERS", raising=False)


# ---------------------------------------------------------------------------------- search
def test_best_fixed_search_recovers_known_optimum():
    """Synthetic cost curves with a known optimum: the selection must find it."""
    grid = np.round(np.linspace(0.0, 1.0, 101), 6)
    thresholds = np.array([0.21, 0.35, 0.42, 0.30])  # state s succeeds iff g >= t_s

    def evaluate(g):  # heat grows with g; a failure pays a large budget
        succ = g >= thresholds
        heat = np.where(succ, 1.0 + g, 50.0 + g)
        return succ, heat

    def search(evaluate):
        cols = [evaluate(float(g)) for g in grid]
        succ = np.stack([c[0] for c in cols], axis=1)
        heat = np.stack([c[1] for c in cols], axis=1)
        return B.select_best(grid, succ, heat), succ

    j, succ = search(evaluate)
    assert grid[j] == pytest.approx(0.42)  # smallest g at which every state succeeds
    assert succ[:, j].all() and succ.shape == (4, 101)

    # all succeed, convex heat with its minimum at 0.63: the minimum is found
    j, _ = search(lambda g: (np.ones(3, bool), (g - 0.63) ** 2 + np.arange(3)))
    assert grid[j] == pytest.approx(0.63)

    # the success rate comes first: a cheaper parameter with a lower success rate loses
    rate = np.array([0.5, 1.0, 1.0, 0.9])
    mh = np.array([0.1, 3.0, 2.0, 0.5])
    assert B.select_best([1, 2, 3, 4], rate, mh) == 2
    assert B.select_best([1, 2, 3, 4], rate, mh, success_tol=0.1) == 3
    # ties go to the smaller parameter
    assert B.select_best([3, 1, 2], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]) == 1


def test_per_state_choice_is_rowwise_best():
    tab = {"grid": np.array([0.1, 0.2, 0.3]), "indices": np.array([0, 1]),
           "success": np.array([[False, True, True], [True, True, False]]),
           "heat": np.array([[9.0, 2.0, 3.0], [1.5, 1.0, 9.0]]), "steps": np.ones((2, 3), int)}
    c = B.per_state_choice(tab)
    assert c["two_amp"] == [0.2, 0.2] and c["heat"] == [2.0, 1.0]


# ---------------------------------------------------------------------------------- baselines
@pytest.mark.parametrize("task", ["unjam", "position"])
def test_every_baseline_runs_on_the_eval_bank(task):
    dec = B.ObservationDecoder.for_task(task)
    idx = [0, 1, 2]
    tab = B.amplitude_table(task, "eval", idx, np.tile([0.0105, 0.0125], (3, 1)))
    start = B.start_observations(task, "eval", idx)
    policies = [B.FixedAmplitude(0.011), B.Eq11Feedback(dec, 1.0), B.TensionHeuristic(dec, 1.0, 0.5),
                B.ContextOracle(dec, 1.4), B.ProbingRule(dec, 0.008, 1.0), B.StartThetaRule(dec, 1.0)]
    env = make_env(task)
    for pol in policies:
        eps = B.run_bank(pol, task, "eval", idx, env=env)
        assert len(eps) == 3
        for e in eps:
            assert e.steps >= 1 and e.heat > 0 and len(e.two_amp) == e.steps
        # SB3 interface: single and batched observations
        a, _ = pol.predict(start[0])
        assert a.shape == (1,) and a.dtype == np.float32 and -1 <= a[0] <= 1
        a, st = pol.predict(start[:3], episode_start=np.ones(3, bool))
        assert a.shape == (3, 1)
    # the per-state bound replays its table on its own states (each state's best amplitude)
    choice = B.per_state_choice(tab)
    eps = B.state_results("episode", task, [("eval", i, {"policy": "fixed", "two_amp": a}, {})
                                            for i, a in zip(idx, choice["two_amp"])])
    assert [e["heat"] for e in eps] == choice["heat"]
    env.close()


def test_decoder_reads_the_observation():
    env = make_env("position")
    obs, info = env.reset(options={"bank": "eval", "index": 0})
    dec = B.ObservationDecoder.from_env(env)
    o = obs[None]
    assert dec.theta(o)[0] == pytest.approx(info["theta"], rel=1e-6)
    assert dec.distance_left(o)[0] == pytest.approx(20.0, abs=1e-5)
    np.testing.assert_allclose(dec.tensions(o)[0], env.unwrapped.chain.tensions(), rtol=1e-5, atol=1e-5)
    obs, _, _, _, info = env.step(env.unwrapped.action_for_two_amp(0.011))
    assert dec.displacement(obs[None])[0] == pytest.approx(info["displacement"], rel=1e-5)
    assert dec.jump(obs[None])[0] == pytest.approx(info["jump"], rel=1e-5)
    # eq. 11 with the known point: the swing of the rule's first step is 2A* + d / 7500
    rule = B.Eq11Feedback(dec, 1.0)
    s = rule.swing(o)[0]
    assert s == pytest.approx(dec.params.two_amp_critical + 20.0 / 7500.0, rel=1e-5)
    tac, slope = dec.physics(o)
    assert tac[0] == dec.params.two_amp_critical and slope[0] == pytest.approx(7500.0)
    # the partial view has no tensions: the tension heuristic refuses it
    with pytest.raises(ValueError, match="observation='full'"):
        B.TensionHeuristic(B.ObservationDecoder.for_task("position", observation="partial"))
    env.close()


# ---------------------------------------------------------------------------------- training
def _tiny_train(tmp_path, algo, task, steps, overrides):
    from slider_chain_agents.config import Args
    from slider_chain_agents.train import train

    out = tmp_path / f"{algo}_{task}"
    s = train(Args(algo=algo, task=task, total_timesteps=steps, num_envs=4, seed=3, out=str(out),
                   overrides=overrides, eval_freq=steps // 2, eval_envs=4, n_eval_episodes=4,
                   checkpoint_freq=steps // 2, progress_bar=False))
    assert (out / "model.zip").is_file() and (out / "vecnormalize.json").is_file()
    assert list((out / "checkpoints").glob("*_vecnormalize_*_steps.json"))
    assert not list(out.rglob("*.pkl"))  # no pickle anywhere
    assert (out / "eval" / "evaluations.npz").is_file() and (out / "eval" / "heat.npz").is_file()
    assert any((out / "tb").iterdir())
    run = json.loads((out / "run.json").read_text())
    assert run["total_timesteps"] == steps and "last_eval" in run
    return out, s


def test_ppo_and_sac_train_save_load_evaluate(tmp_path):
    from slider_chain_agents.evaluate import evaluate
    from slider_chain_agents.train import load_sb3_policy

    ppo, _ = _tiny_train(tmp_path, "ppo", "unjam", 256, {"n_steps": 32, "batch_size": 64, "n_epochs": 2})
    sac, _ = _tiny_train(tmp_path, "sac", "position", 200,
                         {"learning_starts": 50, "batch_size": 32, "gradient_steps": 1,
                          "policy_kwargs": "dict(net_arch=[32, 32])"})
    pol = load_sb3_policy(str(ppo / "model.zip"))
    assert pol.vecnormalize is not None and not pol.vecnormalize.training
    env = make_env("unjam")
    obs, _ = env.reset(options={"bank": "eval", "index": 0})
    a, _ = pol.predict(obs)
    assert a.shape == (1,)
    # normalised with the saved statistics, not raw
    assert not np.allclose(pol.vecnormalize.normalize_obs(obs), obs)
    res = evaluate("unjam", ["fixed:0.011", str(ppo / "model.zip"), str(ppo / "checkpoints" / "ppo_unjam_256_steps.zip")],
                   out=str(tmp_path / "res"), n_states=4, reference="fixed:0.011", progress=False, n_boot=200)
    assert res["sets"] == {"eval": 4} and len(res["rows"]) == 3
    assert (tmp_path / "res" / "unjam_table.md").is_file() and (tmp_path / "res" / "unjam_traces.png").is_file()
    res = evaluate("position", [str(sac / "model.zip")], out=None, n_states=2, reference=None, n_boot=200)
    s = res["rows"][0]["summary"]["eval"]
    assert 0.0 <= s["success_rate"] <= 1.0 and s["half_cycles"] >= 1


def test_cli_evaluate_and_errors(tmp_path, capsys):
    from slider_chain_agents.cli import main

    rc = main(["evaluate", "--task", "position", "--policy", "fixed:0.0125", "--policy", "eq11:0.95",
               "--n-states", "2", "--out", str(tmp_path), "--no-plots", "--quiet", "--n-boot", "200",
               "--reference", "fixed:0.0125"])
    assert rc == 0
    assert "eq. 11 feedback" in capsys.readouterr().out
    assert (tmp_path / "position_table.md").is_file()
    assert main(["evaluate", "--task", "unjam", "--policy", "nonsense", "--out", ""]) == 2
    assert "unknown policy" in capsys.readouterr().err
    assert main(["train", "--algo", "ppo", "--task", "unjam", "--hyperparams", str(tmp_path / "none.yml"),
                 "--out", str(tmp_path / "x")]) == 2


# ---------------------------------------------------------------------------------- run directories
RUN = ["--timesteps", "64", "--num-envs", "4", "--seed", "1", "--eval-freq", "0", "--checkpoint-freq", "32",
       "--no-progress-bar"]
TINY = ["--algo", "ppo", *RUN, "--set", "n_steps=16", "--set", "batch_size=32", "--set", "n_epochs=1"]


def _cli(argv, capsys):
    from slider_chain_agents.cli import main

    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_a_run_directory_refuses_another_run_unless_forced(tmp_path, capsys):
    """A directory records its run (algo, task, env kwargs, hyperparameters): resuming it with
    another --task or --algo, or training into it again without --resume, is a one-line error
    that changes nothing; --force replaces the old run, its resume/ included."""
    out = tmp_path / "run"
    rc, _, err = _cli(["train", "--task", "unjam", *TINY, "--out", out, "--resume"], capsys)
    assert rc == 0, err
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert json.loads((out / "config.json").read_text())["task"] == "unjam" and (out / "resume").is_dir()
    for argv, words in ((["--task", "position", *TINY, "--resume"], ["another run", "task"]),
                        (["--task", "unjam", "--algo", "sac", *RUN, "--resume"], ["another run", "algo"]),
                        (["--task", "unjam", *TINY], ["this run already", "--resume"])):
        rc, _, err = _cli(["train", *argv, "--out", out], capsys)
        assert rc == 2 and "Traceback" not in err and all(w in err for w in words), err
        assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    rc, _, err = _cli(["train", "--task", "position", *TINY, "--out", out, "--force"], capsys)
    assert rc == 0, err
    assert not (out / "resume").exists() and json.loads((out / "run.json").read_text())["args"]["task"] == "position"
    assert json.loads((out / "config.json").read_text())["task"] == "position"


@pytest.mark.parametrize("content, extra, words", [
    ("SliderChain-v0: [\n", [], ["not valid YAML"]),
    ("SliderChain-v0: 5\n", [], ["must be a mapping"]),
    (None, ["--set", "n_steps=0"], ["--set n_steps", "integer >= 1"]),
    (None, ["--set", "batch_size=1"], ["refused by PPO", "batch_size"]),
    (None, ["--hyperparams", "/nonexistent.yml"], ["no hyperparameter file"]),
])
def test_train_refuses_bad_hyperparameters_up_front(tmp_path, capsys, content, extra, words):
    """Malformed or wrongly shaped YAML and values the algorithm refuses: a one-line error and no
    directory left behind (the output check's directories are removed again)."""
    argv = ["train", "--algo", "ppo", "--task", "unjam", "--timesteps", "64", "--out", tmp_path / "runs" / "x",
            "--no-progress-bar", *extra]
    if content is not None:
        (tmp_path / "hp.yml").write_text(content)
        argv += ["--hyperparams", tmp_path / "hp.yml"]
    rc, _, err = _cli(argv, capsys)
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert all(w in err for w in words), err
    assert not (tmp_path / "runs").exists()


def test_grid_and_curves_check_their_arguments_up_front(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv, word in ((["train-grid", "--out", "/proc/g"], "--out"),
                       (["train-grid", "--out", tmp_path / "g", "--seeds", "-1"], "--seeds"),
                       (["train-grid", "--out", tmp_path / "g", "--timesteps", "0"], "--timesteps"),
                       (["train-grid", "--out", tmp_path / "g", "--workers", "0"], "--workers"),
                       (["evaluate", "--curves", "nomatch*", "--out", tmp_path / "res"], "--curves"),
                       (["evaluate", "--curves", "nomatch*"], "--curves")):
        rc, _, err = _cli(argv, capsys)
        assert rc == 2 and word in err and "Traceback" not in err, (argv, err)
    assert list(tmp_path.iterdir()) == []  # no directory, no grid.json


# ---------------------------------------------------------------------------------- caches
def test_episode_cache_is_per_state_validated_and_independent_of_workers(tmp_path):
    """Each state's episode is one cache file named by what it depends on (not by the chunking or
    the number of workers); a damaged record (empty list, wrong length, NaN), even with a checksum
    that matches it, is computed again."""
    from slider_chain_agents.evaluate import evaluate
    from slider_chain_agents.rollouts import AgentCacheWarning, seal

    cache = tmp_path / "cache" / "episode"
    res = evaluate("unjam", ["fixed:0.0108", "eq11:1.1"], n_states=4, n_boot=100, plots=False)
    files = sorted(cache.glob("*.json"))
    assert len(files) == 8
    stamps = {f: f.stat().st_mtime_ns for f in files}
    again = evaluate("unjam", ["fixed:0.0108", "eq11:1.1"], n_states=4, n_boot=100, plots=False, workers=2)
    assert [r["episodes"] for r in again["rows"]] == [r["episodes"] for r in res["rows"]]
    assert {f: f.stat().st_mtime_ns for f in sorted(cache.glob("*.json"))} == stamps  # nothing recomputed
    def record(f):
        return json.loads(f.read_text())["record"]

    bad = {files[0]: seal(files[0].stem, []), files[1]: seal(files[1].stem, {**record(files[1]), "two_amp": []}),
           files[2]: seal(files[2].stem, {**record(files[2]), "heat": float("nan")})}
    for f, text in bad.items():
        f.write_text(text)
    with pytest.warns(AgentCacheWarning, match="3 cached episode result"):
        third = evaluate("unjam", ["fixed:0.0108", "eq11:1.1"], n_states=4, n_boot=100, plots=False)
    assert [r["episodes"] for r in third["rows"]] == [r["episodes"] for r in res["rows"]]
    assert third["rows"][0]["summary"]["eval"]["n_states"] == 4
    for f in bad:
        assert record(f) != [] and "NaN" not in f.read_text()


def test_readme_evaluate_command_writes_outside_the_checkout_with_a_reference(tmp_path, capsys, monkeypatch):
    """``slider-chain evaluate --task unjam --policy fixed:0.011 --policy eq11`` on a cold cache:
    the eq.-11 tuning with progress records runs (no tqdm object reaches the selection), the
    table goes to ./slider-chain-out, the Δ column compares with the first row (there is no
    best-fixed row) and says so, and the committed results are not touched."""
    from dataclasses import replace

    monkeypatch.chdir(tmp_path)
    key = ("point", "unjam")
    monkeypatch.setitem(B.GRIDS, key, replace(B.GRIDS[key], n_rules=4, eq11=(0.9, 1.0, 1.2)))
    results = Path(__file__).resolve().parent.parent / "agents" / "results"
    stamps = {f: f.stat().st_mtime_ns for f in results.iterdir()}
    rc, out, err = _cli(["evaluate", "--task", "unjam", "--policy", "fixed:0.011", "--policy", "eq11",
                         "--n-states", "3", "--n-boot", "200", "--no-plots"], capsys)
    assert rc == 0, err
    assert "tune eq11" in err and "evaluate 2 policies" in err  # the progress records say what runs
    table = (tmp_path / "slider-chain-out" / "unjam_table.md").read_text()
    eq11_row = next(line for line in table.splitlines() if line.startswith("| eq. 11"))
    assert " % [" in eq11_row.split(" | ")[4] and "fixed 2A = 0.011 (the first row, by default)" in table
    assert {f: f.stat().st_mtime_ns for f in results.iterdir()} == stamps


def test_tasks_are_one_line_each():
    from slider_chain_agents import TASKS, task_spec

    for name, env_id in TASKS.items():
        s = task_spec(name)
        assert s.env_id == env_id and s.env_task in ("unjam", "position")
        assert s.varies == name.startswith("random_")
    assert task_spec("random_unjam_v1").kwargs["start"] == "settled"


def test_results_are_saved_as_summaries_and_per_state_outcomes(tmp_path):
    """evaluate writes <task>_eval.json (no episodes) and each row's outcomes as a content-named
    file (the same bytes when saved again); load_result reads both back, checked, and a changed
    outcome file is refused."""
    import numpy as np

    from slider_chain_agents.evaluate import evaluate, load_result

    kw = dict(n_states=3, n_extrap=2, plots=False, n_boot=100, replicas=2)
    res = evaluate("random_unjam_v1", ["fixed:0.0138", "planner"], out=str(tmp_path / "a"), **kw)
    evaluate("random_unjam_v1", ["fixed:0.0138", "planner"], out=str(tmp_path / "b"), **kw)
    rows_a, rows_b = (sorted((tmp_path / d / "random_unjam_v1_rows").glob("*.npz")) for d in "ab")
    assert [p.name for p in rows_a] == [p.name for p in rows_b] and len(rows_a) == 2
    assert all(x.read_bytes() == y.read_bytes() for x, y in zip(rows_a, rows_b))
    back = load_result(tmp_path / "a" / "random_unjam_v1_eval.json")
    assert "episodes" not in back["rows"][0]
    for r, g in zip(res["rows"], back["rows"]):
        assert r["summary"] == g["summary"]
        assert all(np.array_equal(r["outcomes"][b][k], g["outcomes"][b][k]) for b in r["outcomes"]
                   for k in r["outcomes"][b])
    assert back["rows"][1]["outcomes"]["eval"]["heat"].shape == (1, 1, 3)  # the planner runs once
    data = bytearray(rows_a[0].read_bytes())
    data[-30] ^= 1
    rows_a[0].write_bytes(bytes(data))
    with pytest.raises(ValueError, match="SHA-256"):
        load_result(tmp_path / "a" / "random_unjam_v1_eval.json")


