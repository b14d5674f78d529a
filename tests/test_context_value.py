"""The measurement of what a one-swing position reader needs from the context
(``agents/context_value.py``): its features obey the probe's physics, its conv net learns and is
deterministic, its reader scores rank what they are given, and its command loses no output."""

import json
from pathlib import Path

import numpy as np
import pytest
from slider_chain_agents import context_value as V
from slider_chain_agents.policy import ObservationDecoder

RESULT = Path(__file__).resolve().parents[1] / "agents" / "results" / "position_context_v1.json"


def test_a_probe_below_every_threshold_changes_only_the_end_sliders_forces():
    """All sliders stuck: every tension shifts by -l0 probe / 2, so each spring's slip signature is
    0 and an interior slider's force does not change; the end sliders' change by -+l0 probe / 2.
    Tolerance: the float32 rounding of the views (tensions <= ~50, so ~3e-6 absolute) over the
    probe's shift l0 probe / 2 >= 2.5e-3."""
    dec = ObservationDecoder.for_task(V.TASK)
    o0, o1, x = V.probe_views(V.PROBE, 32)
    still = x == 0.0
    assert still.sum() >= 24
    F = V.estimate_features(dec, o0[still], o1[still], x[still], V.PROBE)
    N = dec.n
    df, sig = F[:, 2 * N + 1:3 * N + 1], F[:, 4 * N + 1:5 * N]
    shift = 0.5 * V.PROBE * np.exp(F[:, 2 * N])
    assert np.abs(sig).max() < 2e-3
    assert np.abs(df[:, 1:-1]).max() < 1e-5
    np.testing.assert_allclose(df[:, 0], -shift, rtol=2e-3)
    np.testing.assert_allclose(df[:, -1], shift, rtol=2e-3)
    assert np.all(F[:, -1] == 0.0)


def test_a_probe_that_slips_leaves_a_signature_at_the_ends():
    dec = ObservationDecoder.for_task(V.TASK)
    o0, o1, x = V.probe_views(2e-3, 16)
    sig = V.estimate_features(dec, o0, o1, x, 2e-3)[:, 4 * dec.n + 1:5 * dec.n]
    moved = np.abs(sig) > 1e-2
    assert moved.any(axis=1).mean() > 0.5                       # most chains slip somewhere
    ends = moved[:, :4] | moved[:, -4:]
    assert np.all(ends[moved.any(axis=1)].any(axis=1))          # a slip starts at an end (interior forces do not change)


SMALL = {**V.CONV, "epochs": 40, "channels": 16}


def test_the_conv_net_learns_a_local_pattern_out_of_fold_and_is_deterministic():
    r = np.random.default_rng(1)
    K, N = 400, 12
    f = r.normal(size=(K, N))
    y = (f[:, 1:] * f[:, :-1]).sum(axis=1) + 0.3 * r.normal(size=K)   # neighbours' products: no linear read
    P, E = V._slider_channels(f), r.normal(size=(K, 1))
    a = V.conv_oof(P, E, y, SMALL)
    assert 1 - ((y - a) ** 2).mean() / y.var() > 0.7
    assert np.array_equal(a, V.conv_oof(P, E, y, SMALL))
    b = V.conv_oof(P, E, r.permutation(y), SMALL)                # a target unrelated to its inputs
    assert 1 - ((y - b) ** 2).mean() / y.var() < 0.1


def test_the_reader_needs_exactly_the_entry_the_centre_depends_on(monkeypatch):
    """Centres that are a function of tan alpha alone: given it, the reader lands nearly every
    chain with a window; given the views (noise) or another entry, few; noise on tan alpha lowers
    the share monotonically (margins of > 3 binomial sigmas at K = 400). The reader's trees are
    made lighter here (60 iterations: this tests what ``needs`` gives the reader,
    not the trees)."""
    from sklearn.ensemble import HistGradientBoostingRegressor
    from slider_chain_agents import windows as W

    monkeypatch.setattr(W, "gbm", lambda: HistGradientBoostingRegressor(max_iter=60, learning_rate=0.2, random_state=0))
    r = np.random.default_rng(2)
    K = 400
    C = np.stack([r.uniform(0.2, 0.3, K), r.normal(7, 0.1, K), r.uniform(0.5, 0.7, K), r.normal(-5, 0.2, K)], 1)
    c = 10.0 * C[:, 0]
    w = np.where(np.arange(K) % 5 == 0, 0.0, 0.1)
    X = r.normal(size=(K, 3))
    out = V.needs(X, C, c, w)
    share = 0.8
    assert out["views + one true entry"]["tan_alpha"]["one_swing_landed"] > 0.9 * share
    assert out["views"]["one_swing_landed"] < 0.2
    assert out["views + one true entry"]["mu_s"]["one_swing_landed"] < 0.2
    noisy = [out["views + noisy tan_alpha"][f"{s:g}"]["one_swing_landed"] for s in V.NOISE]
    assert noisy == sorted(noisy, reverse=True) and noisy[-1] < noisy[0] - 0.1


def test_the_command_refuses_to_replace_a_measurement_and_bad_sizes(tmp_path):
    (tmp_path / "position_context_v1.json").write_text("{}")
    with pytest.raises(SystemExit, match="exists"):
        V.main(["--n", "64", "--out", str(tmp_path)])
    assert (tmp_path / "position_context_v1.json").read_text() == "{}"
    with pytest.raises(SystemExit, match="16 <= n <= 4096"):
        V.main(["--n", "8192", "--out", str(tmp_path / "new")])


def test_the_committed_measurement_has_every_entry_its_constants_name():
    res = json.loads(RESULT.read_text())
    assert res["n"] == 4096 and res["context"] == list(V.CONTEXT) and res["probe"] == V.PROBE
    assert set(res["needs"]["views + noisy tan_alpha"]) == {f"{s:g}" for s in V.NOISE}
    assert set(res["estimates"]) == {f"{p:g}" for p in V.PROBES}
    assert set(res["estimates after the first swing"]) == {f"{u:g}" for u in V.SHORTS}
    assert [row["n"] for row in res["estimates"][f"{V.PROBE:g}"]["tan_alpha curve"]] == [m for m in V.CURVE_SIZES if m < 4096]
    landed = [res["needs"]["views"], res["views + estimated context"], res["needs"]["views + true context"]]
    assert all(0 <= s["one_swing_landed"] <= res["window_share"] for s in landed)


@pytest.mark.slow
def test_the_committed_needs_reproduce_bit_for_bit():
    """Part 1 recomputed from the lander's window data (cached, else ~20 minutes of bisection)."""
    res = json.loads(RESULT.read_text())
    dec = ObservationDecoder.for_task(V.TASK)
    d = V.window_data(V.TASK, res["n"])
    X, log_scale = V.features(dec, d["o0"], d["o1"], V.PROBE)
    w = d["U1"] - d["L1"]
    c = 0.5 * (d["L1"] + d["U1"]) - log_scale
    assert json.loads(json.dumps(V.needs(X, V.contexts(res["n"]), c, w))) == res["needs"]
