"""The learned lander's fit (its policy: ``lander``): the landing windows of training chains,
the two window readers, and the margins chosen by the heat of training episodes.

    slider-chain fit-land --task random_position_v1 [--curve --out agents/results]

On the train bank only (the eval and extrap banks are never read):

1. **Data** (``window_data``), for each train entry, in chunks of ``ROWS`` entries (each chunk
   cached as it is done: an interrupted fit resumes): the views at reset and after the probe, and
   the chain's landing window [L, U) for its first swing (bisection on log 2A in [0.3, 3] x 2A*,
   ``BISECT`` halvings, capped at two_amp_max; every step one episode of the env); then, for each
   log shortfall u of ``SHORTS``, a first swing of exp(log L - u) (short of the window, as the
   first reader's misses are), the view it leaves and the window of the next swing, bisected the
   same way.
2. **Readers** (``fit_readers``): the first reader, a regressor of log L - log(N / l0) on the
   adaptation features (``adaptive.features``), and the next reader, of the next swing's log L
   - log(N / l0) on ``lander.next_features`` (the rows whose short swing left the chain in play),
   both ``fits.ridge_gbm`` (a ridge regression plus gradient boosting of its residual), fitted on
   the first ``N_FIT`` train entries; out-of-fold R^2 and residual std reported.
3. **Margins** (``select``): episodes of the policy on the train entries the readers have not
   seen (``N_FIT`` .. the end of the bank) for every (m_1, m_2) of ``MARGINS_FIRST`` x
   ``MARGINS_NEXT``; the chosen pair is the highest success among those whose mean heat is at
   most ``HEAT_BAR`` (the position goal's bar, 1.5 x the simulator planner's held-out mean heat),
   then the least heat; if none is, the least heat.
4. **DAgger** (``visited_data``), ``dagger_rounds`` rounds (default ``DAGGER_ROUNDS``): the lander of the last round (its
   readers and margins) plays the first ``N_FIT`` train entries; every state it leaves in play
   after its swings 1 .. ``DAGGER_SWINGS`` is labelled with its own next window (bisected from
   that episode's swings, the same way as step 1) and joins the next reader's data (the states
   the lander itself reaches, not only those after one short swing); the next reader is
   refitted and the margins selected again (step 3). The module is the last round's readers
   (fitted on the first ``N_FIT`` entries and their visited states only: the selection measured
   it), saved as arrays in ``cache_dir()/land/`` with its record.
5. The learning curve (``data_curve``): the readers fitted on the first n train entries (and
   the visited states of those entries), n of ``CURVE_SIZES``, at the chosen margins, on the
   same tuning entries.
"""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np

from slider_env.benchmark.rollout import run_episodes

from . import components, task_spec
from .adapt_fit import _vector_env as vector_env
from .adaptive import features
from .fits import ridge_gbm
from .lander import NEXT_ENTRIES, LanderModule, LanderPolicy, next_features
from .outputs import commit_main, commit_module, write_file
from .policy import ObservationDecoder, file_digest
from .rollouts import banks_of, cache_dir, cache_key
from .searches import Search, cached_fit, save_fit_record, select_best
from .trees import to_arrays

