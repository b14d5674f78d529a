"""Evaluate policies on the randomised tasks: the held-out eval set and, beside it, the
extrapolation set, every policy on the same (context, state) pairs in the same order.

    slider-chain evaluate --task random_unjam --policy best-fixed --policy oracle --policy eq11-true \\
        --policy probe --policy start-theta --policy per-state --policy planner \\
        --policy "PPO=agents/models/random_unjam_ppo_full_s*/model.zip" --out agents/results

Sets (``--n-states``/``--n-extrap`` shorten them): entries 0-383 of the "eval" bank (held out:
other seeds, other contexts; entries 384-511 are the learning curves' monitoring set, never
reported) and all 512 of the "extrap" bank (contexts up to 25 % of each range's width outside the
training box), in order.

Policy specs (``LABEL=SPEC`` sets the label), all tuned on the first 512 training entries
(``agents.random_baselines``; cached):

* ``fixed:<2A>``; ``best-fixed`` / ``best-fixed:<tol>``: (a) the best fixed amplitude (with a
  success tolerance as v0's ``best-fixed:<tol>``);
* ``oracle`` / ``oracle:<c>``: (b) c x 2A* of the context, read from the context features
  (``context_obs=True``);
* ``eq11-true`` / ``eq11-true:<safety>``: (c) eq. 11 with the context's true 2A* and slope (same
  mechanism);
* ``probe`` / ``probe:<first_swing>:<safety>``: (d) the probing rule (partial observation);
* ``start-theta`` / ``start-theta:<k>:<safety>``: the rule that reads 2A* from the start theta
  (partial observation);
* ``per-state``: (e) the per-state bound (a bound: it has tried every amplitude on the state);
* ``planner``: (f) the simulator planner (a ceiling: it reads the simulator);
* ``PATH.zip`` (a glob pools seeds): a PPO / SAC / RecurrentPPO model with its VecNormalize
  statistics, on the env kwargs of its ``run.json`` (observation "partial" for the partial ones).

Per row and set: success rate, mean and median heat with 95 % bootstrap CIs over the states
(pooled rows average each state over seeds first), half-cycles, and the **fraction of the gap
closed** between the best fixed amplitude (0) and the context oracle (1), (H_bf - H) / (H_bf -
H_or) of the mean heats, with a paired bootstrap CI (states resampled jointly; shown when both
rows are evaluated). Episodes run in chunks of states on ``parallel_map`` (``--workers``);
every policy is rebuilt in the worker from its spec, so results do not depend on the number of
workers; every policy is deterministic, so each chunk's episodes are cached on disk (keyed by the
entries, the policy spec, a model file's bytes, the env kwargs and the solver version):
re-running a table with one more row only runs that row.

Outputs in ``--out``: ``<task>_eval.json`` (everything, every episode), ``<task>_table.md``,
``<task>_heat.png``, ``<task>_traces.png`` (one episode per policy: eval entry
``--trace-index``).
"""

from __future__ import annotations

import glob
import json
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from . import baselines as B
from . import evaluate as E
from . import random_baselines as R

#: The reported sets: bank -> number of entries from 0 (eval: 384, the rest monitors training).
DEFAULT_SETS = {"eval": 384, "extrap": 512}
SET_TITLES = {"eval": "held-out", "extrap": "extrapolation"}


# ---------------------------------------------------------------------------------- specs
def _floats(spec: str, n: int, what: str) -> list[float]:
    parts = spec.split(":")[1:]
    if len(parts) != n:
        raise ValueError(f"policy {what} needs {n} number(s) after ':', got {spec!r}")
    try:
        return [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"policy {what} needs numbers, got {spec!r}") from None


_RANDOM_SPEC_HELP = ("use fixed:<2A>, best-fixed[:<tol>], oracle[:<c>], eq11-true[:<safety>], "
                     "probe[:<first_swing>:<safety>], start-theta[:<k>:<safety>], per-state, planner or PATH.zip "
                     "(a glob pools seeds)")


