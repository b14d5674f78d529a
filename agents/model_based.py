"""The model-based agent: a learned model of the next half-cycle's jump, inverted to act.

    slider-chain fit-model --task random_unjam_v1

1. Data (``collect``): from each of the first ``n_states`` train entries, ``episodes`` episodes
   of random amplitudes (each half-cycle's 2A log-uniform in [``lo_frac``, 1] x 2A_max, drawn
   from ``default_rng([seed, entry, episode])``), at most ``max_steps`` half-cycles each: the
   samples (observation before the half-cycle, 2A, jump = x after - x before). The observation is
   the task's default (full) one: the agent reads only what a policy reads.
2. Model (``fit``): gradient-boosting quantile regressors of the jump on (observation, log 2A)
   for the quantiles ``QUANTILES`` (scikit-learn ``HistGradientBoostingRegressor``,
   ``loss="quantile"``), saved as arrays in the agents' cache (``model/``: ``trees``, one ensemble
   per quantile, ``learned.quantile_name``; no pickle).
3. Policy: ``baselines.ModelPolicy`` (the grid inversion); its ``q`` (unjam) or ``kappa``
   (position) selected on the first ``n_tune`` (default ``N_TUNE``, 128, or ``n_states`` if
   fewer) train entries by ``baselines.select_best`` (the highest success rate, then the lowest
   mean heat): fewer than the rules' 256-512, because every step of the agent costs a prediction
   on its 160-point grid of 2A and a too-low quantile plays sub-threshold swings up to the
   episode's 200 half-cycles.

Everything is seeded, so the same arguments give the same model bit for bit; the cost is one
half-cycle per sample plus the fits (the record beside the model, ``<key>.json``, holds both and
the model file's sha256). A complete cached model (its record names its digest) is reused; the
cache never replaces a model file by other bytes unasked: one without a matching record (another
process's, an interrupted write's, an altered one) is refused unless ``force`` (``use_cache``
False or ``force``: fitted again and replaced). The record is written before the model file,
both atomically, so that an interrupted fit leaves no model file without its record; the fit of
one key is locked (``outputs.FileLock``) against a second process fitting it at the same time.
"""

from __future__ import annotations

import hashlib
import json
import time

import numpy as np

from slider_env.parallel import parallel_map

from . import make_env, policy, rollouts, searches, task_spec
from .learned import quantile_name
from .outputs import FileLock, write_file
from .trees import TreeEnsemble, ensembles_bytes

QUANTILES = (0.1, 0.5, 0.8, 0.9, 0.95, 0.99)
#: Position: the quantiles of the (low, median, high) interval ModelPolicy uses are the first,
#: the middle and the last of ``QUANTILES_POSITION``.
QUANTILES_POSITION = (0.1, 0.5, 0.9)
Q_GRID = tuple(range(len(QUANTILES)))
KAPPA_GRID = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0)
#: Train entries the policy's q / kappa is selected on by default (at most ``n_states``).
N_TUNE = 128


def _collect_chunk(item) -> tuple[list, list]:
    """Worker: the samples of a chunk of train entries (top-level, picklable)."""
    task, entries, episodes, max_steps, lo_frac, seed = item
    env = make_env(task)
    u = env.unwrapped
    tam = u.two_amp_max
    X, y = [], []
    try:
        for i in entries:
            for e in range(episodes):
                rng = np.random.default_rng([seed, int(i), e])
                obs, info = env.reset(options={"bank": "train", "index": int(i)})
                x = 0.0
                for _ in range(max_steps):
                    two = float(np.exp(rng.uniform(np.log(lo_frac * tam), np.log(tam))))
                    nobs, _, term, trunc, info = env.step(u.action_for_two_amp(two))
                    X.append(np.r_[obs.astype(np.float64), np.log(info["two_amp"])])
                    y.append(info["displacement"] - x)
                    x, obs = info["displacement"], nobs
                    if term or trunc:
                        break
    finally:
        env.close()
    return X, y


