"""The model-based agent: a learned model of the next half-cycle's jump, inverted to act.

    slider-chain fit-model --task random_unjam_v1

1. Data (``collect``): from each of the first ``n_states`` train entries, ``episodes`` episodes
   of random amplitudes (each half-cycle's 2A log-uniform in [``lo_frac``, 1] x 2A_max, drawn
   from ``default_rng([seed, entry, episode])``), at most ``max_steps`` half-cycles each: the
   samples (observation before the half-cycle, 2A, jump = x after - x before). The observation is
   the task's default (full) one: the agent reads only what a policy reads.
2. Model (``fit``): gradient-boosting quantile regressors of the jump on (observation, log 2A)
   for the quantiles ``QUANTILES`` (scikit-learn ``HistGradientBoostingRegressor``,
   ``loss="quantile"``), pickled in the agents' cache (``model/``).
3. Policy: ``baselines.ModelPolicy`` (the grid inversion); its ``q`` (unjam) or ``kappa``
   (position) selected on the first ``n_tune`` (128) train entries by ``baselines.select_best``
   (the highest success rate, then the lowest mean heat): fewer than the rules' 256-512, because
   every step of the agent costs a prediction on its 160-point grid of 2A and a too-low quantile
   plays sub-threshold swings up to the episode's 200 half-cycles.

Everything is seeded, so the same arguments give the same model bit for bit; the cost is one
half-cycle per sample plus the fits (``run.json`` beside the model records both).
"""

from __future__ import annotations

import json
import os
import pickle
import time

import numpy as np

from slider_env.parallel import parallel_map

from . import make_env, policy, rollouts, searches, task_spec

QUANTILES = (0.1, 0.5, 0.8, 0.9, 0.95, 0.99)
#: Position: the quantiles of the (low, median, high) interval ModelPolicy uses are the first,
#: the middle and the last of ``QUANTILES_POSITION``.
QUANTILES_POSITION = (0.1, 0.5, 0.9)
Q_GRID = tuple(range(len(QUANTILES)))
KAPPA_GRID = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0)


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


def fit(task: str, n_states: int = 2048, n_tune: int = 128, episodes: int = 6, seed: int = 0, workers=None,
        use_cache: bool = True, progress: bool = False) -> dict:
    """Collect, fit and tune the model-based agent; returns {"spec" (the policy spec), "search",
    "path", "n_samples", "wall_s"} (cached: the same arguments reuse the fitted model)."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    spec = task_spec(task)
    qs = QUANTILES if spec.env_task == "unjam" else QUANTILES_POSITION
    key = rollouts.cache_key("model", spec.env_id, spec.kwargs, n_states, episodes, seed, qs, rollouts.banks_of(task)["train"].fingerprint(
        range(n_states)))
    d = rollouts.cache_dir() / "model"
    d.mkdir(exist_ok=True)
    path, meta_path = d / f"{key}.pkl", d / f"{key}.json"
    t0 = time.perf_counter()
    if not (use_cache and path.is_file() and meta_path.is_file()):
        X, y = collect(task, n_states, episodes, seed=seed, workers=workers, progress=progress)
        models = [HistGradientBoostingRegressor(loss="quantile", quantile=q, max_iter=400, learning_rate=0.05,
                                                random_state=0).fit(X, y) for q in qs]
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(pickle.dumps({"models": models, "quantiles": qs}))
        os.replace(tmp, path)
        meta_path.write_text(json.dumps({"n_samples": int(len(y)), "fit_wall_s": time.perf_counter() - t0}))
    meta = json.loads(meta_path.read_text())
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
    return {"spec": cands[j], "search": search, "path": str(path), **meta}



__all__ = ["collect", "fit", "QUANTILES"]