def _split_label(spec: str) -> tuple[str | None, str]:
    if "=" in spec and not spec.split("=", 1)[0].startswith(("fixed:", "best-fixed:", "oracle:", "eq11-true:",
                                                             "probe:", "start-theta:")):
        label, body = spec.split("=", 1)
        return label, body
    return None, spec


def check_random_spec(spec: str, task: str, flag: str = "policy") -> None:
    """The syntax and numbers of a randomised-task policy spec, checked without tuning,
    simulating or loading anything (``ValueError`` naming ``flag`` and the spec)."""
    R.check_random_task(task)
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"{flag}: empty policy spec; {_RANDOM_SPEC_HELP}")
    label, body = _split_label(spec)
    if label is not None and not label.strip():
        raise ValueError(f"{flag} {spec!r}: empty LABEL before '='")
    head = body.split(":", 1)[0]
    n_args = {"fixed": (1,), "best-fixed": (0, 1), "oracle": (0, 1), "eq11-true": (0, 1), "probe": (0, 2),
              "start-theta": (0, 2), "per-state": (0,), "planner": (0,)}
    if body.endswith(".zip"):
        paths = glob.glob(body) if any(c in body for c in "*?[") else [body]
        if not paths or not all(Path(p).is_file() for p in paths):
            raise ValueError(f"{flag} {spec!r}: no model file matches {body!r}")
        return
    if head not in n_args:
        raise ValueError(f"{flag}: unknown policy {spec!r} for {task}: {_RANDOM_SPEC_HELP}")
    parts = body.split(":")[1:]
    if len(parts) not in n_args[head]:
        raise ValueError(f"{flag} {spec!r}: {head} takes {' or '.join(map(str, n_args[head]))} number(s) after ':'")
    for p in parts:
        try:
            x = float(p)
        except ValueError:
            raise ValueError(f"{flag} {spec!r}: {p!r} is not a number") from None
        if not (np.isfinite(x) and x >= 0):
            raise ValueError(f"{flag} {spec!r}: the numbers must be finite and >= 0, got {p!r}")
    if head == "best-fixed" and parts and not float(parts[0]) < 1.0:
        raise ValueError(f"{flag} {spec!r}: the success tolerance must be in [0, 1)")
    if head in ("oracle", "eq11-true", "probe", "start-theta") and parts and any(float(p) <= 0 for p in parts):
        raise ValueError(f"{flag} {spec!r}: the parameters must be > 0")


