"""Property-based tests (hypothesis): whatever a caller passes, a clear error or a valid result.

Over the env's actions, reset options and constructor keyword arguments, and the command line's
numeric flags, every example must either raise ``ValueError`` (the CLI: exit status 2 with a
message, never a traceback) or give a valid result: finite observations inside the observation
space, finite rewards and infos, finite numbers in ``simulate --json``. Examples are bounded
(``max_examples``, a per-example deadline; valid values are drawn from cheap ranges: small
chains, few half-cycles) so that the default suite stays fast; physics keyword arguments of the
env take only default or invalid values (a new physics would generate a bank of start states).
"""

from __future__ import annotations

import json
import math
import os
from datetime import timedelta

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from slider_env.chain import ChainState, warm_up
from slider_env.envs import SliderChainEnv, register_envs
from slider_env.params import ChainParams

from inprocess_cli import run as cli

register_envs()
#: Derandomized (the same examples on every run: no flaky CI); SC_HYP_EXAMPLES=1000 and
#: SC_HYP_RANDOM=1 explore further by hand.
FAST = settings(max_examples=int(os.environ.get("SC_HYP_EXAMPLES", 60)),
                derandomize=not os.environ.get("SC_HYP_RANDOM"),
                deadline=timedelta(seconds=10), database=None,
                suppress_health_check=[HealthCheck.too_slow])
junk_floats = st.floats(allow_nan=True, allow_infinity=True)
junk = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), junk_floats,
                 st.complex_numbers(max_magnitude=10), st.text(max_size=4),
                 st.lists(st.integers(-2, 2), max_size=2), st.dictionaries(st.text(max_size=2), st.integers(), max_size=1))


@pytest.fixture(scope="module")
def env():
    warm_up(ChainParams())
    e = SliderChainEnv()
    yield e
    e.close()


def assert_valid_step(env, obs, reward, info):
    assert env.observation_space.contains(obs), obs
    assert np.all(np.isfinite(obs))
    assert isinstance(reward, float) and math.isfinite(reward)
    for k, v in info.items():
        assert isinstance(v, (bool, int)) or math.isfinite(v), (k, v)


# ---------------------------------------------------------------------------- actions
actions = st.one_of(
    st.lists(st.floats(-1.5, 1.5), min_size=1, max_size=1),             # mostly valid
    st.lists(junk_floats, min_size=0, max_size=3),
    hnp.arrays(st.sampled_from([np.float16, np.float32, np.float64, np.int8, np.int64, np.uint8,
                                np.bool_, np.complex64, np.complex128]),
               hnp.array_shapes(min_dims=0, max_dims=2, max_side=2)),
    st.lists(junk, min_size=1, max_size=2),
    junk,
)


@FAST
@given(action=actions)
def test_env_actions(env, action):
    env.reset(seed=0)
    try:
        obs, reward, term, trunc, info = env.step(action)
    except ValueError as e:
        assert "action" in str(e)
        return
    assert_valid_step(env, obs, reward, info)
    a = np.asarray(action)
    assert a.dtype.kind in "fiu" and a.shape == (1,) and -1.0 <= float(a[0]) <= 1.0


# ---------------------------------------------------------------------------- reset options
@st.composite
def states(draw):
    """Bank states perturbed (mostly still at rest), wrong shapes, odd offsets and thetas."""
    b = SliderChainEnv().banks["eval"]
    i = draw(st.integers(0, len(b) - 1))
    u = np.array(b.u[i])
    kind = draw(st.sampled_from(["ok", "noise", "shape", "junk-u"]))
    if kind == "noise":
        u = u + draw(hnp.arrays(np.float64, u.shape, elements=st.floats(-1e-2, 1e-2)))
    elif kind == "shape":
        u = u[: draw(st.integers(0, u.size - 1))]
    elif kind == "junk-u":
        u = draw(st.one_of(junk, st.lists(junk_floats, min_size=30, max_size=30)))
    theta = draw(st.one_of(st.just(float(b.theta[i])), junk_floats, junk))
    offset = draw(st.one_of(st.floats(-1e12, 1e12), junk_floats, st.just(1e17), junk))
    if draw(st.booleans()):
        return {"u": u, "theta": theta, "offset": offset}
    try:
        return ChainState(np.asarray(u), theta, offset)
    except Exception:  # noqa: BLE001 - not even constructible: pass the dict
        return {"u": u, "theta": theta}


