"""The adaptive (RMA) agent: its tree files are data, its probe reads the stiffness exactly, its
policy plays probe -> swing -> retry per row, its fit's pieces do what they say; and
``evaluate --add`` adds rows to a table without touching the others."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slider_chain_agents import make_env
from slider_chain_agents.adapt_fit import _steps, _vector_env, fit_module, probe_data
from slider_chain_agents.adaptive import CONTEXT, AdaptationModule, AdaptivePolicy, features, stiffness
from slider_chain_agents.policy import ObservationDecoder
from slider_chain_agents.trees import FIELDS, LinearTrees, TreeEnsemble, load_ensembles, save_ensembles, to_arrays
from test_committed_results import assert_replays

TASK = "random_unjam_v1"


def _fitted(n_features=6, seed=0):
    from sklearn.ensemble import HistGradientBoostingRegressor

    r = np.random.default_rng(seed)
    X = r.normal(size=(600, n_features))
    y = X[:, 0] ** 2 + np.sin(3 * X[:, 1]) + 0.1 * r.normal(size=600)
    return HistGradientBoostingRegressor(max_iter=80, random_state=0).fit(X, y), r.normal(size=(300, n_features))


# ---- trees: sklearn's predictions from arrays, files that run no code ---------------------------
def test_tree_ensemble_predicts_as_sklearn_and_round_trips(tmp_path):
    m, Xt = _fitted()
    t = TreeEnsemble.from_sklearn(m)
    # the same trees summed in another order: equal to the last bits of a sum of 80 terms
    assert np.abs(t.predict(Xt) - m.predict(Xt)).max() < 1e-12
    # summed in scikit-learn's order (the learned baselines' files): bit for bit, any loss
    assert np.array_equal(t.predict(Xt, sequential=True), m.predict(Xt))
    from sklearn.ensemble import HistGradientBoostingRegressor

    X, y = _fitted()[1], np.sin(3 * _fitted()[1][:, 0])
    for q in (0.1, 0.9):
        mq = HistGradientBoostingRegressor(loss="quantile", quantile=q, max_iter=60, random_state=0).fit(X, y)
        assert np.array_equal(TreeEnsemble.from_sklearn(mq).predict(Xt, sequential=True), mq.predict(Xt))
    save_ensembles(tmp_path / "m.npz", {"a": t, "b": t})
    back = load_ensembles(tmp_path / "m.npz", ("a", "b"))
    assert np.array_equal(back["a"].predict(Xt), t.predict(Xt))


def test_linear_trees_predict_as_their_fit_extrapolate_and_round_trip(tmp_path):
    """``fits.ridge_gbm`` as arrays (``LinearTrees``): its predictions to the last bits of a sum of
    300 trees and a 6-term dot product (1e-12 of O(10) values); far outside the training box a
    linear trend is followed by the affine part, where trees alone stay at their edge value."""
    from slider_chain_agents.fits import gbm, ridge_gbm

    r = np.random.default_rng(0)
    X = r.uniform(-1, 1, size=(800, 6))
    y = 2.0 * X[:, 0] - X[:, 1] + 0.3 * np.sin(3 * X[:, 2]) + 0.01 * r.normal(size=800)
    m = ridge_gbm().fit(X, y)
    t = to_arrays(m)
    assert isinstance(t, LinearTrees) and isinstance(to_arrays(gbm().fit(X, y)), TreeEnsemble)
    Xt = r.uniform(-1.5, 1.5, size=(300, 6))
    assert np.abs(t.predict(Xt) - m.predict(Xt)).max() < 1e-12
    far = np.zeros((1, 6))
    far[0, 0] = 1.5  # 25 % of the box's width beyond its edge: truth 3.0
    assert abs(t.predict(far)[0] - 3.0) < 0.15 and abs(to_arrays(gbm().fit(X, y)).predict(far)[0] - 3.0) > 0.5
    save_ensembles(tmp_path / "m.npz", {"a": t, "b": t.trees})
    back = load_ensembles(tmp_path / "m.npz", ("a", "b"), linear=("a",))
    assert np.array_equal(back["a"].predict(Xt), t.predict(Xt)) and isinstance(back["b"], TreeEnsemble)
    with pytest.raises(ValueError, match="exactly their arrays"):
        load_ensembles(tmp_path / "m.npz", ("a", "b"))  # the affine arrays are not a tree's
    with pytest.raises(ValueError, match="exactly their arrays"):
        load_ensembles(tmp_path / "m.npz", ("a", "b"), linear=("a", "b"))
    with pytest.raises(ValueError, match="coef"):
        LinearTrees(np.zeros(5), np.array(0.0), t.trees)
    with pytest.raises(ValueError, match="finite"):
        LinearTrees(np.full(6, np.nan), np.array(0.0), t.trees)


def _arrays(t):
    return {k: np.array(v) for k, v in t.a.items()}


@pytest.mark.parametrize("break_it, msg", [
    (lambda a: a.update(left=np.where(a["is_leaf"], a["left"], a["roots"][0])), "two paths|deeper"),
    (lambda a: a.update(right=np.where(a["is_leaf"], a["right"], 10**9)), "right child index"),
    (lambda a: a.update(feature=np.where(a["is_leaf"], a["feature"], 99)), "feature index"),
    (lambda a: a.update(value=np.full_like(a["value"], np.nan)), "finite"),
    (lambda a: a.update(threshold=a["threshold"].astype(np.float32)), "float64"),
    (lambda a: a.update(extra=np.zeros(1)), "arrays"),
])
def test_a_malformed_ensemble_is_refused(break_it, msg):
    a = _arrays(TreeEnsemble.from_sklearn(_fitted()[0]))
    break_it(a)
    with pytest.raises(ValueError, match=msg):
        TreeEnsemble(a)


def test_an_ensemble_file_with_a_pickle_runs_no_code(tmp_path):
    marker = tmp_path / "ran"

    class Boom:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    t = TreeEnsemble.from_sklearn(_fitted()[0])
    arrays = {f"a/{k}": v for k, v in t.a.items()}
    arrays["a/value"] = np.array([Boom()], dtype=object)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="bad.npz"):
        load_ensembles(tmp_path / "bad.npz", ("a",))
    assert not marker.exists()
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a tree ensemble file"):
        load_ensembles(tmp_path / "junk.npz", ("a",))
    assert set(FIELDS) == {k.split("/")[1] for k in arrays}


# ---- the probe's physics ----------------------------------------------------------------------
def test_the_probe_reads_the_stiffness_of_every_chain():
    """A probe of 2A = 5e-5 slips no spring: every tension shifts by -l0 probe / 2, so the
    median shift gives l0. Tolerance 1e-4 relative: the tensions are float32 observations
    (~6e-8 relative of bounds of O(10)) against shifts of l0 x 2.5e-5 ~ 0.02."""
    d = probe_data(TASK, range(24), 5e-5)
    dec = ObservationDecoder.for_task(TASK)
    l0 = stiffness(dec.tensions(d["o0"]), dec.tensions(d["o1"]), 5e-5)
    from slider_env.envs.context import INFO_KEYS

    true = d["context"][:, list(INFO_KEYS).index("l0")]
    assert np.abs(l0 / true - 1).max() < 1e-4
    # the label: the bisected swing unjams in one half-cycle, 1e-3 below it does not
    env = _vector_env(TASK, 24)
    entries = [("train", i) for i in range(24)]
    _, ok, heat, _ = _steps(env, entries, [np.full(24, 5e-5), d["two_amp"]])
    assert ok.all() and np.allclose(heat, 5e-5 + d["two_amp"] / 2, rtol=1e-9)
    _, ok, _, _ = _steps(env, entries, [np.full(24, 5e-5), d["two_amp"] * (1 - 1e-3)])
    assert not ok.any()


# ---- the policy -------------------------------------------------------------------------------
def _module(n_features):
    from sklearn.ensemble import HistGradientBoostingRegressor

    r = np.random.default_rng(1)
    X = r.normal(size=(200, n_features))

    def fit(y, X):
        return TreeEnsemble.from_sklearn(HistGradientBoostingRegressor(max_iter=10, random_state=0).fit(X, y))

    ests = [fit(X[:, 0] * 0.01 + 0.25, X) for _ in CONTEXT]
    base = fit(np.full(200, -1.6) + 0.01 * X[:, 1], np.c_[np.zeros((200, len(CONTEXT))), X])
    spread = fit(np.full(200, 0.02) + 0.001 * X[:, 2], X)
    return AdaptationModule(ests, base, spread, n_features)


def test_the_policy_probes_swings_and_retries_row_by_row(tmp_path):
    env = make_env(TASK)
    dec = ObservationDecoder.from_env(env)
    mod = _module(2 * dec.n + 1)
    pol = AdaptivePolicy(dec, probe=5e-5, margin=0.05, growth=0.6, spread=1.5, module=mod)
    o0, _ = env.reset(options={"bank": "train", "index": 3})
    a, st = pol.predict(o0[None], None, np.array([True]))
    assert pol.two_amps(o0[None], None, np.array([True]))[0][0] == 5e-5
    o1 = env.step(a[0])[0]
    X, log_scale = features(dec, o0[None], o1[None], 5e-5)
    swing = float(np.exp(mod.log_threshold(X) + log_scale + 0.05 + 1.5 * mod.spread(X))[0])
    ta, st2 = pol.two_amps(o1[None].astype(np.float32), st, np.array([False]))
    assert ta[0] == pytest.approx(swing, rel=1e-12)
    ta3, _ = pol.two_amps(o1[None], st2, np.array([False]))
    assert ta3[0] == pytest.approx(0.6 * swing, rel=1e-12)
    # a second row starting later does not disturb the first
    both, _ = pol.two_amps(np.stack([o1, o0]), np.stack([st[0], np.full_like(st[0], np.nan)]), np.array([False, True]))
    assert both[0] == pytest.approx(swing, rel=1e-12) and both[1] == 5e-5
    # the module as a file, checked by its digest
    mod.save(tmp_path / "m.npz")
    from slider_chain_agents.policy import file_digest

    p2 = AdaptivePolicy(dec, path=str(tmp_path / "m.npz"), probe=5e-5, digest=file_digest(tmp_path / "m.npz"))
    assert np.array_equal(p2.module.log_threshold(X), mod.log_threshold(X))
    with pytest.raises(ValueError, match="digest"):
        AdaptivePolicy(dec, path=str(tmp_path / "m.npz"), digest="0" * 20)
    with pytest.raises(ValueError, match="margin"):
        AdaptivePolicy(dec, module=mod, margin=float("nan"))
    with pytest.raises(ValueError, match="probe"):
        AdaptivePolicy(dec, module=mod, probe=1.0)
    env.close()


def test_the_policy_refuses_views_that_are_not_a_probes():
    env = make_env(TASK)
    dec = ObservationDecoder.from_env(env)
    o0, _ = env.reset(options={"bank": "train", "index": 0})
    with pytest.raises(ValueError, match="stiffness"):
        features(dec, o0[None], o0[None], 5e-5)
    env.close()


def test_the_rma_fit_reports_each_stage():
    """fit_module on a synthetic problem where the label is a function of the context, which is
    a function of the features: the privileged stage and the adapted one explain it."""
    r = np.random.default_rng(0)
    X = r.normal(size=(400, 5))
    Z = np.c_[0.25 + 0.02 * X[:, 0], 0.6 + 0.03 * X[:, 1]]
    y = 3.0 * Z[:, 0] - Z[:, 1] + 0.01 * r.normal(size=400)
    from sklearn.ensemble import HistGradientBoostingRegressor

    mod, (y_oof, s_oof), r2 = fit_module(X, Z, y, lambda: HistGradientBoostingRegressor(max_iter=40, random_state=0))
    assert r2["privileged"] > 0.9 and r2["adapted"] > 0.9 and r2["context_tan_alpha"] > 0.9
    assert np.corrcoef(mod.log_threshold(X), y)[0, 1] > 0.97 and y_oof.shape == y.shape
    assert np.all(s_oof >= 1e-3) and np.all(mod.spread(X) >= 1e-3)


# ---- evaluate --add ---------------------------------------------------------------------------
def test_evaluate_add_keeps_the_earlier_rows(tmp_path):
    from slider_chain_agents.evaluate import add_rows, evaluate

    out = tmp_path / "res"
    evaluate(TASK, ["fixed:0.013", "fixed:0.011"], out=str(out), n_states=4, n_extrap=3, plots=False, n_boot=200)
    before = (out / f"{TASK}_table.md").read_text().splitlines()
    files = set((out / f"{TASK}_rows").iterdir())
    res = add_rows(TASK, ["fixed:0.012"], str(out), n_boot=200)
    after = (out / f"{TASK}_table.md").read_text().splitlines()
    assert [ln for ln in after if not ln.startswith("| fixed 2A = 0.012 |")] == before
    assert len(after) == len(before) + 2 and files < set((out / f"{TASK}_rows").iterdir())
    assert [r["label"] for r in res["rows"]] == ["fixed 2A = 0.013", "fixed 2A = 0.011", "fixed 2A = 0.012"]
    saved = json.loads((out / f"{TASK}_eval.json").read_text())
    assert [r["label"] for r in saved["rows"]][-1] == "fixed 2A = 0.012"
    with pytest.raises(ValueError, match="already has a row"):
        add_rows(TASK, ["fixed:0.012"], str(out), n_boot=200)
    with pytest.raises(ValueError, match="replicas"):
        add_rows(TASK, ["fixed:0.010"], str(out), n_boot=200, replicas=2)
    with pytest.raises(ValueError, match="no result"):
        add_rows(TASK, ["fixed:0.010"], str(tmp_path / "none"))


# ---- the committed row ------------------------------------------------------------------------
@pytest.mark.parametrize("spec_name, model_dir", [("adapt", "random_unjam_v1_adapt"),
                                                   ("adapt-linear", "random_unjam_v1_adapt_linear")])
def test_the_committed_row_replays_from_the_committed_module(spec_name, model_dir):
    """Each committed module (``agents/models/random_unjam_v1_adapt``, ``..._adapt_linear``) is
    its row's (its digest, and a file of arrays) and replays the row's first episodes of every
    set bit for bit."""
    from pathlib import Path

    from slider_chain_agents import baselines as B
    from slider_chain_agents.evaluate import load_result

    root = Path(__file__).resolve().parents[1] / "agents"
    rows = [r for r in load_result(root / "results" / f"{TASK}_eval.json")["rows"] if r["spec"] == spec_name]
    assert len(rows) == 1
    row = rows[0]
    spec = dict(row["policies"][0])
    path = root / "models" / model_dir / "module.npz"
    assert B.file_digest(path) == spec["digest"]
    run = json.loads((path.parent / "run.json").read_text())
    assert {k: v for k, v in run["spec"].items() if k != "path"} == {k: v for k, v in spec.items() if k != "path"}
    module = AdaptationModule.load(path)
    kind = LinearTrees if spec_name == "adapt-linear" else TreeEnsemble
    assert all(isinstance(m, kind) for m in (module.base, *module.estimators))
    spec["path"] = str(path)
    assert_replays(TASK, row, spec, 4)


def test_a_module_file_mixing_linear_and_tree_parts_is_refused(tmp_path):
    """The base and the context estimators of a module file are all ``LinearTrees`` or all trees:
    a file with a linear base beside tree estimators (each part valid) is refused in one line."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "agents" / "models" / "random_unjam_v1_adapt_linear" / "module.npz"
    m = AdaptationModule.load(path)
    save_ensembles(tmp_path / "mixed.npz", {"base": m.base, "spread": m.spread_model,
                                            **{c: e.trees for c, e in zip(CONTEXT, m.estimators)}})
    with pytest.raises(ValueError, match="mixed.npz: the base and the context estimators must be all"):
        AdaptationModule.load(tmp_path / "mixed.npz")
    save_ensembles(tmp_path / "trees.npz", {"base": m.base.trees, "spread": m.spread_model,
                                            **{c: e.trees for c, e in zip(CONTEXT, m.estimators)}})
    assert isinstance(AdaptationModule.load(tmp_path / "trees.npz").base, TreeEnsemble)


def test_the_fit_command_offers_exactly_the_fit_s_bases():
    """``fit-adapt --base`` spells its choices without importing scikit-learn: they are ``BASES``'s keys."""
    import argparse

    from slider_chain_agents.adapt_fit import BASES
    from slider_chain_agents.cli import register_adapt

    sub = argparse.ArgumentParser().add_subparsers()
    register_adapt(sub)
    p = sub.choices["fit-adapt"]
    base = next(a for a in p._actions if a.dest == "base")
    assert sorted(base.choices) == sorted(BASES)
