"""A gradient-boosted tree ensemble as plain arrays: fitted by scikit-learn, saved and read as
data (``.npz`` without pickles), evaluated with numpy.

A fitted ``HistGradientBoostingRegressor`` (squared error, numerical features, no missing
values in the data it is applied to) is the sum of its baseline and of its trees' leaf values;
each tree's nodes are (feature, threshold, left, right, is_leaf, value), a row going left when
``x[feature] <= threshold``. ``TreeEnsemble.from_sklearn`` copies those arrays,
``save_ensembles`` writes named ensembles to one ``.npz``, ``load_ensembles`` reads them with
``allow_pickle=False`` and checks every array (shapes, dtypes, child indices in range, a leaf at
the end of every path: no loop), so that a file from elsewhere runs no code and a malformed one is
refused in one line. ``predict`` equals scikit-learn's ``predict`` on finite inputs (a test).

``LinearTrees`` is an affine map plus such an ensemble on its residual (``fits.RidgeBoost``: a
ridge regression, then gradient boosting of what it leaves): the affine part extrapolates beyond
the training data where trees stay constant. It is saved beside the ensembles with two more
arrays, "<name>/coef" [n_features] and "<name>/intercept" (the ridge in the raw feature units).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

#: The arrays of a saved ensemble and their dtypes (nodes of all trees concatenated; ``roots``
#: the first node of each tree).
FIELDS = {"feature": np.int64, "threshold": np.float64, "left": np.int64, "right": np.int64,
          "is_leaf": np.bool_, "value": np.float64, "roots": np.int64, "baseline": np.float64,
          "n_features": np.int64}
#: The affine part of a ``LinearTrees`` (saved with the ``FIELDS`` of its residual ensemble).
LINEAR_FIELDS = {"coef": np.float64, "intercept": np.float64}
#: Largest depth a saved tree may have (scikit-learn's default trees are far shallower).
MAX_DEPTH = 64


class TreeEnsemble:
    """The sum of ``baseline`` and of one leaf value per tree (module docstring)."""

    def __init__(self, arrays: dict):
        self.a = _checked(arrays)
        self.n_features = int(self.a["n_features"])
        self.depth = _depth(self.a)

    @classmethod
    def from_sklearn(cls, model) -> "TreeEnsemble":
        """From a fitted ``HistGradientBoostingRegressor`` (one output, numerical features)."""
        preds = [p[0] for p in model._predictors]
        feats, thr, left, right, leaf, val, roots, off = [], [], [], [], [], [], [], 0
        for p in preds:
            n = p.nodes
            if np.any(n["is_categorical"]):
                raise ValueError("categorical splits are not supported by TreeEnsemble")
            roots.append(off)
            feats.append(n["feature_idx"].astype(np.int64))
            thr.append(n["num_threshold"].astype(np.float64))
            left.append(n["left"].astype(np.int64) + off)
            right.append(n["right"].astype(np.int64) + off)
            leaf.append(n["is_leaf"].astype(bool))
            val.append(n["value"].astype(np.float64))
            off += len(n)
        return cls({"feature": np.concatenate(feats), "threshold": np.concatenate(thr),
                    "left": np.concatenate(left), "right": np.concatenate(right),
                    "is_leaf": np.concatenate(leaf), "value": np.concatenate(val),
                    "roots": np.array(roots, dtype=np.int64),
                    "baseline": np.array(float(np.ravel(model._baseline_prediction)[0])),
                    "n_features": np.array(int(model.n_features_in_))})

    def predict(self, X, sequential: bool = False) -> np.ndarray:
        """[K] float64 predictions of [K, n_features] finite inputs. ``sequential``: the leaf values
        added to the baseline one tree after another in the trees' order, as scikit-learn sums them
        (its ``predict`` bit for bit); else summed pairwise (to the last bits of that)."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"X must have shape [K, {self.n_features}], got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ValueError("X must be finite")
        a = self.a
        rows = np.arange(X.shape[0])
        node = np.broadcast_to(a["roots"][None, :], (X.shape[0], a["roots"].size)).copy()
        for _ in range(self.depth):
            inner = ~a["is_leaf"][node]
            if not inner.any():
                break
            f = a["feature"][node]
            go_left = X[rows[:, None], np.where(inner, f, 0)] <= a["threshold"][node]
            node = np.where(inner, np.where(go_left, a["left"][node], a["right"][node]), node)
        if not sequential:
            return float(a["baseline"]) + a["value"][node].sum(axis=1)
        v = np.concatenate([np.full((X.shape[0], 1), float(a["baseline"])), a["value"][node]], axis=1)
        return np.add.accumulate(v, axis=1)[:, -1].copy()   # left to right: scikit-learn's order



