"""SliderChainEnv: API checks, rewards, observations, start states, determinism, copies."""

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

from slider_env.chain import ChainState, validate_state
from slider_env.envs import SliderChainEnv, register_envs
from slider_env.envs import banks as B
from slider_env.envs.observations import softsign, tension_bounds
from slider_env.envs.render import DisplayUnavailableError
from slider_env.params import ChainParams

register_envs()


def _human_available():
    try:
        SliderChainEnv(render_mode="human").close()
        return True
    except DisplayUnavailableError:
        return False


def _run(env, policy, seed=None, options=None, max_steps=200):
    obs, info = env.reset(seed=seed, options=options)
    traj = [(obs, info)]
    ret = 0.0
    for _ in range(max_steps):
        obs, r, term, trunc, info = env.step(policy(env, obs, info))
        traj.append((obs, r, term, trunc, info))
        ret += r
        if term or trunc:
            break
    return ret, info, traj


def fixed(two_amp):
    return lambda env, obs, info: env.unwrapped.action_for_two_amp(two_amp)


def nothing(env, obs, info):
    return np.array([-1.0], dtype=np.float32)


def reckless(env, obs, info):
    return np.array([1.0], dtype=np.float32)


def eq11_feedback(env, obs, info):
    """Aim for the target (window centre): swing s = 2A* + (D - x) / slope, 2A = 2 (s - |theta|)."""
    u = env.unwrapped
    p = u.params
    s = p.two_amp_critical + (u.task.target_distance - info["displacement"]) / p.eq11_slope
    two_amp = float(np.clip(2.0 * (s - abs(info["theta"])), 0.0, u.two_amp_max))
    return u.action_for_two_amp(two_amp)


# ---------------------------------------------------------------------------- registration, checkers
def test_registration_is_idempotent_and_complete():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        register_envs()
        register_envs()
    for env_id, task in (("SliderChain-v0", "unjam"), ("SliderChainPosition-v0", "position")):
        spec = gym.spec(env_id)
        assert spec.entry_point == "slider_env.envs.slider_chain:SliderChainEnv"
        assert spec.vector_entry_point == "slider_env.envs.vector:SliderChainVectorEnv"
        assert spec.max_episode_steps == 200
        assert spec.kwargs == {"task": task}
        env = gym.make(env_id)
        assert env.unwrapped.task.name == task
        env.close()


@pytest.mark.parametrize("env_id", ["SliderChain-v0", "SliderChainPosition-v0"])
@pytest.mark.parametrize("observation", ["full", "partial"])
def test_gymnasium_check_env_warnings_as_errors(env_id, observation):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id, observation=observation)
        # the render modes are checked for every declared mode through the spec; "human" needs a
        # display (tests/test_render.py checks rgb_array and ansi with the passive checker)
        check_env(env.unwrapped, skip_render_check=not _human_available())
        env.close()


@pytest.mark.parametrize("task", ["unjam", "position"])
def test_sb3_check_env_warnings_as_errors(task):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(SliderChainEnv(task=task), warn=True)
        check_env(SliderChainEnv(task=task, observation="partial"), warn=True)


def test_types_and_info_keys():
    for task in ("unjam", "position"):
        env = gym.make("SliderChain-v0" if task == "unjam" else "SliderChainPosition-v0")
        obs, info = env.reset(seed=3)
        keys = {"jump", "heat", "work", "dissipation", "rearrangements", "theta", "two_amp",
                "displacement", "heat_total", "quiescent", "is_success"}
        assert set(info) == keys
        assert obs.dtype == np.float32 and obs in env.observation_space
        for a in (-0.5, 0.1):
            obs, r, term, trunc, info = env.step(np.array([a], np.float32))
            assert type(r) is float and type(term) is bool and type(trunc) is bool
            assert set(info) == keys
            for k, v in info.items():
                want = {"rearrangements": int, "quiescent": bool, "is_success": bool}.get(k, float)
                assert type(v) is want, (k, type(v))
            assert info["quiescent"] == (abs(info["jump"]) < 0.7)