#: The probe (the adaptive agent's: the first half-cycle's 2A).
PROBE = 1e-5
#: Halvings of the windows' bisections.
BISECT = 16
#: Bisection range of the windows, in multiples of 2A*.
RANGE = (0.3, 3.0)
#: Log shortfalls of the first swings whose next windows are the next reader's data.
SHORTS = (0.015, 0.05)
#: Train entries the readers are fitted on (the rest of the bank tunes the margins).
N_FIT = 3072
#: Log margins of the selection (the first swing's, the later swings').
MARGINS_FIRST = (0.0, 0.01, 0.02, 0.03)
MARGINS_NEXT = (0.02, 0.04, 0.06, 0.08)
#: DAgger rounds of the next reader (default: none; one round, measured, raised success and heat
#: together and lost under the heat bar: the results page), and the swings after which the lander's
#: states are labelled.
DAGGER_ROUNDS = 0
MAX_DAGGER_ROUNDS = 3
DAGGER_SWINGS = 3
#: The heat bar of the selection: the position goal's, 1.5 x the simulator planner's held-out mean heat.
HEAT_BAR = 10.2e-3
#: The heat after which the lander plays 2A = 0 (the identifying planner's cap).
HEAT_CAP = 30e-3
#: Train entries of the learning curve's fits.
CURVE_SIZES = (256, 512, 1024, 2048, 3072)
#: Rows of the vector env of the data and selection episodes.
ROWS = 512
#: The arrays of a data chunk: dtype and second dimension ("dim": the observation's; None: 1-d).
CHUNK_FIELDS = {"o0": (np.float32, "dim"), "o1": (np.float32, "dim"), "L1": (np.float64, None),
                "U1": (np.float64, None), "s1": (np.float64, "shorts"), "o2": (np.float32, "dim x shorts"),
                "live": (np.bool_, "shorts"), "L2": (np.float64, "shorts"), "U2": (np.float64, "shorts")}


def _vector_env(task: str, rows: int):
    """The vector env of the windows' episodes: an ended row resets on its next step (a no-op
    half-cycle), so that rows that end early need not stop the others."""
    return vector_env(task, rows, "NextStep")


def _play(env, entries, amps: list) -> tuple[list, np.ndarray, np.ndarray, np.ndarray]:
    """Reset rows to ``entries`` and play the 2A of ``amps`` (one [K] array per half-cycle; an
    ended row is not played on): (views after reset and each half-cycle, x at the end, the rows
    still in play, 2A* of each row's context)."""
    K = len(entries)
    obs, info = env.reset_rows(np.arange(K), None, [{"bank": b, "index": int(i)} for b, i in entries])
    views, done, x = [obs.copy()], np.zeros(K, dtype=bool), np.zeros(K)
    tam = env.action.two_amp_max
    for a in amps:
        act = np.array([env.action_for_two_amp(min(float(t), tam)) for t in a]).reshape(K, 1)
        act[done] = -1.0
        obs, _, term, trunc, step = env.step(act)
        views.append(obs.copy())
        live = ~done
        x[live] = step["displacement"][live]
        done |= term | trunc
    return views, x, ~done, info["context"]["two_amp_critical"].copy()


def _window(env, entries, prefix: list, tac: np.ndarray, D: float, delta: float,
            span: tuple = RANGE) -> tuple[np.ndarray, np.ndarray]:
    """(log L, log U) of the next swing after ``prefix`` (module docstring, step 1), bisected on
    log 2A in [span[0], span[1]] x 2A*."""
    edges = []
    for hit in (lambda x: x >= D - delta, lambda x: x > D + delta):
        lo, hi = np.log(span[0] * tac), np.log(span[1] * tac)
        for _ in range(BISECT):
            mid = 0.5 * (lo + hi)
            ok = hit(_play(env, entries, prefix + [np.exp(mid)])[1])
            hi, lo = np.where(ok, mid, hi), np.where(ok, lo, mid)
        edges.append(hi)
    return edges[0], edges[1]


def _chunk(task: str, start: int, stop: int) -> dict:
    dec = ObservationDecoder.for_task(task)
    ent = [("train", i) for i in range(start, stop)]
    K = len(ent)
    env = _vector_env(task, K)
    pr = np.full(K, PROBE)
    v, _, _, tac = _play(env, ent, [pr])
    L1, U1 = _window(env, ent, [pr], tac, dec.target_distance, dec.delta)
    s1, o2, live, L2, U2 = [], [], [], [], []
    for u in SHORTS:
        s = np.exp(L1 - u)
        w, _, ok, _ = _play(env, ent, [pr, s])
        lo, hi = _window(env, ent, [pr, s], tac, dec.target_distance, dec.delta)
        s1.append(s), o2.append(w[2]), live.append(ok), L2.append(lo), U2.append(hi)
    env.close()
    return {"o0": v[0], "o1": v[1], "L1": L1, "U1": U1, "s1": np.stack(s1, 1), "o2": np.stack(o2, 1),
            "live": np.stack(live, 1), "L2": np.stack(L2, 1), "U2": np.stack(U2, 1)}


