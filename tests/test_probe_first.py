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
from slider_chain_agents.probe_first import ProbeFirstPolicy, ProbeFirstVecEnv, log_start_actions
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


def _wrapper_two_amps(out, wrapper) -> list:
    """The 2A of the first episode of each row of ``wrapper`` played by the run ``out``'s model
    with its saved statistics (training off), as training played them."""
    vn = load_vecnormalize(out / "vecnormalize.json", wrapper)
    vn.norm_reward = False
    model = SAC.load(str(out / "model.zip"))
    K = wrapper.num_envs
    obs, seen, over = vn.reset(), [[] for _ in range(K)], np.zeros(K, bool)
    while not over.all():
        obs, _, done, infos = vn.step(model.predict(obs, deterministic=True)[0])
        for k in np.flatnonzero(~over):
            seen[k].append(infos[k]["two_amp"])
        over |= done
    return seen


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
    seen = _wrapper_two_amps(out, ProbeFirstVecEnv(_ordered(4), PROBE, 0.03))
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


def test_the_pair_view_forces_nothing_and_pairs_the_views():
    """The probe as an action: the same pairs as with a probe, every half-cycle the agent's own."""
    K = 2
    w = ProbeFirstVecEnv(_ordered(K), None, 0.03)
    plain = make_env(TASK)
    d = plain.observation_space.shape[0]
    obs = w.reset()
    o0 = plain.reset(options={"bank": "eval", "index": K - 1})[0]
    np.testing.assert_array_equal(obs[K - 1], np.concatenate([o0, o0]))
    a = np.tile(plain.unwrapped.action_for_two_amp(1e-5), (K, 1))           # the agent's own probe, 2A = 1e-5
    obs, _, done, infos = w.step(a)
    assert [i["two_amp"] for i in infos] == pytest.approx([1e-5] * K, rel=1e-4)  # float32 action: 1e-4
    o1 = plain.step(plain.unwrapped.action_for_two_amp(1e-5))[0]
    np.testing.assert_array_equal(obs[K - 1], np.concatenate([o0, o1]))
    _, _, done, infos = w.step(np.ones((K, 1), np.float32))
    assert [i["two_amp"] for i in infos] == pytest.approx([0.03] * K, rel=1e-6)
    assert done.all() and obs.shape == (K, 2 * d)
    _, _, _, infos = w.step(np.ones((K, 1), np.float32))
    assert [i["two_amp"] for i in infos] == pytest.approx([0.03] * K, rel=1e-6)  # a new episode: nothing forced


@pytest.mark.parametrize("log_start", [False, True])
def test_a_model_trained_on_the_pair_view_acts_in_the_plain_env_as_in_training(tmp_path, log_start):
    out = tmp_path / "sac_pair"
    train(Args(algo="sac", task=TASK, pair_view=True, log_start=log_start, total_timesteps=96, num_envs=4, seed=3,
               out=str(out),
               overrides={"learning_starts": 32, "batch_size": 16, "gradient_steps": 1,
                          "policy_kwargs": "dict(net_arch=[16, 16])"},
               eval_freq=48, eval_envs=4, n_eval_episodes=4, checkpoint_freq=0, progress_bar=False))
    run = json.loads((out / "run.json").read_text())
    assert run["args"]["pair_view"] is True and run["record"]["pair_view"] is True and "probe" not in run["record"]
    pol = load_sb3_policy(str(out / "model.zip"), TASK)
    assert isinstance(pol, ProbeFirstPolicy) and pol.probe is None and pol.log_start is log_start
    assert run["record"].get("log_start", False) is log_start
    env = make_env(TASK)
    eps = [B.rollout(pol, env, "eval", i) for i in range(4)]
    seen = _wrapper_two_amps(out, ProbeFirstVecEnv(_ordered(4), None, 0.03, log_start))
    assert seen == [e.two_amp for e in eps]     # the first half-cycle included: the model's own


def test_the_pair_view_is_checked_up_front(tmp_path):
    with pytest.raises(ValueError, match="pair_view: the last two views without a forced probe"):
        train(Args(algo="sac", task=TASK, probe=PROBE, pair_view=True, total_timesteps=8, out=str(tmp_path / "x"),
                   progress_bar=False))
    with pytest.raises(ValueError, match="pair_view"):
        train(Args(algo="ppo_lstm", task=TASK, pair_view=True, total_timesteps=8, out=str(tmp_path / "y"),
                   progress_bar=False))
    with pytest.raises(ValueError, match="log_start: a log-scaled first action is the pair view's"):
        train(Args(algo="sac", task=TASK, log_start=True, total_timesteps=8, out=str(tmp_path / "z"),
                   progress_bar=False))
    assert not any((tmp_path / d).exists() for d in "xyz")