def parse_random_policy(spec: str, task: str, use_cache: bool = True, progress: bool = False,
                        workers: int | None = None) -> dict:
    """A spec -> {"label", "factories" (one per seed: JSON-able), "env_kwargs", "kind", "info", "spec"}."""
    check_random_spec(spec, task)
    label, spec = _split_label(spec)
    info: dict = {}
    kw: dict = {}
    kind = "baseline"
    tam = R.decoder_for(task).two_amp_max
    if spec.startswith("fixed:"):
        (ta,) = _floats(spec, 1, "fixed:<2A>")
        if not 0 <= ta <= tam:
            raise ValueError(f"fixed:<2A> needs 0 <= 2A <= {tam}, got {ta}")
        fac = [{"kind": "fixed", "two_amp": ta}]
        label = label or f"fixed 2A = {ta:g}"
    elif spec == "best-fixed" or spec.startswith("best-fixed:"):
        tol = _floats(spec, 1, "best-fixed:<tol>")[0] if ":" in spec else 0.0
        if not 0.0 <= tol < 1.0:
            raise ValueError(f"best-fixed success tolerance must be in [0, 1), got {tol}")
        res = R.best_fixed(task, tol, workers=workers, use_cache=use_cache, progress=progress)
        fac = [{"kind": "fixed", "two_amp": res.best}]
        info = {"two_amp": res.best, "search": res.to_dict()}
        label = label or (f"best fixed (2A = {res.best:.5f})" if tol == 0 else
                          f"cheapest fixed within {100 * tol:g} pts of max success (2A = {res.best:.5f})")
    elif spec == "oracle" or spec.startswith("oracle:"):
        if ":" in spec:
            (c,) = _floats(spec, 1, "oracle:<c>")
        else:
            res = R.tune_oracle(task, workers=workers, use_cache=use_cache, progress=progress)
            c, info = res.best, {"search": res.to_dict()}
        fac, kw = [{"kind": "rule", "spec": {"rule": "oracle", "c": c}}], {"context_obs": True}
        info["c"] = c
        label = label or f"context oracle ({c:g} x 2A*)"
    elif spec == "eq11-true" or spec.startswith("eq11-true:"):
        if ":" in spec:
            (sf,) = _floats(spec, 1, "eq11-true:<safety>")
            rs = {"rule": "eq11-true", "safety": sf}
        else:
            res = R.tune_eq11_true(task, workers=workers, use_cache=use_cache, progress=progress)
            rs, info = res.extra["spec"], {"search": res.to_dict()}
        fac, kw = [{"kind": "rule", "spec": rs}], {"context_obs": True}
        label = label or f"eq. 11, true parameters (safety {rs['safety']:g})"
    elif spec == "probe" or spec.startswith("probe:"):
        if ":" in spec:
            f0, sf = _floats(spec, 2, "probe:<first_swing>:<safety>")
            rs = {"rule": "probe", "first_swing": f0, "safety": sf, "growth": R.PROBE_GROWTH, "C": R.train_C(task)}
        else:
            res = R.tune_probe(task, workers=workers, use_cache=use_cache, progress=progress)
            rs, info = res.extra["spec"], {"search": res.to_dict()}
        fac, kw = [{"kind": "rule", "spec": rs}], {"observation": "partial"}
        label = label or f"probing rule (first swing {1e3 * rs['first_swing']:g}e-3, safety {rs['safety']:g})"
    elif spec == "start-theta" or spec.startswith("start-theta:"):
        if ":" in spec:
            k, sf = _floats(spec, 2, "start-theta:<k>:<safety>")
            rs = {"rule": "start-theta", "k": k, "safety": sf, "C": R.train_C(task)}
        else:
            res = R.tune_start_theta(task, workers=workers, use_cache=use_cache, progress=progress)
            rs, info = res.extra["spec"], {"search": res.to_dict()}
        fac, kw = [{"kind": "rule", "spec": rs}], {"observation": "partial"}
        label = label or f"start-theta rule (k {rs['k']:g}, safety {rs['safety']:g})"
    elif spec == "per-state":
        fac, kind = [{"kind": "per-state"}], "bound"
        label = label or "per-state best fixed (bound)"
    elif spec == "planner":
        fac, kind = [{"kind": "planner"}], "ceiling"
        label = label or "simulator planner, 1-2 swings (ceiling)"
    elif spec.endswith(".zip"):
        paths = sorted(glob.glob(spec)) if any(ch in spec for ch in "*?[") else [spec]
        if not paths:
            raise ValueError(f"no model matches {spec!r}")
        # a model trained on a subset bank file (``agents.grid.subset_bank_file``: the shipped
        # eval and extrap sets with fewer train pairs) is evaluated on the shipped file's sets,
        # which are the same entries
        kws = [{k: v for k, v in E.run_env_kwargs(p).items() if k != "bank_file"} for p in paths]
        if any(k != kws[0] for k in kws):
            raise ValueError(f"the models of {spec!r} were trained with different env kwargs")
        fac, kw, kind = [{"kind": "sb3", "path": p, "env_kwargs": kws[0]} for p in paths], kws[0], "learned"
        info = {"paths": paths, "env_kwargs": kws[0]}
        label = label or (f"{len(paths)} models {spec}" if len(paths) > 1 else paths[0])
    else:
        raise ValueError(f"unknown policy {spec!r} for {task}: use fixed:<2A>, best-fixed[:<tol>], oracle[:<c>], "
                         "eq11-true[:<safety>], probe[:<first_swing>:<safety>], start-theta[:<k>:<safety>], "
                         "per-state, planner or PATH.zip (a glob pools seeds)")
    return {"label": label, "factories": fac, "env_kwargs": kw, "kind": kind, "info": info, "spec": spec}


