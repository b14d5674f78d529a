"""The probe report (``agents/probe_sizes.py``): a half-cycle that slides nothing is a probe, read
from the episode's positions; a policy with a known first half-cycle is reported as exactly that."""

import numpy as np
import pytest
from slider_chain_agents.probe_sizes import episode_probes, summarize


def test_probes_are_the_half_cycles_before_the_chain_first_moves():
    r = episode_probes([1e-5, 2e-5, 0.01, 0.01], [0.0, 0.0, 0.3, 0.5], 0.0)
    assert r == {"probes": 2, "probe_two_amps": [1e-5, 2e-5], "first_move": 0.01}
    assert episode_probes([0.02], [0.1], 0.0) == {"probes": 0, "probe_two_amps": [], "first_move": 0.02}
    assert episode_probes([1e-5, 0.0], [0.0, 0.0], 0.0)["first_move"] is None   # never moved


def test_the_summary_counts_and_scales():
    eps = [dict(episode_probes([1e-5, 0.01], [0.0, 0.2], 0.0), first=1e-5, first_probe=1e-5, scale=0.005),
           dict(episode_probes([0.02], [0.1], 0.0), first=0.02, first_probe=None, scale=0.01)]
    s = summarize(eps)
    assert s["episodes"] == 2 and s["share_probing"] == 0.5 and s["probes_per_episode"] == 0.5
    assert s["probes_histogram"] == {"0": 1, "1": 1}
    assert s["probe_two_amp_quantiles"] == [1e-5] * 5
    assert s["first_move_over_critical_quantiles"][0] == pytest.approx(2.0)
    assert s["first_move_over_critical_quantiles"][-1] == pytest.approx(2.0)


def test_a_half_cycle_that_does_not_move_the_chain_dissipates_nothing():
    """The report's criterion checked against friction: on the held-out entries a half-cycle
    leaves x unchanged exactly when its frictional dissipation is zero (nothing slid)."""
    from slider_chain_agents import make_env

    env = make_env("random_unjam_v1")
    seen = []
    for i in range(24):
        for probe in (1e-6, 5e-4):
            _, info0 = env.reset(options={"bank": "eval", "index": i})
            _, _, _, _, info = env.step(env.unwrapped.action_for_two_amp(probe))
            still = info["displacement"] == info0["displacement"]
            assert still == (info["dissipation"] == 0.0), (i, probe)
            seen.append(still)
    assert any(seen) and not all(seen)             # both cases occur in this sample


def test_a_forced_probe_is_reported_as_played(tmp_path, monkeypatch):
    """A probe-then-fixed rule plays 2A = 1e-6 first: the report's first half-cycle is that, a
    probe where the chain did not move under it, and then the rule's fixed 2A moves it."""
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))
    from slider_chain_agents import make_env
    from slider_chain_agents.policy import ObservationDecoder
    from slider_chain_agents.probe_policies import ProbeThenFixed
    from slider_chain_agents.rollouts import run_bank

    env = make_env("random_unjam_v1")
    pol = ProbeThenFixed(ObservationDecoder.from_env(env), 1e-6, 0.025)
    eps = run_bank(pol, "random_unjam_v1", "eval", range(12), env=env)
    x0 = [float(env.reset(options={"bank": "eval", "index": i})[1]["displacement"]) for i in range(12)]
    recs = [episode_probes(e.two_amp, e.x, x0[e.index]) for e in eps]
    # the float32 action resolves 2A to ~0.03 x 2^-25 ~ 1e-9: 1e-3 of this probe
    assert all(e.two_amp[0] == pytest.approx(1e-6, rel=1e-3) for e in eps)
    still = np.array([e.x[0] == x for e, x in zip(eps, x0)])
    assert [r["probes"] for r in recs] == [int(s) for s in still] and still.any()
    assert all(r["first_move"] == pytest.approx(0.025, rel=1e-6) for r, s in zip(recs, still) if s)
