"""Evaluate policies on held-out bank entries: every policy on the same states in the same order.

    slider-chain evaluate --task unjam --policy best-fixed --policy eq11 --policy "PPO=runs/ppo_*/model.zip"

Sets (``default_sets``): a one-point context's whole "eval" bank; a varying context's eval
entries 0-383 (384-511 monitor training) and all "extrap" entries (contexts outside the training
box). ``n_states`` / ``n_extrap`` shorten them (``n_extrap=0``: no extrap set).

Policy specs (``LABEL=SPEC`` sets the row's label; tuned values come from ``baselines``' searches
on the train bank, cached): ``fixed:<2A>``; ``best-fixed[:<tol>]`` (with a tolerance: the cheapest
amplitude within ``tol`` of the highest success rate); ``oracle[:<c>]`` (c x 2A*);
``eq11[:<safety>]`` (alias ``eq11-true``); ``tension[:<gain>:<safety>]`` (one-point contexts);
``probe[:<first_swing>:<safety>[:<growth>]]`` (growth by default ``B.PROBE_GROWTH``) and
``start-theta[:<k>:<safety>]`` (partial observation);
``identify[:<probe>]`` (``sysid.IdentifyingPlanner``: probe, identify the context from the
tensions, plan on the simulator; full view of a randomised task; probe ``sysid.PROBE``);
``per-state`` (the per-state bound); ``planner`` (the simulator planner, a ceiling); ``PATH.zip``
(a saved model, on the env kwargs of its run.json without ``bank_file``; a glob pools seeds into
one row). Every spec is checked (``check_policy_spec``) before the first one is tuned or run.
Episodes are ``baselines.state_results`` "episode" jobs: parallel over ``workers``, cached per
state.

Per row and set: success rate, mean and median heat (sum of swings |dtheta| per episode; a
failure counts the heat spent until its end) with 95 % bootstrap CIs over the states (a pooled
row averages each state over its seeds first, and lists each seed's mean heat), half-cycles,
work and friction dissipation; **Δ** the relative difference of the mean heat to the reference
row with a paired bootstrap CI (reference: ``reference`` if given, else the ``best-fixed`` row if
any, else the first row; the footer says which); **gap closed** (H_bf - H) / (H_bf - H_oracle)
with a paired bootstrap CI when a ``best-fixed`` and an ``oracle[:<c>]`` row are both there ("—"
where the oracle spends no less than best-fixed). The markdown has one table per set.

Outputs in ``out`` (none when None): ``<task>_eval.json.gz`` (everything: every episode, the
perturbed replicas with their scalars only (what the statistics read; the per-half-cycle
``B.TRACES`` are kept for the unperturbed episodes of each set's first ``TRACE_ENTRIES``
entries); the JSON text gzip-compressed, written
atomically with a zero timestamp so the same result gives the same bytes; ``load_result``
reads it, and an uncompressed ``<task>_eval.json`` of an earlier version in ``out`` is replaced
by it), ``<task>_table.md``, ``<task>_heat.png``, ``<task>_traces.png`` (one episode per
policy: eval entry ``trace_index``).
"""

from __future__ import annotations

import glob
import gzip
import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from . import baselines as B
from . import components, task_spec
from .sysid import PROBE, ROBUST
from .train import algo_of, find_vecnormalize, run_summary

N_BOOT = 10_000
SET_TITLES = {"eval": "held-out", "extrap": "extrapolation"}
#: Numbers a policy spec takes after ':' (all, or none but for fixed): (argument, name, lower
#: bound, bound excluded).
SPECS = {
    "fixed": [("two_amp", "2A", 0.0, False)], "best-fixed": [("tol", "the success tolerance", 0.0, False)],
    "oracle": [("c", "c", 0.0, True)], "eq11": [("safety", "the safety factor", 0.0, True)],
    "tension": [("gain", "the gain", 0.0, False), ("safety", "the safety factor", 0.0, True)],
    "probe": [("first_swing", "the first swing", 0.0, True), ("safety", "the safety factor", 0.0, True),
              ("growth", "the growth", 1.0, True)],
    "start-theta": [("k", "k", 0.0, True), ("safety", "the safety factor", 0.0, True)], "per-state": [], "planner": [],
    "identify": [("probe", "the probe 2A", 0.0, True)], "probe-read": [("probe", "the probe 2A", 0.0, True)],
    "ladder": [("first", "the first 2A", 0.0, True), ("growth", "the growth", 1.0, False)], "supervised": [],
    "model": [],
}
LABELS = {"oracle": "context oracle ({c:g} x 2A*)", "eq11": "eq. 11{how} (safety {safety:g})",
          "tension": "tension heuristic (gain {gain:g}, safety {safety:g})",
          "probe": "probing rule (first swing {milli:g}e-3, safety {safety:g}{optional})",
          "start-theta": "start-theta rule (k {k:g}, safety {safety:g})",
          "ladder": "escalation ladder (first 2A {milli2:g}e-3, growth {growth:g})"}
