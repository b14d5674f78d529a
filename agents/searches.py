"""The searches that tune the baselines, on the first ``n_train`` / ``n_rules`` entries of the
train bank (``GRIDS`` by kind of context and env task).

``best_fixed`` (2A on ``fixed``, refined by ``fixed_refine`` over +-1 step around the best when
set), ``tune_oracle`` (c on ``oracle``, extended by ``oracle_below`` when the best is its
lowest), ``tune_rule`` (the specs of a rule: eq11 safety; tension gain x safety; probe first
swing x safety x growth; start-theta k x safety; ladder first x growth), and
``per_state_bound`` (each state's best fixed amplitude on ``per_state``, x the state's 2A* when
``per_state_relative``, refined by ``per_state_refine`` around its best: a bound, as it has seen
every amplitude's outcome). Every selection (``select_best``): the highest success rate (within
a tolerance), then the lowest mean heat over all episodes (a failure counted with the heat spent
until its end), then the smaller parameter (a rule spec's index).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Sequence

import numpy as np

from . import components, task_spec
from .outputs import write_file
from .policy import ObservationDecoder, file_digest
from .rollouts import banks_of, cache_dir, state_results
from .rules import PROBE_GROWTH, reference_dead_swing


@dataclass(frozen=True)
class SearchGrids:
    """The grids of a kind of context and env task (module docstring)."""

    n_train: int | None           # first train entries of best_fixed / tune_oracle (None: all)
    n_rules: int | None           # ... of tune_rule
    fixed: tuple
    fixed_refine: float | None
    per_state: tuple
    per_state_relative: bool
    per_state_refine: float | None
    eq11: tuple
    oracle: tuple
    oracle_below: tuple
    probe_first: tuple
    probe_safety: tuple = (0.6, 0.8, 1.0, 1.2, 1.4, 1.7, 2.0)
    probe_growth: tuple = (PROBE_GROWTH,)
    theta_k: tuple = (0.98, 1.0, 1.02)
    theta_safety: tuple = (0.6, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.6, 1.8, 2.0)
    tension_gain: tuple = (0.0, 0.5, 1.0)
    tension_safety: tuple = tuple(round(0.80 + 0.04 * i, 3) for i in range(16))
    planner: dict = field(default_factory=dict)   # SimulatorPlanner's search (default: dense grids)
    n_supervised: int = 2048      # first train entries of fit_supervised
    margin: tuple = tuple(round(-0.10 + 0.01 * i, 3) for i in range(51))   # log margins of fit_supervised
    ladder_first: tuple = ()      # 2A of the ladder's first half-cycle (empty: the fixed grid's)
    ladder_growth: tuple = (1.0, 1.05, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0)


def _steps(lo: float, step: float, n: int, digits: int = 7) -> tuple:
    return tuple(round(lo + step * i, digits) for i in range(n))


_POINT_FIXED = _steps(0.0072, 2e-5, 371)                        # 0.0072-0.0146
_ORACLE = {"unjam": _steps(1.10, 0.005, 121, 4), "position": _steps(1.04, 0.005, 153, 4)}
_PROBE_FIRST = {"unjam": _steps(0.0060, 0.001, 9, 5), "position": _steps(0.0040, 0.00075, 9, 5)}
GRIDS = {
    ("point", t): SearchGrids(None, None, _POINT_FIXED, None, _POINT_FIXED, False, None,
                              _steps(0.70, 0.01, 71, 3), _ORACLE[t], (), _PROBE_FIRST[t])
    for t in ("unjam", "position")
}
GRIDS[("box", "unjam")] = SearchGrids(512, 256, _steps(0.0100, 1e-4, 101), 1e-5, _steps(1.10, 0.01, 61, 4), True,
                                      0.0005, _steps(0.70, 0.02, 51, 3), _ORACLE["unjam"], (),
                                      _PROBE_FIRST["unjam"])
GRIDS[("box", "position")] = SearchGrids(512, 256, _steps(0.0040, 1.5e-4, 121), 1e-5, _steps(1.04, 0.01, 77, 4),
                                         True, 0.0005, _steps(0.70, 0.02, 51, 3), _ORACLE["position"],
                                         _steps(0.98, 0.005, 12, 4), _PROBE_FIRST["position"])
# the probing rule from a settled position start: near the onset the chain moves in bursts of up
# to ~7 distance units from swings 1 % apart, so it creeps up in small steps from a small first
# swing and aims short (a first search on 0.002-0.004 x 0.2-1.0 x growth 1.01-1.15 peaked at its
# small-growth, small-safety, large-first-swing edges: growth 1.04 / 1.08 / 1.15 landed at most
# 80 / 70 / 59 % of the tuning states, safety 0.8 / 1.0 77 / 71 %; this grid extends those edges)
_SETTLED_PROBE = {"probe_first": _steps(0.0025, 0.0005, 6, 5), "probe_safety": (0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6),
                  "probe_growth": (1.005, 1.01, 1.02, 1.04)}
for _t in ("unjam", "position"):
    # the v0 randomised tables' planner bisected the reaching swing; the settled starts' searches
    # are dense (the grids above cover their amplitudes: one swing from theta = 0 unjams at 2A =
    # 1.1-1.6 x 2A*)
    GRIDS[("box", _t)] = replace(GRIDS[("box", _t)], planner={"scan": 12, "fine": 0, "bisect": 12})
    GRIDS[("box-settled", _t)] = replace(GRIDS[("box", _t)], planner={},
                                         ladder_first=_steps(0.0110, 5e-4, 15) if _t == "unjam" else _steps(0.004, 1e-3, 13),
                                         # position episodes cost ~3x unjam's: the supervised fit on 1024 entries
                                         # and the oracle's multiple on a grid of step 0.02 (v0: 0.005),
                                         # extended down to 0.84 when its best is 1.04
                                         n_supervised=2048 if _t == "unjam" else 1024,
                                         **({} if _t == "unjam" else {"oracle": _steps(1.04, 0.02, 39, 4),
                                                                      "oracle_below": _steps(0.84, 0.02, 10, 4),
                                                                      **_SETTLED_PROBE}))


def grids_of(task: str) -> SearchGrids:
    s = task_spec(task)
    kind = "point" if not s.varies else "box-settled" if s.kwargs.get("start") == "settled" else "box"
    return GRIDS[(kind, s.env_task)]


# ---------------------------------------------------------------------------------- searches
def select_best(params: Sequence[float], success, heat, success_tol: float = 0.0) -> int:
    """Index of the best parameter: highest success rate (within ``success_tol``), then lowest
    mean heat, then the smaller parameter. ``success``, ``heat``: [S, G] or [G] (averaged)."""
    p = np.asarray(params, dtype=np.float64)
    s = np.asarray(success, dtype=np.float64)
    h = np.asarray(heat, dtype=np.float64)
    rate = s.mean(axis=0) if s.ndim == 2 else s
    mh = h.mean(axis=0) if h.ndim == 2 else h
    if rate.shape != p.shape or mh.shape != p.shape:
        raise ValueError(f"shapes disagree: params {p.shape}, success {s.shape}, heat {h.shape}")
    cand = np.flatnonzero(rate >= rate.max() - success_tol - 1e-12)
    return int(cand[np.lexsort((p[cand], mh[cand]))[0]])


@dataclass
class Search:
    """A search's result: the grid (amplitudes, multiples of 2A* or rule specs), the success rate
    and mean heat of each value on the tuning states, and the selected value."""

    what: str
    task: str
    bank: str
    n_states: int
    grid: list
    success_rate: list
    mean_heat: list
    best: object
    best_success_rate: float
    best_mean_heat: float
    wall_s: float
    extra: dict = field(default_factory=dict)

    def to_dict(self):
        return asdict(self)


def cached_fit(sub: str, key: str, load, use_cache: bool = True) -> tuple:
    """(module file, record file, the record's ``Search`` or None) of a fitted module cached in
    ``cache_dir()/sub/`` under ``key``: the ``Search`` when ``use_cache``, both files are there,
    the record names the module file's digest and ``load(path)`` accepts the file; else None (fit
    again, then ``save_fit_record``)."""
    d = cache_dir() / sub
    d.mkdir(exist_ok=True)
    path, rec_path = d / f"{key}.npz", d / f"{key}.json"
    if use_cache and path.is_file() and rec_path.is_file():
        try:  # a record naming the file's digest, and a file that is a module: reused
            rec = json.loads(rec_path.read_text())
            if rec.get("digest") == file_digest(path):
                load(path)
                return path, rec_path, Search(**rec["search"])
        except (ValueError, TypeError, KeyError):
            pass
    return path, rec_path, None


def save_fit_record(rec_path, search: "Search") -> None:
    """The record ``cached_fit`` reads back: the module file's digest (``search.best``'s) and the search."""
    write_file(rec_path, json.dumps({"digest": search.best["digest"], "search": search.to_dict()}, indent=1).encode())


def bank_physics(task: str, bank: str, indices) -> tuple[list, np.ndarray, np.ndarray]:
    """(indices, 2A* [S], eq.-11 slope [S]) of bank entries' contexts (None: all entries)."""
    b = banks_of(task)[bank]
    idx = list(range(len(b))) if indices is None else [int(i) for i in indices]
    N = components(task).space.n_sliders
    ps = [b.context_of(i).params(N) for i in idx]
    return idx, np.array([p.two_amp_critical for p in ps]), np.array([p.eq11_slope for p in ps])