def build_policy(fac: dict, task: str, env, sets: dict | None = None):
    """The policy of a factory dict, for ``env`` (the planner is bound to it)."""
    k = fac["kind"]
    if k == "fixed":
        return B.FixedAmplitude(fac["two_amp"], env.unwrapped.two_amp_max)
    if k == "rule":
        return R.make_rule(fac["spec"], R.ContextObservationDecoder.from_env(env))
    if k == "per-state":
        return R.per_state_policy(task, {b: list(range(n)) for b, n in (sets or DEFAULT_SETS).items()})
    if k == "planner":
        return R.SimulatorPlanner(task).bind(env)
    if k == "sb3":
        return E.load_sb3_policy(fac["path"], task, fac.get("env_kwargs", E.run_env_kwargs(fac["path"])))
    raise ValueError(f"unknown policy factory {fac!r}")


def _episodes_key(task, bank, idx, fac, env_kwargs) -> str:
    """Cache key of a chunk's episodes: everything they depend on (the bank entries' bits, the
    policy factory, a model file's bytes, the env kwargs, the solver version via ``B._key``)."""
    import hashlib

    _, _, _, fp = R.bank_info(task, bank, idx)
    extra = ""
    if fac["kind"] == "sb3":
        h = hashlib.sha256()
        for p in (fac["path"], E.find_vecnormalize(fac["path"])):
            if p:
                h.update(Path(p).read_bytes())
        extra = h.hexdigest()
    return B._key("episodes", task, bank, fp, fac, env_kwargs, extra, "v1")


def _episodes_chunk(args) -> list[dict]:
    """Worker: the episodes of one policy factory on a chunk of one set's entries (cached on
    disk: every policy here is deterministic)."""
    task, bank, idx, fac, env_kwargs, sets, use_cache = args
    path = B.cache_dir() / f"episodes_{task}_{bank}_{_episodes_key(task, bank, idx, fac, env_kwargs)}.json"
    if use_cache and path.is_file():
        try:
            return json.loads(path.read_text())
        except ValueError:
            pass  # a damaged cache file: recompute
    env = B.make_env(task, **env_kwargs)
    pol = build_policy(fac, task, env, sets)
    eps = [asdict(e) for e in B.run_bank(pol, task, bank, idx, env=env)]
    env.close()
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(eps, default=E._json_default))
    os.replace(tmp, path)
    return eps


# ---------------------------------------------------------------------------------- statistics
def gap_closed(eps, best, oracle, n_boot: int = E.N_BOOT, seed: int = 2) -> dict:
    """(H_bf - H) / (H_bf - H_or) of mean heats with a paired bootstrap 95 % CI; undefined (NaN)
    when the oracle spends no less than the best fixed amplitude (H_bf <= H_or: no gap to close,
    as on random_position's held-out set, where both land by slow sub-critical creep)."""
    H = E._matrix(eps, "heat").mean(axis=0)
    Hb = E._matrix(best, "heat").mean(axis=0)
    Ho = E._matrix(oracle, "heat").mean(axis=0)
    den0 = Hb.mean() - Ho.mean()
    if not den0 > 0:
        return {"gap_closed": float("nan"), "gap_closed_ci": [float("nan")] * 2, "gap": float(den0)}
    idx = E._boot_idx(H.size, n_boot, seed)
    num = Hb[idx].mean(axis=1) - H[idx].mean(axis=1)
    den = Hb[idx].mean(axis=1) - Ho[idx].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        reps = num / den
    reps = reps[np.isfinite(reps)]
    return {"gap_closed": float((Hb.mean() - H.mean()) / den0),
            "gap_closed_ci": E._interval(reps) if reps.size else [float("nan")] * 2,
            "gap": float(den0)}


