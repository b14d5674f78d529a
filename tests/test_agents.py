"""Smoke and unit tests of ``agents``: searches, baselines, training, loading, evaluation, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents import baselines as B

pytest.importorskip("stable_baselines3")


# ---------------------------------------------------------------------------------- search
def test_best_fixed_search_recovers_known_optimum():
    """Synthetic cost curves with a known optimum: the selection must find it."""
    grid = np.round(np.linspace(0.0, 1.0, 101), 6)
    thresholds = np.array([0.21, 0.35, 0.42, 0.30])  # state s succeeds iff g >= t_s

    def evaluate(g):  # heat grows with g; a failure pays a large budget
        succ = g >= thresholds
        heat = np.where(succ, 1.0 + g, 50.0 + g)
        return succ, heat

    j, succ, heat = B.search_best_fixed(evaluate, grid)
    assert grid[j] == pytest.approx(0.42)  # smallest g at which every state succeeds
    assert succ[:, j].all() and succ.shape == (4, 101)

    # all succeed, convex heat with its minimum at 0.63: the minimum is found
    j, _, _ = B.search_best_fixed(lambda g: (np.ones(3, bool), (g - 0.63) ** 2 + np.arange(3)), grid)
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
    tab = B.fixed_amplitude_table(task, "eval", grid=[0.0105, 0.0125], indices=idx, use_cache=False)
    start = B.bank_start_observations(task, "eval")
    per_state = B.PerStateBest(start[idx], np.array(B.per_state_choice(tab)["two_amp"]), dec.two_amp_max)
    policies = [B.FixedAmplitude(0.011), B.Eq11Feedback(dec, 1.0), B.TensionHeuristic(dec, 1.0, 0.5), per_state]
    env = B.make_env(task)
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
    # the per-state bound reproduces the table's heat on its own states
    eps = B.run_bank(per_state, task, "eval", idx, env=env)
    assert [e.heat for e in eps] == pytest.approx(B.per_state_choice(tab)["heat"])
    env.close()


def test_decoder_reads_the_observation():
    env = B.make_env("position")
    obs, info = env.reset(options={"bank": "eval", "index": 0})
    dec = B.ObservationDecoder.from_env(env)
    o = obs[None]
    assert dec.theta(o)[0] == pytest.approx(info["theta"], rel=1e-6)
    assert dec.distance_left(o)[0] == pytest.approx(20.0, abs=1e-5)
    np.testing.assert_allclose(dec.tensions(o)[0], env.unwrapped.chain.tensions(), rtol=1e-5, atol=1e-5)
    obs, _, _, _, info = env.step(env.unwrapped.action_for_two_amp(0.011))
    assert dec.displacement(obs[None])[0] == pytest.approx(info["displacement"], rel=1e-5)
    # eq. 11: the swing of the rule's first step is 2A* + d / 7500
    rule = B.Eq11Feedback(dec, 1.0)
    s = rule.swing(o)[0]
    assert s == pytest.approx(dec.two_amp_critical + 20.0 / 7500.0, rel=1e-5)
    with pytest.raises(ValueError):
        B.PerStateBest(np.zeros((1, dec.dim)), np.array([0.01])).predict(obs)
    env.close()


# ---------------------------------------------------------------------------------- training
def _tiny_train(tmp_path, algo, task, steps, overrides):
    from agents.train import Args, train

    out = tmp_path / f"{algo}_{task}"
    s = train(Args(algo=algo, task=task, total_timesteps=steps, num_envs=4, seed=3, out=str(out),
                   overrides=overrides, eval_freq=steps // 2, eval_envs=4, n_eval_episodes=4,
                   checkpoint_freq=steps // 2, progress_bar=False))
    assert (out / "model.zip").is_file() and (out / "vecnormalize.pkl").is_file()
    assert list((out / "checkpoints").glob("*_vecnormalize_*_steps.pkl"))
    assert (out / "eval" / "evaluations.npz").is_file() and (out / "eval" / "heat.npz").is_file()
    assert any((out / "tb").iterdir())
    run = json.loads((out / "run.json").read_text())
    assert run["total_timesteps"] == steps and "last_eval" in run
    return out, s


def test_ppo_and_sac_train_save_load_evaluate(tmp_path):
    from agents.evaluate import evaluate, load_sb3_policy

    ppo, _ = _tiny_train(tmp_path, "ppo", "unjam", 256, {"n_steps": 32, "batch_size": 64, "n_epochs": 2})
    sac, _ = _tiny_train(tmp_path, "sac", "position", 200,
                         {"learning_starts": 50, "batch_size": 32, "gradient_steps": 1,
                          "policy_kwargs": "dict(net_arch=[32, 32])"})
    pol = load_sb3_policy(str(ppo / "model.zip"))
    assert pol.vecnormalize is not None and not pol.vecnormalize.training
    env = B.make_env("unjam")
    obs, _ = env.reset(options={"bank": "eval", "index": 0})
    a, _ = pol.predict(obs)
    assert a.shape == (1,)
    # normalised with the saved statistics, not raw
    assert not np.allclose(pol.vecnormalize.normalize_obs(obs), obs)
    res = evaluate("unjam", ["fixed:0.011", str(ppo / "model.zip"), str(ppo / "checkpoints" / "ppo_unjam_256_steps.zip")],
                   out=str(tmp_path / "res"), n_states=4, reference="fixed:0.011", progress=False, n_boot=200)
    assert res["n_states"] == 4 and len(res["rows"]) == 3
    assert (tmp_path / "res" / "unjam_table.md").is_file() and (tmp_path / "res" / "unjam_traces.png").is_file()
    res = evaluate("position", [str(sac / "model.zip")], out=None, n_states=2, reference=None, n_boot=200)
    s = res["rows"][0]["summary"]
    assert 0.0 <= s["success_rate"] <= 1.0 and s["half_cycles"] >= 1


def test_cli_evaluate_and_errors(tmp_path, capsys):
    from slider_env.cli import main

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