def test_the_log_start_scale_spans_one_micro_to_the_largest_swing():
    """2A = 1e-6 (2A_max / 1e-6)^((a + 1) / 2) at an episode's first step, the env's own scale after."""
    lo, hi = 1e-6, 0.03
    aff = log_start_actions(np.array([-1.0, 0.0, 1.0]), hi)
    two_amp = (aff.astype(np.float64) + 1.0) / 2.0 * hi
    assert two_amp[0] == pytest.approx(lo, abs=2e-9) and two_amp[2] == hi and aff[2] == 1.0
    # the float32 action resolves 2A to 2A_max / 2 x 2^-24 ~ 1e-9 near a = -1: the tolerance
    assert two_amp[1] == pytest.approx(np.sqrt(lo * hi), abs=2e-9)
    assert log_start_actions(np.array([1.5]), hi)[0] > 1.0        # beyond the space: the env refuses it
    w = ProbeFirstVecEnv(_ordered(2), None, hi, log_start=True)
    w.reset()
    _, _, _, infos = w.step(np.zeros((2, 1), np.float32))
    assert [i["two_amp"] for i in infos] == pytest.approx([np.sqrt(lo * hi)] * 2, abs=2e-9)
    _, _, _, infos = w.step(np.zeros((2, 1), np.float32))          # the second half-cycle: affine
    assert [i["two_amp"] for i in infos] == pytest.approx([hi / 2] * 2, rel=1e-6)
    with pytest.raises(ValueError, match="log_start"):
        ProbeFirstVecEnv(_ordered(1), PROBE, hi, log_start=True)


def test_a_manifest_with_a_probe_and_the_pair_view_is_refused():
    from slider_chain_agents.model_dir.manifest import check_manifest

    base = {"args": {"algo": "sac", "task": TASK, "probe": PROBE, "pair_view": True}, "env_id": ENV_ID,
            "env_kwargs": {}}
    with pytest.raises(ValueError, match="args.pair_view and args.probe"):
        check_manifest(base, "run.json", need_files=False)
    ok = {"args": {"algo": "sac", "task": TASK, "pair_view": True}, "env_id": ENV_ID, "env_kwargs": {},
          "record": {"algo": "sac", "task": TASK}}
    with pytest.raises(ValueError, match="record.pair_view False differs from args.pair_view True"):
        check_manifest(ok, "run.json", need_files=False)
    ok["record"]["pair_view"] = True
    assert check_manifest(ok, "run.json", need_files=False) is ok
    bad = {"args": {"algo": "sac", "task": TASK, "log_start": True}, "env_id": ENV_ID, "env_kwargs": {}}
    with pytest.raises(ValueError, match="args.log_start without args.pair_view"):
        check_manifest(bad, "run.json", need_files=False)


def test_a_run_initialised_from_a_probe_run_starts_from_its_weights(tmp_path):
    """init_from: the forced-probe SAC continued with the probe released starts from the source's
    weights (no gradient step before learning_starts: they are still equal after 16 steps) and
    statistics; a source of another task or other hyperparameters is refused in one line."""
    import torch

    small = {"learning_starts": 32, "batch_size": 16, "gradient_steps": 1, "policy_kwargs": "dict(net_arch=[16, 16])"}
    src = tmp_path / "src"
    train(Args(algo="sac", task=TASK, probe=PROBE, total_timesteps=48, num_envs=4, seed=3, out=str(src),
               overrides=small, eval_freq=0, checkpoint_freq=0, progress_bar=False))
    out = tmp_path / "released"
    train(Args(algo="sac", task=TASK, pair_view=True, log_start=True, init_from=str(src / "model.zip"),
               total_timesteps=16, num_envs=4, seed=4, out=str(out), overrides=small, eval_freq=0,
               checkpoint_freq=0, progress_bar=False))
    run = json.loads((out / "run.json").read_text())
    assert run["record"]["init_from"] == str(src / "model.zip") and run["num_timesteps"] == 16
    a, b = SAC.load(str(src / "model.zip")).policy.state_dict(), SAC.load(str(out / "model.zip")).policy.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    n_src = json.loads((src / "vecnormalize.json").read_text())
    n_out = json.loads((out / "vecnormalize.json").read_text())
    assert n_out != n_src                                           # the statistics went on from the source's
    with pytest.raises(ValueError, match="records other hyperparams than this run's \\(differing: batch_size"):
        train(Args(algo="sac", task=TASK, pair_view=True, init_from=str(src / "model.zip"), total_timesteps=16,
                   out=str(tmp_path / "x"), overrides={**small, "batch_size": 32}, progress_bar=False))
    with pytest.raises(ValueError, match="init_from: .* not of this run's sac on 'random_position_v1'"):
        train(Args(algo="sac", task="random_position_v1", pair_view=True, init_from=str(src / "model.zip"),
                   total_timesteps=16, out=str(tmp_path / "y"), progress_bar=False))
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