def _cell(s: dict, g: dict | None) -> list[str]:
    h = E._h
    seeds = ""
    if s["n_seeds"] > 1:
        seeds = " (seeds " + ", ".join(h(v) for v in s["per_seed_mean_heat"]) + ")"
    gtxt = "—"
    if g is not None and np.isfinite(g["gap_closed"]):
        gtxt = (f"{100 * g['gap_closed']:.0f} % [{100 * g['gap_closed_ci'][0]:.0f}, "
                f"{100 * g['gap_closed_ci'][1]:.0f}]")
    return [f"{100 * s['success_rate']:.1f} % [{100 * s['success_rate_ci'][0]:.1f}, {100 * s['success_rate_ci'][1]:.1f}]",
            f"{h(s['mean_heat'])} [{h(s['mean_heat_ci'][0])}, {h(s['mean_heat_ci'][1])}]{seeds}",
            f"{h(s['median_heat'])} [{h(s['median_heat_ci'][0])}, {h(s['median_heat_ci'][1])}]",
            f"{s['half_cycles']:.2f}", gtxt]


def markdown_table(task: str, rows: list[dict], sets: dict, n_boot: int) -> str:
    cols = ["success [95 % CI]", "mean heat ×10⁻³ [95 % CI]", "median heat ×10⁻³ [95 % CI]", "half-cycles",
            "gap closed [95 % CI]"]
    names = list(sets)
    head = "| policy | " + " | ".join(f"{SET_TITLES.get(b, b)}: {c}" for b in names for c in cols) + " |"
    lines = [head, "|" + "---|" * (1 + len(cols) * len(names))]
    for r in rows:
        cells = []
        for b in names:
            cells += _cell(r["summary"][b], r.get("gap", {}).get(b))
        lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
    desc = ", ".join(f"{SET_TITLES.get(b, b)} = {sets[b]} entries of the {b!r} bank" for b in names)
    lines += ["", f"Task {task!r} ({B.RANDOM_TASK_ENV_IDS[task]}): {desc}, fixed order; heat = sum of swings "
              "|Δθ| per episode (×10⁻³), failures counted with the heat spent until their episode ended; CIs: "
              f"bootstrap over states ({n_boot} resamples), pooled rows average each state over seeds; gap closed: "
              "(H_best-fixed − H) / (H_best-fixed − H_oracle) of the mean heats (0 = best fixed, 1 = context oracle); "
              "— where the oracle spends no less than the best fixed amplitude (no gap)."]
    return "\n".join(lines)