def train_indices(task: str, n: int | None) -> list:
    return list(range(len(banks_of(task)["train"]) if n is None else int(n)))


def amplitude_table(task: str, bank: str, indices: Sequence[int], amps, workers=None, use_cache: bool = True,
                    progress: bool = False, label: str = "fixed-amplitude table", base: dict | None = None) -> dict:
    """success, heat, steps [S, G] of fixed-amplitude episodes: state ``indices[s]`` with
    2A = ``amps[s, g]`` every half-cycle (``base``: the spec {**base, "two_amp": 2A} of another
    policy of one amplitude instead of {"policy": "fixed", ...}, e.g. a probe first)."""
    idx = [int(i) for i in indices]
    amps = np.asarray(amps, dtype=np.float64)
    if amps.shape[0] != len(idx):
        raise ValueError(f"amps must have one row per state ({len(idx)}), got shape {amps.shape}")
    base = {"policy": "fixed"} if base is None else dict(base)
    reqs = [(bank, i, [{**base, "two_amp": a} for a in row], {}) for i, row in zip(idx, amps.tolist())]
    recs = state_results("outcomes", task, reqs, workers, use_cache, progress,
                         f"{label}: {amps.shape[1]} amplitudes x {len(idx)} states ({task}, {bank})")
    return {"indices": np.array(idx), "amps": amps, **{k: np.array([r[k] for r in recs]).reshape(amps.shape)
                                                       for k in ("success", "heat", "steps")}}


