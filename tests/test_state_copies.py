"""``get_state`` / ``set_state`` of every env: a copy restores the episode exactly, and a
tampered copy is refused with a ``ValueError`` naming what is wrong, before anything changes,
with the rules of ``reset`` (nothing unchecked reaches the compiled kernels)."""

from __future__ import annotations

import copy
import os
from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slider_env.envs.registration import ENV_IDS
from slider_env.envs.slider_chain import SliderChainEnv

FAST = settings(max_examples=int(os.environ.get("SC_HYP_EXAMPLES", 60)), derandomize=not os.environ.get("SC_HYP_RANDOM"),
                deadline=timedelta(seconds=10), database=None, suppress_health_check=[HealthCheck.too_slow,
                                                                                     HealthCheck.function_scoped_fixture])


def random_env(bank, **kw):
    return SliderChainEnv(**{**ENV_IDS["SliderChainRandom-v0"], "bank_file": bank, **kw})


@pytest.fixture(params=["paper", "random"])
def env(request, context_bank_file):
    e = SliderChainEnv("unjam") if request.param == "paper" else random_env(context_bank_file)
    e.reset(seed=3)
    e.step(e.action_for_two_amp(0.004))
    return e


def test_round_trip_is_bit_for_bit(env):
    snap = env.get_state()
    a = env.action_for_two_amp(0.012)
    o1, r1, t1, _, i1 = env.step(a)
    env.set_state(snap)
    o2, r2, t2, _, i2 = env.step(a)
    assert np.array_equal(o1, o2) and r1 == r2 and t1 == t2 and i1 == i2
    other = copy.deepcopy(env)
    other.set_state(snap)
    assert np.array_equal(other.step(a)[0], o1)


def _tampered(env, **changes):
    d = env.get_state()
    d.update(changes)
    return d


@pytest.mark.parametrize("change, match", [
    (lambda e, d: d.update(u=d["u"][:-1]), "shape"),                     # 29 sliders: was a heap corruption
    (lambda e, d: d.update(u=d["u"][:5]), "shape"),
    (lambda e, d: d.update(u=np.r_[d["u"], 0.0]), "shape"),
    (lambda e, d: d.update(offset=1e17), "too far from the origin"),
    (lambda e, d: d.update(theta=5.0), "theta"),
    (lambda e, d: d.update(theta=float("nan")), "theta"),
    (lambda e, d: d.update(u=d["u"] + np.r_[np.zeros(29), 5.0]), "not at rest"),
    (lambda e, d: d.update(_steps=-5), "_steps"),
    (lambda e, d: d.update(_steps=1.5), "_steps"),
    (lambda e, d: d.update(_heat_total=-1.0), "_heat_total"),
    (lambda e, d: d.update(_x=d["_x"] + 1e3), "displacement"),
    (lambda e, d: d.update(_hist=np.zeros((1, 3))), "_hist"),
    (lambda e, d: d.update(_p0=np.zeros(4)), "_p0"),
    (lambda e, d: d.update(np_random={"state": 1}), "np_random"),
    (lambda e, d: d.update(_ready="yes"), "_ready"),
    (lambda e, d: d.pop("_x"), "get_state"),
    (lambda e, d: d.update(context={"tan_alpha": 0.25}), "context"),
    (lambda e, d: d.update(context=[0.25, 1000.0, 0.6, 0.5]), "context"),
])
def test_tampered_states_are_refused(env, change, match):
    before = env.get_state()
    obs = env.observation()
    d = env.get_state()
    change(env, d)
    with pytest.raises(ValueError, match=match):
        env.set_state(d)
    assert np.array_equal(env.observation(), obs)  # nothing changed
    after = env.get_state()
    assert np.array_equal(after["u"], before["u"]) and after["_steps"] == before["_steps"]


def test_a_context_outside_the_envelope_is_refused(context_bank_file):
    e = random_env(context_bank_file)
    e.reset(seed=0)
    d = e.get_state()
    d["context"] = {"tan_alpha": 0.45, "l0": 1000.0, "mu_s": 0.6, "mu_d": 0.5}
    with pytest.raises(ValueError, match="tan_alpha"):
        e.set_state(d)


def test_a_dict_context_is_accepted(context_bank_file):
    """A copy whose context was turned into a dict (e.g. through JSON) restores the same episode."""
    e = random_env(context_bank_file)
    e.reset(seed=0)
    d = e.get_state()
    c = d["context"]
    d["context"] = {"tan_alpha": c.tan_alpha, "l0": c.l0, "mu_s": c.mu_s, "mu_d": c.mu_d}
    a = e.action_for_two_amp(0.015)
    o1 = e.step(a)[0]
    e.set_state(d)
    assert np.array_equal(e.step(a)[0], o1)


def test_the_paper_env_refuses_another_context():
    e = SliderChainEnv("position")
    e.reset(seed=0)
    d = e.get_state()
    d["context"] = {"tan_alpha": 0.2, "l0": 1000.0, "mu_s": 0.6, "mu_d": 0.5}
    with pytest.raises(ValueError, match="only context"):
        e.set_state(d)


junk = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(allow_nan=True, allow_infinity=True),
                 st.text(max_size=3), st.lists(st.floats(-1e3, 1e3), max_size=31))


@FAST
@given(key=st.sampled_from(sorted(SliderChainEnv._STATE_KEYS)), value=junk)
def test_any_tampered_entry_is_refused_or_harmless(key, value, context_bank_file):
    """Whatever one entry is replaced by, set_state raises ValueError or restores a state from
    which the env steps on normally (finite observation in the space, finite reward)."""
    e = random_env(context_bank_file)
    e.reset(seed=1)
    d = e.get_state()
    d[key] = value
    try:
        e.set_state(d)
    except ValueError:
        return
    obs, r, *_ = e.step(e.action_for_two_amp(0.01))
    assert e.observation_space.contains(obs) and np.isfinite(r)