def plot_traces(task: str, rows: list[dict], index: int, path: str, target: float, delta: float) -> None:
    """One episode (eval entry ``index``, first seed) per policy: 2A per half-cycle and x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, r in enumerate(rows):
        e = r["episodes"]["eval"][0][index]
        t = np.arange(1, len(e["two_amp"]) + 1)[:12]
        a1.step(t, np.array(e["two_amp"][:12]) * 1e3, where="mid", marker="o", ms=3, color=f"C{i % 10}",
                label=f"{r['label']} ({1e3 * e['heat']:.2f}e-3)")
        a2.plot(np.r_[0, t], np.r_[0.0, e["x"][:12]], marker="o", ms=3, color=f"C{i % 10}")
    if B.env_task(task) == "position":
        a2.axhspan(target - delta, target + delta, color="0.85", label="window")
    else:
        a2.axhline(target, color="0.5", ls="--", label="D")
    a1.set_ylabel("2A of the half-cycle (×10⁻³)")
    a2.set_ylabel("centre-of-mass displacement x")
    a2.set_xlabel("half-cycle")
    a1.set_title(f"{task}: eval entry {index}, one episode per policy (first 12 half-cycles; heat in the legend)")
    a1.legend(fontsize=6)
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_heat(task: str, rows: list[dict], sets: dict, path: str) -> None:
    """Mean heat per policy and set with its CI (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(7.0, 1.1 * len(rows)), 4.5))
    w = 0.8 / max(len(sets), 1)
    for j, b in enumerate(sets):
        for i, r in enumerate(rows):
            s = r["summary"][b]
            y = 1e3 * s["mean_heat"]
            ax.errorbar(i + (j - (len(sets) - 1) / 2) * w, y,
                        yerr=[[y - 1e3 * s["mean_heat_ci"][0]], [1e3 * s["mean_heat_ci"][1] - y]], fmt="o",
                        color=f"C{j}", capsize=3, label=SET_TITLES.get(b, b) if i == 0 else None)
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([r["label"] for r in rows], rotation=25, ha="right", fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("mean heat per episode (×10⁻³) [95 % CI]")
    ax.set_title(f"{task}: mean heat per policy")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------- evaluate
def evaluate_random(task: str, specs: list[str], out: str | None = "agents/results", sets: dict | None = None,
                    trace_index: int = 0, use_cache: bool = True, progress: bool = False, plots: bool = True,
                    n_boot: int = E.N_BOOT, workers: int | None = None) -> dict:
    """Every policy of ``specs`` on every set of ``sets`` ({bank: number of entries from 0})."""
    from slider_env.sweep.parallel import parallel_map

    R.check_random_task(task)
    if not specs:
        raise ValueError("give at least one policy")
    for spec in specs:  # every spec checked before the first one is tuned or run
        check_random_spec(spec, task)
    sets = dict(DEFAULT_SETS if sets is None else sets)
    env = B.make_env(task)
    for b, n in sets.items():
        if b not in env.unwrapped.banks:
            raise ValueError(f"unknown set {b!r}: the env's banks are {sorted(env.unwrapped.banks)}")
        if not (isinstance(n, int) and 1 <= n <= len(env.unwrapped.banks[b])):
            raise ValueError(f"the number of {b!r} entries must be in 1..{len(env.unwrapped.banks[b])}, got {n!r}")
    if not (0 <= trace_index < sets.get("eval", min(sets.values()))):
        raise ValueError(f"trace_index must index an evaluated eval entry, got {trace_index}")
    dec = R.decoder_for(task)
    env.close()
    w = R.agent_workers(workers)
    t0 = time.perf_counter()
    rows = [parse_random_policy(s, task, use_cache, progress, workers) for s in specs]
    for r in rows:
        if any(f["kind"] == "per-state" for f in r["factories"]):
            for b, n in sets.items():  # tables computed once here (parallel, cached) before the workers read them
                R.per_state_bound(task, b, range(n), workers, use_cache, progress)
    for r in rows:
        t1 = time.perf_counter()
        r["episodes"] = {}
        for b, n in sets.items():
            parts = [p for p in np.array_split(np.arange(n), max(1, min(n, 4 * w))) if len(p)]
            per_seed = []
            for fac in r["factories"]:
                items = [(task, b, [int(i) for i in p], fac, r["env_kwargs"], sets, use_cache) for p in parts]
                chunks = parallel_map(_episodes_chunk, items, workers=w, progress=progress,
                                      desc=f"{r['label'][:30]} ({b})", unit="chunk")
                per_seed.append([e for c in chunks for e in c])
            r["episodes"][b] = per_seed
        r["wall_s"] = time.perf_counter() - t1
        r["summary"] = {b: E.summarize([[B.Episode(**e) for e in eps] for eps in r["episodes"][b]], n_boot)
                        for b in sets}
    ref = next((r for r in rows if r["spec"] == "best-fixed"), None)
    orc = next((r for r in rows if r["spec"] == "oracle"), None)
    if ref is not None and orc is not None:
        for r in rows:
            r["gap"] = {b: gap_closed(*([[B.Episode(**e) for e in eps] for eps in x["episodes"][b]]
                                        for x in (r, ref, orc)), n_boot=n_boot) for b in sets}
    table = markdown_table(task, rows, sets, n_boot)
    result = {"task": task, "env_id": B.RANDOM_TASK_ENV_IDS[task], "sets": sets, "wall_s": time.perf_counter() - t0,
              "table_markdown": table,
              "rows": [{k: r.get(k) for k in ("label", "spec", "kind", "info", "env_kwargs", "factories", "summary",
                                               "gap", "wall_s", "episodes")} for r in rows]}
    if out:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        (o / f"{task}_eval.json").write_text(json.dumps(result, default=E._json_default))
        (o / f"{task}_table.md").write_text(table + "\n")
        if plots:
            plot_heat(task, rows, sets, str(o / f"{task}_heat.png"))
            plot_traces(task, rows, trace_index, str(o / f"{task}_traces.png"), dec.target_distance, dec.delta)
    return result
