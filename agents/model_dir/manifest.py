"""The manifest, ``run.json``: its schema (keys, types, ranges), the digests of the files it names, and
the reads that check them before anything else is read."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

from .. import TASKS, task_spec
from ..config import ALGOS, Args, check_env_kwargs, check_hyperparams
from .files import (
    MANIFEST,
    MAX_JSON_BYTES,
    MAX_MODEL_BYTES,
    ROLES,
    parse_json,
    read_bytes,
    sha256_bytes,
    sha256_file,
    write_atomic,
)

# ---------------------------------------------------------------------------------- the manifest
_SHA = re.compile(r"[0-9a-f]{64}")
_TYPES = {"str": (str,), "int": (int,), "bool": (bool,), "dict": (dict,), "float": (int, float)}
#: Top-level keys of a manifest: name -> (types, required).
MANIFEST_KEYS = {
    "args": ((dict,), True), "env_id": ((str,), True), "env_kwargs": ((dict,), True), "files": ((dict,), True),
    "frame_stack": ((int,), False), "record": ((dict,), False), "hyperparams": ((dict,), False),
    "hyperparams_file": ((str,), False), "num_envs": ((int,), False), "total_timesteps": ((int,), False),
    "num_timesteps": ((int,), False), "wall_s": ((int, float), False), "cpu_s": ((int, float), False),
    "steps_per_s": ((int, float), False), "versions": ((dict,), False), "machine": ((dict,), False),
    "last_eval": ((dict,), False), "sessions": ((list,), False), "resumed_from": ((int,), False),
    "completed": ((bool,), False), "checkpoint_steps": ((int,), False), "imitation": ((dict,), False),
    "note": ((str,), False),
}


def _arg_types() -> dict:
    """Args field -> the types its annotation allows (None included where it says so)."""
    out = {}
    for f in dataclasses.fields(Args):
        parts = [t.strip() for t in str(f.type).split("|")]
        out[f.name] = tuple(t for p in parts if p != "None" for t in _TYPES[p]) + ((type(None),) if "None" in parts
                                                                                   else ())
    return out


def _typed(v, types) -> bool:
    if isinstance(v, bool) and bool not in types:
        return False
    if isinstance(v, float) and not math.isfinite(v):
        return False
    return isinstance(v, types)


def _names(types) -> str:
    return " or ".join(sorted({"null" if t is type(None) else {"str": "a string", "int": "an integer",
                                                                "float": "a number", "bool": "true/false",
                                                                "dict": "a mapping", "list": "a list"}[t.__name__]
                               for t in types}))


def check_manifest(d, where: str, need_files: bool = True) -> dict:
    """A run.json's content checked before anything is loaded: the keys of ``MANIFEST_KEYS`` with
    their types (no other key); ``args`` of ``config.Args``'s fields and types (algo of
    ``ALGOS``, task of ``TASKS``, observation full or partial, probe > 0, not both probe and
    pair_view, log_start only with pair_view, seed >= 0); ``env_id`` the task's; ``env_kwargs`` (``config.check_env_kwargs``) whose observation layout is
    ``args.observation``'s; ``frame_stack`` 1..64; ``record`` (if any) agreeing with them;
    ``hyperparams`` (if any) that ``config.check_hyperparams`` accepts; ``files``: role ->
    {"path": a file name of this directory, "sha256"} with a "model" (``need_files``: required,
    else only checked when present). Returns ``d``; one-line ``ValueError`` naming ``where``."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object (a run's manifest), got {type(d).__name__}")
    for k, v in d.items():
        if k not in MANIFEST_KEYS:
            raise ValueError(f"{where}: unknown key {k!r} (known: {', '.join(sorted(MANIFEST_KEYS))})")
        types = MANIFEST_KEYS[k][0]
        if not _typed(v, types):
            raise ValueError(f"{where}: {k}: expected {_names(types)}, got {v!r:.80}")
    missing = [k for k, (_, req) in MANIFEST_KEYS.items() if req and k not in d and (k != "files" or need_files)]
    if missing:
        hint = (" (a run.json of an earlier version: convert the directory with "
                "`python -m slider_chain_agents.model_dir --trust-pickle DIR` if you made it yourself)"
                if missing == ["files"] else "")
        raise ValueError(f"{where}: missing {', '.join(missing)}{hint}")
    args = d["args"]
    types = _arg_types()
    for k, v in args.items():
        if k not in types:
            raise ValueError(f"{where}: args: unknown argument {k!r} (known: {', '.join(sorted(types))})")
        if not _typed(v, types[k]):
            raise ValueError(f"{where}: args.{k}: expected {_names(types[k])}, got {v!r:.80}")
    for k in ("algo", "task"):
        if k not in args:
            raise ValueError(f"{where}: args.{k} is missing")
    if args["algo"] not in ALGOS:
        raise ValueError(f"{where}: args.algo: expected one of {ALGOS}, got {args['algo']!r}")
    if args["task"] not in TASKS:
        raise ValueError(f"{where}: args.task: expected one of {tuple(TASKS)}, got {args['task']!r}")
    if args.get("observation", "full") not in ("full", "partial"):
        raise ValueError(f"{where}: args.observation: expected 'full' or 'partial', got {args['observation']!r}")
    probe = args.get("probe")
    if probe is not None and not probe > 0:
        raise ValueError(f"{where}: args.probe: expected null or a number > 0, got {probe!r}")
    pair_view = args.get("pair_view", False)
    if pair_view and probe is not None:
        raise ValueError(f"{where}: args.pair_view and args.probe {probe!r}: a run has a forced probe or none")
    log_start = args.get("log_start", False)
    if log_start and not pair_view:
        raise ValueError(f"{where}: args.log_start without args.pair_view: a log-scaled first action is the pair "
                         "view's")
    if args.get("seed", 0) < 0:
        raise ValueError(f"{where}: args.seed: expected an integer >= 0, got {args['seed']!r}")
    if "env_kwargs" in args:
        check_env_kwargs(args["env_kwargs"], f"{where}: args.env_kwargs")
    if "overrides" in args:
        check_hyperparams(args["overrides"], args["algo"], f"{where}: args.overrides")
    env_id = task_spec(args["task"]).env_id
    if d["env_id"] != env_id:
        raise ValueError(f"{where}: env_id {d['env_id']!r} is not the env of task {args['task']!r} ({env_id!r})")
    kw = check_env_kwargs(d["env_kwargs"], f"{where}: env_kwargs")
    layout = kw.get("observation", "full")
    if "observation" in args and args["observation"] != layout:
        raise ValueError(f"{where}: args.observation {args['observation']!r} but env_kwargs.observation {layout!r}")
    fs = d.get("frame_stack", 1)
    if not 1 <= fs <= 64:
        raise ValueError(f"{where}: frame_stack: expected an integer in 1..64, got {fs!r}")
    if "record" in d:
        rec = d["record"]
        mine = {"algo": args["algo"], "task": args["task"], "env_id": d["env_id"], "observation": layout,
                "env_kwargs": kw, **({"seed": args["seed"]} if "seed" in args else {})}
        for k, v in mine.items():
            if k in rec and rec[k] != v:
                raise ValueError(f"{where}: record.{k} {rec[k]!r} differs from the run's {v!r}")
        if rec.get("probe") != probe:
            raise ValueError(f"{where}: record.probe {rec.get('probe')!r} differs from args.probe {probe!r}")
        if rec.get("pair_view", False) != pair_view:
            raise ValueError(f"{where}: record.pair_view {rec.get('pair_view', False)!r} differs from args.pair_view "
                             f"{pair_view!r}")
        if rec.get("log_start", False) != log_start:
            raise ValueError(f"{where}: record.log_start {rec.get('log_start', False)!r} differs from args.log_start "
                             f"{log_start!r}")
    if "hyperparams" in d:
        check_hyperparams(d["hyperparams"], args["algo"], f"{where}: hyperparams")
    files = d.get("files", {})
    for role, entry in files.items():
        at = f"{where}: files.{role}"
        if role not in ROLES:
            raise ValueError(f"{where}: files: unknown role {role!r} (known: {', '.join(ROLES)})")
        if not (isinstance(entry, dict) and set(entry) == {"path", "sha256"}):
            raise ValueError(f"{at}: expected {{\"path\": ..., \"sha256\": ...}}, got {entry!r:.80}")
        name = entry["path"]
        if not (isinstance(name, str) and name and name == Path(name).name and not name.startswith(".")
                and "\\" not in name):
            raise ValueError(f"{at}: path: expected a file name of the model's directory, got {name!r:.80}")
        if not (isinstance(entry["sha256"], str) and _SHA.fullmatch(entry["sha256"])):
            raise ValueError(f"{at}: sha256: expected 64 lowercase hexadecimal digits, got {entry['sha256']!r:.80}")
    if need_files and "model" not in files:
        raise ValueError(f"{where}: files: no model")
    if "vecnormalize" in files and not files["vecnormalize"]["path"].endswith((".json", ".pkl")):
        raise ValueError(f"{where}: files.vecnormalize: expected a .json (or trusted .pkl) file, got "
                         f"{files['vecnormalize']['path']!r}")
    return d