def _checked(z: dict, want: dict) -> dict:
    """``z`` if it holds exactly the arrays of ``want`` ({name: (dtype, shape)}), finite where not
    boolean; ``ValueError`` naming the first that is not."""
    if set(z) != set(want):
        raise ValueError(f"arrays {sorted(set(z) ^ set(want))[:4]}")
    for k, (dt, shape) in want.items():
        if z[k].dtype != np.dtype(dt) or z[k].shape != shape or (dt != np.bool_ and not np.all(np.isfinite(z[k]))):
            raise ValueError(k)
    return z


def _chunk_arrays(K: int, dim: int) -> dict:
    """{name: (dtype, shape)} of a data chunk of ``K`` entries (``CHUNK_FIELDS``)."""
    S = len(SHORTS)
    shapes = {None: (K,), "dim": (K, dim), "shorts": (K, S), "dim x shorts": (K, S, dim)}
    return {k: (dt, shapes[w]) for k, (dt, w) in CHUNK_FIELDS.items()}


def window_data(task: str, n: int, use_cache: bool = True, progress: bool = False) -> dict:
    """The data of the first ``n`` train entries (module docstring, step 1): the ``CHUNK_FIELDS``
    concatenated over chunks; each chunk cached in ``cache_dir()/land/`` by (env id, kwargs,
    entries, probe, bisection, shortfalls), read with ``allow_pickle=False`` and every array's
    dtype and shape checked (a file that is not right is recomputed with a warning)."""
    import warnings

    from .rollouts import AgentCacheWarning

    spec, bank = task_spec(task), banks_of(task)["train"]
    dim = components(task).observer.dim
    d = cache_dir() / "land"
    d.mkdir(exist_ok=True)
    parts, t0 = [], time.perf_counter()
    for s in range(0, n, ROWS):
        e = min(n, s + ROWS)
        idx = list(range(s, e))
        path = d / f"data-{cache_key('land-data', spec.env_id, spec.kwargs, bank.fingerprint(idx), PROBE, BISECT, RANGE, SHORTS)}.npz"
        z = None
        if use_cache and path.is_file():
            try:
                with np.load(path, allow_pickle=False) as f:
                    z = _checked({k: f[k] for k in f.files}, _chunk_arrays(e - s, dim))
            except (OSError, ValueError, EOFError) as err:
                warnings.warn(f"{path}: not a window data file of these entries ({err}); recomputed",
                              AgentCacheWarning, stacklevel=2)
        if z is None:
            z = {k: np.asarray(v, dtype=CHUNK_FIELDS[k][0]) for k, v in _chunk(task, s, e).items()}
            buf = io.BytesIO()
            np.savez(buf, **z)
            write_file(path, buf.getvalue())
        parts.append(z)
        if progress:
            print(f"  windows of {e}/{n} train entries ({time.perf_counter() - t0:.0f} s)", flush=True)
    return {k: np.concatenate([p[k] for p in parts]) for k in CHUNK_FIELDS}