class LinearTrees:
    """x . coef + intercept + trees(x) (module docstring); ``trees`` a ``TreeEnsemble``."""

    def __init__(self, coef, intercept, trees: TreeEnsemble):
        coef, intercept = np.asarray(coef), np.asarray(intercept)
        if coef.dtype != np.float64 or intercept.dtype != np.float64:
            raise ValueError(f"coef and intercept must be float64, got {coef.dtype}, {intercept.dtype}")
        if coef.shape != (trees.n_features,) or intercept.shape != ():
            raise ValueError(f"coef must have shape ({trees.n_features},) and intercept be a scalar, got "
                             f"{coef.shape}, {intercept.shape}")
        if not (np.all(np.isfinite(coef)) and np.isfinite(intercept)):
            raise ValueError("coef and intercept must be finite")
        coef.setflags(write=False)
        self.coef, self.intercept, self.trees, self.n_features = coef, float(intercept), trees, trees.n_features
        self.a = {**trees.a, "coef": coef, "intercept": np.array(self.intercept)}

    @classmethod
    def from_sklearn(cls, model) -> "LinearTrees":
        """From a fitted ``fits.RidgeBoost``: its pipeline's scaler folded into the ridge's weights."""
        scaler, ridge = model.linear_.named_steps["standardscaler"], model.linear_.named_steps["ridgecv"]
        coef = np.asarray(ridge.coef_, np.float64) / scaler.scale_
        intercept = float(ridge.intercept_) - float(np.dot(coef, scaler.mean_))
        return cls(coef, np.array(intercept), TreeEnsemble.from_sklearn(model.trees_))

    def predict(self, X) -> np.ndarray:
        """[K] float64 predictions of [K, n_features] finite inputs."""
        t = self.trees.predict(X)
        return np.asarray(X, dtype=np.float64) @ self.coef + self.intercept + t


def to_arrays(model):
    """The array form of a fitted regressor: ``LinearTrees`` of a ``fits.RidgeBoost``, else
    ``TreeEnsemble`` (a ``HistGradientBoostingRegressor``)."""
    return LinearTrees.from_sklearn(model) if hasattr(model, "linear_") else TreeEnsemble.from_sklearn(model)


def ensembles_bytes(ensembles: dict) -> bytes:
    """The ``.npz`` bytes of named ensembles (``TreeEnsemble`` or ``LinearTrees``): arrays "<name>/<field>"."""
    buf = io.BytesIO()
    np.savez(buf, **{f"{name}/{k}": v for name, e in ensembles.items() for k, v in e.a.items()})
    return buf.getvalue()


def save_ensembles(path, ensembles: dict) -> None:
    """Write named ensembles (``ensembles_bytes``) to one ``.npz`` atomically."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(ensembles_bytes(ensembles))
    os.replace(tmp, path)


def ensemble_names(path, shown=None) -> list[str]:
    """The names of the ensembles a ``save_ensembles`` file holds (sorted; no pickle: ``ValueError``
    naming the file, or ``shown``, when it is not an ``.npz`` of arrays)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = list(z.files)
    except (OSError, ValueError, EOFError) as e:
        raise ValueError(f"{shown or path}: not a tree ensemble file ({e})") from None
    return sorted({k.rsplit("/", 1)[0] for k in keys})