#: Trailing numbers a spec may leave out, with their values then (a label names one only where
#: it differs): probe:<first>:<safety> swings ``B.PROBE_GROWTH`` times larger while nothing creeps.
OPTIONAL = {"probe": {"growth": B.PROBE_GROWTH}}
ALIASES = {"eq11-true": "eq11"}
_HELP = ("use fixed:<2A>, best-fixed[:<tol>], oracle[:<c>], eq11[:<safety>], tension[:<gain>:<safety>], "
         "probe[:<first_swing>:<safety>[:<growth>]], start-theta[:<k>:<safety>], ladder[:<first>:<growth>], "
         "supervised, model, identify[:<probe>], probe-read[:<probe>], per-state, planner or PATH.zip (a glob pools "
         "seeds)")


# ---------------------------------------------------------------------------------- specs
def split_spec(spec: str) -> tuple[str | None, str, list[str]]:
    """(label or None, body with its alias resolved, the strings after ':')."""
    label, body = None, spec
    if "=" in spec and not spec.split("=", 1)[0].startswith(tuple(f"{h}:" for h in (*SPECS, *ALIASES))):
        label, body = spec.split("=", 1)
    if body.endswith(".zip"):
        return label, body, []
    head, *parts = body.split(":")
    head = ALIASES.get(head, head)
    return label, ":".join([head, *parts]), parts


