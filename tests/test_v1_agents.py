"""The v1 agents' tools on small data: the escalation ladder, the supervised "read the chain"
baseline, the model-based agent (its inversion contract and its seeded data), imitation of the
planner, and Optuna tuning. Each builds the real component (real simulations, real fits) with
budgets small enough for the default suite; the caches go to a temporary directory."""

import json
from dataclasses import replace

import numpy as np
import pytest

from slider_chain_agents import baselines as B
from slider_chain_agents import make_env

TASK = "random_unjam_v1"


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))


def _reset_obs(task: str, bank: str, indices) -> np.ndarray:
    return B.start_observations(task, bank, indices)


def test_ladder_grows_by_its_factor_and_restarts_with_each_episode():
    dec = B.ObservationDecoder.for_task(TASK)
    lad = B.Ladder(dec, first=0.01, growth=1.5)
    obs = _reset_obs(TASK, "train", [0, 1])
    state, seen = None, []
    for k in range(4):
        ta, state = lad.two_amps(obs, state, np.array([k == 0, k == 0]))
        seen.append(ta.copy())
    np.testing.assert_allclose(np.array(seen)[:, 0], [0.01, 0.015, 0.0225, 0.03375])
    a, _ = lad.predict(obs, state, episode_start=np.array([False, False]))
    assert np.all(a == 1.0)  # 0.01 x 1.5^4 > 2A_max = 0.03: capped at the top of the action range
    ta, _ = lad.two_amps(obs, state, np.array([True, False]))
    assert ta[0] == 0.01 and ta[1] > 0.03  # a new episode starts the ladder again
    with pytest.raises(ValueError, match="growth"):
        B.Ladder(dec, first=0.01, growth=0.9)


def test_supervised_baseline_acts_by_its_regressor_and_margin(monkeypatch):
    key = ("box-settled", "unjam")
    small = replace(B.GRIDS[key], n_supervised=64, per_state=B._steps(1.10, 0.05, 13), per_state_refine=None,
                    margin=(-0.1, 0.0, 0.1, 0.2, 0.3, 0.4))
    monkeypatch.setitem(B.GRIDS, key, small)
    res = B.fit_supervised(TASK, workers=1)
    spec = res.best
    assert spec["policy"] == "supervised" and spec["margin"] in small.margin
    assert np.isfinite(res.extra["oof_r2"])
    # the chosen margin is the search's best: highest training success, then least heat
    j = small.margin.index(spec["margin"])
    succ, heat = np.array(res.success_rate), np.array(res.mean_heat)
    assert succ[j] == succ.max() and heat[j] == heat[succ == succ.max()].min()
    # the policy: 2A = exp(f(obs) + margin) of the saved regressor (arrays) at reset, kept for the episode
    from slider_chain_agents.trees import load_ensembles

    model = load_ensembles(spec["path"], ("model",))["model"]
    env = make_env(TASK)
    pol = B.make_policy(spec, env, TASK)
    obs = _reset_obs(TASK, "eval", [0, 1, 2])
    ta, state = pol.two_amps(obs, None, np.array([True, True, True]))
    expect = np.minimum(np.exp(model.predict(obs.astype(np.float64), sequential=True) + spec["margin"]), 0.03)
    np.testing.assert_array_equal(ta, expect)
    assert len(set(np.round(ta, 12))) == 3  # it reads the observation: three chains, three swings
    ta2, _ = pol.two_amps(obs[::-1], state, np.array([False, False, False]))
    np.testing.assert_array_equal(ta2, ta)
    with pytest.raises(ValueError, match="digest"):
        B.make_policy({**spec, "digest": "0" * 20}, env, TASK)
    env.close()


def test_model_based_agent_inverts_its_quantile_models():
    from slider_chain_agents import model_based as M

    X1, y1 = M.collect(TASK, n_states=4, episodes=2, workers=1)
    X2, y2 = M.collect(TASK, n_states=4, episodes=2, workers=2)
    np.testing.assert_array_equal(X1, X2)  # seeded per (entry, episode): workers change nothing
    np.testing.assert_array_equal(y1, y2)
    assert X1.shape[1] == _reset_obs(TASK, "train", [0]).shape[1] + 1 and np.isfinite(y1).all()
    res = M.fit(TASK, n_states=12, n_tune=2, episodes=2, workers=1)
    spec = res["spec"]
    assert spec["policy"] == "model" and spec["q"] in M.Q_GRID and res["n_samples"] > 12
    env = make_env(TASK)
    pol = B.make_policy(spec, env, TASK)
    from slider_chain_agents.learned import quantile_name
    from slider_chain_agents.trees import load_ensembles

    saved = load_ensembles(spec["path"], [quantile_name(q) for q in M.QUANTILES])
    obs = _reset_obs(TASK, "eval", [0, 1])
    ta, _ = pol.two_amps(obs, None, np.array([True, True]))
    grid = np.linspace(0.0, 0.03, B.ModelPolicy.GRID + 1)[1:]
    for k in range(2):  # the smallest 2A of the grid whose q-quantile jump reaches D = 10 from x = 0
        feats = np.column_stack([np.repeat(obs[k:k + 1].astype(np.float64), grid.size, axis=0), np.log(grid)])
        jq = saved[quantile_name(M.QUANTILES[spec["q"]])].predict(feats, sequential=True)
        ok = np.flatnonzero(jq >= 10.0)
        assert ta[k] == (grid[ok[0]] if ok.size else grid[-1])
    env.close()


