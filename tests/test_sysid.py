"""The identifying planner (``agents/sysid.py``): the context comes back exactly from a probe's
response (checked against the true context the agent never reads), a probe that slips nothing
gives l0 only, the actions depend on the observations alone, and an episode lands as pinned."""

import numpy as np
import pytest

from slider_chain_agents import baselines as B
from slider_chain_agents import make_env
from slider_chain_agents.evaluate import check_policy_spec, parse_policy
from slider_chain_agents.sysid import ContextFit, IdentifyingPlanner

TASK = "random_position_v1"


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))


def _probe(env, bank: str, index: int, two_amp: float):
    """(fit with the probe's half-cycle, the true context) of one probe from a bank entry."""
    u = env.unwrapped
    dec = B.ObservationDecoder.from_env(env)
    obs0, info = env.reset(options={"bank": bank, "index": index})
    obs1, *_ = env.step(u.action_for_two_amp(two_amp))
    fit = ContextFit(u.space, dec.bounds, dec.target_distance)
    p, q = obs0[None], obs1[None]
    fit.add(dec.tensions(p)[0], dec.theta(p)[0], dec.tensions(q)[0], dec.theta(q)[0], dec.jump(q)[0])
    return fit, info["context"]


def test_one_probe_gives_the_exact_context_back():
    # eval entry 2: a probe of 2A = 5e-4 (heat 2.5e-4) slips six end sliders. The true context's
    # residual is the float32 rounding of the observation (~1e-7 of the bounds), a wrong one's
    # ~1e-2 (measured over the grid), so a fit within fit_tol = 1e-5 is the context to ~1e-6.
    env = make_env(TASK)
    fit, true = _probe(env, "eval", 2, 5e-4)
    assert fit.slipped(0)
    ctx, r = fit.fit()
    assert r <= fit.fit_tol and fit.informative
    assert abs(ctx.tan_alpha - true["tan_alpha"]) < 1e-6
    assert abs(ctx.l0 - true["l0"]) < 1e-3 * 1e-3 * true["l0"]
    assert abs(ctx.mu_s - true["mu_s"]) < 1e-6 and ctx.mu_d == true["mu_d"]
    # and the fit is a real test: the envelope's centre does not explain the probe
    x = np.array([0.25, ctx.l0, 0.125])
    assert np.max(np.abs(fit._residuals(x, fit.data))) > 100 * fit.fit_tol


def test_a_probe_that_slips_nothing_gives_l0_only():
    # eval entry 1 was settled by a contraction: a dilation of 2A = 5e-4 slips no slider, every
    # tension shifts by -l0 dtheta, so l0 is exact and (tan_alpha, gap) are not identified
    env = make_env(TASK)
    fit, true = _probe(env, "eval", 1, 5e-4)
    assert not fit.slipped(0)
    assert abs(fit.l0_estimate(0) - true["l0"]) < 1e-4 * true["l0"]
    ctx, r = fit.fit()
    assert not fit.informative and r <= fit.fit_tol


def _episode(pol, env, bank, index):
    obs, _ = env.reset(options={"bank": bank, "index": index})
    seen, acts, start = [obs], [], True
    while True:
        a, _ = pol.predict(obs, episode_start=np.array([start]))
        start = False
        acts.append(a.copy())
        obs, _, term, trunc, info = env.step(a)
        seen.append(obs)
        if term or trunc:
            return seen, acts, info


def test_actions_follow_from_the_observations_alone():
    # the same observations fed to a planner bound to another env (on another entry, another
    # context) give the same actions: nothing of the bound env's true state is read
    env, other = make_env(TASK), make_env(TASK)
    seen, acts, info = _episode(IdentifyingPlanner(probe=5e-4).bind(env), env, "eval", 2)
    other.reset(options={"bank": "train", "index": 7})
    pol = IdentifyingPlanner(probe=5e-4).bind(other)
    for k, (obs, a) in enumerate(zip(seen[:-1], acts)):
        b, _ = pol.predict(obs, episode_start=np.array([k == 0]))
        np.testing.assert_array_equal(a, b)


def test_an_identified_episode_lands_as_pinned():
    # eval entry 2: the probe, then one planned swing of 2A ~ 8.28e-3 into the window (measured:
    # heat 4.64e-3; the simulator planner with the true state spends 4.88e-3 on this entry)
    env = make_env(TASK)
    pol = IdentifyingPlanner(probe=5e-4).bind(env)
    _, acts, info = _episode(pol, env, "eval", 2)
    assert info["is_success"] and len(acts) == 2
    assert info["heat_total"] == pytest.approx(4.64e-3, abs=0.01e-3)
    assert pol.residuals[0] <= 1e-5 and pol.inconsistent == 0