options = st.one_of(
    st.none(),
    st.fixed_dictionaries({}, optional={"bank": st.one_of(st.sampled_from(["train", "eval", "x"]), junk),
                                        "index": st.one_of(st.integers(-3, 300), junk),
                                        "state": states(),
                                        "seed": junk}),
    junk,
)


@FAST
@given(opts=options, seed=st.one_of(st.none(), st.integers(0, 2**32)))
def test_env_reset_options(env, opts, seed):
    try:
        obs, info = env.reset(seed=seed, options=opts)
    except ValueError as e:
        assert "options" in str(e) or "state" in str(e)
        return
    assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))
    obs, reward, term, trunc, info = env.step(env.unwrapped.action_for_two_amp(0.011))
    assert_valid_step(env, obs, reward, info)


# ---------------------------------------------------------------------------- constructor kwargs
PHYSICS_INVALID = {
    "n_sliders": [1, 0, -4, 257, 2.5, None],
    "l0": [0.0, -1.0, math.inf, math.nan, None],
    "tan_alpha": [0.6, -0.1, math.nan, 10.0],
    "mu_s": [0.4, math.nan, -1.0, 1e308],
    "mu_d": [0.7, -0.5, math.inf],
    "solver": ["rk4", "", 3],
    "dt": [0.0, -1e-3, 1.0, math.nan],
}
phys = st.sampled_from(sorted(PHYSICS_INVALID)).flatmap(
    lambda k: st.tuples(st.just(k), st.sampled_from(PHYSICS_INVALID[k])))
# Finite numbers are drawn from [-2, 50] and [1e-6, 1e6] (plus nan, infinities, zero and
# non-numbers): see test_known_gaps_of_extreme_task_numbers for what lies beyond.
specials = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, -1e308])
not_numbers = st.one_of(st.none(), st.booleans(), st.text(max_size=4), st.lists(st.integers(), max_size=2),
                        st.complex_numbers(max_magnitude=10))
numbers = st.one_of(st.floats(-2.0, 50.0), st.floats(1e-6, 1e6), specials, not_numbers,
                    st.integers(-10, 10**6))
kwargs = st.fixed_dictionaries({}, optional={
    "task": st.one_of(st.sampled_from(["unjam", "position", "other"]), junk),
    "target_distance": st.one_of(st.none(), numbers),
    "delta": numbers, "two_amp_max": st.one_of(st.floats(1e-6, 1.99), st.floats(2.0, 10.0), numbers),
    "heat_unit": numbers, "progress_bonus": numbers, "success_bonus": numbers,
    "observation": st.one_of(st.sampled_from(["full", "partial", "none"]), junk),
    "history": st.one_of(st.integers(-2, 40), st.integers(-10**30, 10**30), not_numbers, specials),
    "bank": st.one_of(st.sampled_from(["train", "eval", "test"]), junk),
    "bank_file": st.one_of(st.none(), st.just("/nonexistent/banks.npz"), st.text(max_size=3)),
    "render_mode": st.one_of(st.sampled_from([None, "ansi", "rgb_array", "video"]), junk),
})


@FAST
@given(kw=kwargs, bad=st.one_of(st.none(), phys))
def test_env_constructor_kwargs(kw, bad):
    if bad is not None:
        kw = dict(kw, **{bad[0]: bad[1]})
    try:
        e = SliderChainEnv(**kw)
    except ValueError as err:
        assert str(err)
        return
    assert bad is None, f"invalid {bad} accepted"
    try:
        obs, info = e.reset(seed=1)
        assert e.observation_space.contains(obs) and np.all(np.isfinite(obs))
        obs, reward, term, trunc, info = e.step(e.action_space.sample())
        assert_valid_step(e, obs, reward, info)
    finally:
        e.close()


