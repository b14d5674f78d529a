"""SliderChainRandom-v0 / SliderChainRandomPosition-v0: registration, checkers, contexts
(sampling, pinning, info), observations (hidden context, fixed bounds, context features),
determinism, state copies, the native vector env against SyncVectorEnv, the SB3 adapter."""

import copy
import warnings

import gymnasium as gym
import numpy as np
import pytest

from slider_env.envs import banks as B
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.utils.env_match import check_environments_match
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from stable_baselines3.common.vec_env import DummyVecEnv

from slider_env.chain import ChainState
from slider_env.envs import register_envs
from slider_env.envs.context import ContextSpace, context_info
from slider_env.sb3 import SB3VecEnv
from conftest import TWO_AMP_MAX_RANDOM, RandomChainEnv, RandomChainVectorEnv  # noqa: F401
from slider_env.envs.vector import SliderChainVectorEnv

register_envs()
IDS = ["SliderChainRandom-v0", "SliderChainRandomPosition-v0"]
V1_IDS = ["SliderChainRandom-v1", "SliderChainRandomPosition-v1"]
CTX_KEYS = {"tan_alpha", "l0", "mu_s", "mu_d", "two_amp_critical"}


def _same(a, b):
    return data_equivalence(a, b, exact=True)


@pytest.fixture
def bank(context_bank_file):
    return context_bank_file


@pytest.fixture(scope="module")
def settled_bank(settled_bank_file):
    return settled_bank_file


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """Pinned states go to a private cache, never to ~/.cache."""
    monkeypatch.setenv("SLIDER_CHAIN_CACHE", str(tmp_path / "cache"))


def _actions(rng, k):
    """Mixed actions: standing still, small swings, large swings (creep, often termination)."""
    a = rng.uniform(-1.0, 1.0, (k, 1))
    u = rng.uniform(size=(k, 1))
    a[u < 0.3] = -1.0
    small = (u >= 0.3) & (u < 0.7)
    a[small] = rng.uniform(-1.0, -0.4, small.sum())
    return a.astype(np.float32)


# ---------------------------------------------------------------------------- registration, checkers
def test_registration():
    for env_id, task in zip(IDS, ("unjam", "position")):
        spec = gym.spec(env_id)
        assert spec.entry_point == "slider_env.envs.slider_chain:SliderChainEnv"
        assert spec.vector_entry_point == "slider_env.envs.vector:SliderChainVectorEnv"
        assert spec.max_episode_steps == 200
        assert spec.kwargs == {"task": task, "context": "random", "two_amp_max": TWO_AMP_MAX_RANDOM}
    assert gym.spec("SliderChain-v0").kwargs == {"task": "unjam"}  # v0 untouched


@pytest.mark.parametrize("env_id", IDS + V1_IDS)
@pytest.mark.parametrize("kw", [{}, {"observation": "partial"}, {"context_obs": True},
                                {"observation": "partial", "context_obs": True}])
def test_gymnasium_check_env_warnings_as_errors(env_id, kw, bank, settled_bank):
    """No warning from the checker; making a v0 randomised id warns once that it is out of date
    (Gymnasium's deprecation for an id with a newer version: v1 is the benchmark)."""
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if env_id.endswith("-v0"):
            with pytest.warns(DeprecationWarning, match="out of date.*v1"):
                env = gym.make(env_id, bank_file=bank, **kw)
        else:
            env = gym.make(env_id, bank_file=settled_bank, **kw)
        check_env(env.unwrapped, skip_render_check=True)
        env.close()


@pytest.mark.parametrize("task", ["unjam", "position"])
def test_sb3_check_env_warnings_as_errors(task, bank):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(RandomChainEnv(task=task, bank_file=bank), warn=True)
        check_env(RandomChainEnv(task=task, bank_file=bank, observation="partial", context_obs=True), warn=True)


