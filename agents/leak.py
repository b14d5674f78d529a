"""What the reset observation tells about the hidden context: out-of-fold R^2 of gradient boosting.

For a task whose context varies, the reset observations of the first ``n_train`` train entries
(``views``: the partial observation; the full observation without its tension entries; the
tension entries alone; the full observation) are regressed on two targets of each entry:
"two_amp_critical" (log 2A* of its context) and "unjam_amplitude" (log of its per-state best
amplitude of the unjam task on the same bank: ``baselines.per_state_bound``). ``oof_r2``: 5-fold
out-of-fold R^2 of scikit-learn's ``HistGradientBoostingRegressor`` (R^2 <= 0: no better than the
mean; a view whose features are the same for every entry predicts the training folds' mean).

A start leaks the context when the views that the physics does not make (partial, full without
tensions) predict it: with jammed starts (v0) theta = +-A0 with 2A0 = 0.962-1.017 x 2A* gives
R^2 ~ 0.99; with settled starts (v1) those views are the same for every context. The tensions'
R^2 is the information a learner can honestly use.

    slider-chain leak --task random_unjam_v1 --n-train 2048

``write_report`` writes ``leak.md`` and ``leak.json`` (``REPORT_FILES``) atomically; a folder that
holds a report of other measurements (other tasks, sizes or targets: ``report_id``), or files
that do not say what they measured, is refused unless ``force`` (``check_report_dir``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import TASKS, components, fits, rollouts, searches, task_spec
from .outputs import refusal, write_file

VIEWS = ("partial", "full without tensions", "tensions", "full")
TARGETS = ("two_amp_critical", "unjam_amplitude")
#: What ``write_report`` writes: the table, then the reports (the record of what was measured).
REPORT_FILES = ("leak.md", "leak.json")


def unjam_task_of(task: str) -> str:
    """The unjam task on the same context space and start as ``task``."""
    kw = {k: v for k, v in task_spec(task).kwargs.items() if k != "task"}
    for name in TASKS:
        s = task_spec(name)
        if s.env_task == "unjam" and {k: v for k, v in s.kwargs.items() if k != "task"} == kw:
            return name
    raise ValueError(f"no unjam task shares the context and start of {task}")


def reset_views(task: str, indices, bank: str = "train") -> dict:
    """{view: features [S, d]} of the reset observations of bank entries ``indices``."""
    full = rollouts.start_observations(task, bank, indices).astype(np.float64)
    part = rollouts.start_observations(task, bank, indices, {"observation": "partial"}).astype(np.float64)
    t = components(task).observer.layout["tensions"]
    rest = np.delete(full, np.arange(full.shape[1])[t], axis=1)
    return {"partial": part, "full without tensions": rest, "tensions": full[:, t], "full": full}


def targets(task: str, indices, bank: str = "train", which=TARGETS, workers=None, use_cache: bool = True,
            progress: bool = False) -> dict:
    """{target: [S]} (module docstring) of bank entries ``indices``."""
    out = {}
    if "two_amp_critical" in which:
        out["two_amp_critical"] = np.log(searches.bank_physics(task, bank, indices)[1])
    if "unjam_amplitude" in which:
        ch = searches.per_state_bound(unjam_task_of(task), bank, indices, workers, use_cache, progress)
        out["unjam_amplitude"] = np.log(np.array(ch["two_amp"]))
    return out


def oof_r2(X: np.ndarray, y: np.ndarray, folds: int = 5, seed: int = 0) -> float:
    """Out-of-fold R^2 of gradient boosting of ``y`` on ``X`` (module docstring)."""
    from sklearn.model_selection import KFold, cross_val_predict

    y = np.asarray(y, dtype=np.float64)
    cv = KFold(folds, shuffle=True, random_state=seed)
    if np.all(X == X[:1]):  # constant features: every fold predicts its training mean
        pred = np.empty_like(y)
        for tr, te in cv.split(X):
            pred[te] = y[tr].mean()
    else:
        pred = cross_val_predict(fits.gbm(), X, y, cv=cv)
    return float(1.0 - np.mean((y - pred) ** 2) / np.var(y))


def leak_report(task: str, n_train: int = 2048, which=TARGETS, workers=None, use_cache: bool = True,
                progress: bool = False) -> dict:
    """R^2 of every (view, target) on the first ``n_train`` train entries of ``task``."""
    if not task_spec(task).varies:
        raise ValueError(f"{task}: its context does not vary (nothing is hidden)")
    n = len(rollouts.banks_of(task)["train"])
    if isinstance(n_train, bool) or not isinstance(n_train, int) or not 10 <= n_train <= n:
        raise ValueError(f"n_train must be an integer with 10 <= n_train <= {n}, got {n_train!r}")
    idx = list(range(n_train))
    X, Y = reset_views(task, idx), targets(task, idx, "train", which, workers, use_cache, progress)
    r2 = {t: {v: oof_r2(X[v], Y[t]) for v in VIEWS} for t in Y}
    constant = {v: bool(np.all(X[v] == X[v][:1])) for v in VIEWS}
    return {"task": task, "env_id": task_spec(task).env_id, "n_train": n_train, "r2": r2, "constant": constant}


def markdown(reports: list[dict]) -> str:
    """One table: a row per (task, target), a column per view."""
    lines = ["| task | target | " + " | ".join(f"R² {v}" for v in VIEWS) + " |", "|" + "---|" * (2 + len(VIEWS))]
    for rep in reports:
        for t, row in rep["r2"].items():
            cells = [f"{row[v]:.3f}" + (" (constant)" if rep["constant"][v] else "") for v in VIEWS]
            lines.append(f"| {rep['env_id']} | {t} | " + " | ".join(cells) + " |")
    n = sorted({rep["n_train"] for rep in reports})
    lines += ["", f"Out-of-fold (5 folds) R² of gradient boosting on the reset observations of the first "
              f"{' / '.join(map(str, n))} train "
              "entries; targets: log 2A* of the context, log of the per-state best unjam amplitude. A view that is "
              "the same for every entry predicts the training folds' mean (R² <= 0)."]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- the report's files
def report_id(measured) -> list:
    """What a report measured: sorted (task, n_train, targets) of ``leak_report`` dicts, or of
    (task, n_train, targets) triples."""
    out = []
    for m in measured:
        if isinstance(m, dict):
            m = (m["task"], m["n_train"], tuple(m["r2"]))
        task, n, which = m
        out.append((task, n, tuple(sorted(which))))
    return sorted(out)


def check_report_dir(out, measured, force: bool = False, flag: str = "--out") -> None:
    """Refuse (``ValueError``, one line) a folder whose report is not of ``measured`` (``report_id``),
    unless ``force``; a folder without a report, or with one of the same measurements, passes."""
    out = Path(out)
    present = [f for f in REPORT_FILES if (out / f).exists()]
    if not present or force:
        return
    try:
        reps = json.loads((out / "leak.json").read_text())
        if not (isinstance(reps, list) and reps and all(isinstance(r, dict) and isinstance(r.get("r2"), dict)
                                                        for r in reps)):
            raise TypeError("not a list of reports")
        old = report_id(reps)
    except (OSError, ValueError, TypeError, KeyError):
        raise ValueError(refusal(flag, out, f"{' and '.join(present)} that do not say what they measured")) from None
    if old != report_id(measured):
        what = "; ".join(f"{t}, n_train {n}, {' and '.join(w)}" for t, n, w in old)
        raise ValueError(refusal(flag, out, f"a leak report of other measurements (leak.json: {what})"))


def write_report(out, reports: list, text: str) -> list:
    """``leak.json`` (the reports), then ``leak.md`` (``text``), each written atomically; the paths."""
    out = Path(out)
    write_file(out / "leak.json", json.dumps(reports, indent=1))
    write_file(out / "leak.md", text + "\n")
    return [out / "leak.json", out / "leak.md"]