def load_ensembles(path, names, linear=(), maybe_linear=(), shown=None) -> dict:
    """The ensembles ``names`` of a file written by ``save_ensembles`` (no pickle: ``ValueError``
    naming the file when it is not such a file, holds other arrays or a malformed ensemble); the
    names in ``linear`` are ``LinearTrees`` (their ``LINEAR_FIELDS`` too), and so are those of
    ``maybe_linear`` whose "<name>/coef" the file holds; the others ``TreeEnsemble``. ``shown``:
    the name the errors give the file (default ``path``)."""
    path_shown = shown or path
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as e:
        raise ValueError(f"{path_shown}: not a tree ensemble file ({e})") from None
    if not set(linear) | set(maybe_linear) <= set(names):
        raise ValueError(f"the linear ensembles {sorted(set(linear) | set(maybe_linear))} must be among {sorted(names)}")
    linear = set(linear) | {n for n in maybe_linear if f"{n}/coef" in arrays}
    want = {f"{n}/{k}" for n in names for k in (FIELDS | LINEAR_FIELDS if n in linear else FIELDS)}
    if set(arrays) != want:
        raise ValueError(f"{path_shown}: a file of the ensembles {sorted(names)} holds exactly their arrays, got "
                         f"{sorted(set(arrays) ^ want)[:4]} in difference")
    out = {}
    for n in names:
        try:
            out[n] = TreeEnsemble({k: arrays[f"{n}/{k}"] for k in FIELDS})
            if n in linear:
                out[n] = LinearTrees(arrays[f"{n}/coef"], arrays[f"{n}/intercept"], out[n])
        except ValueError as e:
            raise ValueError(f"{path_shown}: ensemble {n!r}: {e}") from None
    return out


def _checked(arrays: dict) -> dict:
    if set(arrays) != set(FIELDS):
        raise ValueError(f"a tree ensemble has the arrays {sorted(FIELDS)}, got {sorted(arrays)}")
    out = {}
    for k, dt in FIELDS.items():
        v = np.asarray(arrays[k])
        if v.dtype != np.dtype(dt):
            raise ValueError(f"array {k!r} must be {np.dtype(dt)}, got {v.dtype}")
        out[k] = v
    n = out["feature"].shape
    if len(n) != 1 or any(out[k].shape != n for k in ("threshold", "left", "right", "is_leaf", "value")):
        raise ValueError("the node arrays must be 1-d and of one length")
    if out["baseline"].shape != () or out["n_features"].shape != () or out["roots"].ndim != 1 or out["roots"].size == 0:
        raise ValueError("baseline and n_features must be scalars, roots a non-empty 1-d array")
    nf, size = int(out["n_features"]), n[0]
    if nf < 1:
        raise ValueError("n_features must be >= 1")
    inner = ~out["is_leaf"]
    if np.any((out["roots"] < 0) | (out["roots"] >= size)):
        raise ValueError("a root index is out of range")
    for k in ("left", "right"):
        if np.any(inner & ((out[k] < 0) | (out[k] >= size))):
            raise ValueError(f"a {k} child index is out of range")
    if np.any(inner & ((out["feature"] < 0) | (out["feature"] >= nf))):
        raise ValueError("a feature index is out of range")
    if not (np.all(np.isfinite(out["value"])) and np.isfinite(out["baseline"])
            and np.all(np.isfinite(out["threshold"][inner]) | np.isinf(out["threshold"][inner]))):
        raise ValueError("values must be finite")
    for v in out.values():
        v.setflags(write=False)
    return out


def _depth(a: dict) -> int:
    """The largest root-to-leaf depth (``ValueError`` if a path does not end in a leaf within
    ``MAX_DEPTH``: a loop or a malformed tree)."""
    node = a["roots"].copy()
    for d in range(MAX_DEPTH + 1):
        inner = ~a["is_leaf"][node]
        if not inner.any():
            return d
        node = np.concatenate([a["left"][node[inner]], a["right"][node[inner]], node[~inner]])
        if node.size > a["is_leaf"].size:
            raise ValueError("a node is reached by two paths: the arrays are not trees")
    raise ValueError(f"a tree is deeper than {MAX_DEPTH} nodes (or loops)")
