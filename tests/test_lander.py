"""The learned lander of the v1 position task: its module file is data, its policy plays probe ->
first reader -> next reader per row (checked against the readers applied by hand), it stops at its
heat cap, bad parameters are refused by name, its windows are the env's, and it applies to the
v1 position task only."""

from __future__ import annotations

import numpy as np
import pytest
from slider_chain_agents import make_env
from slider_chain_agents.adaptive import features
from slider_chain_agents.lander import (
    NEXT_ENTRIES,
    LanderModule,
    LanderPolicy,
    next_features,
)
from slider_chain_agents.policy import ObservationDecoder
from slider_chain_agents.trees import LinearTrees, TreeEnsemble, save_ensembles

TASK = "random_position_v1"


def _constant(n_features: int, value: float = 0.0) -> TreeEnsemble:
    """One tree of one leaf: predicts ``value``."""
    return TreeEnsemble({"feature": np.zeros(1, np.int64), "threshold": np.zeros(1), "left": np.zeros(1, np.int64),
                         "right": np.zeros(1, np.int64), "is_leaf": np.ones(1, bool), "value": np.array([value]),
                         "roots": np.zeros(1, np.int64), "baseline": np.array(0.0), "n_features": np.array(n_features)})


def _linear(coef, intercept: float) -> LinearTrees:
    coef = np.asarray(coef, np.float64)
    return LinearTrees(coef, np.array(float(intercept)), _constant(coef.size))


def _module(dec, first_log=0.0, next_log=0.0, slope=0.0):
    """Readers of known output: first = first_log (+ slope x log l0), next = next_log."""
    n = dec.n
    c1 = np.zeros(2 * n + 1)
    c1[-1] = slope
    return LanderModule(_linear(c1, first_log), _linear(np.zeros(2 * n + 2 + len(NEXT_ENTRIES)), next_log), n)


def test_next_features_read_the_view_the_swing_left():
    dec = ObservationDecoder.for_task(TASK)
    env = make_env(TASK)
    o, _ = env.reset(options={"bank": "train", "index": 0})
    o = o[None].astype(np.float64)
    Y = next_features(dec, o, np.array([4e-3]), np.array([-1.0]), np.array([2.0]))
    n = dec.n
    assert Y.shape == (1, 2 * n + 2 + len(NEXT_ENTRIES))
    assert Y[0, 2 * n] == 2.0 and Y[0, 2 * n + 1] == np.log(4e-3) + 1.0
    assert np.array_equal(Y[0, 2 * n + 2:], o[0, [dec.layout[k] for k in NEXT_ENTRIES]])
    # the forces of a chain at rest sum to zero (free ends): the springs only pass force along
    assert abs(Y[0, :n].sum()) < 1e-5
    with pytest.raises(ValueError, match="last swing must be a positive"):
        next_features(dec, o, np.array([0.0]), np.array([0.0]), np.array([0.0]))
    env.close()


def test_the_policy_plays_probe_then_the_readers_and_stops_at_its_cap():
    """On one env: the probe, then exp(first + log(N / l0) + m_1) with l0 read from the probe's
    response, then exp(next + log(N / l0) + m_2) on every later half-cycle; against the cap a
    swing is 0."""
    dec = ObservationDecoder.for_task(TASK)
    env = make_env(TASK)
    pol = LanderPolicy(dec, probe=1e-5, margin_first=0.01, margin_next=-0.02, heat_cap=0.03,
                       module=_module(dec, first_log=-4.0, next_log=-4.5))
    o0, _ = env.reset(options={"bank": "train", "index": 3})
    a, st = pol.two_amps(o0[None], None, np.array([True]))
    assert a[0] == 1e-5
    o1, *_ = env.step(pol.predict(o0, None, np.array([True]))[0])
    _, ls = features(dec, o0[None], o1[None], 1e-5)
    a, st = pol.two_amps(o1[None], st, np.array([False]))
    assert a[0] == pytest.approx(np.exp(-4.0 + ls[0] + 0.01), rel=1e-12)
    first = a[0]
    a, st = pol.two_amps(o1[None], st, np.array([False]))
    assert a[0] == pytest.approx(np.exp(-4.5 + ls[0] - 0.02), rel=1e-12)
    assert st[0, 1] == a[0] and st[0, 2] == pytest.approx(1e-5 + first + a[0])
    # a reader that asks for more than the cap leaves: 0 from then on, the last swing kept
    big = LanderPolicy(dec, probe=1e-5, heat_cap=0.005, module=_module(dec, first_log=5.0))
    _, s = big.two_amps(o0[None], None, np.array([True]))
    a, s = big.two_amps(o1[None], s, np.array([False]))
    assert a[0] == 0.0 and s[0, 1] == 1e-5
    env.close()


def test_the_module_file_is_data_and_a_mismatch_is_refused(tmp_path):
    dec = ObservationDecoder.for_task(TASK)
    m = _module(dec, -4.0, -4.5, slope=0.5)
    m.save(tmp_path / "m.npz")
    back = LanderModule.load(tmp_path / "m.npz", dec.n)
    X = np.random.default_rng(0).normal(size=(5, 2 * dec.n + 1))
    assert np.array_equal(back.first.predict(X), m.first.predict(X))
    # readers of another chain length, a file without the affine parts, a file that is not one
    with pytest.raises(ValueError, match="first reader reads"):
        LanderModule.load(tmp_path / "m.npz", dec.n + 1)
    save_ensembles(tmp_path / "t.npz", {"first": m.first.trees, "next": m.next.trees})
    with pytest.raises(ValueError, match="t.npz.*holds exactly their arrays"):
        LanderModule.load(tmp_path / "t.npz", dec.n)
    (tmp_path / "x.npz").write_bytes(b"not a file of arrays")
    with pytest.raises(ValueError, match="x.npz: not a tree ensemble file"):
        LanderModule.load(tmp_path / "x.npz", dec.n)
    with pytest.raises(ValueError, match="digest"):
        LanderPolicy(dec, path=str(tmp_path / "m.npz"), digest="0" * 20)