def test_render_modes(bank):
    env = RandomChainEnv(bank_file=bank, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (400, 640, 3)
    env.step(env.action_for_two_amp(0.01))
    a = RandomChainEnv(bank_file=bank, render_mode="ansi")
    a.reset(seed=0)
    assert "reset" in a.render()


# ---------------------------------------------------------------------------- contexts and info
def test_info_keys_and_types_at_reset_and_every_step(bank):
    for env_id in IDS:
        env = gym.make(env_id, bank_file=bank)
        obs, info = env.reset(seed=3)
        base = {"jump", "heat", "work", "dissipation", "rearrangements", "theta", "two_amp", "displacement",
                "heat_total", "quiescent", "context", "is_success"}
        assert set(info) == base and set(info["context"]) == CTX_KEYS
        u = env.unwrapped
        assert info["context"] == context_info(u.params)
        assert all(type(v) is float for v in info["context"].values())
        assert info["context"]["two_amp_critical"] == u.params.two_amp_critical
        for a in (-0.6, 0.0, 0.3):
            obs, r, term, trunc, info = env.step(np.array([a], np.float32))
            assert type(r) is float and type(term) is bool and type(trunc) is bool
            assert set(info) == base and info["context"] == context_info(u.params)
            assert all(type(v) is float for v in info["context"].values())
            assert obs in env.observation_space
            if term:
                break


def test_reset_draws_entries_with_their_context(bank):
    banks, _, _ = B.load_banks(bank)
    env = RandomChainEnv(bank_file=bank)
    seen = set()
    for s in range(30):
        _, info = env.reset(seed=s)
        b = banks[env.start_bank]
        assert env.start_bank == "train"
        ctx = b.context_of(env.start_index)
        assert env.context == ctx and info["context"]["l0"] == ctx.l0 and env.params.l0 == ctx.l0
        assert env.chain.params == env.params
        assert info["theta"] == b.theta[env.start_index]
        seen.add(env.start_index)
    assert len(seen) >= 6  # 8 entries, 30 draws
    _, info = env.reset(options={"bank": "extrap", "index": 2})
    assert (env.start_bank, env.start_index) == ("extrap", 2) and env.context == banks["extrap"].context_of(2)
    assert not env.space.in_training_box(env.context)
    assert RandomChainEnv(bank_file=bank, bank="eval").reset(seed=0)[1]["context"]["l0"] in banks["eval"].context[:, 1]


def test_pinning_a_context(bank):
    banks, _, _ = B.load_banks(bank)
    env = RandomChainEnv(bank_file=bank)
    # the exact context of a bank entry: that entry
    ctx = banks["eval"].context_of(3)
    obs, info = env.reset(options={"context": dict(zip(("tan_alpha", "l0", "mu_s", "mu_d"), ctx.as_tuple()))})
    assert (env.start_bank, env.start_index) == ("eval", 3) and env.context == ctx
    # a copy of info["context"] (with two_amp_critical) is accepted
    obs2, _ = env.reset(options={"context": info["context"]})
    assert np.array_equal(obs, obs2)
    # a new context: a jammed state made for it, deterministic, cached
    new = {"tan_alpha": 0.21, "l0": 1100.0, "mu_s": 0.58, "mu_d": 0.5}
    o1, i1 = env.reset(options={"context": new})
    assert (env.start_bank, env.start_index) == ("pinned", 0) and i1["context"]["l0"] == 1100.0
    st1 = env.chain.state
    from slider_env.chain import validate_state
    validate_state(st1, env.params)
    o2, _ = RandomChainEnv(bank_file=bank).reset(seed=99, options={"context": new})
    assert np.array_equal(o1, o2)
    o3, _ = env.reset(options={"context": new, "state_seed": 1})
    assert env.start_index == 1 and not np.array_equal(o1, o3)
    assert list((B.cache_dir()).glob("context-state-*.npz"))
    # a given state for a context: validated against that context's physics
    env.reset(options={"context": new, "state": st1})
    assert env.start_bank == "state" and np.array_equal(env.chain.state.u, st1.u)
    moved = ChainState(st1.u + np.r_[np.zeros(29), 5.0], st1.theta, st1.offset)
    with pytest.raises(ValueError, match="not at rest"):
        env.reset(options={"context": new, "state": moved})


@pytest.mark.parametrize("options, match", [
    ({"context": {"tan_alpha": 0.4, "l0": 1000.0, "mu_s": 0.6, "mu_d": 0.5}}, "tan_alpha"),
    ({"context": {"tan_alpha": 0.25, "l0": 3000.0, "mu_s": 0.6, "mu_d": 0.5}}, "l0"),
    ({"context": {"tan_alpha": 0.25, "l0": 1000.0, "mu_s": 0.9, "mu_d": 0.5}}, "mu_s"),
    ({"context": {"tan_alpha": 0.25, "l0": 1000.0, "mu_s": 0.6}}, "missing"),
    ({"context": [0.25, 1000.0, 0.6, 0.5]}, "dict"),
    ({"context": {"tan_alpha": 0.25, "l0": 1000.0, "mu_s": 0.6, "mu_d": 0.5}, "bank": "eval"}, "excludes"),
    ({"context": {"tan_alpha": 0.25, "l0": 1000.0, "mu_s": 0.6, "mu_d": 0.5}, "state_seed": -1}, "state_seed"),
    ({"state_seed": 1}, "needs options\\['context'\\]"),
    ({"state": ChainState(np.zeros(30))}, "needs options\\['context'\\]"),
    ({"bank": "test"}, "bank"), ({"bank": "eval", "index": 4}, "index"), ({"seed": 1}, "unknown"),
])
def test_bad_reset_options(options, match, bank):
    with pytest.raises(ValueError, match=match):
        RandomChainEnv(bank_file=bank).reset(options=options)


def test_constructor_validation(bank):
    for kw, name in (({"bank": "extra"}, "bank"), ({"context_obs": 1}, "context_obs"),
                     ({"two_amp_max": 0.0}, "two_amp_max"), ({"observation": "pixels"}, "observation"),
                     ({"task": "fly"}, "task"), ({"solver": "rk4"}, "solver")):
        with pytest.raises(ValueError, match=name):
            RandomChainEnv(bank_file=bank, **kw)
    with pytest.raises(ValueError, match="made for"):
        RandomChainEnv(bank_file=bank, n_sliders=20)
    with pytest.raises(ValueError, match="mu_s"):
        RandomChainVectorEnv(num_envs=2, bank_file=bank, mu_s=0.6)  # v0's physics kwargs are not ranges
    with pytest.raises(TypeError):
        RandomChainVectorEnv(num_envs=2, bank_file=bank, friction=0.6)  # no such keyword


# ---------------------------------------------------------------------------- observations
def test_observations_hide_the_context_and_use_fixed_bounds(bank):
    env = RandomChainEnv(bank_file=bank)
    Bnd = env.space.tension_bounds()
    assert env.observation_space.shape == (33,) and np.array_equal(env.observer.bounds, Bnd)
    for s in range(4):
        obs, _ = env.reset(seed=s, options={"bank": "extrap", "index": s})
        T = env.chain.tensions()
        assert np.allclose(obs[:29], (T / Bnd).astype(np.float32), rtol=1e-6, atol=1e-7)
        assert np.all(np.abs(T) <= Bnd)  # the proof's bound holds for the extrapolation contexts
        assert obs[29] == np.float32(env.chain.theta / (TWO_AMP_MAX_RANDOM / 2)) and abs(obs[29]) <= 1
    part = RandomChainEnv(bank_file=bank, observation="partial", history=5)
    assert part.observation_space.shape == (8,)


def test_context_features(bank):
    env = RandomChainEnv(bank_file=bank, context_obs=True)
    assert env.observation_space.shape == (38,)
    assert env.observer.labels[-5:] == ["context:tan_alpha", "context:l0", "context:friction_gap",
                                        "context:mu_d", "context:two_amp_critical"]
    hidden = RandomChainEnv(bank_file=bank)
    for name in ("train", "extrap"):
        obs, info = env.reset(seed=1, options={"bank": name, "index": 1})
        oh, _ = hidden.reset(seed=1, options={"bank": name, "index": 1})
        assert np.array_equal(obs[:33], oh)
        assert np.array_equal(obs[33:], env.space.features(env.context).astype(np.float32))
        assert obs in env.observation_space
        if name == "train":
            assert np.all(np.abs(obs[33:]) <= 1.0)
    p = RandomChainEnv(bank_file=bank, context_obs=True, observation="partial")
    assert p.observation_space.shape == (16,)


def test_episodes_stay_in_the_observation_space(bank):
    env = gym.make("SliderChainRandomPosition-v0", bank_file=bank, context_obs=True)
    rng = np.random.default_rng(0)
    for s in range(6):
        obs, _ = env.reset(seed=s, options={"bank": ("train", "eval", "extrap")[s % 3]})
        for _ in range(8):
            assert obs in env.observation_space
            obs, r, term, trunc, info = env.step(_actions(rng, 1)[0])
            if term or trunc:
                break
        assert obs in env.observation_space


# ---------------------------------------------------------------------------- tasks, actions
def test_rewards_telescope_as_v0(bank):
    env = RandomChainEnv(bank_file=bank)
    env.reset(seed=0, options={"bank": "train", "index": 0})
    ret, term, heat = 0.0, False, 0.0
    while not term:
        _, r, term, trunc, info = env.step(env.action_for_two_amp(1.5 * env.params.two_amp_critical))
        ret += r
        assert not trunc
    assert ret == pytest.approx(10.0 - info["heat_total"] / 0.01, abs=1e-9)


def test_largest_action_overshoots_the_window_from_the_hardest_context(bank):
    """two_amp_max = 0.03 covers the position task over the whole envelope: one swing of 2A_max
    from a jammed state of its hardest corner (largest 2A*, smallest creep slope) passes beyond
    D + delta = 21 (the state is made for the pinned context on the fly, ~4 s)."""
    env = RandomChainEnv(task="position", bank_file=bank)
    hardest = {"tan_alpha": 0.175, "l0": 687.5, "mu_s": 0.5125, "mu_d": 0.5}
    env.reset(options={"context": hardest})
    assert env.params.two_amp_critical == pytest.approx(0.01397, abs=1e-5)
    _, r, term, _, info = env.step(np.array([1.0], np.float32))
    assert term and not info["is_success"] and info["displacement"] > 21.0


# ---------------------------------------------------------------------------- determinism, copies
def _episode(env, seed, n=8, options=None):
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed, options=options)]
    for _ in range(n):
        res = env.step(_actions(rng, 1)[0])
        out.append(res)
        if res[2] or res[3]:
            out.append(env.reset())
    return out


