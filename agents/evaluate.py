"""Evaluate policies on held-out bank entries: every policy on the same states in the same order.

    slider-chain evaluate --task unjam --policy best-fixed --policy eq11 --policy "PPO=runs/ppo_*/model.zip"

Sets (``default_sets``): a one-point context's whole "eval" bank; a varying context's eval
entries 0-383 (384-511 monitor training) and all "extrap" entries (contexts outside the training
box). ``n_states`` / ``n_extrap`` shorten them (``n_extrap=0``: no extrap set).

Policy specs (``LABEL=SPEC`` sets the row's label; tuned values come from ``baselines``' searches
on the train bank, cached): ``fixed:<2A>``; ``best-fixed[:<tol>]`` (with a tolerance: the cheapest
amplitude within ``tol`` of the highest success rate); ``oracle[:<c>]`` (c x 2A*);
``eq11[:<safety>]`` (alias ``eq11-true``); ``tension[:<gain>:<safety>]`` (one-point contexts);
``probe[:<first_swing>:<safety>[:<growth>]]`` (growth by default ``rules.PROBE_GROWTH``) and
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

Statistics: ``slider_env.benchmark.stats`` on each row's per-state outcomes (the benchmark's
loop and statistics: a researcher's ``slider_env.benchmark.score`` and these tables are one
computation). Outputs in ``out`` (none when None): ``<task>_eval.json`` (every row's label,
spec, tuning, policies and statistics; indented JSON, written atomically), the rows' per-state
outcomes in ``rows_dir`` (default ``out/<task>_rows``; the committed tables use the package's
reference folder, ``slider_env/benchmark/reference/<env id>``: ``publish``), ``<task>_table.md``,
``<task>_heat.png``, ``<task>_traces.png`` (one episode per policy: eval entry
``trace_index``; traces are not saved, an episode being deterministic in (policy, state)).
"""

from __future__ import annotations

import glob
import hashlib
import os
import time
from pathlib import Path

import numpy as np

from slider_env.benchmark import stats as S
from slider_env.benchmark.protocol import SET_TITLES
from slider_env.benchmark.reference import atomic_write
from slider_env.benchmark.report import _h, markdown_table
from slider_env.benchmark.rollout import ACTION_NOISE
from slider_env.benchmark.stats import N_BOOT

from . import policy, rollouts, searches, task_spec
from . import publish as P
from . import registry as R
from .sb3_policy import algo_of, find_vecnormalize, run_summary


# ---------------------------------------------------------------------------------- specs
def _help() -> str:
    return "use " + R.grammar_help()


def split_spec(spec: str) -> tuple[str | None, str, list[str]]:
    """(label or None, body with its alias resolved, the strings after ':')."""
    label, body = None, spec
    heads = tuple(f"{k.name}:" for k in R.spec_kinds()) + tuple(f"{a}:" for a in R.ALIASES)
    if "=" in spec and not spec.split("=", 1)[0].startswith(heads):
        label, body = spec.split("=", 1)
    if body.endswith(".zip"):
        return label, body, []
    head, *parts = body.split(":")
    head = R.ALIASES.get(head, head)
    return label, ":".join([head, *parts]), parts


