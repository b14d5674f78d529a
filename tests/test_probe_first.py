"""RL on the probe's response (``agents/probe_first.py``): the training wrapper forces the probe
and pairs the views as documented, and a trained model acts in the plain env (``rollout``,
``evaluate``) exactly as it acted in its training wrapper."""

import json

import numpy as np
import pytest
from stable_baselines3 import SAC

from slider_chain_agents import baselines as B
from slider_chain_agents import make_env
from slider_chain_agents.config import Args
from slider_chain_agents.model_dir import load_vecnormalize
from slider_chain_agents.probe_first import ProbeFirstPolicy, ProbeFirstVecEnv
from slider_chain_agents.train import load_sb3_policy, train
from slider_env.sb3 import BankOrder, SB3VecEnv

TASK, ENV_ID, PROBE = "random_unjam_v1", "SliderChainRandom-v1", 5e-4


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))


def _ordered(K: int, bank: str = "eval") -> SB3VecEnv:
    venv = SB3VecEnv.from_id(ENV_ID, K)
    venv.start_order = BankOrder(bank, 0, len(venv.venv.banks[bank]), K)
    return venv


def test_the_wrapper_forces_the_probe_and_pairs_the_views():
    K = 3
    w = ProbeFirstVecEnv(_ordered(K), PROBE, 0.03)
    plain = make_env(TASK)
    d = plain.observation_space.shape[0]
    assert w.observation_space.shape == (2 * d,)
    obs = w.reset()
    o0 = [plain.reset(options={"bank": "eval", "index": i})[0] for i in range(K)]
    np.testing.assert_array_equal(obs, np.stack([np.concatenate([o, o]) for o in o0]))
    obs, rew, done, infos = w.step(np.ones((K, 1), np.float32))            # asks for 2A = 0.03
    assert [i["two_amp"] for i in infos] == pytest.approx([PROBE] * K, rel=1e-6)  # gets the probe
    o1 = plain.step(plain.unwrapped.action_for_two_amp(PROBE))[0]          # entry K - 1
    np.testing.assert_array_equal(obs[K - 1], np.concatenate([o0[K - 1], o1]))
    assert not done.any()
    obs2, _, done, infos = w.step(np.ones((K, 1), np.float32))             # now the agent's 2A
    assert [i["two_amp"] for i in infos] == pytest.approx([0.03] * K, rel=1e-6)
    for i in np.flatnonzero(done):   # a 2A = 0.03 swing unjams: the terminal pair, then a new reset pair
        np.testing.assert_array_equal(infos[i]["terminal_observation"][:d], obs[i, d:])
        np.testing.assert_array_equal(obs2[i, :d], obs2[i, d:])
    assert done.all()
    _, _, _, infos = w.step(np.ones((K, 1), np.float32))
    assert [i["two_amp"] for i in infos] == pytest.approx([PROBE] * K, rel=1e-6)  # each new episode probes
    with pytest.raises(ValueError, match="probe must satisfy 0 < probe <= two_amp_max"):
        ProbeFirstVecEnv(_ordered(1), 0.05, 0.03)


def test_a_model_trained_with_the_probe_acts_in_the_plain_env_as_in_training(tmp_path):
    out = tmp_path / "sac_probe"
    train(Args(algo="sac", task=TASK, probe=PROBE, total_timesteps=96, num_envs=4, seed=3, out=str(out),
               overrides={"learning_starts": 32, "batch_size": 16, "gradient_steps": 1,
                          "policy_kwargs": "dict(net_arch=[16, 16])"},
               eval_freq=48, eval_envs=4, n_eval_episodes=4, checkpoint_freq=0, progress_bar=False))
    run = json.loads((out / "run.json").read_text())
    assert run["args"]["probe"] == PROBE and run["record"]["probe"] == PROBE
    pol = load_sb3_policy(str(out / "model.zip"), TASK)
    assert isinstance(pol, ProbeFirstPolicy) and pol.vecnormalize.observation_space.shape[0] == 2 * 33
    env = make_env(TASK)
    eps = [B.rollout(pol, env, "eval", i) for i in range(4)]
    assert all(e.two_amp[0] == pytest.approx(PROBE, rel=1e-6) for e in eps)
    # the same four episodes in the training wrapper, with the saved statistics and the model
    vn = load_vecnormalize(out / "vecnormalize.json", ProbeFirstVecEnv(_ordered(4), PROBE, 0.03))
    vn.norm_reward = False
    model = SAC.load(str(out / "model.zip"))
    obs, seen, over = vn.reset(), [[] for _ in range(4)], np.zeros(4, bool)
    while not over.all():
        obs, _, done, infos = vn.step(model.predict(obs, deterministic=True)[0])
        for k in np.flatnonzero(~over):
            seen[k].append(infos[k]["two_amp"])
        over |= done
    assert seen == [e.two_amp for e in eps]
    # the evaluation reads the run's probe from its run.json
    from slider_chain_agents.evaluate import evaluate

    res = evaluate(TASK, [str(out / "model.zip")], out=None, n_states=2, n_extrap=0, reference=None, n_boot=50)
    assert [e["two_amp"] for e in res["rows"][0]["episodes"]["eval"][0]] == [e.two_amp for e in eps[:2]]


def test_the_probe_is_checked_up_front(tmp_path):
    with pytest.raises(ValueError, match="probe must satisfy 0 < probe <= two_amp_max = 0.03"):
        train(Args(algo="sac", task=TASK, probe=-1e-4, total_timesteps=8, out=str(tmp_path / "x"),
                   progress_bar=False))
    with pytest.raises(ValueError, match="not ppo_lstm"):
        train(Args(algo="ppo_lstm", task=TASK, probe=PROBE, total_timesteps=8, out=str(tmp_path / "y"),
                   progress_bar=False))
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