def _merge(tabs: list[dict], grid: np.ndarray) -> tuple:
    """Tables side by side, columns sorted by ``grid`` (first of equal values kept)."""
    succ = np.concatenate([t["success"] for t in tabs], axis=1)
    heat = np.concatenate([t["heat"] for t in tabs], axis=1)
    order = np.argsort(grid, kind="stable")
    grid, succ, heat = grid[order], succ[:, order], heat[:, order]
    grid, first = np.unique(grid, return_index=True)
    return grid, succ[:, first], heat[:, first]


def _search(what, task, idx, grid, succ, heat, j, t0, extra=None) -> Search:
    return Search(what, task, "train", len(idx), list(grid), succ.mean(0).tolist(), heat.mean(0).tolist(), grid[j],
                  float(succ[:, j].mean()), float(heat[:, j].mean()), time.perf_counter() - t0, extra or {})


def best_fixed(task: str, success_tol: float = 0.0, workers=None, use_cache: bool = True,
               progress: bool = False) -> Search:
    """The best fixed 2A on the first ``n_train`` train entries (``grids_of(task).fixed``, refined
    over +-1 step around the best by ``fixed_refine`` when set), by ``select_best`` with
    ``success_tol``."""
    g, t0 = grids_of(task), time.perf_counter()
    idx = train_indices(task, g.n_train)
    grid = np.array(g.fixed)
    tab = amplitude_table(task, "train", idx, np.tile(grid, (len(idx), 1)), workers, use_cache, progress,
                          "best-fixed search")
    succ, heat = tab["success"], tab["heat"]
    if g.fixed_refine:
        j, step = select_best(grid, succ, heat, success_tol), grid[1] - grid[0]
        fine = np.round(np.arange(grid[j] - step, grid[j] + step + 1e-12, g.fixed_refine), 7)
        fine = fine[(fine > 0) & (fine <= grid[-1] + step)]
        tab2 = amplitude_table(task, "train", idx, np.tile(fine, (len(idx), 1)), workers, use_cache, progress,
                               "best-fixed refinement")
        grid, succ, heat = _merge([tab, tab2], np.concatenate([grid, fine]))
    j = select_best(grid, succ, heat, success_tol)
    return _search("best-fixed", task, idx, grid.tolist(), succ, heat, j, t0, {"success_tol": success_tol})