def check_policy_spec(spec: str, task: str | None = None, flag: str = "policy") -> None:
    """The syntax and numbers of a spec (and, given the task, whether it applies to it), checked
    without tuning, simulating or loading anything (``ValueError`` naming the flag and spec)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"{flag}: empty policy spec; {_HELP}")
    label, body, parts = split_spec(spec)
    if label is not None and not label.strip():
        raise ValueError(f"{flag} {spec!r}: empty LABEL before '='")
    if body.endswith(".zip"):
        paths = glob.glob(body) if any(c in body for c in "*?[") else [body]
        if not paths or not all(Path(p).is_file() for p in paths):
            raise ValueError(f"{flag} {spec!r}: no model file matches {body!r}")
        return
    head = body.split(":")[0]
    if head not in SPECS:
        raise ValueError(f"{flag}: unknown policy {spec!r}: {_HELP}")
    args = SPECS[head]
    n_opt = len(OPTIONAL.get(head, ()))
    if len(parts) not in ({0, len(args) - n_opt, len(args)} if head != "fixed" else {1}):
        raise ValueError(f"{flag} {spec!r}: {head} takes {len(args)} number(s) after ':'" +
                         (f" (or the first {len(args) - n_opt})" if n_opt else "") +
                         ("" if head == "fixed" else " or none"))
    for text, (_, what, low, low_open) in zip(parts, args):
        try:
            x = float(text)
        except ValueError:
            raise ValueError(f"{flag} {spec!r}: {what} must be a number, got {text!r}") from None
        if not (np.isfinite(x) and (x > low if low_open else x >= low)):
            raise ValueError(f"{flag} {spec!r}: {what} must be a finite number {'>' if low_open else '>='} "
                             f"{low:g}, got {text!r}")
    if head == "best-fixed" and parts and not float(parts[0]) < 1.0:
        raise ValueError(f"{flag} {spec!r}: the success tolerance must be in [0, 1)")
    if task is not None:
        if head == "fixed" and float(parts[0]) > components(task).action.two_amp_max:
            raise ValueError(f"{flag} {spec!r}: 2A must be <= two_amp_max = {components(task).action.two_amp_max}")
        if head == "tension" and task_spec(task).varies:
            raise ValueError(f"{flag} {spec!r}: the tension heuristic needs known physical parameters, "
                             f"not the varying context of {task}")
        if head in ("identify", "probe-read") and not (task_spec(task).varies and
                                                       components(task).observer.mode == "full"):
            raise ValueError(f"{flag} {spec!r}: {head} reads the tensions of a varying context: {task} is not "
                             "a randomised task of the full view")


def parse_policy(spec: str, task: str, use_cache: bool = True, progress: bool = False, workers=None) -> dict:
    """A spec -> {"label", "spec", "kind", "policies" (one JSON-able policy spec per seed),
    "env_kwargs", "info"}; tunes what the spec leaves open."""
    check_policy_spec(spec, task)
    label, body, parts = split_spec(spec)
    head, nums = body.split(":")[0], [float(p) for p in parts]
    ts, kw = task_spec(task), dict(workers=workers, use_cache=use_cache, progress=progress)
    kind, env_kwargs, info = "baseline", {}, {}
    if head in ("fixed", "best-fixed"):
        if head == "fixed":
            ta = nums[0]
        else:
            tol = nums[0] if nums else 0.0
            res = B.best_fixed(task, tol, **kw)
            ta = res.best
            info = {"two_amp": ta, "train_success_rate": res.best_success_rate, "train_mean_heat": res.best_mean_heat,
                    "success_tol": tol, "search": res.to_dict()}
        pols = [{"policy": "fixed", "two_amp": ta}]
        default = (f"fixed 2A = {ta:g}" if head == "fixed" else f"best fixed (2A = {ta:.5f})" if not nums[:1] or
                   nums[0] == 0 else f"cheapest fixed within {100 * nums[0]:g} pts of max success (2A = {ta:.5f})")
    elif head in LABELS:  # a rule: its spec from the numbers, or tuned
        specs, env_kwargs = B.rule_specs(task, head)
        if nums:
            p = {**specs[0], **OPTIONAL.get(head, {}), **{a[0]: x for a, x in zip(SPECS[head], nums)}}
        else:
            res = B.tune_oracle(task, **kw) if head == "oracle" else B.tune_rule(task, head, **kw)
            p, info = res.best if head != "oracle" else {**specs[0], "c": res.best}, {"search": res.to_dict()}
        pols = [p]
        default = LABELS[head].format(**p, milli=1e3 * p.get("first_swing", 0.0), milli2=1e3 * p.get("first", 0.0),
                                      how=", true parameters" if ts.varies else " feedback",
                                      optional="".join(f", {a} {p[a]:g}" for a, d in OPTIONAL.get(head, {}).items()
                                                       if p.get(a, d) != d))
    elif head == "model":
        from .model_based import fit

        res = fit(task, workers=workers, use_cache=use_cache, progress=progress)
        pols, kind, info = [res["spec"]], "learned", {"search": res["search"].to_dict(), "n_samples": res["n_samples"]}
        default = "model-based agent (learned jump model, inverted)"
    elif head == "supervised":
        res = B.fit_supervised(task, **kw)
        pols, info = [res.best], {"search": res.to_dict()}
        default = (f"supervised, reads the chain (margin {res.best['margin']:+.2f}, out-of-fold R² "
                   f"{res.extra['oof_r2']:.2f})")
    elif head == "per-state":
        pols, kind, default = [{"policy": "per-state"}], "bound", "per-state best fixed (bound)"
    elif head == "identify":
        pols = [{"policy": "identify", **B.grids_of(task).planner, "probe": nums[0] if nums else PROBE,
                 "robust": ROBUST}]
        default = f"identify the context from a probe of 2A = {1e3 * pols[0]['probe']:g}e-3, then plan"
    elif head == "probe-read":
        from .reader import PROBE as READ_PROBE
        from .reader import fit_reader

        res = fit_reader(task, nums[0] if nums else READ_PROBE, **kw)
        pols, kind, info = [res.best], "learned", {"search": res.to_dict()}
        default = (f"probe and read (a probe of 2A = {1e3 * res.best['probe']:g}e-3, then a learned swing: "
                   f"margin {res.best['margin']:+.2f}, out-of-fold R² {res.extra['oof_r2']:.2f})")
    elif head == "planner":
        pols, kind = [{"policy": "planner", **B.grids_of(task).planner}], "ceiling"
        default = "simulator planner, 1-2 swings (ceiling)"
    else:  # a model file, or a glob of them (seeds)
        paths = sorted(glob.glob(body)) if any(ch in body for ch in "*?[") else [body]
        kws = [{k: v for k, v in run_summary(p).get("env_kwargs", {}).items() if k != "bank_file"} for p in paths]
        if any(k != kws[0] for k in kws):
            raise ValueError(f"the models of {spec!r} were trained with different env kwargs")
        kind, env_kwargs, info = "learned", kws[0], {"paths": paths, "env_kwargs": kws[0]}
        pols = [{"policy": "sb3", "path": p, "env_kwargs": kws[0], "digest": hashlib.sha256(b"".join(
                    Path(f).read_bytes() for f in (p, find_vecnormalize(p)) if f)).hexdigest()[:20]}
                for p in paths]
        algo = (algo_of(paths[0]) or "model").upper()
        default = f"{algo} ({len(paths)} seeds)" if len(paths) > 1 else f"{algo} {paths[0]}"
    return {"label": label or default, "spec": body, "kind": kind, "policies": pols, "env_kwargs": env_kwargs,
            "info": info}


def default_sets(task: str, n_states: int | None = None, n_extrap: int | None = None) -> dict:
    """{bank: number of entries from 0} of the task's reported sets (module docstring)."""
    banks = B.banks_of(task)
    if task_spec(task).varies:
        sets = {"eval": min(384, len(banks["eval"])) if n_states is None else n_states,
                "extrap": len(banks["extrap"]) if n_extrap is None else n_extrap}
    elif n_extrap:
        raise ValueError(f"n_extrap: the task {task} has no extrapolation set")
    else:
        sets = {"eval": len(banks["eval"]) if n_states is None else n_states}
    for b, n in sets.items():
        if not (isinstance(n, int) and not isinstance(n, bool) and (1 if b == "eval" else 0) <= n <= len(banks[b])):
            raise ValueError(f"the number of {b!r} entries must be in {1 if b == 'eval' else 0}..{len(banks[b])}, "
                             f"got {n!r}")
    return {b: n for b, n in sets.items() if n}