def test_bad_arguments_name_the_parameter():
    env = make_env(TASK)
    with pytest.raises(ValueError, match="probe"):
        IdentifyingPlanner(probe=0.0)
    with pytest.raises(ValueError, match="max_probes"):
        IdentifyingPlanner(max_probes=0)
    with pytest.raises(ValueError, match="heat_cap"):
        IdentifyingPlanner(heat_cap=float("nan"))
    with pytest.raises(ValueError, match="margin"):
        IdentifyingPlanner(margin=1.0).bind(env)
    with pytest.raises(ValueError, match="margin"):
        B.SimulatorPlanner(margin=-0.1)
    with pytest.raises(ValueError, match="observation='full'"):
        IdentifyingPlanner().bind(make_env(TASK, observation="partial"))
    with pytest.raises(ValueError, match="the probe 2A must be a finite number > 0"):
        check_policy_spec("identify:0", TASK)
    with pytest.raises(ValueError, match="not a randomised task of the full view"):
        parse_policy("identify", "position")
    p = parse_policy("identify:0.001", TASK)
    assert p["policies"][0]["policy"] == "identify" and p["policies"][0]["probe"] == 0.001


def test_the_robust_landing_swing_survives_the_observation_rounding():
    # eval entry 0: the planner's cheapest landing swing on the reconstruction (2A = 14.55e-3)
    # lands short on the true chain (a burst that a 1e-7 error of the state moves), and the
    # correction costs a second landing swing; the swing that lands from the reconstruction and
    # from 4 copies with the rounding redrawn (14.91e-3) lands on the chain (measured: 22.45e-3
    # heat in 5 half-cycles against 7.96e-3 in 3)
    env = make_env(TASK)
    plain = IdentifyingPlanner(probe=5e-4, robust=0).bind(env)
    _, acts0, info0 = _episode(plain, env, "eval", 0)
    robust = IdentifyingPlanner(probe=5e-4, robust=4).bind(env)
    _, acts, info = _episode(robust, env, "eval", 0)
    assert info["is_success"] and len(acts) == 3 and len(acts0) == 5
    assert info["heat_total"] < 0.5 * info0["heat_total"]
    snap = robust._snapshot(robust.context, env.unwrapped.observation())
    copies = robust._perturbed(snap)
    assert 1 <= len(copies) <= 4
    assert all(not np.array_equal(c["u"], snap["u"]) and c["context"].l0 != snap["context"].l0 for c in copies)


def test_a_stop_is_a_wrong_fit_not_the_observations_rounding():
    """Held-out entry 134 of the position task stops right after its probe: the fit explains the
    probe's response within ``fit_tol`` with a tan_alpha off by 0.013, under which the observed
    chain is not at rest by 1.3e-3 of mu_s cos(alpha), where the float32 rounding of its
    tensions (2^-24 of each, two per slider) is ~1e-7 of it: the stop is right, the fit wrong."""
    import math

    from slider_env.physics.forces import forces_numpy

    env = make_env(TASK)
    spec = parse_policy("identify", TASK)["policies"][0]
    pol = B.make_policy(spec, env, TASK)
    out = B.rollout(pol, env, "eval", 134)
    assert not out.success and pol.inconsistent > 0 and len(pol.residuals) == 1
    assert pol.residuals[0] <= pol.fit.fit_tol
    ctx, true = pol.context, env.unwrapped.context
    assert abs(ctx.l0 / true.l0 - 1) < 1e-6 and abs(ctx.tan_alpha - true.tan_alpha) > 1e-2
    dec = pol.dec
    o = pol._prev[None]
    T, th = dec.tensions(o)[0].astype(np.float64), float(dec.theta(o)[0])
    u = pol._model_state(ctx, T, th, 0.0, 0.0)["u"]
    cos = 1.0 / math.sqrt(1.0 + ctx.tan_alpha ** 2)
    F = np.abs(forces_numpy(u, ctx.tan_alpha * cos, ctx.l0 * th))
    a = np.abs(T)
    rounding = 2.0 ** -24 * (np.r_[0.0, a] + np.r_[a, 0.0])
    excess = (F - ctx.mu_s * cos) / (ctx.mu_s * cos)
    assert excess.max() > 1e-3 and excess.max() > 1e3 * (rounding / (ctx.mu_s * cos)).max()
    env.close()


def test_the_rest_checked_fit_keeps_every_observed_chain_at_rest():
    """With ``rest_check`` a fit must also keep every observed state at rest (as the physics
    does: every half-cycle ends at rest). The true context does so to the observation's float32
    rounding (<< REST_TOL); entry 134's wrong fit above does not, and with the check the episode
    is fitted again and lands (measured: tan_alpha within 1e-4)."""
    from slider_chain_agents.sysid import REST_TOL

    env = make_env(TASK)
    fit, true = _probe(env, "eval", 134, 5e-4)
    x_true = np.array([true["tan_alpha"], true["l0"], true["mu_s"] - true["mu_d"]])
    assert fit.rest_excess(x_true) < 1e-2 * REST_TOL
    spec = {**parse_policy("identify", TASK)["policies"][0], "rest_check": True, "max_refits": 2}
    assert parse_policy("identify-rest", TASK)["policies"][0] == spec
    pol = B.make_policy(spec, env, TASK)
    out = B.rollout(pol, env, "eval", 134)
    assert out.success and pol.inconsistent == 0
    assert abs(pol.context.tan_alpha - env.unwrapped.context.tan_alpha) < 1e-4
    assert pol.fit.rest_excess([pol.context.tan_alpha, pol.context.l0, pol.context.mu_s - pol.context.mu_d]) <= REST_TOL
    with pytest.raises(ValueError, match="rest_check"):
        ContextFit(env.unwrapped.space, pol.dec.bounds, pol.dec.target_distance, rest_check=1)
    env.close()
