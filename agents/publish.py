"""An evaluation's rows as files: per-state outcomes (the benchmark's reference format) and a
summary, and the conversion of the earlier single-file results.

``save_rows(folder, ...)`` writes each row's outcomes ``{set: {field: [seeds, replicas,
states]}}`` as ``<digest>.npz`` (``slider_env.benchmark.reference``: named by content, the same
bytes for the same content) and ``index.json`` (every row's label, spec, kind, what it reads,
env kwargs, policies, statistics, file, SHA-256 and the command that reproduces it). For the
committed tables the folder is the package's ``slider_env/benchmark/reference/<env id>/``: the
shipped reference data and the committed results are one set of files. Per-half-cycle traces
are not saved: an episode is deterministic in (policy, state), and ``evaluate`` replays the one
its traces plot shows.
"""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path

import numpy as np

from slider_env.benchmark import protocol
from slider_env.benchmark.reference import INDEX, atomic_write, load_outcomes, save_outcomes
from slider_env.benchmark.stats import FIELDS

from . import task_spec


def outcomes_of(episodes, replicas=None) -> dict:
    """``episodes[seed][state]`` and ``replicas[seed][r][state]`` (records with the fields of
    ``FIELDS``) -> ``{field: [seeds, 1 + replicas, states]}``."""
    recs = [[eps] + list(replicas[s] if replicas else []) for s, eps in enumerate(episodes)]
    return {k: np.array([[[e[k] for e in rep] for rep in per] for per in recs], dtype=dt) for k, dt in FIELDS.items()}


def reads_of(row: dict) -> str:
    """What a row's policy reads (the tables' "reads" column)."""
    kw, kind, spec = row.get("env_kwargs") or {}, row.get("kind"), str(row.get("spec", ""))
    if kind == "bound":
        return "the future"
    if kind == "ceiling":
        return "the simulator"
    if spec.startswith(("fixed", "best-fixed")):
        return "nothing"
    if kw.get("context_obs"):
        return "the true context"
    return "partial view" if kw.get("observation") == "partial" else "full view"


def command_of(task: str, row: dict, replicas: int, sets: dict) -> str:
    """The command that reproduces a row (its spec re-tuned from the cached searches)."""
    spec = row["spec"]
    lab = f"{row['label']}={spec}" if spec.endswith(".zip") else spec
    extra = []
    full = protocol.SETS[task_spec(task).env_id]
    if sets.get("eval") != full.get("eval"):
        extra.append(f"--n-states {sets['eval']}")
    if "extrap" in full and sets.get("extrap", 0) != full["extrap"]:
        extra.append(f"--n-extrap {sets.get('extrap', 0)}")
    if replicas > 1:
        extra.append(f"--replicas {replicas}")
    return " ".join([f"slider-chain evaluate --task {task} --policy '{lab}'", *extra])


def save_rows(folder, task: str, rows: list[dict], sets: dict, replicas: int) -> list[dict]:
    """Each row's outcomes into ``folder`` and its ``index.json``; returns the index rows."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    env_id = task_spec(task).env_id
    entries = []
    for r in rows:
        name, sha = save_outcomes(folder, r["outcomes"])
        o = next(iter(r["outcomes"].values()))["heat"]
        entries.append({"label": r["label"], "spec": r["spec"], "kind": r["kind"], "reads": reads_of(r),
                        "env_kwargs": r.get("env_kwargs") or {}, "policies": r.get("policies") or [],
                        "n_seeds": int(o.shape[0]), "n_replicas": int(o.shape[1]), "file": name, "sha256": sha,
                        "summary": r["summary"], "vs_ref": r.get("vs_ref"), "gap": r.get("gap"),
                        "command": command_of(task, r, replicas, sets)})
    try:  # the rows the folder's previous index named: the only files this may remove
        before = {r["file"] for r in json.loads((folder / INDEX).read_text())["rows"]}
    except (OSError, ValueError, KeyError, TypeError):
        before = set()
    index = {"env_id": env_id, "task": task, "protocol_version": protocol.PROTOCOL_VERSION,
             "fingerprint": protocol.fingerprint(env_id), "sets": sets, "replicas": replicas, "rows": entries}
    atomic_write(folder / INDEX, (json.dumps(index, indent=1, default=_default) + "\n").encode())
    for name in before - {e["file"] for e in entries}:  # rows no longer in the table
        if "/" not in str(name) and name.endswith(".npz"):
            (folder / name).unlink(missing_ok=True)
    return entries


def _default(x):
    return x.item() if isinstance(x, np.generic) else x.tolist() if isinstance(x, np.ndarray) else str(x)


def write_result(path, result: dict) -> None:
    """The evaluation's summary (no per-state outcomes) as indented JSON, atomically."""
    atomic_write(path, (json.dumps(result, indent=1, default=_default) + "\n").encode())