# ---------------------------------------------------------------------------------- statistics
def _matrix(episodes, name: str, replicas=None) -> np.ndarray:
    """[seeds, states] of one episode field, averaged over the replicas when given
    (``replicas[seed][r][state]``, the perturbed replicas beside the unperturbed ``episodes``)."""
    M = np.array([[e[name] for e in eps] for eps in episodes], dtype=float)
    if replicas:
        R = np.array([[[e[name] for e in eps] for eps in reps] for reps in replicas], dtype=float)
        if R.size:
            M = (M + R.sum(axis=1)) / (1 + R.shape[1])
    return M


def _boot_idx(n_states: int, n_boot: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, n_states, size=(n_boot, n_states))


def _interval(vals) -> list:
    return [float(np.percentile(vals, 2.5)), float(np.percentile(vals, 97.5))]


def summarize(episodes, n_boot: int = N_BOOT, seed: int = 0, replicas=None) -> dict:
    """Statistics of one row on one set: ``episodes[seed][state]`` (the same states per seed),
    each state's values averaged over its replicas first (``replicas[seed][r][state]``)."""
    H, S, steps = (_matrix(episodes, k, replicas) for k in ("heat", "success", "steps"))
    idx = _boot_idx(H.shape[1], n_boot, seed)
    ci = lambda f, M: _interval(np.array([f(M[:, i]) for i in idx]))  # noqa: E731
    med = lambda M: float(np.median(M))  # noqa: E731
    out = {"n_states": int(H.shape[1]), "n_seeds": int(H.shape[0]),
           "n_replicas": 1 + (len(replicas[0]) if replicas else 0),
           "success_rate": float(S.mean()), "success_rate_ci": ci(np.mean, S),
           "mean_heat": float(H.mean()), "mean_heat_ci": ci(np.mean, H),
           "median_heat": med(H), "median_heat_ci": ci(med, H),
           "mean_heat_success": float(H[S > 0].mean()) if (S > 0).any() else float("nan"),
           "half_cycles": float(steps.mean()), "half_cycles_max": int(_matrix(episodes, "steps").max()),
           "work": float(_matrix(episodes, "work", replicas).mean()),
           "dissipation": float(_matrix(episodes, "dissipation", replicas).mean()),
           "per_seed_mean_heat": H.mean(axis=1).tolist(), "per_seed_success_rate": S.mean(axis=1).tolist()}
    if replicas:  # each replica's mean heat over seeds and states: the spread the arithmetic makes
        per = [float(_matrix(episodes, "heat").mean())] + [float(np.mean([[e["heat"] for e in reps[r]] for reps in replicas]))
                                                     for r in range(len(replicas[0]))]
        out["per_replica_mean_heat"] = per
    return out


def paired_delta(eps, ref, n_boot: int = N_BOOT, seed: int = 1, reps=None, ref_reps=None) -> dict:
    """Relative difference of mean heat (row / ref - 1) and difference of success rate, with
    paired bootstrap CIs (states resampled jointly)."""
    H, R = _matrix(eps, "heat", reps).mean(axis=0), _matrix(ref, "heat", ref_reps).mean(axis=0)
    S, Sr = _matrix(eps, "success", reps).mean(axis=0), _matrix(ref, "success", ref_reps).mean(axis=0)
    idx = _boot_idx(H.size, n_boot, seed)
    return {"rel_mean_heat": float(H.mean() / R.mean() - 1.0),
            "rel_mean_heat_ci": _interval(H[idx].mean(axis=1) / R[idx].mean(axis=1) - 1.0),
            "success_diff": float(S.mean() - Sr.mean()),
            "success_diff_ci": _interval(S[idx].mean(axis=1) - Sr[idx].mean(axis=1))}


