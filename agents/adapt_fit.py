"""The adaptive agent's fit (its policy: ``adaptive``): data, the RMA adaptation module, and the
probe, margin and retry chosen by the heat of training episodes.

    slider-chain evaluate --task random_unjam_v1 --policy adapt     (fits on first use, cached)

On the train bank only (the eval and extrap banks are never read):

1. **Data** (``probe_data``), for each probe of ``PROBES`` and each train entry: the views o_0
   (reset) and o_1 (after the probe), the true context (the privileged input, training only) and
   the label: the smallest swing 2A after the probe that unjams the chain in that one half-cycle,
   by bisection on log 2A in [0.5, 2.5] x 2A* (``BISECT`` halvings: 2A to 1e-5 relative), every
   bisection step one episode of the env (probe, swing) in the native vector env. A bisection
   assumes that a swing above the threshold unjams too; a few states unjam at the threshold and
   not at 1-10 % above it (their response is not monotone), which the margin and the retry absorb.
2. **Adaptation module** (``fit_module``, RMA): the context estimators z_j(x) (gradient
   boosting, ``fits.gbm``) of ``adaptive.CONTEXT`` from the features x; the base regressor
   g(z, x) of the log threshold in units of N / l0, trained first on the true context (the
   privileged policy: its out-of-fold R^2 is reported as the bound of this route) and then
   refitted end to end on the estimators' 5-fold out-of-fold output, so that it learns how far to
   trust them. Out-of-fold predictions of the whole chain (stacked: z out of fold, g out of fold on
   them) drive step 3.
3. **Selection** (``select``): on the first ``N_TUNE`` train entries, episodes of the policy
   with the out-of-fold thresholds and spreads, first for every (margin, growth) of ``MARGINS``
   x ``GROWTHS`` without the spread term, then for every (margin, spread factor) of ``MARGINS``
   x ``SPREADS`` at that growth; the best by ``searches.select_best`` (the highest success, then
   the least mean heat); then the probe of ``PROBES`` whose best is best, so that the probe's
   size is a choice of the fit.
4. The module fitted on every train entry of the chosen probe, saved as arrays
   (``AdaptationModule.save``) in ``cache_dir()/adapt/`` with its record.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from slider_env.benchmark.rollout import run_episodes
from slider_env.envs.context import INFO_KEYS

from . import components, task_spec
from .adaptive import CONTEXT, MIN_SPREAD, AdaptationModule, AdaptivePolicy, features
from .fits import gbm, ridge_gbm
from .outputs import commit_main, commit_module, write_file
from .policy import ObservationDecoder, file_digest
from .rollouts import banks_of, cache_dir, cache_key
from .searches import Search, cached_fit, save_fit_record, select_best
from .trees import to_arrays

#: The probes the fit chooses from (2A of the first half-cycle; heat = 2A: to probe / 2 and back).
PROBES = (1e-5, 5e-5, 2e-4, 5e-4)
#: Halvings of the label's bisection.
BISECT = 18
#: Log margins and retry growths of the selection.
MARGINS = tuple(round(0.02 * i, 3) for i in range(11))
GROWTHS = (0.6, 1.0, 1.25)
#: Spread factors k of the selection's second stage (margin m + k x the module's spread).
SPREADS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
#: Train entries of the selection episodes.
N_TUNE = 2048
#: Rows of the vector env of the data and selection episodes.
ROWS = 512


def _vector_env(task: str, rows: int, autoreset_mode: str = "Disabled"):
    """The native vector env of ``task``'s registered kwargs, ``rows`` rows (the fits' episodes)."""
    from slider_env.envs.registration import MAX_EPISODE_STEPS
    from slider_env.envs.vector import SliderChainVectorEnv

    return SliderChainVectorEnv(num_envs=rows, max_episode_steps=MAX_EPISODE_STEPS, autoreset_mode=autoreset_mode,
                                **task_spec(task).kwargs)


def _steps(env, entries, amps: list) -> tuple[list, np.ndarray, np.ndarray, np.ndarray]:
    """Reset rows to ``entries`` and play the 2A of ``amps`` (one [K] array per half-cycle; a row
    that ended is not stepped again): (views after reset and each half-cycle, success, heat, the
    true contexts [K, len(INFO_KEYS)])."""
    K = len(entries)
    obs, info0 = env.reset_rows(np.arange(K), None, [{"bank": b, "index": int(i)} for b, i in entries])
    views, done = [obs.copy()], np.zeros(K, dtype=bool)
    ok, heat = np.zeros(K, dtype=bool), np.zeros(K)
    for a in amps:
        act = np.array([env.action_for_two_amp(float(t)) for t in a]).reshape(K, 1)
        act[done] = -1.0
        obs, _, term, trunc, info = env.step(act)
        views.append(obs.copy())
        live = ~done
        ok[live], heat[live] = info["is_success"][live], info["heat_total"][live]
        done |= term | trunc
        if done.all():
            break
    return views, ok, heat, np.stack([info0["context"][k] for k in INFO_KEYS], axis=1)


def probe_data(task: str, indices, probe: float, progress: bool = False) -> dict:
    """{o0, o1 [S, dim] float32, context [S, len(INFO_KEYS)], two_amp (the label), heat (of the
    probe and the label's swing)} of the train entries ``indices`` (module docstring, step 1)."""
    idx = [int(i) for i in indices]
    c_tac = list(INFO_KEYS).index("two_amp_critical")
    out = {k: [] for k in ("o0", "o1", "context", "two_amp", "heat")}
    for s in range(0, len(idx), ROWS):
        chunk = [("train", i) for i in idx[s:s + ROWS]]
        env = _vector_env(task, len(chunk))
        K = len(chunk)
        v, _, _, ctx = _steps(env, chunk, [np.full(K, probe)])
        lo, hi = np.log(0.5 * ctx[:, c_tac]), np.log(2.5 * ctx[:, c_tac])
        for _ in range(BISECT):
            mid = 0.5 * (lo + hi)
            _, ok, _, _ = _steps(env, chunk, [np.full(K, probe), np.exp(mid)])
            hi, lo = np.where(ok, mid, hi), np.where(ok, lo, mid)
        _, ok, heat, _ = _steps(env, chunk, [np.full(K, probe), np.exp(hi)])
        if not ok.all():
            raise RuntimeError(f"{int((~ok).sum())} train entries do not unjam at 2.5 x 2A* after the probe")
        for k, a in (("o0", v[0]), ("o1", v[1]), ("context", ctx), ("two_amp", np.exp(hi)), ("heat", heat)):
            out[k].append(a)
        env.close()
        if progress:
            print(f"  probe {probe:g}: labels of {s + K}/{len(idx)} train entries", flush=True)
    return {k: np.concatenate(v) for k, v in out.items()}


def _kfold():
    from sklearn.model_selection import KFold

    return KFold(5, shuffle=True, random_state=0)


def _oof(X, y, model=gbm) -> np.ndarray:
    from sklearn.model_selection import cross_val_predict

    return cross_val_predict(model(), X, y, cv=_kfold())


def _r2(y, p) -> float:
    return float(1.0 - np.mean((y - p) ** 2) / np.var(y))


def fit_module(X: np.ndarray, Z: np.ndarray, y: np.ndarray, model=gbm,
               spread_model=gbm) -> tuple[AdaptationModule, np.ndarray, dict]:
    """(the module fitted on all rows, (the out-of-fold log thresholds [S], the out-of-fold
    spreads [S]), the R^2 of each stage) from features X [S, F], true contexts Z [S, len(CONTEXT)] and labels y (module
    docstring, step 2); ``model`` makes the unfitted regressor of the context estimators and the
    base (default ``fits.gbm``; ``fits.ridge_gbm`` for the linear base), ``spread_model`` the
    spread's."""
    z_oof = np.stack([_oof(X, Z[:, j], model) for j in range(Z.shape[1])], axis=1)
    privileged = _oof(np.concatenate([Z, X], axis=1), y, model)
    y_oof = _oof(np.concatenate([z_oof, X], axis=1), y, model)
    direct = _oof(X, y, model)
    err_oof = _oof(X, np.abs(y - y_oof), spread_model)
    ests = [to_arrays(model().fit(X, Z[:, j])) for j in range(Z.shape[1])]
    base = to_arrays(model().fit(np.concatenate([z_oof, X], axis=1), y))
    spread = to_arrays(spread_model().fit(X, np.abs(y - y_oof)))
    r2 = {f"context_{c}": _r2(Z[:, j], z_oof[:, j]) for j, c in enumerate(CONTEXT)}
    r2.update(privileged=_r2(y, privileged), adapted=_r2(y, y_oof), direct=_r2(y, direct),
              adapted_residual_std=float(np.std(y - y_oof)),
              spread_corr=float(np.corrcoef(np.abs(y - y_oof), err_oof)[0, 1]))
    return AdaptationModule(ests, base, spread, X.shape[1]), (y_oof, np.maximum(err_oof, MIN_SPREAD)), r2


class _Lookup:
    """The out-of-fold log thresholds and spreads of the selection episodes, looked up by feature row."""

    def __init__(self, X: np.ndarray, y_oof: np.ndarray, s_oof: np.ndarray):
        self.table = {r.tobytes(): (float(v), float(w)) for r, v, w in zip(np.asarray(X, np.float64), y_oof, s_oof)}

    def log_threshold(self, X):
        return np.array([self.table[r.tobytes()][0] for r in np.asarray(X, np.float64)])

    def spread(self, X):
        return np.array([self.table[r.tobytes()][1] for r in np.asarray(X, np.float64)])


def select(task: str, probe: float, X: np.ndarray, oof: tuple, indices, progress: bool = False) -> dict:
    """The (margin, growth, spread) of the best selection episodes with the out-of-fold
    thresholds and spreads (module docstring, step 3): first (margin, growth) on ``MARGINS`` x
    ``GROWTHS`` without the spread term, then (margin, spread) on ``MARGINS`` x ``SPREADS`` at
    that growth. {"margin", "growth", "spread", "success", "heat", "grid", "grid_success",
    "grid_heat"}."""
    dec = ObservationDecoder.for_task(task)
    look = _Lookup(X, *oof)
    env = _vector_env(task, min(ROWS, len(indices)))
    entries = [("train", int(i)) for i in indices]
    grid, succ, heat = [], [], []

    def run(points):
        for m, g, k in points:
            rec = run_episodes(AdaptivePolicy(dec, probe=probe, margin=m, growth=g, spread=k, module=look), env, entries)
            grid.append((m, g, k))
            succ.append([r["success"] for r in rec])
            heat.append([r["heat"] for r in rec])
        s, h = np.array(succ, dtype=np.float64).T, np.array(heat).T
        return s, h, select_best(np.arange(len(grid)), s, h)

    _, _, j = run([(m, g, 0.0) for g in GROWTHS for m in MARGINS])
    s, h, j = run([(m, grid[j][1], k) for k in SPREADS for m in MARGINS])
    env.close()
    m, g, k = grid[j]
    if progress:
        print(f"  probe {probe:g}: margin {m:g}, growth {g:g}, spread {k:g}: success {s[:, j].mean():.4f}, "
              f"heat {1e3 * h[:, j].mean():.4f}e-3", flush=True)
    return {"margin": m, "growth": g, "spread": k, "success": float(s[:, j].mean()), "heat": float(h[:, j].mean()),
            "grid": [list(p) for p in grid], "grid_success": s.mean(0).tolist(), "grid_heat": h.mean(0).tolist()}


#: The regressors of the context estimators and the base: gradient boosting (spec ``adapt``), or
#: a ridge regression plus gradient boosting of its residual (spec ``adapt-linear``: its affine
#: part extrapolates beyond the training box, where trees stay constant).
BASES = {"trees": gbm, "linear": ridge_gbm}
#: The probes of the linear base's fit: the one the trees' fit chose (its R^2 does not depend on
#: the probe's size, and each probe's selection costs ~6 minutes).
LINEAR_PROBES = (1e-5,)


def fit_adaptive(task: str, probes=None, n_tune: int = N_TUNE, use_cache: bool = True,
                 progress: bool = False, workers=None, base: str = "trees") -> Search:
    """The adaptive agent (module docstring). ``base``: a key of ``BASES``; ``probes`` default
    ``PROBES`` (trees) or ``LINEAR_PROBES`` (linear). ``best``: the policy spec {"policy":
    "adapt" or "adapt-linear", "path", "probe", "margin", "growth", "digest"}; ``extra``: per
    probe, the R^2 of every stage and the selection; the chosen probe; the seconds of each step."""
    if base not in BASES:
        raise ValueError(f"base must be one of {sorted(BASES)}, got {base!r}")
    if probes is None:
        probes = PROBES if base == "trees" else LINEAR_PROBES
    c, spec = components(task), task_spec(task)
    if c.observer.mode != "full" or not spec.varies or spec.kwargs.get("start") != "settled":
        raise ValueError(f"the adaptive agent reads the probe's response of a chain at rest: {task} is not a "
                         "randomised v1 task of the full view")
    if spec.env_task != "unjam":
        raise ValueError(f"the adaptive agent's label is the unjamming swing: {task} is a position task")
    bank = banks_of(task)["train"]
    idx = list(range(len(bank)))
    tune = idx[:n_tune]
    key = cache_key("adapt", spec.env_id, spec.kwargs, bank.fingerprint(idx), tuple(probes), BISECT, MARGINS,
                    GROWTHS, SPREADS, n_tune, _sklearn_version(), *(() if base == "trees" else (base,)))
    path, rec_path, cached = cached_fit("adapt", key, AdaptationModule.load, use_cache)
    if cached is not None:
        return cached
    t0 = time.perf_counter()
    dec = ObservationDecoder.for_task(task)
    per, fitted = {}, {}
    for p in probes:
        t = time.perf_counter()
        data = cached_probe_data(task, idx, p, use_cache, progress)
        t_data = time.perf_counter() - t
        X, log_scale = features(dec, data["o0"], data["o1"], p)
        Z = data["context"][:, [list(INFO_KEYS).index(k) for k in CONTEXT]]
        y = np.log(data["two_amp"]) - log_scale
        t = time.perf_counter()
        module, (y_oof, s_oof), r2 = fit_module(X, Z, y, BASES[base])
        t_fit = time.perf_counter() - t
        t = time.perf_counter()
        sel = select(task, p, X[:n_tune], (y_oof[:n_tune], s_oof[:n_tune]), tune, progress)
        per[p] = {"r2": r2, "selection": sel, "label_heat": float(np.mean(data["heat"][:n_tune])),
                  "seconds": {"data": t_data, "fit": t_fit, "selection": time.perf_counter() - t}}
        fitted[p] = module
    params = list(probes)
    j = select_best(params, np.array([[per[p]["selection"]["success"] for p in params]]),
                    np.array([[per[p]["selection"]["heat"] for p in params]]))
    p = params[j]
    fitted[p].save(path)
    sel = per[p]["selection"]
    best = {"policy": "adapt" if base == "trees" else f"adapt-{base}", "path": str(path), "probe": p, "margin": sel["margin"], "growth": sel["growth"],
            "spread": sel["spread"], "digest": file_digest(path)}
    search = Search(best["policy"], task, "train", len(tune), params, [per[q]["selection"]["success"] for q in params],
                    [per[q]["selection"]["heat"] for q in params], best, sel["success"], sel["heat"],
                    time.perf_counter() - t0, {"probe": p, "per_probe": {f"{q:g}": per[q] for q in params},
                                               "n_fit": len(idx), "base": base})
    save_fit_record(rec_path, search)
    return search


def _sklearn_version() -> str:
    import sklearn

    return sklearn.__version__


#: The arrays of a cached ``probe_data`` file, their dtypes and their second dimension (None: 1-d).
DATA_FIELDS = {"o0": (np.float32, "dim"), "o1": (np.float32, "dim"), "context": (np.float64, len(INFO_KEYS)),
               "two_amp": (np.float64, None), "heat": (np.float64, None)}


def cached_probe_data(task: str, indices, probe: float, use_cache: bool = True, progress: bool = False) -> dict:
    """``probe_data``, cached in ``cache_dir()/adapt/`` by (env id, kwargs, entries, probe,
    bisection): read with ``allow_pickle=False`` and every array's dtype and shape checked; a file
    that is not right is recomputed with a warning."""
    import io
    import warnings

    from .rollouts import AgentCacheWarning

    spec, idx = task_spec(task), [int(i) for i in indices]
    bank = banks_of(task)["train"]
    d = cache_dir() / "adapt"
    d.mkdir(exist_ok=True)
    path = d / f"data-{cache_key('adapt-data', spec.env_id, spec.kwargs, bank.fingerprint(idx), probe, BISECT)}.npz"
    dim = components(task).observer.dim
    if use_cache and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            if set(data) != set(DATA_FIELDS):
                raise ValueError("arrays")
            for k, (dt, w) in DATA_FIELDS.items():
                want = (len(idx),) if w is None else (len(idx), dim if w == "dim" else w)
                if data[k].dtype != np.dtype(dt) or data[k].shape != want or not np.all(np.isfinite(data[k])):
                    raise ValueError(k)
            return data
        except (OSError, ValueError, EOFError) as e:
            warnings.warn(f"{path}: not a probe data file of these entries ({e}); recomputed", AgentCacheWarning,
                          stacklevel=2)
    data = probe_data(task, idx, probe, progress)
    data = {k: np.asarray(data[k], dtype=DATA_FIELDS[k][0]) for k in DATA_FIELDS}
    buf = io.BytesIO()
    np.savez(buf, **data)
    write_file(path, buf.getvalue())
    return data


#: Train entries of the data curve's fits.
CURVE_SIZES = (256, 512, 1024, 2048, 4096)


def data_curve(task: str, search: Search, sizes=CURVE_SIZES, use_cache: bool = True, progress: bool = False) -> dict:
    """The adaptive agent's learning curve over its data: for each size n of ``sizes``, the
    module fitted on the first n train entries (the chosen probe, margin, growth and spread of
    ``search``), its out-of-fold R^2 and residual std, and the selection entries' episodes with
    thresholds it has not seen (out of fold for the first n, its predictions for the others):
    {"probe", "rows": [{"n", "adapted_r2", "residual_std", "success", "heat"}]}."""
    b = search.best
    idx = list(range(len(banks_of(task)["train"])))
    data = cached_probe_data(task, idx, b["probe"], use_cache, progress)
    dec = ObservationDecoder.for_task(task)
    X, log_scale = features(dec, data["o0"], data["o1"], b["probe"])
    Z = data["context"][:, [list(INFO_KEYS).index(k) for k in CONTEXT]]
    y = np.log(data["two_amp"]) - log_scale
    n_tune = int(search.n_states)
    env = _vector_env(task, min(ROWS, n_tune))
    rows = []
    for n in sizes:
        if n > len(idx):
            continue
        module, (y_oof, s_oof), r2 = fit_module(X[:n], Z[:n], y[:n], BASES[search.extra.get("base", "trees")])
        yt, st = module.log_threshold(X[:n_tune]), module.spread(X[:n_tune])
        k = min(n, n_tune)
        yt[:k], st[:k] = y_oof[:k], s_oof[:k]
        pol = AdaptivePolicy(dec, probe=b["probe"], margin=b["margin"], growth=b["growth"], spread=b["spread"],
                             module=_Lookup(X[:n_tune], yt, st))
        rec = run_episodes(pol, env, [("train", i) for i in range(n_tune)])
        rows.append({"n": n, "adapted_r2": r2["adapted"], "residual_std": r2["adapted_residual_std"],
                     "success": float(np.mean([r["success"] for r in rec])),
                     "heat": float(np.mean([r["heat"] for r in rec]))})
        if progress:
            print(f"  curve: n = {n}: R² {r2['adapted']:.3f}, heat {1e3 * rows[-1]['heat']:.4f}e-3", flush=True)
    env.close()
    return {"task": task, "probe": b["probe"], "n_tune": n_tune, "rows": rows}


def curve_markdown(curve: dict) -> str:
    lines = ["| train entries | out-of-fold R² | residual std (log) | success | mean heat ×10⁻³ |",
             "|---:|---:|---:|---:|---:|"]
    for r in curve["rows"]:
        lines.append(f"| {r['n']} | {r['adapted_r2']:.3f} | {r['residual_std']:.4f} | {100 * r['success']:.2f} % | "
                     f"{1e3 * r['heat']:.3f} |")
    return "\n".join(lines) + (f"\n\nThe first {curve['n_tune']} train entries' episodes (probe 2A = "
                               f"{curve['probe']:g}); thresholds out of fold or from entries the fit has not seen.\n")


def commit(task: str, out, force: bool = False, base: str = "trees") -> Path:
    """Copy the fitted module (``fit_adaptive``, cached) to ``out/module.npz`` with
    ``out/run.json`` (its spec, the fit's record, versions: ``outputs.commit_module``); refuses to
    replace them unless ``force``."""
    gb = "sklearn HistGradientBoostingRegressor(max_iter=300, learning_rate=0.05, random_state=0)"
    reg = (f"{gb}, saved as arrays (trees.TreeEnsemble)" if base == "trees" else
           f"context estimators and base: a ridge regression (StandardScaler, RidgeCV over fits.RIDGE_ALPHAS) plus "
           f"{gb} on its residual, saved as arrays (trees.LinearTrees); spread: {gb} (trees.TreeEnsemble)")
    run = {"agent": "adaptive, RMA (agents/adaptive.py, agents/adapt_fit.py)", "task": task,
           "env_id": task_spec(task).env_id,
           "command": f"slider-chain fit-adapt --task {task}" + ("" if base == "trees" else f" --base {base}"),
           "spec": None, "regressor": reg,
           "seed": "none: the fit has no random part (KFold(5, shuffle, random_state=0) for the out-of-fold stages)"}
    return commit_module(out, lambda: fit_adaptive(task, base=base), run, force)


def main(argv=None) -> int:
    return commit_main(argv, "python -m slider_chain_agents.adapt_fit", "adaptive module", "random_unjam_v1", commit,
                       (("--base", {"choices": sorted(BASES), "default": "trees",
                                    "help": "the fit's base (fit-adapt --base)"}),))


if __name__ == "__main__":
    raise SystemExit(main())