def test_same_seed_same_trajectory_bit_for_bit(bank):
    for kw in ({}, {"observation": "partial", "context_obs": True}):
        a = _episode(gym.make("SliderChainRandomPosition-v0", bank_file=bank, **kw), 7)
        b = _episode(gym.make("SliderChainRandomPosition-v0", bank_file=bank, **kw), 7)
        assert _same(a, b)
        c = _episode(gym.make("SliderChainRandomPosition-v0", bank_file=bank, **kw), 8)
        assert not _same(a, c)
    pin = {"context": {"tan_alpha": 0.27, "l0": 950.0, "mu_s": 0.66, "mu_d": 0.5}}
    a = _episode(gym.make("SliderChainRandom-v0", bank_file=bank), 3, options=pin)
    b = _episode(gym.make("SliderChainRandom-v0", bank_file=bank), 3, options=pin)
    assert _same(a, b)


def test_get_state_set_state_and_deepcopy(bank):
    env = RandomChainEnv(task="position", bank_file=bank, observation="partial", context_obs=True)
    env.reset(seed=4)
    env.step(env.action_for_two_amp(0.004))
    snap = env.get_state()
    acts = [np.array([x], np.float32) for x in (-0.7, -0.5, 0.1)]
    ref = [env.step(a) for a in acts]
    ref_reset = env.reset()
    env.set_state(snap)
    assert _same(ref, [env.step(a) for a in acts])
    assert _same(ref_reset, env.reset())  # the generator was restored too
    # restoring into another env (another context before) works too
    other = RandomChainEnv(task="position", bank_file=bank, observation="partial", context_obs=True)
    other.reset(seed=0, options={"bank": "extrap", "index": 0})
    other.set_state(snap)
    assert _same(ref, [other.step(a) for a in acts])
    # deepcopy: independent, sharing only the read-only banks
    env.set_state(snap)
    twin = copy.deepcopy(env)
    assert twin.banks is env.banks and twin.chain._u is not env.chain._u
    assert _same(ref, [twin.step(a) for a in acts])
    assert _same(ref, [env.step(a) for a in acts])
    with pytest.raises(ValueError):
        env.set_state({"u": 1})
    with pytest.raises(gym.error.ResetNeeded):
        RandomChainEnv(bank_file=bank).get_state()