def gap_closed(eps, best, oracle, n_boot: int = N_BOOT, seed: int = 2, reps=(None, None, None)) -> dict:
    """(H_bf - H) / (H_bf - H_or) of mean heats with a paired bootstrap CI; NaN when H_bf <= H_or."""
    H, Hb, Ho = (_matrix(x, "heat", r).mean(axis=0) for x, r in zip((eps, best, oracle), reps))
    gap = Hb.mean() - Ho.mean()
    if not gap > 0:
        return {"gap_closed": float("nan"), "gap_closed_ci": [float("nan")] * 2, "gap": float(gap)}
    idx = _boot_idx(H.size, n_boot, seed)
    with np.errstate(divide="ignore", invalid="ignore"):
        reps_ = (Hb[idx].mean(axis=1) - H[idx].mean(axis=1)) / (Hb[idx].mean(axis=1) - Ho[idx].mean(axis=1))
    reps_ = reps_[np.isfinite(reps_)]
    return {"gap_closed": float((Hb.mean() - H.mean()) / gap),
            "gap_closed_ci": _interval(reps_) if reps_.size else [float("nan")] * 2, "gap": float(gap)}


# ---------------------------------------------------------------------------------- evaluate
def reference_row(rows: list[dict], reference: str | None) -> tuple[dict, str]:
    """(the reference row, why it is the reference): ``reference``'s, else best-fixed's, else the first."""
    if reference is not None:
        return next(r for r in rows if r["spec"] == split_spec(reference)[1]), "--reference"
    ref = next((r for r in rows if r["spec"] == "best-fixed"), None)
    return (ref, "the best fixed amplitude, by default") if ref else (rows[0], "the first row, by default")


def evaluate(task: str, specs: list[str], out: str | None = None, n_states: int | None = None,
             n_extrap: int | None = None, reference: str | None = None, trace_index: int = 0,
             use_cache: bool = True, progress: bool = False, plots: bool = True, n_boot: int = N_BOOT,
             workers=None, replicas: int = 1) -> dict:
    """Run every policy of ``specs`` on every set (module docstring); returns the result (also
    written to ``out``). ``replicas`` R > 1: every (state, policy) also at R - 1 replicas with
    perturbed actions (``baselines.rollout``), and every statistic on the per-state means over the
    R replicas; the planner (a ceiling) runs once."""
    if not specs:
        raise ValueError("give at least one policy")
    for spec in specs:  # every spec checked before the first one is tuned or run
        check_policy_spec(spec, task)
    if reference is not None:
        check_policy_spec(reference, task, "--reference")
        if split_spec(reference)[1] not in {split_spec(s)[1] for s in specs}:
            raise ValueError(f"--reference {reference!r} is not one of the --policy specs")
    sets = default_sets(task, n_states, n_extrap)
    if isinstance(replicas, bool) or not isinstance(replicas, int) or not 1 <= replicas <= 100:
        raise ValueError(f"replicas must be an integer with 1 <= replicas <= 100, got {replicas!r}")
    if not 0 <= trace_index < sets["eval"]:
        raise ValueError(f"trace_index must index an evaluated eval entry (0..{sets['eval'] - 1}), got {trace_index}")
    t0 = time.perf_counter()
    rows = [parse_policy(s, task, use_cache, progress, workers) for s in specs]
    slots, requests = [], []  # every episode of the table, computed in one parallel map
    for r in rows:
        r["episodes"] = {}
        for b, n in sets.items():
            pols = [[p] * n for p in r["policies"]]
            if r["kind"] == "bound":  # the per-state bound: each state's own best fixed amplitude
                ch = B.per_state_bound(task, b, range(n), workers, use_cache, progress)
                r["info"].setdefault("choice", {})[b] = ch
                pols = [[{"policy": "fixed", "two_amp": a} for a in ch["two_amp"]]]
            # the planner (a ceiling: it replans whenever the env leaves its simulation) runs once
            R = 1 if r["kind"] == "ceiling" else replicas
            r["episodes"][b] = [[] for _ in pols]
            r.setdefault("replicas", {})[b] = [[[] for _ in range(R - 1)] for _ in pols]
            for seed, ps in enumerate(pols):
                slots += [r["episodes"][b][seed]] * n
                requests += [(b, i, p, r["env_kwargs"]) for i, p in enumerate(ps)]
                for k in range(1, R):
                    slots += [r["replicas"][b][seed][k - 1]] * n
                    requests += [(b, i, {**p, "replica": k, "noise": B.ACTION_NOISE}, r["env_kwargs"])
                                 for i, p in enumerate(ps)]
    t1 = time.perf_counter()
    for slot, e in zip(slots, B.state_results("episode", task, requests, workers, use_cache, progress,
                                              f"evaluate {len(rows)} policies: {len(requests)} episodes ({task})")):
        slot.append(e)
    wall = time.perf_counter() - t1
    for r in rows:
        r["summary"] = {b: summarize(r["episodes"][b], n_boot, replicas=r["replicas"][b]) for b in sets}
    ref, why = reference_row(rows, reference)
    bf = next((r for r in rows if r["spec"] == "best-fixed"), None)
    orc = next((r for r in rows if r["spec"].split(":")[0] == "oracle"), None)
    for r in rows:
        r["vs_ref"] = None if r is ref or len(rows) < 2 else {
            b: paired_delta(r["episodes"][b], ref["episodes"][b], n_boot, reps=r["replicas"][b],
                            ref_reps=ref["replicas"][b]) for b in sets}
        r["gap"] = None if bf is None or orc is None else {
            b: gap_closed(r["episodes"][b], bf["episodes"][b], orc["episodes"][b], n_boot,
                          reps=(r["replicas"][b], bf["replicas"][b], orc["replicas"][b])) for b in sets}
    table = markdown_table(task, rows, sets, ref, why, n_boot)
    result = {"task": task, "env_id": task_spec(task).env_id, "sets": sets, "reference": ref["spec"],
              "reference_label": ref["label"], "wall_s": time.perf_counter() - t0, "episodes_wall_s": wall,
              "replicas": replicas, "table_markdown": table,
              "rows": [{**{k: r[k] for k in ("label", "spec", "kind", "info", "env_kwargs", "policies", "summary",
                                             "vs_ref", "gap")},
                        "episodes": saved_episodes(r["episodes"]),
                        "replicas": scalars_of_replicas(r["replicas"])} for r in rows]}
    if out:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        save_result(o / f"{task}{RESULT_SUFFIX}", result)
        (o / f"{task}_eval.json").unlink(missing_ok=True)
        (o / f"{task}_table.md").write_text(table + "\n")
        if plots:
            plot_results(task, rows, sets, trace_index, o)
    return result