def check_policy_spec(spec: str, task: str | None = None, flag: str = "policy") -> None:
    """The syntax and numbers of a spec (and, given the task, whether it applies to it), checked
    without tuning, simulating or loading anything (``ValueError`` naming the flag and spec)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"{flag}: empty policy spec; {_help()}")
    label, body, parts = split_spec(spec)
    if label is not None and not label.strip():
        raise ValueError(f"{flag} {spec!r}: empty LABEL before '='")
    if body.endswith(".zip"):
        paths = glob.glob(body) if any(c in body for c in "*?[") else [body]
        if not paths or not all(Path(p).is_file() for p in paths):
            raise ValueError(f"{flag} {spec!r}: no model file matches {body!r}")
        return
    kind = R.lookup(body.split(":")[0])
    if kind is None or kind.resolve is None:
        raise ValueError(f"{flag}: unknown policy {spec!r}: {_help()}")
    n_opt = len(kind.optional)
    if len(parts) not in kind.counts():
        raise ValueError(f"{flag} {spec!r}: {kind.name} takes {len(kind.args)} number(s) after ':'" +
                         (f" (or the first {len(kind.args) - n_opt})" if n_opt else "") +
                         ("" if kind.exactly else " or none"))
    nums = []
    for text, arg in zip(parts, kind.args):
        try:
            x = float(text)
        except ValueError:
            raise ValueError(f"{flag} {spec!r}: {arg.what} must be a number, got {text!r}") from None
        why = arg.check(x)
        if why:
            raise ValueError(f"{flag} {spec!r}: {why}, got {text!r}")
        nums.append(x)
    if task is not None:
        why = (kind.applies(task) if kind.applies else None) or (kind.check(nums, task) if kind.check and nums
                                                                 else None)
        if why:
            raise ValueError(f"{flag} {spec!r}: {why}")


def parse_policy(spec: str, task: str, use_cache: bool = True, progress: bool = False, workers=None) -> dict:
    """A spec -> {"label", "spec", "kind", "policies" (one JSON-able policy spec per seed),
    "env_kwargs", "info"}: the kind's hook (``registry``) tunes or fits what the spec leaves open."""
    check_policy_spec(spec, task)
    label, body, parts = split_spec(spec)
    if not body.endswith(".zip"):
        kind = R.lookup(body.split(":")[0])
        res = R.resolve(kind, task, [float(p) for p in parts], dict(workers=workers, use_cache=use_cache,
                                                                    progress=progress))
        return {"label": label or res.label, "spec": body, "kind": kind.row, "policies": res.policies,
                "env_kwargs": dict(res.env_kwargs), "info": dict(res.info)}
    # a model file, or a glob of them (seeds)
    paths = sorted(glob.glob(body)) if any(ch in body for ch in "*?[") else [body]
    kws = [{k: v for k, v in run_summary(p).get("env_kwargs", {}).items() if k != "bank_file"} for p in paths]
    if any(k != kws[0] for k in kws):
        raise ValueError(f"the models of {spec!r} were trained with different env kwargs")
    pols = [{"policy": "sb3", "path": p, "env_kwargs": kws[0], "digest": hashlib.sha256(b"".join(
                Path(f).read_bytes() for f in (p, find_vecnormalize(p)) if f)).hexdigest()[:20]}
            for p in paths]
    algo = (algo_of(paths[0]) or "model").upper()
    default = f"{algo} ({len(paths)} seeds)" if len(paths) > 1 else f"{algo} {paths[0]}"
    return {"label": label or default, "spec": body, "kind": "learned", "policies": pols, "env_kwargs": kws[0],
            "info": {"paths": paths, "env_kwargs": kws[0]}}