# ---------------------------------------------------------------------------- vector envs
@pytest.mark.parametrize("env_id, kwargs", [
    ("SliderChainRandom-v0", {"context_obs": True}),
    ("SliderChainRandomPosition-v0", {"observation": "partial", "history": 3}),
])
def test_native_equals_sync_with_autoresets(env_id, kwargs, bank):
    K = 4
    kw = dict(kwargs, max_episode_steps=5, bank_file=bank)
    nat = gym.make_vec(env_id, num_envs=K, **kw)
    syn = gym.make_vec(env_id, num_envs=K, vectorization_mode="sync", **kw)
    assert isinstance(nat, SliderChainVectorEnv) and nat.space.varies and isinstance(syn, SyncVectorEnv)
    assert nat.observation_space == syn.observation_space and nat.action_space == syn.action_space
    assert _same(nat.reset(seed=11), syn.reset(seed=11))
    rng = np.random.default_rng(2)
    n_term = n_trunc = 0
    contexts = set()
    for step in range(36):
        acts = _actions(rng, K)
        rn, rs = nat.step(acts), syn.step(acts)
        for x, y, name in zip(rn, rs, ("obs", "reward", "terminated", "truncated", "info")):
            assert _same(x, y), (step, name)
        n_term += int(rn[2].sum())
        n_trunc += int(rn[3].sum())
        contexts.update(rn[4]["context"]["l0"].tolist())
        if step == 20:  # a full reset with a list of seeds and per-row options
            seeds = [5, None, 7, 8]
            opts = {"bank": "extrap"}
            assert _same(nat.reset(seed=seeds, options=opts), syn.reset(seed=seeds, options=opts))
    assert n_term > 0 and n_trunc > 0 and len(contexts) >= 4