def test_heat_is_the_swing_and_first_swing_costs_a0_plus_a():
    env = SliderChainEnv()
    _, info0 = env.reset(options={"bank": "eval", "index": 0})
    theta0 = info0["theta"]
    a0 = abs(theta0)
    assert a0 == pytest.approx(B.get_banks(ChainParams())["eval"].two_amp0[0] / 2, rel=0, abs=0)
    _, r, _, _, info = env.step(env.action_for_two_amp(0.011))
    assert info["theta"] == (0.5 * info["two_amp"] if theta0 <= 0 else -0.5 * info["two_amp"])
    assert abs(info["two_amp"] - 0.011) < 1e-9
    assert info["heat"] == abs(info["theta"] - theta0)
    assert info["heat"] == pytest.approx(a0 + 0.5 * info["two_amp"], abs=1e-15)
    # the next target has the opposite sign: +A after a contraction, -A after a dilation
    th1 = info["theta"]
    _, _, _, _, info = env.step(env.action_for_two_amp(0.008))
    assert np.sign(info["theta"]) == -np.sign(th1)
    assert info["heat_total"] == pytest.approx(abs(th1 - theta0) + abs(info["theta"] - th1), abs=1e-15)


def test_action_validation_no_clipping():
    env = SliderChainEnv()
    env.reset(seed=0)
    for bad in ([1.0001], [-1.5], [np.nan], [np.inf], [-np.inf], [[0.1]], [0.1, 0.2], 0.3, "a"):
        with pytest.raises(ValueError):
            env.step(np.asarray(bad) if not isinstance(bad, str) else bad)
    env.step(np.array([1.0], np.float32))
    env.step(np.array([-1.0], np.float64))
    with pytest.raises(gym.error.ResetNeeded):
        SliderChainEnv().step(np.array([0.0], np.float32))


@pytest.mark.parametrize("kwargs, name", [
    ({"mu_d": 0.7}, "mu_d"), ({"tan_alpha": 0.5}, "tan_alpha"), ({"n_sliders": 1}, "n_sliders"),
    ({"l0": -1.0}, "l0"), ({"solver": "rk4"}, "solver"), ({"dt": 1.0, "solver": "verlet"}, "dt"),
    ({"two_amp_max": 0.0}, "two_amp_max"), ({"two_amp_max": 2.0}, "two_amp_max"),
    ({"two_amp_max": float("nan")}, "two_amp_max"), ({"task": "fly"}, "task"),
    ({"target_distance": -1.0}, "target_distance"), ({"task": "position", "delta": 25.0}, "delta"),
    ({"heat_unit": 0.0}, "heat_unit"), ({"progress_bonus": -1.0}, "progress_bonus"),
    ({"task": "position", "success_bonus": float("inf")}, "success_bonus"),
    ({"observation": "pixels"}, "observation"), ({"history": 0, "observation": "partial"}, "history"),
    ({"bank": "test"}, "bank"), ({"render_mode": "rgb"}, "render_mode"),
])
def test_invalid_constructor_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SliderChainEnv(**kwargs)


def test_reset_options_bank_index_state():
    env = SliderChainEnv()
    banks = B.get_banks(env.params)
    obs, info = env.reset(options={"bank": "eval", "index": 7})
    st = banks["eval"].state(7)
    assert env.start_bank == "eval" and env.start_index == 7
    assert info["theta"] == st.theta
    assert np.allclose(env.chain.state.u + env.chain.state.offset, st.u + st.offset, rtol=0, atol=1e-9)
    # the same entry from a ChainState and from a dict gives the same observation
    obs2, _ = env.reset(options={"state": st})
    obs3, _ = env.reset(options={"state": st.to_dict()})
    assert np.array_equal(obs, obs2) and np.array_equal(obs, obs3)
    assert env.start_bank == "state" and env.start_index == -1
    # drawn entries come from the default bank (train) unless told otherwise
    env.reset(seed=11)
    assert env.start_bank == "train" and 0 <= env.start_index < len(banks["train"])
    env.reset(seed=11, options={"bank": "eval"})
    assert env.start_bank == "eval"
    assert SliderChainEnv(bank="eval").reset(seed=1) is not None


@pytest.mark.parametrize("options", [
    {"state": ChainState(np.zeros(29))},
    {"state": ChainState(np.full(30, np.nan))},
    {"state": {"u": np.zeros(30)}},
    {"state": ChainState(np.r_[np.zeros(29), 5.0])},          # not at rest
    {"state": ChainState(np.zeros(30), theta=1.5)},
    {"state": "jammed"},
    {"index": 128, "bank": "eval"}, {"index": -1}, {"index": True}, {"index": 1.0},
    {"bank": "test"}, {"seed": 3}, {"state": ChainState(np.zeros(30)), "index": 0},
])
def test_reset_rejects_bad_options(options):
    env = SliderChainEnv()
    with pytest.raises(ValueError):
        env.reset(options=options)


