"""The probe-and-read agent (``agents/reader.py``): the probe comes first, the swing it reads is
the regressor's on the two views, kept; its actions depend on the observations alone; it refuses
what it cannot read; and the committed row replays from the committed regressor."""

from dataclasses import replace

import numpy as np
import pytest

from slider_chain_agents import baselines as B
from slider_chain_agents import make_env
from slider_chain_agents.evaluate import check_policy_spec, load_result
from slider_chain_agents.reader import PROBE, ProbeReader, ProbeThenFixed, features, fit_reader, probe_observations

from test_committed_results import MODELS, RESULTS, assert_replays

TASK = "random_unjam_v1"


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))


def _reader(tmp_path, margin=0.05):
    """A reader of a small fitted regressor (log 2A near log 0.012, varying with the views), saved
    as arrays: (env, decoder, its sklearn model, the policy)."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    from slider_chain_agents.trees import TreeEnsemble, save_ensembles

    env = make_env(TASK)
    dec = B.ObservationDecoder.from_env(env)
    X = features(*probe_observations(TASK, "train", range(64), PROBE))
    y = np.log(0.012) + 0.05 * np.tanh(X[:, 0] - X[:, 0].mean())
    model = HistGradientBoostingRegressor(max_iter=20, min_samples_leaf=4, random_state=0).fit(X, y)
    path = tmp_path / "reader.npz"
    save_ensembles(path, {"model": TreeEnsemble.from_sklearn(model)})
    return env, dec, model, ProbeReader(dec, str(path), probe=PROBE, margin=margin, digest=B.file_digest(path))


def test_probe_then_fixed_plays_the_probe_first_then_its_amplitude():
    env = make_env(TASK)
    pol = ProbeThenFixed(B.ObservationDecoder.from_env(env), 5e-4, 0.012)
    ep = B.rollout(pol, env, "train", 0)
    assert ep.two_amp[0] == pytest.approx(5e-4, rel=1e-6)
    assert all(a == pytest.approx(0.012, rel=1e-6) for a in ep.two_amp[1:]) and ep.steps >= 2
    # the probe's view is the one fit_reader learns from
    o0, o1 = probe_observations(TASK, "train", [0], 5e-4)
    obs, _ = env.reset(options={"bank": "train", "index": 0})
    assert np.array_equal(obs, o0[0])
    assert np.array_equal(env.step(pol.predict(obs, episode_start=np.ones(1, bool))[0])[0], o1[0])


def test_the_reader_swings_what_its_regressor_reads_from_the_two_views(tmp_path):
    env, dec, model, pol = _reader(tmp_path)
    o0, _ = env.reset(options={"bank": "eval", "index": 3})
    a0, st = pol.predict(o0, episode_start=np.ones(1, bool))
    assert pol.two_amp_max * (a0[0] + 1) / 2 == pytest.approx(PROBE, rel=1e-6)
    o1, *_ = env.step(a0)
    a1, st = pol.predict(o1, state=st, episode_start=np.zeros(1, bool))
    want = np.exp(model.predict(features(o0[None], o1[None]))[0] + 0.05)
    assert pol.two_amp_max * (float(a1[0]) + 1) / 2 == pytest.approx(want, rel=1e-6)
    assert want != pytest.approx(np.exp(np.log(0.012) + 0.05), rel=1e-9)  # the views moved it
    o2, *_ = env.step(a1)
    a2, _ = pol.predict(o2, state=st, episode_start=np.zeros(1, bool))   # kept, whatever the chain did
    assert a2[0] == a1[0]


def test_the_readers_actions_depend_on_the_observations_alone(tmp_path):
    # a batch of two rows in different episodes, one restarting: each row's actions are those of
    # its own episode played alone
    env, dec, model, pol = _reader(tmp_path)
    alone = {i: B.rollout(pol, env, "eval", i, trace=True).two_amp for i in (5, 6)}
    envs = [make_env(TASK), make_env(TASK)]
    obs = np.stack([e.reset(options={"bank": "eval", "index": i})[0] for e, i in zip(envs, (5, 6))])
    st, start, got = None, np.ones(2, bool), {5: [], 6: []}
    for _ in range(2):
        a, st = pol.predict(obs, state=st, episode_start=start)
        start = np.zeros(2, bool)
        for k, (e, i) in enumerate(zip(envs, (5, 6))):
            o, _, _, _, info = e.step(a[k])
            obs[k] = o
            got[i].append(info["two_amp"])
    for i in (5, 6):
        assert got[i] == alone[i][:2]


def test_the_reader_refuses_what_it_cannot_read(tmp_path):
    env, dec, model, pol = _reader(tmp_path)
    with pytest.raises(ValueError, match="digest"):
        ProbeReader(dec, pol_path(tmp_path), digest="0" * 20)
    with pytest.raises(ValueError, match="probe must satisfy 0 < probe <= two_amp_max"):
        ProbeReader(dec, pol_path(tmp_path), probe=0.0)
    with pytest.raises(ValueError, match="probe must satisfy"):
        fit_reader(TASK, probe=float("nan"))
    with pytest.raises(ValueError, match="reads the tensions of a varying context"):
        ProbeReader(B.ObservationDecoder.for_task(TASK, observation="partial"), pol_path(tmp_path))
    with pytest.raises(ValueError, match="varying context"):
        fit_reader("unjam")
    with pytest.raises(ValueError, match="probe-read reads the tensions"):
        check_policy_spec("probe-read", "unjam")
    with pytest.raises(ValueError, match="the probe 2A must be a finite number > 0"):
        check_policy_spec("probe-read:0", TASK)


def pol_path(tmp_path):
    return str(tmp_path / "reader.npz")


def test_the_committed_row_replays_from_the_committed_regressor():
    """The committed regressor (``agents/models/random_unjam_v1_probe_read``, arrays converted
    from the row's pickled regressor, whose digest its record keeps) is its record's spec, and
    replays the row's first 16 episodes of each set bit for bit (trees summed in scikit-learn's
    order)."""
    import json

    rows = [r for r in load_result(RESULTS / f"{TASK}_eval.json")["rows"] if r["spec"] == "probe-read"]
    assert len(rows) == 1
    row = rows[0]
    run = json.loads((MODELS / "random_unjam_v1_probe_read" / "run.json").read_text())
    assert run["converted_from"]["digest"] == row["policies"][0]["digest"]
    spec = dict(run["spec"])
    path = MODELS / "random_unjam_v1_probe_read" / "model.npz"
    assert B.file_digest(path) == spec["digest"] and not list(path.parent.glob("*.pkl"))
    assert {k: v for k, v in spec.items() if k not in ("path", "digest")} == \
        {k: v for k, v in row["policies"][0].items() if k not in ("path", "digest")}
    spec["path"] = str(path)
    assert_replays(TASK, row, spec, 16)


def test_fit_reader_labels_the_state_after_the_probe_and_picks_its_best_margin(monkeypatch):
    key = ("box-settled", "unjam")
    small = replace(B.GRIDS[key], n_supervised=48, per_state=B._steps(1.10, 0.05, 13), per_state_refine=None,
                    margin=(-0.1, 0.0, 0.1, 0.2, 0.3))
    monkeypatch.setitem(B.GRIDS, key, small)
    res = fit_reader(TASK, probe=5e-4, workers=1)
    spec = res.best
    assert spec["policy"] == "probe-read" and spec["probe"] == 5e-4 and spec["margin"] in small.margin
    j = small.margin.index(spec["margin"])
    succ, heat = np.array(res.success_rate), np.array(res.mean_heat)
    assert succ[j] == succ.max() and heat[j] == heat[succ == succ.max()].min()
    # the labels are the best amplitudes of probe-then-fixed episodes, not of the bare swing's
    after = B.per_state_bound(TASK, "train", range(48), policy={"policy": "probe-fixed", "probe": 5e-4})
    bare = B.per_state_bound(TASK, "train", range(48))
    from slider_chain_agents.trees import load_ensembles

    assert spec["path"].endswith(".npz")
    model = load_ensembles(spec["path"], ("model",))["model"]
    X = features(*probe_observations(TASK, "train", range(48), 5e-4))
    assert after["two_amp"] != bare["two_amp"]
    # the saved regressor is the one fitted on these features and these labels (a deterministic
    # fit), as arrays that predict as scikit-learn does bit for bit
    ref = B.gbm().fit(X, np.log(after["two_amp"]))
    assert np.array_equal(model.predict(X, sequential=True), ref.predict(X))
    assert not np.array_equal(model.predict(X, sequential=True), B.gbm().fit(X, np.log(bare["two_amp"])).predict(X))


def test_the_probes_response_tells_the_critical_amplitude_that_the_reset_view_does_not():
    # out-of-fold R^2 of log 2A* by gradient boosting on the first 512 train entries: measured 0.944
    # from the two views, 0.383 from the reset view alone (on the four disjoint sets of 512 of the
    # first 2048 entries: 0.942-0.949 and 0.32-0.40; on all 2048: 0.965 and 0.41). The bounds leave
    # ~0.1 of room beyond that spread.
    from sklearn.model_selection import KFold, cross_val_predict

    idx = list(range(512))
    o0, o1 = probe_observations(TASK, "train", idx, PROBE)
    _, tac, _ = B.bank_physics(TASK, "train", idx)
    y = np.log(tac)

    def r2(X):
        oof = cross_val_predict(B.gbm(), X, y, cv=KFold(5, shuffle=True, random_state=0))
        return 1.0 - np.mean((y - oof) ** 2) / np.var(y)

    assert r2(features(o0, o1)) > 0.85
    assert r2(o0.astype(np.float64)) < 0.5