# ---------------------------------------------------------------------------- CLI numeric flags
text_junk = st.one_of(st.integers(-10**20, 10**20).map(str), junk_floats.map(repr),
                      st.text(alphabet="0123456789.-+eEinfa:,", min_size=1, max_size=6))


#: Junk for the counts of half-cycles: no large positive integers (those are valid, long runs).
count_junk = st.one_of(st.integers(-10**20, 0).map(str), junk_floats.map(repr),
                       st.text(alphabet=".-+eEinfa:,", min_size=1, max_size=4))
COUNTS = ("--half-cycles", "--warmup")


@st.composite
def flag_values(draw, valid: dict, invalid: dict | None = None, required=()):
    """Values for a subset of ``valid``'s flags (always ``required``): each a cheap valid value,
    except for 0 (40 %), 1 (40 %) or 2 of them, which get junk (``invalid``'s plausible wrong
    values or random text); returns (values, the junk flags)."""
    invalid = invalid or {}
    names = sorted(valid)
    present = [f for f in names if f in required or draw(st.booleans())]
    n_bad = min(len(present), draw(st.sampled_from([0, 0, 1, 1, 2])))
    bad = set(draw(st.permutations(present))[:n_bad]) if present else set()
    values = {}
    for f in present:
        if f not in bad:
            values[f] = draw(st.sampled_from(valid[f]))
            continue
        pool = [count_junk if f in COUNTS else text_junk]
        if invalid.get(f):
            pool.append(st.sampled_from(invalid[f]))
        values[f] = draw(st.one_of(pool))
    return values, bad


def assert_clean_exit(rc, out, err, bad=()):
    """Exit 0, or 2 with a message (argparse's usage + error, or our one line naming a flag)."""
    assert rc in (0, 2), (rc, out, err)
    assert "Traceback" not in err
    if rc == 2:
        lines = [x for x in err.splitlines() if x.strip()]
        assert lines and "error" in lines[-1], err
        if not lines[0].startswith("usage:"):   # our own errors: exactly one line
            assert len(lines) == 1, err
        if len(bad) == 1:                       # one junk value: the message names its flag
            (f,) = bad
            assert f in err or f[2:].replace("-", "_") in err, (f, err)


SIMULATE_FLAGS = {
    "--two-amp": ["0", "0.01", "0.05", "0.3"], "--half-cycles": ["1", "2", "4"],
    "--warmup": ["0", "1", "3"], "--seed": ["0", "1", str(2**32 - 1)], "--chunk": ["1", "2", "2000"],
    "--n-sliders": ["2", "5", "10"], "--l0": ["10", "50", "100"], "--mu-s": ["0.6", "0.7"],
    "--mu-d": ["0.5", "0.45"], "--tan-alpha": ["0.25", "0.1"], "--dt": ["0.001", "0.01"],
}


@FAST
@given(vb=flag_values(SIMULATE_FLAGS, required=("--two-amp", "--n-sliders", "--l0",
                                                  "--half-cycles", "--warmup")))
def test_cli_simulate_numeric_flags(vb):
    values, bad = vb
    rc, out, err = cli(["simulate", "--json"] + [x for kv in values.items() for x in kv])
    assert_clean_exit(rc, out, err, bad)
    if rc == 0:
        d = json.loads(out)
        for k, v in d.items():
            if isinstance(v, float) and k != "half_cycles_per_s":   # (a rate: inf if instantaneous)
                assert math.isfinite(v), (k, v)
    elif not bad:
        # every value was a valid one on its own: only a combination can be refused
        assert any(w in err for w in ("mu_d", "tan_alpha", "never stops")), err


SWEEP_FLAGS = {
    "--two-amp-range": ["0.01:0.02:0.005", "0.01:0.01:1"], "--seeds": ["1", "0,1", "1:3:1"],
    "--half-cycles": ["10"], "--warmup": ["0"], "--chunk": ["5"], "--n-sliders": ["8", "8,10"],
    "--workers": ["1"],
}
SWEEP_INVALID = {
    "--two-amp-range": ["1:0:1", "0:1:0", "0.01:0.02", "0:0.5:1e-9"], "--seeds": ["-1", "1:1e9:1"],
    "--half-cycles": ["0"], "--warmup": ["-1"], "--n-sliders": ["1", "8,1000"], "--workers": ["0"],
}