def _json_default(x):
    return x.item() if isinstance(x, np.generic) else x.tolist() if isinstance(x, np.ndarray) else str(x)


#: The file name of an evaluation's result after its task: ``<task>_eval.json.gz``.
RESULT_SUFFIX = "_eval.json.gz"


def save_result(path, result: dict) -> None:
    """Write ``result`` as gzip-compressed JSON (level 9, mtime 0: the same bytes for the same
    result), atomically (a temporary file renamed over ``path``)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(gzip.compress(json.dumps(result, default=_json_default).encode(), compresslevel=9, mtime=0))
    os.replace(tmp, path)


def _scalars(e: dict) -> dict:
    return {k: v for k, v in e.items() if k not in B.TRACES}


def scalars_of_replicas(replicas: dict) -> dict:
    """``replicas[set][seed][r][state]`` episodes without their traces (``B.TRACES``)."""
    return {b: [[[_scalars(e) for e in eps] for eps in seed] for seed in per] for b, per in replicas.items()}


#: Entries of each set whose unperturbed episodes keep their traces in a saved result, for every
#: seed of every row (the replay tests and the traces plot read the first few); the statistics
#: read the scalars, which every episode keeps.
TRACE_ENTRIES = 64


def saved_episodes(episodes: dict) -> dict:
    """``episodes[set][seed][state]`` as saved: the traces of the first ``TRACE_ENTRIES``
    entries, the scalars of every one."""
    return {b: [[e if i < TRACE_ENTRIES else _scalars(e) for i, e in enumerate(eps)] for eps in per]
            for b, per in episodes.items()}


def load_result(path) -> dict:
    """An evaluation's result from ``<task>_eval.json.gz`` (or an uncompressed ``.json``)."""
    path = Path(path)
    data = path.read_bytes()
    return json.loads(gzip.decompress(data) if path.suffix == ".gz" else data)


# ---------------------------------------------------------------------------------- tables, plots
def _h(x: float) -> str:
    return f"{1e3 * x:.3f}"


def _ci(x, ci, fmt, unit: str = "") -> str:
    return f"{fmt(x)}{unit} [{fmt(ci[0])}, {fmt(ci[1])}]"