@pytest.mark.parametrize("kw, match", [({"margin_first": 2.0}, "margin_first must be a log margin in"),
                                       ({"margin_next": float("nan")}, "margin_next must be a log margin in"),
                                       ({"heat_cap": 0.0}, "heat_cap must satisfy 0 < heat_cap <= 1"),
                                       ({"probe": 1.0}, "probe must satisfy 0 < probe <= two_amp_max")])
def test_bad_parameters_are_refused_by_name(kw, match):
    dec = ObservationDecoder.for_task(TASK)
    with pytest.raises(ValueError, match=match):
        LanderPolicy(dec, module=_module(dec), **kw)


def test_the_lander_applies_to_the_v1_position_task_only():
    from slider_chain_agents import registry as R

    assert R.lookup("land").applies(TASK) is None
    assert "unjam task" in R.lookup("land").applies("random_unjam_v1")
    assert "starts jammed" in R.lookup("land").applies("random_position")


def test_a_window_is_the_env_s_landing_swings():
    """The bisected window of one train chain after the probe: its lower edge reaches D - delta
    and 1e-4 (log) below it does not; a swing inside it lands, one past its upper edge overshoots."""
    from slider_chain_agents.lander_fit import PROBE, _play, _vector_env, _window

    dec = ObservationDecoder.for_task(TASK)
    env = _vector_env(TASK, 2)
    ent = [("train", 0), ("train", 1)]
    _, _, _, tac = _play(env, ent, [np.full(2, PROBE)])
    L, U = _window(env, ent, [np.full(2, PROBE)], tac, dec.target_distance, dec.delta)
    D, d = dec.target_distance, dec.delta
    x = _play(env, ent, [np.full(2, PROBE), np.exp(L)])[1]
    assert np.all(x >= D - d)
    x = _play(env, ent, [np.full(2, PROBE), np.exp(L - 1e-4)])[1]
    assert np.all(x < D - d)
    has = U > L
    if has.any():
        x = _play(env, ent, [np.full(2, PROBE), np.exp(0.5 * (L + U))])[1]
        assert np.all((x[has] >= D - d) & (x[has] <= D + d))
    env.close()


def test_the_committed_row_replays_from_the_committed_module():
    """The committed module (``agents/models/random_position_v1_land``) is its row's (its digest,
    readers of arrays with their affine parts) and replays the row's first episodes of every set
    bit for bit."""
    import json
    from pathlib import Path

    from slider_chain_agents import baselines as B
    from slider_chain_agents.evaluate import load_result
    from test_committed_results import assert_replays

    root = Path(__file__).resolve().parents[1] / "agents"
    rows = [r for r in load_result(root / "results" / f"{TASK}_eval.json")["rows"] if r["spec"] == "land"]
    assert len(rows) == 1
    row = rows[0]
    spec = dict(row["policies"][0])
    path = root / "models" / "random_position_v1_land" / "module.npz"
    assert B.file_digest(path) == spec["digest"]
    run = json.loads((path.parent / "run.json").read_text())
    assert {k: v for k, v in run["spec"].items() if k != "path"} == {k: v for k, v in spec.items() if k != "path"}
    m = LanderModule.load(path, ObservationDecoder.for_task(TASK).n)
    assert isinstance(m.first, LinearTrees) and isinstance(m.next, LinearTrees)
    spec["path"] = str(path)
    assert_replays(TASK, row, spec, 4)


def test_the_dagger_states_are_the_lander_s_own_and_their_labels_their_windows():
    """A lander of constant readers (every swing exp(-1.3) x N / l0, ~2/3 of a typical L: short)
    on 3 train chains: each state it leaves in play after swings 1-3 is a DAgger row (grouped by
    swing) whose last swing is the one played and whose label is the window bisected afresh from
    that episode's swings."""
    from slider_chain_agents.lander_fit import (
        DAGGER_SWINGS,
        PROBE,
        _play,
        _vector_env,
        _visited_chunk,
        _window,
    )

    dec = ObservationDecoder.for_task(TASK)
    m = _module(dec, first_log=-1.3, next_log=-1.3)
    v = _visited_chunk(TASK, m, 0.0, 0.0, 0, 3)
    assert set(v["entry"][:3]) == {0, 1, 2}  # after swing 1 all three are in play (short swings)
    assert 3 < len(v["entry"]) <= 3 * DAGGER_SWINGS  # later some have crept into the window or past it
    n = dec.n
    env = _vector_env(TASK, 1)
    for j, i in enumerate(v["entry"]):
        i, k = int(i), int(np.sum(v["entry"][:j] == i)) + 1  # grouped by swing: the k-th time entry i is in play
        views, _, _, tac = _play(env, [("train", i)], [np.full(1, PROBE)])
        _, ls = features(dec, views[0], views[1], PROBE)
        s = np.exp(-1.3 + ls)
        assert v["X2"][j, 2 * n + 1] == pytest.approx(-1.3, abs=1e-12)
        lo, hi = _window(env, [("train", i)], [np.full(1, PROBE)] + [s] * k, tac, dec.target_distance, dec.delta)
        assert v["L2"][j] == lo[0] - ls[0] and v["U2"][j] == hi[0] - ls[0]
    env.close()