@FAST
@given(vb=flag_values(SWEEP_FLAGS, SWEEP_INVALID, required=("--two-amp-range", "--half-cycles",
                                                              "--warmup")))
def test_cli_sweep_numeric_flags_dry_run(vb, tmp_path_factory):
    values, bad = vb
    store = tmp_path_factory.getbasetemp() / "never-written.zarr"
    argv = ["sweep", "--store", store, "--dry-run"] + [x for kv in values.items() for x in kv]
    assert_clean_exit(*cli(argv), bad)
    assert not store.exists()


TRAIN_FLAGS = {
    "--timesteps": ["1", "1000"], "--num-envs": ["1", "8"], "--seed": ["0", "7"],
    "--eval-freq": ["0", "100"], "--eval-envs": ["1", "16"], "--n-eval-episodes": ["16", "128"],
    "--checkpoint-freq": ["0", "10"], "--torch-threads": ["1", "2"], "--verbose": ["0", "1"],
}
TRAIN_INVALID = {
    "--timesteps": ["0", "-3"], "--num-envs": ["0", "100000"], "--seed": ["-1", str(2**40)],
    "--eval-freq": ["-5"], "--eval-envs": ["0", "3"], "--torch-threads": ["0"], "--verbose": ["3"],
}


@FAST
@given(vb=flag_values(TRAIN_FLAGS, TRAIN_INVALID))
def test_cli_train_numeric_flags(vb, tmp_path_factory):
    """Parsing and checking only (a valid set would start a training run)."""
    import argparse

    from slider_chain_agents.cli import check_train_args
    from slider_chain_agents.config import add_arguments

    values, bad = vb
    p = argparse.ArgumentParser(exit_on_error=False)
    add_arguments(p)
    argv = [x for kv in values.items() for x in kv]
    argv += ["--out", str(tmp_path_factory.getbasetemp() / "train-out")]
    try:
        a = p.parse_args(argv)
    except (argparse.ArgumentError, SystemExit):
        return                                           # argparse's own error: exit status 2
    try:
        check_train_args(a)
    except ValueError as e:
        assert str(e).startswith("--"), e
        if len(bad) == 1:
            assert next(iter(bad)) in str(e) or "--n-eval-episodes" in str(e), (bad, e)
    else:
        assert not bad or all(values[f] not in TRAIN_INVALID.get(f, ()) for f in bad)


@pytest.mark.parametrize("kw, name", [(dict(two_amp_max=1e-138), "two_amp_max"),
                                      (dict(progress_bonus=1e308), "progress_bonus"),
                                      (dict(success_bonus=2e6, task="position"), "success_bonus"),
                                      (dict(heat_unit=1e-310), "heat_unit"),
                                      (dict(target_distance=1e9), "target_distance")])
def test_extreme_task_numbers_are_refused(kw, name):
    """Found by test_env_constructor_kwargs with wider ranges: a tiny two_amp_max made the
    theta / A_max bound of the observation space infinite (float32 overflow), a huge bonus or a
    tiny heat unit an infinite or near-overflow reward. They are refused, naming the parameter
    and its range; the edges of the ranges give finite observations and rewards."""
    with pytest.raises(ValueError, match=name):
        SliderChainEnv(**kw)


@pytest.mark.parametrize("kw", [dict(two_amp_max=1e-6), dict(progress_bonus=1e6), dict(heat_unit=1e-6),
                                dict(heat_unit=1e3), dict(task="position", success_bonus=1e6)])
def test_edges_of_the_task_ranges_give_finite_values(kw):
    e = SliderChainEnv(**kw)
    obs, _ = e.reset(seed=1)
    assert np.all(np.isfinite(e.observation_space.high))
    obs, reward, *_ = e.step(np.array([0.0], dtype=np.float32))
    assert np.all(np.isfinite(obs)) and math.isfinite(reward) and abs(reward) < 1e12