def test_imitation_clones_the_planner_and_records_its_rounds(tmp_path):
    from stable_baselines3 import PPO

    from slider_chain_agents import imitate as I

    run = I.imitate(TASK, str(tmp_path / "bc"), n_states=2, dagger=1, workers=1, log=lambda *_: None)
    rounds = run["imitation"]["rounds"]
    assert [r["round"] for r in rounds] == [0, 1] and rounds[1]["n_samples"] > rounds[0]["n_samples"]
    assert json.loads((tmp_path / "bc" / "run.json").read_text())["completed"] is True
    assert run["frame_stack"] == 1 and not (tmp_path / "bc" / "vecnormalize.json").exists()
    # the student reproduces the expert's first action on the states it was cloned on
    F, y = I._labels(TASK, [0, 1], None, 1, False, "labels")
    X = I.inputs(F)
    assert X.shape == (len(y), len(F[0][-1]))
    model = PPO.load(tmp_path / "bc" / "model.zip", device="cpu")
    a = model.predict(X, deterministic=True)[0].reshape(-1)
    assert np.abs(np.clip(a, -1, 1) - y).max() < 0.05
    # a DAgger round labels at most label_steps half-cycles of each student episode
    Fs, _ = I._labels(TASK, [0, 1], str(tmp_path / "bc" / "model.zip"), 1, False, "labels", label_steps=1)
    assert len(Fs) == 2
    with pytest.raises(ValueError, match="label_steps"):
        I.imitate(TASK, str(tmp_path / "bad"), n_states=1, dagger=1, workers=1, label_steps=0)
    with pytest.raises(ValueError, match="expert must be one of"):
        I.imitate(TASK, str(tmp_path / "bad"), n_states=1, dagger=0, workers=1, expert="oracle")


def test_imitating_the_probing_rule_stacks_what_the_evaluation_feeds(tmp_path, monkeypatch):
    """A student of the probing rule on two stacked, standardised observations: the inputs it was
    fitted on are, row by row, the stack its evaluation builds along the same episode; the rule
    labels the student's states with the state it carried along them."""
    from slider_chain_agents import imitate as I
    from slider_chain_agents.train import load_sb3_policy

    PTASK = "random_position_v1"
    spec = {"policy": "probe", "first_swing": 0.004, "safety": 0.15, "growth": 1.005, "C": B.train_C(PTASK)}
    monkeypatch.setattr(I, "expert_spec", lambda task, expert, workers=None: spec)
    run = I.imitate(PTASK, str(tmp_path / "st"), n_states=2, dagger=1, workers=1, log=lambda *_: None,
                    expert="probe", frame_stack=2, norm_obs=True, epochs=2, label_steps=3)
    assert run["frame_stack"] == 2 and run["imitation"]["expert_spec"] == spec
    path = str(tmp_path / "st" / "model.zip")
    pol = load_sb3_policy(path, PTASK)
    assert pol.frame_stack == 2 and pol.vecnormalize is not None
    F, y = I._labels(PTASK, [0], path, 1, False, "labels", label_steps=3, spec=spec, frame_stack=2)
    env = make_env(PTASK)
    obs, _ = env.reset(options={"bank": "train", "index": 0})
    rule = B.make_policy(spec, env, PTASK)
    state, est, start, stacks, labels = None, None, np.ones(1, bool), [], []
    for _ in range(len(F)):
        a_rule, est = rule.predict(obs, state=est, episode_start=start)
        labels.append(float(a_rule[0]))
        a, state = pol.predict(obs, state=state, episode_start=start)
        stacks.append(state[0].copy())
        start = np.zeros(1, bool)
        obs, _, term, trunc, _ = env.step(np.asarray(a, np.float32).reshape(1))
        if term or trunc:
            break
    assert np.array_equal(I.inputs(F, pol.vecnormalize), np.array(stacks)) and labels == y.tolist()
    assert not np.any(I.inputs(F, pol.vecnormalize)[0, :len(F[0][-1])])     # zeros before the episode's first


def test_tuning_writes_its_study_and_a_usable_hyperparameter_file(tmp_path):
    from slider_chain_agents import tune as T
    from slider_chain_agents.config import load_hyperparams

    res = T.tune("ppo", TASK, trials=2, timesteps=1024, out=str(tmp_path / "t"), observation="partial",
                 log=lambda *_: None)
    study = json.loads((tmp_path / "t" / "study.json").read_text())
    assert [r["trial"] for r in study] == [0, 1]
    assert res["best"]["score"] == min(r["score"] for r in study)
    for r in study:  # the score: mean heat + the success rate missing
        assert r["score"] == pytest.approx(r["last_eval"]["mean_heat"] + 1 - r["last_eval"]["success_rate"])
    hp = load_hyperparams(tmp_path / "t" / "best.yml", "SliderChainRandom-v1")
    assert hp["learning_rate"] == res["best"]["overrides"]["learning_rate"]