# ---------------------------------------------------------------------------- determinism, copies
def _episode_data(env, seed, n=6, actions=None):
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)]
    for k in range(n):
        a = np.array([rng.uniform(-1, 0.2)], np.float32) if actions is None else actions[k]
        res = env.step(a)
        out.append(res)
        if res[2] or res[3]:
            out.append(env.reset())
    return out


def _same(a, b):
    from gymnasium.utils.env_checker import data_equivalence

    return data_equivalence(a, b, exact=True)


def test_same_seed_same_episode_bit_for_bit():
    a = _episode_data(gym.make("SliderChain-v0"), 42)
    b = _episode_data(gym.make("SliderChain-v0"), 42)
    assert _same(a, b)
    c = _episode_data(gym.make("SliderChain-v0"), 43)
    assert not _same(a, c)


def test_pickle_and_deepcopy_do_not_share_state():
    env = SliderChainEnv(task="position", observation="partial")
    env.reset(seed=5)
    env.step(env.action_for_two_amp(0.006))
    clone = pickle.loads(pickle.dumps(env))
    twin = copy.deepcopy(env)
    acts = [np.array([x], np.float32) for x in (-0.3, 0.05, -0.2)]
    ref = [env.step(a) for a in acts]
    assert _same(ref, [clone.step(a) for a in acts])
    assert _same(ref, [twin.step(a) for a in acts])
    # stepping the copies did not touch the original, and vice versa
    env2 = copy.deepcopy(twin)
    twin.step(np.array([0.5], np.float32))
    assert not np.array_equal(env2.chain.state.u, twin.chain.state.u)
    assert env2.np_random is not twin.np_random and env2.chain._u is not twin.chain._u


# ---------------------------------------------------------------------------- observations
def test_observation_layout_and_bounds():
    env = SliderChainEnv()
    p = env.params
    b = tension_bounds(p)
    assert b.shape == (29,) and np.all(b > 0)
    m, s = p.static_threshold, p.sin_alpha
    assert b[0] == pytest.approx(max(min(m - s, 29 * (m + s)), min(m + s, 29 * (m - s))))
    space = env.observation_space
    assert space.shape == (33,) and np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    assert space.high[29] == np.float32(1 / 0.01)
    worst = 0.0
    rng = np.random.default_rng(0)
    for i in range(0, 128, 9):
        obs, info = env.reset(options={"bank": "eval", "index": i})
        for _ in range(3):
            assert obs in space
            T = env.chain.tensions()
            worst = max(worst, float(np.max(np.abs(T) / b)))
            assert np.allclose(obs[:29], np.clip(T / b, -1, 1), rtol=0, atol=1e-6)
            assert obs[29] == np.float32(env.chain.theta / 0.01)
            assert obs[30] == (1.0 if env.chain.theta <= 0 else -1.0)
            assert obs[32] == np.float32(softsign(info["displacement"] / 10))
            obs, _, term, _, info = env.step(np.array([rng.uniform(-1, 1)], np.float32))
            assert obs[31] == np.float32(softsign(info["jump"] / 10))
            if term:
                break
    assert worst <= 1.0 + 1e-9  # the at-rest bound holds (the clip only absorbs rounding)


def test_partial_observation_shows_the_jump_history():
    env = SliderChainEnv(task="position", observation="partial", history=4)
    assert env.observation_space.shape == (7,)
    obs, _ = env.reset(options={"bank": "eval", "index": 2})
    assert np.all(obs[:4] == 0)
    jumps = []
    for a in (-0.6, -0.5, -0.4, -0.3, -0.35):
        obs, _, term, _, info = env.step(np.array([a], np.float32))
        jumps.append(info["jump"])
        want = np.zeros(4)
        last = jumps[-4:]
        want[4 - len(last):] = last
        assert np.array_equal(obs[:4], softsign(want / 20).astype(np.float32))
        assert obs[6] == np.float32(softsign((20 - info["displacement"]) / 20))
        if term:
            break


