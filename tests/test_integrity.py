"""The numbered findings of issue 13 that are not store faults (those are in test_faults.py):
validate_state's rounding tolerance (3), reset offsets (5), the one-line CLI errors (4, 7, 8),
actions, reset options, the SB3 adapter's reset and Chain after a RearrangementError (8).
Each test failed before its fix."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

from slider_env.chain import (POSITION_MAX, Chain, ChainState, RearrangementError,
                              fixed_amplitude_targets, initial_state, rest_force_tolerance,
                              validate_state)
from slider_env.envs import SliderChainEnv, register_envs
from slider_env.params import ChainParams
from slider_env.physics.forces import forces_numpy

from inprocess_cli import run as cli

register_envs()
EQUAL = dict(mu_s=0.5, mu_d=0.5)     # mu_s = mu_d: the quasi-static limit


def simulator_states(params, two_amps, n, seed=1):
    """The chain's state after each of n half-cycles at each amplitude (the simulator's own)."""
    out = []
    for ta in two_amps:
        c = Chain(params, seed=seed)
        for t in fixed_amplitude_targets(ta, n):
            c.half_cycle(t)
            out.append(c.state)
    return out


def excess(state, params):
    f = np.abs(forces_numpy(state.u, params.sin_alpha, params.l0 * state.theta)).max()
    return f - params.static_threshold


# ---------------------------------------------------------------------------- finding 3
def test_every_simulator_state_at_mu_s_equal_mu_d_is_accepted():
    """1793 of 2000 such states were refused (excess up to 4e-11 relative to a 1e-12
    tolerance): the sliders of the quasi-static solver end exactly at threshold, up to the
    rounding of their moves. Now every one passes validate_state and Chain(p, state=s)."""
    p = ChainParams(**EQUAL)
    states = simulator_states(p, np.array([0.97, 1.0, 1.03, 1.2, 1.6]) * p.two_amp_critical, 420)
    assert len(states) >= 2000
    above = 0
    for s in states:
        above += excess(s, p) > 0
        validate_state(s, p)
        Chain(p, state=s)
    assert above > 1000          # most of them do exceed the threshold by rounding
    worst = max(excess(s, p) / rest_force_tolerance(s.u, p) for s in states)
    assert 0 < worst < 0.05      # ... by far less than the bound


@pytest.mark.parametrize("kw", [dict(n_sliders=120, l0=250.0), dict(n_sliders=256, l0=100.0)])
def test_large_chains_at_mu_s_equal_mu_d_are_accepted(kw):
    p = ChainParams(**EQUAL, **kw)
    for s in simulator_states(p, [1.0 * p.two_amp_critical, 1.5 * p.two_amp_critical], 12):
        validate_state(s, p)
        far = ChainState(s.u, s.theta, s.offset + 2.0**32)    # a large offset changes nothing
        validate_state(far, p)


def test_env_reset_accepts_the_simulator_states(tmp_path):
    bank = tmp_path / "equal.npz"
    rc, out, err = cli(["make-banks", "--out", bank, "--n-train", "2", "--n-eval", "1",
                        "--mu-s", "0.5", "--mu-d", "0.5"])
    assert rc == 0, err
    env = SliderChainEnv(**EQUAL, bank_file=str(bank))
    p = env.params
    for s in simulator_states(p, [0.0074, 0.009], 150):
        obs, _ = env.reset(options={"state": s})
        assert env.observation_space.contains(obs)


def _end_loaded_chain(p, e):
    """A chain at rest except for slider 0, whose force is mu_s cos(alpha) + e (theta = 0, all
    springs of one tension t, so F_0 = sin a + t and every other |F_n| is below threshold)."""
    t = p.static_threshold - p.sin_alpha + e
    return ChainState(np.arange(p.n_sliders) * t, 0.0, 0.0)


@pytest.mark.parametrize("kw", [dict(), EQUAL, dict(n_sliders=120, l0=250.0)])
def test_states_beyond_the_rounding_bound_are_refused(kw):
    """Both sides of the bound: half of it is accepted, one and a half refused (the forces of
    these states are computed to < 1e-15, far below the bound)."""
    p = ChainParams(**kw)
    tol = rest_force_tolerance(_end_loaded_chain(p, 0.0).u, p)
    assert 1e-12 < tol < 1e-7
    ok = _end_loaded_chain(p, 0.5 * tol)
    assert abs(excess(ok, p) - 0.5 * tol) < 0.01 * tol
    validate_state(ok, p)
    with pytest.raises(ValueError, match=r"not at rest: max \|F_n\| .*more than the rounding tolerance"):
        validate_state(_end_loaded_chain(p, 1.5 * tol), p)
    # and the probe: one slider moved by 0.5 (max |F| 1.08 > 0.58)
    s = simulator_states(p, [p.two_amp_critical], 3)[-1]
    s.u[5] += 0.5
    with pytest.raises(ValueError, match="not at rest"):
        Chain(p, state=s)


# ---------------------------------------------------------------------------- finding 5
def test_reset_offsets_beyond_the_exact_range_are_refused():
    """An offset of 1e17 gave displacement 16.0 for a true 8.24 (and paid the bonus); from 1e20
    on the episode never terminated. Offsets up to 2^33 give the offset-0 displacement."""
    env = gym.make("SliderChain-v0")
    u = env.unwrapped
    b = u.banks["eval"]
    a = u.action_for_two_amp(0.0105)

    def displacement(offset):
        st = ChainState(np.array(b.u[3]), float(b.theta[3]), float(offset))
        env.reset(options={"state": st})
        return env.step(a)[4]["displacement"]

    x0 = displacement(0.0)
    assert 5 < x0 < 15
    for off in (1e6, -3e8, 2.0**32):
        assert abs(displacement(off) - x0) < 1e-5
    for off in (1e17, -1e20, POSITION_MAX * 1.01):
        with pytest.raises(ValueError, match=r"options\['state'\] is too far from the origin.*2\^33"):
            displacement(off)
    with pytest.raises(ValueError, match="too far from the origin"):
        Chain(ChainParams(), state=ChainState(np.zeros(30), 0.0, 1e17))


# ---------------------------------------------------------------------------- finding 8
def test_chain_refuses_to_go_on_after_a_rearrangement_error():
    p = ChainParams(n_sliders=8, l0=100.0, max_rearrangements=1)
    c = Chain(p, seed=1)
    with pytest.raises(RearrangementError):
        c.run(fixed_amplitude_targets(0.03, 4))
    for call in (lambda: c.half_cycle(0.01), lambda: c.run([0.01]),
                 lambda: c.rearrange(np.zeros(8), np.zeros(8))):
        with pytest.raises(RuntimeError, match="stopped in the middle of a rearrangement"):
            call()
    c.set_state(initial_state(p, 1))      # a state at rest: it goes on
    c.half_cycle(0.001)


@pytest.mark.parametrize("action", [[0.5 + 1j], np.array([0.5 + 0j]), ["0.5"], np.array(["0.5"]),
                                    [True], np.array([False]), np.array([0.5], dtype=object)])
def test_complex_string_and_bool_actions_are_refused(action):
    env = SliderChainEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be a real"):
        env.step(action)
    env.step(np.array([0], dtype=np.int64))          # integers are real numbers


@pytest.mark.parametrize("bank", [["eval"], {"eval": 1}, 3, b"eval", None])
def test_unhashable_or_wrong_bank_option_is_a_value_error(bank):
    env = SliderChainEnv()
    with pytest.raises(ValueError, match=r"options\['bank'\] must be one of"):
        env.reset(options={"bank": bank})


def test_sb3_reset_validates_every_option_before_redrawing():
    from slider_env.sb3 import SB3VecEnv

    venv = SB3VecEnv(num_envs=3)
    venv.seed(0)
    venv.reset()
    before = venv.venv._U.copy()
    venv.set_options([{"bank": "eval", "index": 0}, {"bank": "eval", "index": 10**6}, None])
    with pytest.raises(ValueError, match=r"reset options of sub-env 1: options\['index'\]"):
        venv.reset()
    assert np.array_equal(venv.venv._U, before)        # sub-env 0 was not re-drawn
    venv.seed(-1)
    with pytest.raises(ValueError, match="seed of sub-env 0"):
        venv.reset()
    assert np.array_equal(venv.venv._U, before)
    venv.seed(0)
    venv.set_options([{"bank": "eval", "index": 0}, None, None])
    venv.reset()                                        # and a good reset still works
    venv.close()


# ---------------------------------------------------------------------------- findings 4, 7, 8: CLI
def one_line_error(rc, out, err, *words):
    lines = [x for x in err.splitlines() if x.strip()]
    assert rc == 2, (rc, out, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.mark.parametrize("argv, words", [
    (["train", "--timesteps", "0"], ["--timesteps", "1 <= --timesteps", "got 0"]),                    # 4
    (["train", "--num-envs", "0"], ["--num-envs"]),                               # 4
    (["train", "--set", "foo=bar"], ["--set foo", "unknown hyperparameter"]),     # 7
    (["train", "--set", "seed=3"], ["--set seed"]),
    (["train", "--set", "learning_rate=abc"], ["--set learning_rate", "expected a number"]),
    (["train", "--eval-envs", "0"], ["--eval-envs"]),
    (["train", "--env-kwargs", '{"nope": 1}'], ["--env-kwargs", "nope"]),
    (["simulate", "--two-amp", "0.0074", "--half-cycles", "0"], ["--half-cycles", ">= 1"]),  # 7
    (["simulate", "--two-amp", "0.0074", "--half-cycles", str(10**12)],           # 7 (MemoryError)
     ["--half-cycles", "GiB of memory"]),
    (["simulate", "--two-amp", "0.0074", "--seed", "-1"], ["--seed"]),           # 8
    (["render", "--seed", "-1"], ["--seed"]),
    (["make-banks", "--out", "x.npz", "--seed", "-1"], ["--seed"]),
    (["train", "--seed", "-1"], ["--seed"]),
    (["sweep", "--store", "s.zarr", "--two-amp", "0.02", "--seeds", "-1", "--half-cycles", "5",
      "--warmup", "0"], ["--seeds"]),
    (["simulate", "--two-amp", "0.0074", "--out", "x.txt"], ["--out", ".npz", "x.txt"]),   # 8
    (["evaluate", "--policy", "eq11:-1"], ["--policy", "eq11:-1", "> 0"]),        # 8
    (["evaluate", "--policy", "tension:1:-5"], ["--policy", "tension:1:-5", "> 0"]),
    (["evaluate", "--policy", "fixed:0.011", "--policy", "eq11:x"], ["eq11:x"]),
    (["render", "--fps", "inf"], ["--fps"]),
])
def test_bad_flags_are_one_line_errors(argv, words, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    one_line_error(*cli(argv), *words)


def _unwritable(tmp_path):
    """Paths no command can write (as root too): below a regular file, on a read-only fs."""
    (tmp_path / "file").write_text("x")
    return [tmp_path / "file" / "sub", "/proc/slider-chain-test"]


@pytest.mark.parametrize("make_argv", [
    lambda p: ["simulate", "--two-amp", "0.0074", "--half-cycles", "300000", "--out", f"{p}.npz"],
    lambda p: ["simulate", "--two-amp", "0.0074", "--half-cycles", "300000", "--store", p],
    lambda p: ["sweep", "--store", p, "--two-amp", "0.0074", "--half-cycles", "300000", "--warmup", "0"],
    lambda p: ["render", "--out", f"{p}.gif", "--episodes", "50"],
    lambda p: ["make-banks", "--out", f"{p}.npz", "--n-train", "1000"],
    lambda p: ["evaluate", "--policy", "fixed:0.011", "--out", p],
    lambda p: ["train", "--timesteps", "1000000", "--out", p],
    lambda p: ["reproduce", "--quick", "--out", p],
], ids=["simulate-out", "simulate-store", "sweep", "render", "make-banks", "evaluate", "train",
        "reproduce"])
def test_unwritable_outputs_are_refused_before_any_work(make_argv, tmp_path):
    """Finding 7: an unwritable --out/--store was a traceback (simulate only found out after
    simulating, losing the result). Each command here would compute for minutes: the error
    comes at once, in one line naming the flag."""
    for p in _unwritable(tmp_path):
        t0 = time.perf_counter()
        line = one_line_error(*cli(make_argv(p)))
        assert time.perf_counter() - t0 < 20
        assert "--out" in line or "--store" in line, line


def test_simulate_out_needs_an_existing_directory(tmp_path):
    line = one_line_error(*cli(["simulate", "--two-amp", "0.0074", "--half-cycles", "300000",
                                "--out", tmp_path / "missing" / "r.npz"]))
    assert "--out" in line and "does not exist" in line


def test_out_without_suffix_names_the_file_it_wrote(tmp_path):
    """Finding 8: --out x.txt wrote x.txt.npz but printed "wrote x.txt"."""
    rc, out, err = cli(["simulate", "--two-amp", "0.0074", "--half-cycles", "5", "--warmup", "0",
                        "--n-sliders", "8", "--l0", "100", "--out", tmp_path / "run"])
    assert rc == 0, err
    assert f"wrote {tmp_path / 'run.npz'}" in out and (tmp_path / "run.npz").is_file()
    assert not (tmp_path / "run").exists()


def test_train_timesteps_zero_no_longer_means_the_default():
    from slider_chain_agents.train import Args, train

    with pytest.raises(ValueError, match="num_envs and total_timesteps must be >= 1"):
        train(Args(total_timesteps=0, out="/tmp/never-used"))
    with pytest.raises(ValueError, match="num_envs and total_timesteps must be >= 1"):
        train(Args(num_envs=0, out="/tmp/never-used"))


def test_evaluate_checks_every_policy_before_running_any():
    from slider_chain_agents.evaluate import evaluate

    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="'eq11:-1'"):
        evaluate("unjam", ["best-fixed", "eq11:-1"], out=None)      # best-fixed would tune first
    assert time.perf_counter() - t0 < 5


@pytest.mark.parametrize("actions", [[[0.5 + 1j], [0.0]], np.array([[0.5 + 0j], [0.1]]),
                                     [["0.5"], ["0.1"]], np.array([[True], [False]]),
                                     np.array([[0.5], [0.1]], dtype=object)])
def test_vector_env_refuses_complex_string_and_bool_actions(actions):
    """The native vector env applies the single env's rule to every row."""
    import gymnasium as gym

    venv = gym.make_vec("SliderChain-v0", num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be a real"):
        venv.step(actions)
    venv.step(np.zeros((2, 1), dtype=np.int64))      # integers are real numbers
    venv.close()


@pytest.mark.parametrize("bank_file", [False, 3, ["a.npz"]])
def test_bank_file_of_the_wrong_type_is_a_value_error(bank_file):
    with pytest.raises(ValueError, match="bank_file must be None or a path"):
        SliderChainEnv(bank_file=bank_file)


def test_demo_refuses_an_unwritable_out_before_any_work(tmp_path):
    """`slider-chain demo --out` under a file: one line, exit 2, nothing computed."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, out, err = cli(["demo", "--out", str(blocker / "sub")])
    assert rc == 2 and "--out" in err and "Traceback" not in err


def test_probe_spec_takes_its_growth_or_leaves_it_at_the_default():
    """probe:<first>:<safety> keeps the default growth; a third number sets it (> 1); the label
    names a growth that is not the default."""
    from slider_chain_agents import baselines as B
    from slider_chain_agents.evaluate import check_policy_spec, parse_policy

    two = parse_policy("probe:0.003:0.5", "random_position_v1")
    three = parse_policy("probe:0.003:0.5:1.01", "random_position_v1")
    assert two["policies"][0]["growth"] == B.PROBE_GROWTH and three["policies"][0]["growth"] == 1.01
    assert two["label"] == "probing rule (first swing 3e-3, safety 0.5)"
    assert three["label"] == "probing rule (first swing 3e-3, safety 0.5, growth 1.01)"
    for bad, what in [("probe:0.003:0.5:1", "the growth must be a finite number > 1"),
                      ("probe:0.003", "probe takes 3 number"), ("probe:0.003:0.5:1.1:2", "probe takes 3 number")]:
        with pytest.raises(ValueError, match=what):
            check_policy_spec(bad)


@pytest.mark.parametrize("flag,value", [("--frame-stack", "0"), ("--epochs", "0"), ("--label-steps", "0")])
def test_imitate_refuses_bad_numbers_before_any_work(tmp_path, flag, value):
    rc, out, err = cli(["imitate", "--task", "random_position_v1", "--expert", "probe", flag, value,
                        "--out", str(tmp_path / "im")])
    assert rc == 2 and flag in err and "Traceback" not in err and not (tmp_path / "im").exists()
