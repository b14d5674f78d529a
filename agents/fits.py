"""The learned one-swing baselines' fits: a gradient-boosting regressor of the log of each
training state's best amplitude, and its margin chosen out of fold (``fit_with_margin``, shared
by the supervised baseline, ``fit_supervised``, and the probe-and-read agent, ``reader``)."""

from __future__ import annotations

import hashlib
import time

import numpy as np

from . import components, task_spec
from .policy import file_digest
from .rollouts import banks_of, cache_dir, cache_key, start_observations
from .searches import (
    Search,
    amplitude_table,
    grids_of,
    per_state_bound,
    select_best,
    train_indices,
)


def gbm():
    from sklearn.ensemble import HistGradientBoostingRegressor

    return HistGradientBoostingRegressor(max_iter=300, learning_rate=0.05, random_state=0)


def out_of_fold(X: np.ndarray, y: np.ndarray, model=gbm) -> np.ndarray:
    """Out-of-fold predictions [K] of ``y`` by ``model()`` over ``KFold(5, shuffle=True,
    random_state=0)`` (the folds of every out-of-fold score of the agents)."""
    from sklearn.model_selection import KFold, cross_val_predict

    return cross_val_predict(model(), X, y, cv=KFold(5, shuffle=True, random_state=0))


#: The ridge's penalties (chosen by its own leave-one-out cross-validation, ``RidgeCV``).
RIDGE_ALPHAS = tuple(float(a) for a in np.logspace(-4, 3, 15))
_RIDGE_BOOST = []


def ridge_gbm():
    """An unfitted ``RidgeBoost``: a ridge regression of standardised features (``RIDGE_ALPHAS``),
    then ``gbm()`` on its residual; ``predict`` is their sum (``trees.LinearTrees`` its arrays).
    The affine part carries a trend beyond the training data, where trees alone stay constant."""
    if not _RIDGE_BOOST:
        from sklearn.base import BaseEstimator, RegressorMixin
        from sklearn.linear_model import RidgeCV
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        class RidgeBoost(RegressorMixin, BaseEstimator):
            def __init__(self, alphas=RIDGE_ALPHAS):
                self.alphas = alphas

            def fit(self, X, y):
                self.linear_ = make_pipeline(StandardScaler(), RidgeCV(alphas=self.alphas)).fit(X, y)
                self.trees_ = gbm().fit(X, np.asarray(y) - self.linear_.predict(X))
                self.n_features_in_ = self.trees_.n_features_in_
                return self

            def predict(self, X):
                return self.linear_.predict(X) + self.trees_.predict(X)

        _RIDGE_BOOST.append(RidgeBoost)
    return _RIDGE_BOOST[0]()


def fit_with_margin(what: str, kind: str, task: str, idx: list, X: np.ndarray, y: np.ndarray, key_parts: tuple,
                    t0: float, *, base: dict | None = None, label: str, spec_extra: dict | None = None,
                    extra: dict | None = None, workers=None, use_cache: bool = True, progress: bool = False) -> Search:
    """A learned one-swing policy's regressor and margin: ``gbm()`` on (X, y), y the log of each
    train entry ``idx[s]``'s best amplitude; 5-fold out-of-fold predictions f_oof and the margin m
    of the task's ``margin`` grid whose episodes ({**base, "two_amp": exp(f_oof + m)}, ``base``
    default the fixed amplitude) give the best ``select_best`` on those entries; the final
    regressor fitted on all rows, saved as arrays (``trees``: the ensemble "model") in
    ``cache_dir()/<kind>/`` named by ``cache_key(kind, *key_parts)`` (fitted and written
    atomically unless cached and ``use_cache``). ``best``: the
    policy spec {"policy": what, "path", **spec_extra, "margin", "digest"}; ``extra``: the
    out-of-fold R^2, the margin and ``extra``."""
    from sklearn.model_selection import KFold, cross_val_predict

    from .trees import TreeEnsemble, save_ensembles

    oof = cross_val_predict(gbm(), X, y, cv=KFold(5, shuffle=True, random_state=0))
    margins = np.array(grids_of(task).margin)
    tam = components(task).action.two_amp_max
    tab = amplitude_table(task, "train", idx, np.minimum(np.exp(oof)[:, None] * np.exp(margins)[None, :], tam),
                          workers, use_cache, progress, label, base)
    j = select_best(margins, tab["success"], tab["heat"])
    d = cache_dir() / kind
    d.mkdir(exist_ok=True)
    path = d / f"{cache_key(kind, *key_parts)}.npz"
    if not (use_cache and path.is_file()):
        save_ensembles(path, {"model": TreeEnsemble.from_sklearn(gbm().fit(X, y))})
    m = float(margins[j])
    best = {"policy": what, "path": str(path), **(spec_extra or {}), "margin": m, "digest": file_digest(path)}
    r2 = float(1.0 - np.mean((y - oof) ** 2) / np.var(y))
    return Search(what, task, "train", len(idx), margins.tolist(), tab["success"].mean(0).tolist(),
                  tab["heat"].mean(0).tolist(), best, float(tab["success"][:, j].mean()),
                  float(tab["heat"][:, j].mean()), time.perf_counter() - t0,
                  {"oof_r2": r2, "margin": m, **(extra or {})})


def fit_supervised(task: str, workers=None, use_cache: bool = True, progress: bool = False) -> Search:
    """The "read the chain" baseline's regressor and margin (``fit_with_margin``): on the first
    ``n_supervised`` train entries, the log of each state's per-state best amplitude
    (``per_state_bound``) regressed on its reset observation (the task's default, full view),
    the margin's episodes fixed amplitudes 2A = exp(f_oof + m), the regressor saved as arrays in
    ``cache_dir()/supervised/``. ``best``: the policy spec {"policy": "supervised", "path",
    "margin", "digest"}; ``extra``: the out-of-fold R^2 and the margin."""
    import sklearn

    g, t0, spec = grids_of(task), time.perf_counter(), task_spec(task)
    idx = train_indices(task, g.n_supervised)
    ch = per_state_bound(task, "train", idx, workers, use_cache, progress)
    X = start_observations(task, "train", idx).astype(np.float64)
    y = np.log(np.array(ch["two_amp"]))
    key = (spec.env_id, spec.kwargs, banks_of(task)["train"].fingerprint(idx), hashlib.sha256(y.tobytes()).hexdigest(),
           sklearn.__version__)
    return fit_with_margin("supervised", "supervised", task, idx, X, y, key, t0, label="supervised margin",
                           workers=workers, use_cache=use_cache, progress=progress)