# ---------------------------------------------------------------------------- rewards
def test_unjam_rewards_telescope_and_doing_nothing_is_worse():
    env = gym.make("SliderChain-v0")
    B_, D, hu = 10.0, 10.0, 0.01
    rets_fixed, rets_nothing = [], []
    for i in range(6):
        opts = {"bank": "eval", "index": i}
        ret, info, traj = _run(env, fixed(0.011), options=opts)
        assert info["displacement"] >= D and traj[-1][2]          # terminated: success
        assert ret == pytest.approx(B_ - info["heat_total"] / hu, abs=1e-9)
        rets_fixed.append(ret)
        ret0, info0, traj0 = _run(env, nothing, options=opts, max_steps=20)
        assert ret0 == pytest.approx(B_ * min(info0["displacement"], D) / D - info0["heat_total"] / hu, abs=1e-9)
        rets_nothing.append(ret0)
    assert max(rets_nothing) < 1.0 < min(rets_fixed)
    assert np.mean(rets_fixed) > 8.0


def test_unjam_truncates_at_200_steps():
    env = gym.make("SliderChain-v0")
    ret, info, traj = _run(env, nothing, seed=0)
    assert len(traj) == 201 and traj[-1][3] is True and traj[-1][2] is False
    assert info["heat_total"] == pytest.approx(abs(traj[0][1]["theta"]))  # only the first swing


def test_position_careful_beats_nothing_beats_reckless():
    env = gym.make("SliderChainPosition-v0")
    B_, S, hu = 10.0, 10.0, 0.01
    res = {"careful": [], "nothing": [], "reckless": []}
    succ = []
    for i in range(8):
        opts = {"bank": "eval", "index": i}
        for name, pol in (("careful", eq11_feedback), ("reckless", reckless)):
            ret, info, traj = _run(env, pol, options=opts)
            x = info["displacement"]
            phi = min(x, 19.0) / 19.0
            want = B_ * phi + S * (19 <= x <= 21) - S * (x > 21) - info["heat_total"] / hu
            assert ret == pytest.approx(want, abs=1e-9)
            assert info["is_success"] == (19 <= x <= 21)
            res[name].append(ret)
            if name == "careful":
                succ.append(info["is_success"])
            else:
                assert x > 21 and not info["is_success"] and len(traj) == 2  # one swing overshoots
        ret0, _, _ = _run(env, nothing, options=opts, max_steps=10)
        res["nothing"].append(ret0)
    m = {k: float(np.mean(v)) for k, v in res.items()}
    assert m["careful"] > m["nothing"] > m["reckless"], m
    assert max(res["reckless"]) < min(res["nothing"])  # an overshoot is worse than standing still
    assert sum(succ) >= 3


# ---------------------------------------------------------------------------- other parameters
def test_other_solver_uses_the_shipped_bank():
    env = SliderChainEnv(solver="verlet", dt=5e-3)
    obs, info = env.reset(options={"bank": "eval", "index": 0})
    ref = SliderChainEnv()
    obs_ref, _ = ref.reset(options={"bank": "eval", "index": 0})
    assert np.array_equal(obs, obs_ref)
    obs, r, term, trunc, info = env.step(env.action_for_two_amp(0.011))
    _, r_ref, _, _, info_ref = ref.step(ref.action_for_two_amp(0.011))
    assert abs(info["displacement"] - info_ref["displacement"]) < 1.0


def test_state_validation_uses_the_simulator():
    env = SliderChainEnv()
    st = B.get_banks(env.params)["train"].state(0)
    validate_state(st, env.params)
    bad = st.copy()
    bad.u[3] += 2.0
    with pytest.raises(ValueError, match="not at rest"):
        env.reset(options={"state": bad})


@pytest.mark.parametrize("task", ["unjam", "position"])
def test_scalar_and_array_rewards_agree(task):
    from slider_env.envs.tasks import make_task

    t = make_task(task)
    D, d = t.target_distance, getattr(t, "delta", 0.0)
    rng = np.random.default_rng(0)
    xp = np.r_[rng.uniform(-5, 30, 400), 0.0, D, D - d, D + d, 0.0, -0.0]
    xn = np.r_[xp[:400] + rng.uniform(-2, 30, 400), D, D, D - d, D + d, D - d, D + d]
    heat = np.r_[rng.uniform(0, 0.02, 400), np.zeros(6)]
    ra, ta, sa = t.evaluate(xp, xn, heat)
    for i in range(xp.size):
        r, term, succ = t.evaluate_one(float(xp[i]), float(xn[i]), float(heat[i]))
        assert np.float64(r).tobytes() == np.float64(ra[i]).tobytes()
        assert term == bool(ta[i]) and succ == bool(sa[i])