def _visited_chunk(task: str, module: LanderModule, m1: float, m2: float, start: int, stop: int) -> dict:
    dec = ObservationDecoder.for_task(task)
    ent = [("train", i) for i in range(start, stop)]
    K = len(ent)
    env = _vector_env(task, K)
    tam = env.action.two_amp_max
    pol = LanderPolicy(dec, probe=PROBE, margin_first=m1, margin_next=m2, heat_cap=HEAT_CAP, module=module)
    obs, info = env.reset_rows(np.arange(K), None, [{"bank": b, "index": int(i)} for b, i in ent])
    tac = info["context"]["two_amp_critical"].copy()
    st, starts, live = None, np.ones(K, dtype=bool), np.ones(K, dtype=bool)
    amps, views, lives = [], [obs.copy()], []
    for _ in range(1 + DAGGER_SWINGS):
        a, st = pol.two_amps(obs, st, starts)
        starts = np.zeros(K, dtype=bool)
        a = np.minimum(a, tam)
        act = np.array([env.action_for_two_amp(float(t)) for t in a]).reshape(K, 1)
        act[~live] = -1.0
        obs, _, term, trunc, _ = env.step(act)
        live &= ~(term | trunc)
        amps.append(a), views.append(obs.copy()), lives.append(live.copy())
    env.close()
    X1, ls = features(dec, views[0], views[1], PROBE)
    out = {k: [] for k in ("entry", "X2", "L2", "U2")}
    for k in range(1, 1 + DAGGER_SWINGS):
        rows = np.flatnonzero(lives[k] & (amps[k] > 0.0))
        if rows.size == 0:
            continue
        sub = [ent[r] for r in rows]
        env = _vector_env(task, len(sub))
        lo, hi = _window(env, sub, [a[rows] for a in amps[:k + 1]], tac[rows], dec.target_distance, dec.delta)
        env.close()
        out["entry"].append(start + rows)
        out["X2"].append(next_features(dec, views[k + 1][rows], amps[k][rows], ls[rows], X1[rows, -1]))
        out["L2"].append(lo - ls[rows]), out["U2"].append(hi - ls[rows])
    dim = 2 * dec.n + 2 + len(NEXT_ENTRIES)
    return {"entry": np.concatenate(out["entry"]) if out["entry"] else np.zeros(0, np.int64),
            "X2": np.concatenate(out["X2"]) if out["X2"] else np.zeros((0, dim)),
            "L2": np.concatenate(out["L2"]) if out["L2"] else np.zeros(0),
            "U2": np.concatenate(out["U2"]) if out["U2"] else np.zeros(0)}