def tune_oracle(task: str, success_tol: float = 0.0, workers=None, use_cache: bool = True,
                progress: bool = False) -> Search:
    """c of ``ContextOracle`` (2A = c x 2A* of each context) on the first ``n_train`` train
    entries: ``oracle`` grid, extended by ``oracle_below`` when the best c is its lowest."""
    g, t0 = grids_of(task), time.perf_counter()
    idx, tac, _ = bank_physics(task, "train", train_indices(task, g.n_train))
    rel = np.array(g.oracle)
    tab = amplitude_table(task, "train", idx, tac[:, None] * rel[None, :], workers, use_cache, progress,
                          "oracle search")
    succ, heat = tab["success"], tab["heat"]
    j = select_best(rel, succ, heat, success_tol)
    below = np.array([c for c in g.oracle_below if c < rel[0]])
    if j == 0 and len(below):
        low = amplitude_table(task, "train", idx, tac[:, None] * below[None, :], workers, use_cache, progress,
                              "oracle search below")
        rel = np.concatenate([below, rel])
        succ, heat = np.concatenate([low["success"], succ], axis=1), np.concatenate([low["heat"], heat], axis=1)
        j = select_best(rel, succ, heat, success_tol)
    return _search("oracle", task, idx, rel.tolist(), succ, heat, j, t0, {"success_tol": success_tol})


def per_state_choice(tab: dict) -> dict:
    """For each state (row of a table with "amps" [S, G] or "grid" [G]) its best amplitude
    (``select_best`` on its row alone), with the success, heat and half-cycles there."""
    succ, heat, steps = tab["success"], tab["heat"], tab["steps"]
    amps = np.broadcast_to(np.asarray(tab["amps"] if "amps" in tab else tab["grid"], dtype=np.float64), succ.shape)
    out = {"indices": [int(i) for i in tab["indices"]], "two_amp": [], "success": [], "heat": [], "steps": []}
    for k in range(succ.shape[0]):
        o = np.argsort(amps[k], kind="stable")
        j = o[select_best(amps[k][o], succ[k][o], heat[k][o])]
        out["two_amp"].append(float(amps[k, j]))
        out["success"].append(bool(succ[k, j]))
        out["heat"].append(float(heat[k, j]))
        out["steps"].append(int(steps[k, j]))
    return out