def manifest_candidates(model_path) -> list[Path]:
    """Where the manifest of a model file may be: ``<stem>.run.json``, then ``run.json`` beside it."""
    p = Path(model_path)
    return [p.with_name(p.stem + ".run.json"), p.with_name(MANIFEST)]


def read_manifest(model_path) -> tuple[dict, Path]:
    """The checked manifest of a model file (the first of ``manifest_candidates`` that exists),
    which must name that file as its model; (manifest, its path)."""
    p = Path(model_path)
    m = next((c for c in manifest_candidates(p) if c.exists()), None)
    if m is None:
        raise ValueError(f"{p}: no manifest ({' or '.join(c.name for c in manifest_candidates(p))} beside it) "
                         "records what the model is and the digests of its files")
    d = check_manifest(parse_json(read_bytes(m, MAX_JSON_BYTES, "manifest"), str(m)), str(m))
    if d["files"]["model"]["path"] != p.name:
        raise ValueError(f"{m}: names the model {d['files']['model']['path']!r}, not {p.name!r}")
    return d, m


def read_named(directory, d: dict, role: str, where: str, limit: int = MAX_MODEL_BYTES) -> bytes:
    """The bytes of the file of ``role`` that manifest ``d`` (at ``where``) names, in ``directory``,
    checked against its sha256."""
    entry = d["files"][role]
    p = Path(directory) / entry["path"]
    if not p.is_file():
        raise ValueError(f"{p}: missing ({where} names it as the {role} file)")
    data = read_bytes(p, limit, f"{role} file")
    if sha256_bytes(data) != entry["sha256"]:
        raise ValueError(f"{p}: not the {role} file {where} names (sha256 differs): a file of another model, or "
                         "altered")
    return data