def test_native_masked_reset_with_pinned_context_equals_sync(bank):
    K = 3
    nat = gym.make_vec("SliderChainRandom-v0", num_envs=K, bank_file=bank)
    syn = gym.make_vec("SliderChainRandom-v0", num_envs=K, vectorization_mode="sync", bank_file=bank)
    assert _same(nat.reset(seed=1), syn.reset(seed=1))
    acts = np.array([[-1.0], [0.2], [-0.5]], np.float32)
    assert _same(nat.step(acts), syn.step(acts))
    mask = np.array([True, False, True])
    opts = {"reset_mask": mask, "context": {"tan_alpha": 0.29, "l0": 820.0, "mu_s": 0.7, "mu_d": 0.5}}
    assert _same(nat.reset(options=dict(opts)), syn.reset(options=dict(opts)))
    assert nat.context_of(0) == nat.context_of(2) != nat.context_of(1)
    assert _same(nat.step(acts), syn.step(acts))


@pytest.mark.parametrize("env_id", IDS)
def test_check_environments_match(env_id, bank):
    a = gym.make_vec(env_id, num_envs=1, max_episode_steps=4, bank_file=bank)
    b = gym.make_vec(env_id, num_envs=1, vectorization_mode="sync", max_episode_steps=4, bank_file=bank)
    check_environments_match(a, b, num_steps=20, seed=3, skip_render=True, info_comparison="equivalence")


def test_vector_env_uses_per_chain_physics_in_one_call(bank, monkeypatch):
    import slider_env.envs.vector as V

    calls = []
    real = V.run_batch

    def counting(*args):
        calls.append(args[3].copy())  # PHYS [K, PH_SIZE]
        return real(*args)

    monkeypatch.setattr(V, "run_batch", counting)
    v = RandomChainVectorEnv(num_envs=3, bank_file=bank, autoreset_mode=AutoresetMode.DISABLED)
    v.reset(seed=0, options={"bank": "eval"})
    v.step(np.zeros((3, 1), np.float32))
    from slider_env.chain import kernel_params

    assert len(calls) == 1 and calls[0].shape == (3, 9)
    for i in range(3):
        assert np.array_equal(calls[0][i], kernel_params(v.params_of(i)))
    assert len({tuple(r) for r in calls[0]}) > 1


def test_sb3_adapter_equals_dummy_vec_env(bank):
    K = 3
    kw = {"max_episode_steps": 4, "bank_file": bank, "context_obs": True}
    ada = SB3VecEnv.from_id("SliderChainRandomPosition-v0", num_envs=K, **kw)
    dum = DummyVecEnv([lambda: gym.make("SliderChainRandomPosition-v0", **kw) for _ in range(K)])
    assert ada.observation_space == dum.observation_space
    assert ada.seed(5) == dum.seed(5)
    assert np.array_equal(ada.reset(), dum.reset()) and ada.reset_infos == dum.reset_infos
    rng = np.random.default_rng(3)
    n_done = 0
    for step in range(25):
        acts = _actions(rng, K)
        o1, r1, d1, i1 = ada.step(acts)
        o2, r2, d2, i2 = dum.step(acts)
        assert np.array_equal(o1, o2) and r1.dtype == r2.dtype and np.array_equal(r1, r2)
        assert np.array_equal(d1, d2)
        for x, y in zip(i1, i2):
            assert x.keys() == y.keys()
            for k in x:
                if k == "terminal_observation":
                    assert np.array_equal(x[k], y[k])
                else:
                    assert x[k] == y[k] and type(x[k]) is type(y[k]), k
            assert all(type(v) is float for v in x["context"].values())
        assert ada.reset_infos == dum.reset_infos
        n_done += int(d1.sum())
    assert n_done > 0
    with pytest.raises(ValueError, match="not a slider-chain"):
        SB3VecEnv.from_id("CartPole-v1")


@pytest.mark.slow
def test_native_equals_sync_long_run(bank):
    K = 8
    kw = dict(max_episode_steps=20, bank_file=bank, context_obs=True)
    nat = gym.make_vec("SliderChainRandomPosition-v0", num_envs=K, **kw)
    syn = gym.make_vec("SliderChainRandomPosition-v0", num_envs=K, vectorization_mode="sync", **kw)
    assert _same(nat.reset(seed=0), syn.reset(seed=0))
    rng = np.random.default_rng(5)
    for step in range(300):
        acts = _actions(rng, K)
        assert _same(nat.step(acts), syn.step(acts)), step