def markdown_table(task: str, rows: list[dict], sets: dict, ref: dict, why: str, n_boot: int = N_BOOT) -> str:
    """One table per set; the Δ column when there are several rows, the gap column when the
    best-fixed and oracle rows are both there."""
    has_delta, has_gap = len(rows) > 1, rows[0].get("gap") is not None
    pct = lambda v: f"{100 * v:.1f}"  # noqa: E731
    lines = []
    for b, n in sets.items():
        cols = ["success [95 % CI]", "mean heat ×10⁻³ [95 % CI]", "median heat ×10⁻³ [95 % CI]"]
        cols += [f"Δ mean heat vs {ref['label']} [95 % CI]"] * has_delta + ["half-cycles"]
        cols += ["gap closed [95 % CI]"] * has_gap + ["work", "dissipation"]
        if len(sets) > 1:
            lines += [f"**{SET_TITLES.get(b, b)}** ({n} entries of the {b!r} bank)", ""]
        lines += ["| policy | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 1)]
        for r in rows:
            s = r["summary"][b]
            seeds = f" (seeds: {', '.join(_h(v) for v in s['per_seed_mean_heat'])})" if s["n_seeds"] > 1 else ""
            cells = [_ci(s["success_rate"], s["success_rate_ci"], pct, " %"),
                     _ci(s["mean_heat"], s["mean_heat_ci"], _h) + seeds, _ci(s["median_heat"], s["median_heat_ci"], _h)]
            if has_delta:
                d = (r["vs_ref"] or {}).get(b)
                cells.append("—" if d is None else _ci(d["rel_mean_heat"], d["rel_mean_heat_ci"],
                                                        lambda v: f"{100 * v:+.1f}", " %"))
            cells.append(f"{s['half_cycles']:.2f}")
            if has_gap:
                g = r["gap"][b]
                cells.append(_ci(g["gap_closed"], g["gap_closed_ci"], lambda v: f"{100 * v:.0f}", " %")
                             if np.isfinite(g["gap_closed"]) else "—")
            cells += [f"{s['work']:.1f}", f"{s['dissipation']:.1f}"]
            lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
        lines.append("")
    desc = ", ".join(f"{SET_TITLES.get(b, b)} = {n} entries of the {b!r} bank" for b, n in sets.items())
    foot = (f"Task {task!r} ({task_spec(task).env_id}): {desc}, in fixed order; heat = sum of swings |Δθ| per "
            "episode (×10⁻³), failures counted with the heat spent until their episode ended; CIs: bootstrap over "
            f"states ({n_boot} resamples); work and dissipation per episode.")
    if any(r["summary"][b]["n_seeds"] > 1 for r in rows for b in sets):
        foot += " Rows of several seeds average each state over their seeds first."
    R = max(r["summary"][next(iter(sets))].get("n_replicas", 1) for r in rows)
    if R > 1:
        foot += (f" Every (state, policy) at {R} replicas (one unperturbed, {R - 1} with action perturbations of "
                 f"{B.ACTION_NOISE:g} of the action range, far below any physical scale), each state averaged over "
                 "them before the statistics (the planner once).")
    if has_delta:
        foot += (f" Δ: relative difference of the mean heat to the reference row, {ref['label']} ({why}), "
                 "paired bootstrap.")
    if has_gap:
        foot += (" Gap closed: (H_best-fixed − H) / (H_best-fixed − H_oracle) of the mean heats (0 = best fixed, "
                 "1 = context oracle); — where the oracle spends no less than the best fixed amplitude (no gap).")
    return "\n".join(lines + [foot])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_results(task: str, rows: list[dict], sets: dict, index: int, out: Path) -> None:
    """``<task>_heat.png`` (every episode's heat and each row's mean with its CI, per set) and
    ``<task>_traces.png`` (2A and x per half-cycle of eval entry ``index``, first seed)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(rows)), 4.5))
    rng, w = np.random.default_rng(0), 0.8 / len(sets)
    for j, b in enumerate(sets):
        for i, r in enumerate(rows):
            x0 = i + (j - (len(sets) - 1) / 2) * w
            H = 1e3 * _matrix(r["episodes"][b], "heat").ravel()
            S = _matrix(r["episodes"][b], "success").ravel() > 0
            x = x0 + rng.uniform(-0.3 * w, 0.3 * w, H.size)
            ax.scatter(x[S], H[S], s=5, alpha=0.4, color=f"C{j}", label=f"{SET_TITLES.get(b, b)}" if i == 0 else None)
            ax.scatter(x[~S], H[~S], s=8, alpha=0.7, color="C3", marker="x", label="failure" if i == j == 0 else None)
            s = r["summary"][b]
            ax.errorbar(x0, 1e3 * s["mean_heat"], yerr=[[1e3 * (s["mean_heat"] - s["mean_heat_ci"][0])],
                                                        [1e3 * (s["mean_heat_ci"][1] - s["mean_heat"])]],
                        fmt="D", color="k", ms=5, capsize=4, label="mean [95 % CI]" if i == j == 0 else None)
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([r["label"] for r in rows], rotation=20, ha="right", fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("heat per episode (×10⁻³, sum of swings)")
    ax.set_title(f"{task}: heat per episode")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"{task}_heat.png", dpi=120)
    plt.close(fig)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    w = 0.6 / max(len(rows), 1)  # each policy's markers side by side within a half-cycle: all visible
    for i, r in enumerate(rows):
        e = r["episodes"]["eval"][0][index]
        n = min(e["steps"], 12)  # the first 12 half-cycles
        t = np.arange(1, n + 1) + (i - (len(rows) - 1) / 2) * w
        kw = dict(marker="o", ms=4, color=f"C{i % 10}", ls="-" if n > 1 else "none")
        a1.plot(t, 1e3 * np.array(e["two_amp"][:n]), label=f"{r['label']} ({_h(e['heat'])}e-3)", **kw)
        a2.plot(t, e["x"][:n], **kw)
    dec = B.ObservationDecoder.for_task(task)
    if dec.task == "position":
        a2.axhspan(dec.target_distance - dec.delta, dec.target_distance + dec.delta, color="0.85", label="window")
    else:
        a2.axhline(dec.target_distance, color="0.5", ls="--", label="D")
    a1.set_ylabel("2A of the half-cycle (×10⁻³)")
    a2.set_ylabel("centre-of-mass displacement x")
    a2.set_xlabel("half-cycle")
    a1.set_title(f"{task}: eval entry {index}, one episode per policy (first 12 half-cycles; heat in the legend)")
    n_max = min(12, max(r["episodes"]["eval"][0][index]["steps"] for r in rows))
    a2.set_xticks(range(1, 1 + n_max))
    a2.set_xlim(0.5, n_max + 0.5)
    a1.legend(fontsize=6)
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"{task}_traces.png", dpi=120)
    plt.close(fig)


def plot_learning_curves(curves: list[dict], path: str, title: str = "") -> None:
    """Success rate and mean heat of the runs' evaluations against training steps, one line per run."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    key = lambda c: (c["algo"], c["task"], c.get("observation", "full"), c.get("bank", ""),  # noqa: E731
                     c.get("probe") or 0.0)
    groups = sorted({key(c) for c in curves})
    for c in curves:
        algo, tsk, obs, bank, probe = key(c)
        lab = (f"{algo.upper()} {tsk}{' partial' if obs != 'full' else ''}{' ' + bank if bank else ''}"
               f"{f' probe {probe:g}' if probe else ''} s{c['seed']}")
        for ax, y in ((a1, 100 * np.array(c["success_rate"])), (a2, 1e3 * np.array(c["mean_heat"]))):
            ax.plot(c["timesteps"], y, color=f"C{groups.index(key(c)) % 10}", alpha=0.8, label=lab)
    for ax, lab in ((a1, "eval-bank success rate (%)"), (a2, "eval-bank mean heat (×10⁻³)")):
        ax.set_xlabel("training steps (half-cycles)")
        ax.set_ylabel(lab)
    a2.set_yscale("log")
    a1.legend(fontsize=7)
    fig.suptitle(title or "evaluations on the eval bank during training (monitoring only)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------- predictability
def threshold_predictability(task: str = "unjam", bank: str = "train", folds: int = 8, seed: int = 0) -> dict:
    """How well the start observation predicts each state's per-state best amplitude
    (``per_state_bound`` of ``bank``): cross-validated (``folds``) R^2 of ridge regression and of
    k-nearest neighbours on standardised features (R^2 <= 0: no better than the mean)."""
    n = len(B.banks_of(task)[bank])
    y = np.array(B.per_state_bound(task, bank, range(n))["two_amp"])
    X = B.start_observations(task, bank).astype(np.float64)
    X = X[:, X.std(axis=0) > 0]
    parts = np.array_split(np.random.default_rng(seed).permutation(n), folds)

    def cv(fit_predict):
        pred = np.zeros(n)
        for f in parts:
            tr = np.setdiff1d(np.arange(n), f)
            m, s = X[tr].mean(0), X[tr].std(0) + 1e-12
            pred[f] = fit_predict((X[tr] - m) / s, y[tr], (X[f] - m) / s)
        return float(1.0 - np.mean((y - pred) ** 2) / np.var(y))

    def ridge(lam):
        return lambda Xt, yt, Xv: Xv @ np.linalg.solve(Xt.T @ Xt + lam * np.eye(Xt.shape[1]), Xt.T @ (yt - yt.mean())) \
            + yt.mean()

    def knn(k):
        return lambda Xt, yt, Xv: yt[np.argsort(((Xv[:, None] - Xt[None]) ** 2).sum(-1), axis=1)[:, :k]].mean(axis=1)

    return {"task": task, "bank": bank, "n_states": n, "target_mean": float(y.mean()), "target_std": float(y.std()),
            "ridge_r2": {str(lam): cv(ridge(lam)) for lam in (0.1, 1.0, 10.0, 100.0, 1000.0)},
            "knn_r2": {str(k): cv(knn(k)) for k in (1, 5, 20, 50)}}