def norm_candidates(model_path) -> list[Path]:
    """The normalisation files a model file may have beside it (newest format first): the
    directory's ``vecnormalize``, ``<stem>_vecnormalize``, or a checkpoint's
    ``<prefix>_vecnormalize_<n>_steps`` (each .json, then .pkl)."""
    p = Path(model_path)
    stems = [p.with_name("vecnormalize"), p.with_name(p.stem + "_vecnormalize")] if p.name == "model.zip" else \
        [p.with_name(p.stem + "_vecnormalize")]
    if p.stem.endswith("_steps") and p.stem.count("_") >= 2:
        head, n, _ = p.stem.rsplit("_", 2)
        stems.append(p.with_name(f"{head}_vecnormalize_{n}_steps"))
    return [s.with_name(s.name + ext) for s in stems for ext in (".json", ".pkl")]


def files_entry(paths: dict) -> dict:
    """``files`` of a manifest: role -> {"path": the file's name, "sha256"} for role -> path."""
    return {role: {"path": Path(f).name, "sha256": sha256_file(f)} for role, f in paths.items()}


def write_manifest(path, content: dict, files: dict, indent: int = 2) -> dict:
    """``content`` with ``files`` (role -> path, ``files_entry``) as a checked manifest, written
    atomically to ``path``; returns it."""
    d = {**content, "files": files_entry(files)}
    check_manifest(json.loads(json.dumps(d, default=str)), str(path))
    write_atomic(path, json.dumps(d, indent=indent, default=str))
    return d