def per_state_bound(task: str, bank: str, indices: Sequence[int], workers=None, use_cache: bool = True,
                    progress: bool = False, policy: dict | None = None) -> dict:
    """Each state's best fixed amplitude (``per_state_choice``) on ``per_state`` (x the state's
    2A* when ``per_state_relative``), refined over +-1 step around each state's best by
    ``per_state_refine`` when set (``policy``: ``amplitude_table``'s ``base``)."""
    g = grids_of(task)
    idx, tac, _ = bank_physics(task, bank, indices)
    base = np.array(g.per_state)
    amps = tac[:, None] * base[None, :] if g.per_state_relative else np.tile(base, (len(idx), 1))
    tab = amplitude_table(task, bank, idx, amps, workers, use_cache, progress, "per-state bound", policy)
    if g.per_state_refine:
        best = [select_best(base, tab["success"][k], tab["heat"][k]) for k in range(len(idx))]
        step = base[1] - base[0]
        offs = np.arange(-step, step + 1e-12, g.per_state_refine)
        fine = amplitude_table(task, bank, idx, tac[:, None] * np.array([base[b] + offs for b in best]), workers,
                               use_cache, progress, "per-state refinement", policy)
        tab = {k: np.concatenate([tab[k], fine[k]], axis=1) if k != "indices" else tab[k] for k in tab}
    return per_state_choice(tab)


def train_C(task: str, n: int | None = None) -> float:
    """Mean of slope x 2A* over the first ``n`` (default ``n_train``) train entries' contexts."""
    _, tac, slope = bank_physics(task, "train", train_indices(task, grids_of(task).n_train if n is None else n))
    return float(np.mean(tac * slope))


def rule_specs(task: str, rule: str) -> tuple[list, dict]:
    """(the specs of a rule's tuning grid, the env kwargs it needs)."""
    g, spec = grids_of(task), task_spec(task)
    if rule == "oracle":
        return [{"policy": "oracle", "c": c} for c in g.oracle], spec.context_kwargs
    if rule == "eq11":
        return [{"policy": "eq11", "safety": s} for s in g.eq11], spec.context_kwargs
    if rule == "tension":
        if spec.varies:
            raise ValueError(f"the tension heuristic needs the known physical parameters: not for {task}")
        ref = reference_dead_swing(ObservationDecoder.for_task(task))
        return [{"policy": "tension", "gain": a, "safety": s, "dead_ref": ref}
                for a in g.tension_gain for s in g.tension_safety], {}
    if rule == "ladder":
        return [{"policy": "ladder", "first": f, "growth": q} for f in (g.ladder_first or g.fixed)
                for q in g.ladder_growth], {"observation": "partial"}
    C = train_C(task)
    if rule == "probe":
        return [{"policy": "probe", "first_swing": f, "safety": s, "growth": q, "C": C}
                for f in g.probe_first for s in g.probe_safety for q in g.probe_growth], {"observation": "partial"}
    if rule == "start-theta":
        return [{"policy": "start-theta", "safety": s, "k": k, "C": C}
                for k in g.theta_k for s in g.theta_safety], {"observation": "partial"}
    raise ValueError(f"no tuning grid for rule {rule!r}")


def tune_rule(task: str, rule: str, success_tol: float = 0.0, workers=None, use_cache: bool = True,
              progress: bool = False) -> Search:
    """The spec of ``rule`` (``rule_specs``) selected on the first ``n_rules`` train entries
    (ties: the earlier spec)."""
    t0 = time.perf_counter()
    specs, env_kwargs = rule_specs(task, rule)
    idx = train_indices(task, grids_of(task).n_rules)
    recs = state_results("outcomes", task, [("train", i, specs, env_kwargs) for i in idx], workers, use_cache,
                         progress, f"tune {rule}: {len(specs)} rule specs x {len(idx)} train states ({task})")
    succ = np.array([r["success"] for r in recs])
    heat = np.array([r["heat"] for r in recs])
    j = select_best(range(len(specs)), succ, heat, success_tol)
    return _search(rule, task, idx, specs, succ, heat, j, t0, {"env_kwargs": env_kwargs})