def default_sets(task: str, n_states: int | None = None, n_extrap: int | None = None) -> dict:
    """{bank: number of entries from 0} of the task's reported sets (module docstring)."""
    banks = rollouts.banks_of(task)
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
             workers=None, replicas: int = 1, rows_dir=None) -> dict:
    """Run every policy of ``specs`` on every set (module docstring); returns the result, whose
    rows also hold their ``episodes`` (every record with its traces: ``episodes[set][seed]``,
    the unperturbed ones; not saved), and writes it to ``out`` ( the rows' outcomes to ``rows_dir``, default ``out/<task>_rows``). ``replicas`` R > 1: every (state, policy) also at R - 1 replicas with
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
                ch = searches.per_state_bound(task, b, range(n), workers, use_cache, progress)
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
                    requests += [(b, i, {**p, "replica": k, "noise": ACTION_NOISE}, r["env_kwargs"])
                                 for i, p in enumerate(ps)]
    t1 = time.perf_counter()
    for slot, e in zip(slots, rollouts.state_results("episode", task, requests, workers, use_cache, progress,
                                              f"evaluate {len(rows)} policies: {len(requests)} episodes ({task})")):
        slot.append(e)
    wall = time.perf_counter() - t1
    for r in rows:
        r["outcomes"] = {b: P.outcomes_of(r["episodes"][b], r["replicas"][b]) for b in sets}
        r["summary"] = {b: S.summarize(r["outcomes"][b], n_boot, per_replica=True) for b in sets}
    ref, why = reference_row(rows, reference)
    bf = next((r for r in rows if r["spec"] == "best-fixed"), None)
    orc = next((r for r in rows if r["spec"].split(":")[0] == "oracle"), None)
    for r in rows:
        r["vs_ref"] = None if r is ref or len(rows) < 2 else {
            b: S.paired_delta(r["outcomes"][b], ref["outcomes"][b], n_boot) for b in sets}
        r["gap"] = None if bf is None or orc is None else {
            b: S.gap_closed(r["outcomes"][b], bf["outcomes"][b], orc["outcomes"][b], n_boot) for b in sets}
    table = markdown_table(task, task_spec(task).env_id, rows, sets, ref, why, n_boot)
    result = {"task": task, "env_id": task_spec(task).env_id, "sets": sets, "reference": ref["spec"],
              "reference_label": ref["label"], "wall_s": time.perf_counter() - t0, "episodes_wall_s": wall,
              "replicas": replicas, "table_markdown": table,
              "rows": [{k: r[k] for k in ("label", "spec", "kind", "info", "env_kwargs", "policies", "summary",
                                          "vs_ref", "gap", "outcomes", "episodes")} for r in rows]}
    if out:
        try:
            _write_outputs(Path(out), task, result, table, sets, replicas, rows_dir)
            if plots:
                plot_results(task, rows, sets, trace_index, Path(out))
        except OSError as e:  # a full disk or a read-only folder: one line (every file written atomically)
            raise ValueError(f"--out {out}: cannot write {e.filename or out} ({e.strerror or e})") from None
    return result


def add_rows(task: str, specs: list[str], out: str, rows_dir=None, use_cache: bool = True, progress: bool = False,
             n_boot: int = N_BOOT, workers=None, replicas: int = 1, force: bool = False) -> dict:
    """Add the rows of ``specs`` to the committed result in ``out`` (``<task>_eval.json`` and the
    rows' outcomes it names) without running its rows again: the new rows are evaluated on the
    result's sets at its replicas, their Δ and gap closed against its reference, best-fixed and
    oracle rows' saved outcomes, and inserted before its bound and ceiling rows; every earlier
    row (its outcomes, statistics and table lines) is kept as it was. A label already in the
    table is refused unless ``force`` (then that row is replaced). The plots are not redrawn
    (they need every row's episodes)."""
    path = Path(out) / f"{task}{RESULT_SUFFIX}"
    if not path.is_file():
        raise ValueError(f"--add: no result {path} to add rows to (evaluate the table first)")
    prev = P.load_result(path)
    if prev.get("task") != task:
        raise ValueError(f"--add: {path} is the result of task {prev.get('task')!r}, not {task!r}")
    if int(prev.get("replicas", 1)) != replicas:
        raise ValueError(f"--add: {path} was evaluated at --replicas {prev.get('replicas', 1)}, not {replicas}")
    sets = prev["sets"]
    new = evaluate(task, specs, out=None, n_states=sets["eval"], n_extrap=sets.get("extrap"), use_cache=use_cache,
                   progress=progress, plots=False, n_boot=n_boot, workers=workers, replicas=replicas)
    rows = list(prev["rows"])
    labels = {r["label"] for r in rows}
    for r in new["rows"]:
        if r["label"] in labels and not force:
            raise ValueError(f"--add: the table already has a row {r['label']!r} (--force replaces it)")
    ref = next(r for r in rows if r["spec"] == prev["reference"])
    bf = next((r for r in rows if r["spec"] == "best-fixed"), None)
    orc = next((r for r in rows if r["spec"].split(":")[0] == "oracle"), None)
    for r in new["rows"]:
        r["vs_ref"] = {b: S.paired_delta(r["outcomes"][b], ref["outcomes"][b], n_boot) for b in sets}
        r["gap"] = None if bf is None or orc is None else {
            b: S.gap_closed(r["outcomes"][b], bf["outcomes"][b], orc["outcomes"][b], n_boot) for b in sets}
        r.pop("episodes", None)
        old = next((k for k, q in enumerate(rows) if q["label"] == r["label"]), None)
        if old is not None:
            rows[old] = r
        else:
            at = next((k for k, q in enumerate(rows) if q["kind"] in ("bound", "ceiling")), len(rows))
            rows.insert(at, r)
    why = ("the best fixed amplitude, by default" if prev["reference"] == "best-fixed"
           else "the first row, by default" if prev["rows"][0] is ref else "--reference")
    table = markdown_table(task, prev["env_id"], rows, sets, ref, why, n_boot)
    result = {**{k: v for k, v in prev.items() if k not in ("rows", "rows_dir")}, "table_markdown": table,
              "rows": rows}
    _write_outputs(Path(out), task, result, table, sets, replicas, rows_dir)
    return result


def _write_outputs(o: Path, task: str, result: dict, table: str, sets: dict, replicas: int, rows_dir) -> None:
    """The rows' outcome files and index, ``<task>_eval.json`` and ``<task>_table.md``, each
    written atomically (a full disk leaves the old file or none, never a truncated one)."""
    o.mkdir(parents=True, exist_ok=True)
    folder = Path(rows_dir) if rows_dir else o / f"{task}_rows"
    entries = P.save_rows(folder, task, result["rows"], sets, replicas)
    saved = {**{k: v for k, v in result.items() if k != "rows"}, "rows_dir": os.path.relpath(folder, o),
             "rows": [{**{k: v for k, v in r.items() if k not in ("outcomes", "episodes")}, "file": e["file"],
                       "sha256": e["sha256"]} for r, e in zip(result["rows"], entries)]}
    P.write_result(o / f"{task}{RESULT_SUFFIX}", saved)
    (o / f"{task}_eval.json.gz").unlink(missing_ok=True)  # the single-file format this replaces
    atomic_write(o / f"{task}_table.md", (table + "\n").encode())


#: The file name of an evaluation's result after its task: ``<task>_eval.json`` (its rows'
#: outcomes in the rows folder it names: ``publish``).
RESULT_SUFFIX = "_eval.json"
load_result = P.load_result


# ---------------------------------------------------------------------------------- tables, plots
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
            H = 1e3 * r["outcomes"][b]["heat"][:, 0].astype(float).ravel()
            ok = r["outcomes"][b]["success"][:, 0].ravel()
            x = x0 + rng.uniform(-0.3 * w, 0.3 * w, H.size)
            ax.scatter(x[ok], H[ok], s=5, alpha=0.4, color=f"C{j}", label=f"{SET_TITLES.get(b, b)}" if i == 0 else None)
            ax.scatter(x[~ok], H[~ok], s=8, alpha=0.7, color="C3", marker="x", label="failure" if i == j == 0 else None)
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
    dec = policy.ObservationDecoder.for_task(task)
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
                     c.get("probe") or 0.0, " ".join(w for k, w in (("pair_view", "pair view"), ("log_start", "log start"),
                                                                     ("init_from", "released")) if c.get(k)))
    groups = sorted({key(c) for c in curves})
    for c in curves:
        algo, tsk, obs, bank, probe, free = key(c)
        lab = (f"{algo.upper()} {tsk}{' partial' if obs != 'full' else ''}{' ' + bank if bank else ''}"
               f"{f' probe {probe:g}' if probe else ''}{' ' + free if free else ''} s{c['seed']}")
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
    n = len(rollouts.banks_of(task)[bank])
    y = np.array(searches.per_state_bound(task, bank, range(n))["two_amp"])
    X = rollouts.start_observations(task, bank).astype(np.float64)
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