def collect(task: str, n_states: int = 2048, episodes: int = 6, max_steps: int = 3, lo_frac: float = 0.15,
            seed: int = 0, workers=None, progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(features [S, dim + 1], jumps [S]) of random-amplitude episodes (module docstring)."""
    w = rollouts.agent_workers(workers)
    parts = [p for p in np.array_split(np.arange(n_states), max(1, min(n_states, 8 * w))) if len(p)]
    res = parallel_map(_collect_chunk, [(task, p.tolist(), episodes, max_steps, lo_frac, seed) for p in parts],
                       workers=w, progress=progress, desc=f"model data: {n_states} train entries x {episodes} "
                       f"episodes ({task})", unit="chunk")
    X = np.array([r for xs, _ in res for r in xs])
    y = np.array([v for _, ys in res for v in ys])
    return X, y


def cached_meta(path, meta_path) -> dict | None:
    """The record of a cached model if it is complete: a JSON object with n_samples and fit_wall_s
    and, if it names one, the sha256 of the model file's bytes (records of earlier versions name
    none); None if the model file or its record is missing or they do not match."""
    try:
        meta = json.loads(meta_path.read_text())
        data = path.read_bytes()
    except (OSError, ValueError):
        return None
    if not (isinstance(meta, dict) and isinstance(meta.get("n_samples"), int) and "fit_wall_s" in meta):
        return None
    sha = meta.get("sha256")
    if sha is not None and sha != hashlib.sha256(data).hexdigest():
        return None
    return meta


def fit(task: str, n_states: int = 2048, n_tune: int | None = None, episodes: int = 6, seed: int = 0, workers=None,
        use_cache: bool = True, progress: bool = False, force: bool = False) -> dict:
    """Collect, fit and tune the model-based agent; returns {"spec" (the policy spec), "search",
    "path", "n_samples", "wall_s"}. ``n_tune`` None: min(``N_TUNE``, ``n_states``). Cached (module
    docstring): the same arguments reuse the fitted model; a model file without its record is
    refused unless ``force``."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    spec = task_spec(task)
    n_train = len(rollouts.banks_of(task)["train"])
    for name, v in (("n_states", n_states), ("episodes", episodes)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    if n_states > n_train:
        raise ValueError(f"n_states must be <= {n_train} (the train entries of {task}), got {n_states}")
    n_tune = min(N_TUNE, n_states) if n_tune is None else n_tune
    if isinstance(n_tune, bool) or not isinstance(n_tune, int) or not 1 <= n_tune <= n_train:
        raise ValueError(f"n_tune must be an integer with 1 <= n_tune <= {n_train}, got {n_tune!r}")
    qs = QUANTILES if spec.env_task == "unjam" else QUANTILES_POSITION
    key = rollouts.cache_key("model", spec.env_id, spec.kwargs, n_states, episodes, seed, qs, rollouts.banks_of(task)["train"].fingerprint(
        range(n_states)))
    d = rollouts.cache_dir() / "model"
    d.mkdir(exist_ok=True)
    path, meta_path = d / f"{key}.npz", d / f"{key}.json"
    t0 = time.perf_counter()
    with FileLock(d / f"{key}.lock", f"the model-based fit {key} ({task}, n_states {n_states}, episodes {episodes})"):
        meta = cached_meta(path, meta_path) if use_cache and not force else None
        if meta is None and use_cache and not force and path.exists():
            raise ValueError(f"{path}: a cached model file without a matching record ({meta_path.name}: missing, "
                             "unreadable or of other bytes); refit and replace it with fit-model --force")
        if meta is None:
            X, y = collect(task, n_states, episodes, seed=seed, workers=workers, progress=progress)
            models = [HistGradientBoostingRegressor(loss="quantile", quantile=q, max_iter=400, learning_rate=0.05,
                                                    random_state=0).fit(X, y) for q in qs]
            data = ensembles_bytes({quantile_name(q): TreeEnsemble.from_sklearn(m) for q, m in zip(qs, models)})
            meta = {"n_samples": len(y), "fit_wall_s": time.perf_counter() - t0,
                    "sha256": hashlib.sha256(data).hexdigest()}
            write_file(meta_path, json.dumps(meta))   # first: a model file never stands without its record
            write_file(path, data)
    digest = policy.file_digest(path)
    base = {"policy": "model", "path": str(path), "digest": digest}
    cands = ([{**base, "q": q} for q in Q_GRID] if spec.env_task == "unjam"
             else [{**base, "q": 1, "kappa": k} for k in KAPPA_GRID])
    idx = searches.train_indices(task, n_tune)
    recs = rollouts.state_results("outcomes", task, [("train", i, cands, {}) for i in idx], workers, use_cache, progress,
                           f"tune the model-based agent: {len(cands)} specs x {len(idx)} train states ({task})")
    succ, heat = np.array([r["success"] for r in recs]), np.array([r["heat"] for r in recs])
    j = searches.select_best(range(len(cands)), succ, heat)
    search = searches.Search("model", task, "train", len(idx), cands, succ.mean(0).tolist(), heat.mean(0).tolist(),
                      cands[j], float(succ[:, j].mean()), float(heat[:, j].mean()), time.perf_counter() - t0,
                      {"n_samples": meta["n_samples"], "quantiles": list(qs)})
    return {"spec": cands[j], "search": search, "path": str(path), "n_samples": meta["n_samples"],
            "fit_wall_s": meta["fit_wall_s"]}



__all__ = ["N_TUNE", "QUANTILES", "cached_meta", "collect", "fit"]