def load_result(path) -> dict:
    """An evaluation's result (``<task>_eval.json``) with every row's ``outcomes`` read from its
    rows folder and checked against the recorded SHA-256."""
    path = Path(path)
    if path.suffix == ".gz":
        return json.loads(gzip.decompress(path.read_bytes()))
    res = json.loads(path.read_text())
    folder = (path.parent / res["rows_dir"]).resolve()
    for r in res["rows"]:
        r["outcomes"] = load_outcomes(folder / r["file"], r["sha256"], res["sets"])
    return res


# ---------------------------------------------------------------------------------- conversion
def legacy_rows(res: dict) -> list[dict]:
    """The rows of a single-file result (``<task>_eval.json.gz``, every format it had) with their
    outcomes and their policies as ``{"policy": kind, ...}``."""
    sets = res.get("sets") or {res.get("bank", "eval"): res.get("n_states")}
    out = []
    for r in res["rows"]:
        eps = r["episodes"] if isinstance(r["episodes"], dict) else {"eval": r["episodes"]}
        reps = r.get("replicas") or {}
        summ = r["summary"] if set(r["summary"]) <= set(sets) else {"eval": r["summary"]}
        vs = r.get("vs_ref")
        vs = None if vs is None else (vs if set(vs) <= set(sets) else {"eval": vs})
        pols = []
        for p in r.get("policies") or r.get("factories") or []:
            p = dict(p)
            kind = p.pop("policy", None) or p.pop("kind", None) or p.pop("name", None)
            pols.append({"policy": kind, **p})
        out.append({**r, "summary": summ, "vs_ref": vs, "policies": pols,
                    "outcomes": {b: outcomes_of(eps[b], reps.get(b)) for b in sets}})
    return out


def convert(task: str, results_dir, reference_root=None) -> Path:
    """Rewrite ``results_dir/<task>_eval.json.gz`` as the package's reference rows plus
    ``results_dir/<task>_eval.json``; every committed statistic is checked to follow from the
    outcomes as saved (``ValueError`` naming the row otherwise). Returns the new result's path."""
    from slider_env.benchmark import reference, stats

    results_dir = Path(results_dir)
    res = json.loads(gzip.decompress((results_dir / f"{task}_eval.json.gz").read_bytes()))
    env_id = task_spec(task).env_id
    sets = res.get("sets") or {"eval": res["n_states"]}
    if sets != protocol.SETS[env_id]:
        raise ValueError(f"{task}: the committed sets {sets} are not the protocol's {protocol.SETS[env_id]}")
    rows = legacy_rows(res)
    per_replica = "replicas" in res
    for r in rows:
        for b in sets:
            got = stats.summarize(r["outcomes"][b], per_replica=per_replica)
            want = r["summary"][b]
            same = {k: got[k] for k in want}
            if json.dumps(same, sort_keys=True) != json.dumps(want, sort_keys=True):
                raise ValueError(f"{task} {r['label']} {b}: the statistics do not follow from the outcomes")
    folder = Path(reference_root or reference.REFERENCE_DIR) / env_id
    entries = save_rows(folder, task, rows, sets, int(res.get("replicas", 1)))
    new = {k: v for k, v in res.items() if k != "rows"}
    new.update({"env_id": env_id, "sets": sets, "replicas": int(res.get("replicas", 1)),
                "rows_dir": os.path.relpath(folder, results_dir),
                "rows": [{**{k: v for k, v in r.items() if k not in ("episodes", "replicas", "outcomes")},
                          "file": e["file"], "sha256": e["sha256"]} for r, e in zip(rows, entries)]})
    path = results_dir / f"{task}_eval.json"
    write_result(path, new)
    return path