def visited_data(task: str, module: LanderModule, m1: float, m2: float, n: int, use_cache: bool = True,
                 progress: bool = False) -> dict:
    """The DAgger data of a lander (module docstring, step 4) on the first ``n`` train entries:
    {"entry" [V] int64, "X2" [V, next features], "L2", "U2" [V] (log edges in units of N / l0)};
    cached per chunk of ``ROWS`` entries by (the module's arrays, the margins, the entries), read
    with ``allow_pickle=False`` and checked (a file that is not right is recomputed with a warning)."""
    import hashlib
    import warnings

    from .rollouts import AgentCacheWarning

    spec, bank = task_spec(task), banks_of(task)["train"]
    h = hashlib.sha256()
    for r in (module.first, module.next):
        for k in sorted(r.a):
            h.update(k.encode() + np.ascontiguousarray(r.a[k]).tobytes())
    mod_key = h.hexdigest()
    dec = ObservationDecoder.for_task(task)
    dim = 2 * dec.n + 2 + len(NEXT_ENTRIES)
    d = cache_dir() / "land"
    d.mkdir(exist_ok=True)
    parts, t0 = [], time.perf_counter()
    for s in range(0, n, ROWS):
        e = min(n, s + ROWS)
        path = d / (f"visited-{cache_key('land-visited', spec.env_id, spec.kwargs, bank.fingerprint(list(range(s, e))), mod_key, m1, m2, PROBE, BISECT, RANGE, HEAT_CAP, DAGGER_SWINGS)}.npz")
        z = None
        if use_cache and path.is_file():
            try:
                with np.load(path, allow_pickle=False) as f:
                    z = {k: f[k] for k in f.files}
                V = z["entry"].shape[0] if "entry" in z else -1
                _checked(z, {"entry": (np.int64, (V,)), "X2": (np.float64, (V, dim)), "L2": (np.float64, (V,)),
                             "U2": (np.float64, (V,))})
                if np.any((z["entry"] < s) | (z["entry"] >= e)):
                    raise ValueError("entry out of the chunk")
            except (OSError, ValueError, EOFError, KeyError) as err:
                warnings.warn(f"{path}: not a visited-states file of these entries ({err}); recomputed",
                              AgentCacheWarning, stacklevel=2)
                z = None
        if z is None:
            z = {k: np.asarray(v) for k, v in _visited_chunk(task, module, m1, m2, s, e).items()}
            z["entry"] = z["entry"].astype(np.int64)
            b = io.BytesIO()
            np.savez(b, **z)
            write_file(path, b.getvalue())
        parts.append(z)
        if progress:
            print(f"  visited states of {e}/{n} train entries: {sum(len(p['entry']) for p in parts)} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return {k: np.concatenate([p[k] for p in parts]) for k in ("entry", "X2", "L2", "U2")}


def _oof(X, y) -> np.ndarray:
    from sklearn.model_selection import KFold, cross_val_predict

    return cross_val_predict(ridge_gbm(), X, y, cv=KFold(5, shuffle=True, random_state=0))


def reader_data(task: str, data: dict) -> tuple:
    """((X1, y1) of the first reader, (X2, y2) of the next) from ``window_data`` (module
    docstring, step 2); the next reader's rows are the short swings that left the chain in play."""
    dec = ObservationDecoder.for_task(task)
    X1, ls = features(dec, data["o0"], data["o1"], PROBE)
    y1 = data["L1"] - ls
    K, S = data["s1"].shape
    rows = np.repeat(np.arange(K), S)
    live = data["live"].reshape(-1)
    X2 = next_features(dec, data["o2"].reshape(K * S, -1), data["s1"].reshape(-1), ls[rows], X1[rows, -1])
    y2 = data["L2"].reshape(-1) - ls[rows]
    return (X1, y1), (X2[live], y2[live], rows[live])


def fit_readers(task: str, data: dict, n: int, visited: list = ()) -> tuple[LanderModule, dict]:
    """(the readers fitted on the first ``n`` entries of ``data`` and the ``visited_data`` of
    those entries, their out-of-fold R^2 and residual std)."""
    (X1, y1), (X2, y2, rows) = reader_data(task, data)
    for v in visited:
        X2, y2, rows = (np.concatenate([X2, v["X2"]]), np.concatenate([y2, v["L2"]]),
                        np.concatenate([rows, v["entry"]]))
    m2 = rows < n
    stats = {}
    for name, X, y in (("first", X1[:n], y1[:n]), ("next", X2[m2], y2[m2])):
        r = y - _oof(X, y)
        stats[name] = {"rows": len(y), "r2": float(1.0 - r.var() / y.var()), "residual_std": float(r.std())}
    first, nxt = to_arrays(ridge_gbm().fit(X1[:n], y1[:n])), to_arrays(ridge_gbm().fit(X2[m2], y2[m2]))
    return LanderModule(first, nxt, ObservationDecoder.for_task(task).n), stats


def _episodes(task: str, module: LanderModule, m1: float, m2: float, entries, env) -> tuple[np.ndarray, np.ndarray]:
    dec = ObservationDecoder.for_task(task)
    pol = LanderPolicy(dec, probe=PROBE, margin_first=m1, margin_next=m2, heat_cap=HEAT_CAP, module=module)
    rec = run_episodes(pol, env, entries)
    return np.array([r["success"] for r in rec], dtype=np.float64), np.array([r["heat"] for r in rec])


def select(task: str, module: LanderModule, entries, progress: bool = False) -> dict:
    """The margins of the best selection episodes (module docstring, step 3): {"margin_first",
    "margin_next", "success", "heat", "grid", "grid_success", "grid_heat"}."""
    env = vector_env(task, min(ROWS, len(entries)))
    grid, succ, heat = [], [], []
    for m1 in MARGINS_FIRST:
        for m2 in MARGINS_NEXT:
            s, h = _episodes(task, module, m1, m2, entries, env)
            grid.append((m1, m2)), succ.append(s.mean()), heat.append(h.mean())
            if progress:
                print(f"  margins {m1:+.3f}, {m2:+.3f}: success {s.mean():.4f}, heat {1e3 * h.mean():.3f}e-3", flush=True)
    env.close()
    succ, heat = np.array(succ), np.array(heat)
    under = heat <= HEAT_BAR
    if under.any():
        cand = np.flatnonzero(under)
        j = int(cand[select_best(np.arange(len(cand)), succ[cand], heat[cand])])
    else:
        j = int(np.argmin(heat))
    return {"margin_first": grid[j][0], "margin_next": grid[j][1], "success": float(succ[j]), "heat": float(heat[j]),
            "grid": [list(g) for g in grid], "grid_success": succ.tolist(), "grid_heat": heat.tolist()}


def _sklearn_version() -> str:
    import sklearn

    return sklearn.__version__


def _check_task(task: str) -> None:
    c, spec = components(task), task_spec(task)
    if c.observer.mode != "full" or not spec.varies or spec.kwargs.get("start") != "settled" \
            or spec.env_task != "position":
        raise ValueError(f"the lander lands a chain at rest of a randomised v1 position task of the full view, "
                         f"not {task}")


def fit_lander(task: str, use_cache: bool = True, progress: bool = False,
               dagger_rounds: int = DAGGER_ROUNDS) -> Search:
    """The lander (module docstring). ``best``: the policy spec {"policy": "land", "path", "probe",
    "margin_first", "margin_next", "heat_cap", "digest"}; ``extra``: the readers' R^2, the
    selection, each DAgger round's, the seconds of each step."""
    _check_task(task)
    if isinstance(dagger_rounds, bool) or not isinstance(dagger_rounds, int) or not 0 <= dagger_rounds <= MAX_DAGGER_ROUNDS:
        raise ValueError(f"dagger_rounds must be an integer in [0, {MAX_DAGGER_ROUNDS}], got {dagger_rounds!r}")
    spec, bank = task_spec(task), banks_of(task)["train"]
    n = len(bank)
    tune = [("train", i) for i in range(N_FIT, n)]
    key = cache_key("land", spec.env_id, spec.kwargs, bank.fingerprint(list(range(n))), PROBE, BISECT, RANGE, SHORTS,
                    N_FIT, MARGINS_FIRST, MARGINS_NEXT, HEAT_BAR, HEAT_CAP, _sklearn_version(),
                    *(() if dagger_rounds == 0 else ("dagger", dagger_rounds, DAGGER_SWINGS)))
    path, rec_path, cached = cached_fit("land", key, lambda f: LanderModule.load(f, ObservationDecoder.for_task(task).n), use_cache)
    if cached is not None:
        return cached
    t0 = time.perf_counter()
    data = window_data(task, n, use_cache, progress)
    t_data = time.perf_counter() - t0
    t = time.perf_counter()
    module, stats = fit_readers(task, data, N_FIT)
    t_fit = time.perf_counter() - t
    t = time.perf_counter()
    sel = select(task, module, tune, progress)
    t_sel = time.perf_counter() - t
    rounds, visited, t_dagger = [], [], 0.0
    for _ in range(dagger_rounds):
        rounds.append({"readers": stats, "margin_first": sel["margin_first"], "margin_next": sel["margin_next"],
                       "success": sel["success"], "heat": sel["heat"]})
        t = time.perf_counter()
        visited.append(visited_data(task, module, sel["margin_first"], sel["margin_next"], N_FIT, use_cache, progress))
        module, stats = fit_readers(task, data, N_FIT, visited)
        sel = select(task, module, tune, progress)
        t_dagger += time.perf_counter() - t
    module.save(path)
    win = data["U1"] > data["L1"]
    best = {"policy": "land", "path": str(path), "probe": PROBE, "margin_first": sel["margin_first"],
            "margin_next": sel["margin_next"], "heat_cap": HEAT_CAP, "digest": file_digest(path)}
    search = Search("land", task, "train", len(tune), sel["grid"], sel["grid_success"], sel["grid_heat"], best,
                    sel["success"], sel["heat"], time.perf_counter() - t0,
                    {"readers": stats, "n_fit": N_FIT, "window_share": float(win.mean()),
                     "window_width_median": float(np.median((data["U1"] - data["L1"])[win])),
                     "heat_bar": HEAT_BAR, "n_grid": len(sel["grid"]), "dagger_rounds": rounds,
                     "visited_states": [len(v["entry"]) for v in visited],
                     "seconds": {"data": t_data, "fit": t_fit, "selection": t_sel, "dagger": t_dagger}})
    save_fit_record(rec_path, search)
    return search


def data_curve(task: str, search: Search, sizes=CURVE_SIZES, use_cache: bool = True, progress: bool = False) -> dict:
    """The lander's learning curve over its data (module docstring, step 4): {"margins", "n_tune",
    "rows": [{"n", "first_r2", "first_residual_std", "next_r2", "next_residual_std", "success", "heat"}]}."""
    _check_task(task)
    b = search.best
    n_all = len(banks_of(task)["train"])
    data = window_data(task, n_all, use_cache, progress)
    tune = [("train", i) for i in range(N_FIT, n_all)]
    visited = []
    for r in search.extra.get("dagger_rounds", []):  # each round's states, from that round's lander
        module, _ = fit_readers(task, data, N_FIT, visited)
        visited.append(visited_data(task, module, r["margin_first"], r["margin_next"], N_FIT, use_cache, progress))
    env = vector_env(task, min(ROWS, len(tune)))
    rows = []
    for n in sizes:
        if n > N_FIT:
            continue
        module, st = fit_readers(task, data, n, visited)
        s, h = _episodes(task, module, b["margin_first"], b["margin_next"], tune, env)
        rows.append({"n": n, "first_r2": st["first"]["r2"], "first_residual_std": st["first"]["residual_std"],
                     "next_r2": st["next"]["r2"], "next_residual_std": st["next"]["residual_std"],
                     "success": float(s.mean()), "heat": float(h.mean())})
        if progress:
            print(f"  curve: n = {n}: success {s.mean():.4f}, heat {1e3 * h.mean():.3f}e-3", flush=True)
    env.close()
    return {"task": task, "margins": [b["margin_first"], b["margin_next"]], "n_tune": len(tune), "rows": rows}


def curve_markdown(curve: dict) -> str:
    lines = [("| train entries | first reader R² | its residual std (log) | next reader R² | its residual std (log) "
              "| success | mean heat ×10⁻³ |"), "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in curve["rows"]:
        lines.append(f"| {r['n']} | {r['first_r2']:.3f} | {r['first_residual_std']:.4f} | {r['next_r2']:.3f} | "
                     f"{r['next_residual_std']:.4f} | {100 * r['success']:.2f} % | {1e3 * r['heat']:.3f} |")
    m1, m2 = curve["margins"]
    return "\n".join(lines) + (f"\n\nEpisodes of the {curve['n_tune']} train entries the readers are never fitted on "
                               f"(margins {m1:+g}, {m2:+g}); R² out of fold on the fit's entries.\n")


def commit(task: str, out, force: bool = False) -> Path:
    """Copy the fitted module (``fit_lander``, cached) to ``out/module.npz`` with ``out/run.json``
    (its spec, the fit's record, versions: ``outputs.commit_module``); refuses to replace them
    unless ``force``."""
    gb = "sklearn HistGradientBoostingRegressor(max_iter=300, learning_rate=0.05, random_state=0)"
    run = {"agent": "learned lander (agents/lander.py, agents/lander_fit.py)", "task": task,
           "env_id": task_spec(task).env_id, "command": f"slider-chain fit-land --task {task}", "spec": None,
           "regressor": f"both readers: a ridge regression (StandardScaler, RidgeCV over fits.RIDGE_ALPHAS) plus {gb} "
                        "on its residual, saved as arrays (trees.LinearTrees)",
           "seed": "none: the fit has no random part (KFold(5, shuffle, random_state=0) for the out-of-fold R^2)"}
    return commit_module(out, lambda: fit_lander(task), run, force)


def main(argv=None) -> int:
    return commit_main(argv, "python -m slider_chain_agents.lander_fit", "lander module", "random_position_v1", commit)


if __name__ == "__main__":
    raise SystemExit(main())
