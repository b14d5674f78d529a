"""Rollouts on bank entries and the per-state cache of their results.

``rollout(policy, env, bank, index)``: one episode of a ``gym.make`` env from a bank entry
(``slider_env.benchmark.run_episodes``, the benchmark's loop, on the env as a batch of one).

Per-state results (``state_results``): the searches and the evaluation run a job on each bank
entry: "outcomes" (success, heat and half-cycles of a list of policy specs' episodes) or
"episode" (one policy's episode with its trace). Missing states are computed in chunks on
``slider_env.parallel.parallel_map`` (``workers`` processes: the argument, else
``$SLIDER_CHAIN_AGENT_WORKERS``, else 1); each state's result is a JSON file in
``cache_dir()/<job>/`` named by the hash of the job, the env id, its registration and env
kwargs, the bank, the state's bits (``Bank.fingerprint``), the payload (policy specs, with a
model file's digest) and the exact solver's version: neither results nor keys depend on the
chunking or the number of workers. A file holds ``{"key": <its cache key>, "sha256": <the
SHA-256 of the result's canonical JSON>, "record": <the result>}`` (``seal``), written
atomically. On read (``_read``) the key must be the file's own (a result copied from another
state's file is refused), the checksum must match the result (a changed value, however
plausible, is refused) and the result must have its job's fields, lengths, types and finite
values (``_valid``); a file that fails, or one of the earlier format without a checksum, is
recomputed, with one ``AgentCacheWarning`` per call naming how many and the first. The checksum
guards against damage and mistakes (an edited, truncated or misplaced file), not against
someone who recomputes it: the cache is the user's own. ``use_cache=False`` only skips reading.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Sequence

import numpy as np

from slider_env.benchmark.rollout import ACTION_NOISE, TRACES, OneEnv, run_episodes
from slider_env.parallel import ParallelMapError, parallel_map
from slider_env.physics.layout import EXACT_SOLVER_VERSION

from . import components, make_env, task_spec
from .registry import make_policy


def banks_of(task: str, env_kwargs: dict | None = None) -> dict:
    return components(task, env_kwargs).start.banks


# ---------------------------------------------------------------------------------- cache
def cache_dir() -> Path:
    """The agents' cache: ``$SLIDER_CHAIN_AGENTS_CACHE``, else ``$XDG_CACHE_HOME/slider-chain/agents``,
    else ``~/.cache/slider-chain/agents`` (beside the banks' cache, ``slider_env.envs.banks.cache_dir``);
    created if missing."""
    d = os.environ.get("SLIDER_CHAIN_AGENTS_CACHE")
    xdg = os.environ.get("XDG_CACHE_HOME")
    p = Path(d) if d else (Path(xdg) if xdg else Path.home() / ".cache") / "slider-chain" / "agents"
    p.mkdir(parents=True, exist_ok=True)
    return p


def cache_key(*parts) -> str:
    """Hash of a result's inputs and the exact solver's version."""
    return hashlib.sha256(json.dumps(("solver", EXACT_SOLVER_VERSION) + tuple(parts), sort_keys=True,
                                     default=str).encode()).hexdigest()[:20]


def agent_workers(workers=None) -> int:
    """Processes of the searches: ``workers``, else ``$SLIDER_CHAIN_AGENT_WORKERS``, else 1."""
    if workers is None:
        text = os.environ.get("SLIDER_CHAIN_AGENT_WORKERS") or "1"
        workers = int(text) if text.strip().isdigit() else text
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers (or $SLIDER_CHAIN_AGENT_WORKERS) must be an integer >= 1, got {workers!r}")
    return workers


# ---------------------------------------------------------------------------------- rollouts
@dataclass
class Episode:
    """One episode's outcome and per-half-cycle trace."""

    index: int
    success: bool
    heat: float
    steps: int
    work: float
    dissipation: float
    displacement: float
    truncated: bool
    two_amp: list = field(default_factory=list)
    x: list = field(default_factory=list)
    heat_steps: list = field(default_factory=list)


def rollout(policy, env, bank: str, index: int, trace: bool = True, replica: int = 0,
            noise: float = ACTION_NOISE) -> Episode:
    """One episode from bank entry ``index`` of a ``gym.make`` env, deterministic actions, until
    it ends: ``slider_env.benchmark.run_episodes`` on the env as a batch of one (the benchmark's
    loop; ``replica`` and ``noise`` as there)."""
    rec = run_episodes(policy, OneEnv(env), [(bank, index)], replica=replica, noise=noise, trace=trace)[0]
    return Episode(**rec)


def run_bank(policy, task: str, bank: str = "eval", indices: Sequence[int] | None = None,
             env_kwargs: dict | None = None, trace: bool = True, env=None) -> list[Episode]:
    """``rollout`` on every entry of ``indices`` (default: the whole bank, in order)."""
    own = env is None
    env = make_env(task, **(env_kwargs or {})) if own else env
    try:
        if indices is None:
            indices = range(len(env.unwrapped.banks[bank]))
        return [rollout(policy, env, bank, i, trace) for i in indices]
    finally:
        if own:
            env.close()


def start_observations(task: str, bank: str, indices=None, env_kwargs: dict | None = None) -> np.ndarray:
    """The reset observation [S, dim] of bank entries (default: all), in order."""
    env = make_env(task, **(env_kwargs or {}))
    try:
        if indices is None:
            indices = range(len(env.unwrapped.banks[bank]))
        return np.stack([env.reset(options={"bank": bank, "index": int(i)})[0] for i in indices])
    finally:
        env.close()


# ---------------------------------------------------------------------------------- per-state results
def _outcomes_job(env, bank, i, specs, policy) -> dict:
    eps = [rollout(policy(s), env, bank, i, trace=False) for s in specs]
    return {"success": [e.success for e in eps], "heat": [e.heat for e in eps], "steps": [e.steps for e in eps]}


def _episode_job(env, bank, i, spec, policy) -> dict:
    pol = {k: v for k, v in spec.items() if k not in ("replica", "noise")}
    return asdict(rollout(policy(pol), env, bank, i, replica=int(spec.get("replica", 0)),
                          noise=float(spec.get("noise", ACTION_NOISE))))


JOBS = {"outcomes": _outcomes_job, "episode": _episode_job}
#: Most states per work item of each job (the results are per state: chunking changes nothing).
CHUNK = {"outcomes": 2, "episode": 16}


def _real(v, lo=-math.inf) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= lo


def _count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 1


def _valid(job: str, rec, index: int, payload) -> bool:
    """Whether a cached per-state result has its job's fields, lengths, types and finite values."""
    if not isinstance(rec, dict):
        return False
    if job == "outcomes":
        return (sorted(rec) == ["heat", "steps", "success"] and all(isinstance(rec[k], list) and len(rec[k]) ==
                                                                    len(payload) for k in rec)
                and all(isinstance(v, bool) for v in rec["success"]) and all(_real(v, 0.0) for v in rec["heat"])
                and all(_count(v) for v in rec["steps"]))
    traces = [rec.get(k) for k in TRACES]
    return (sorted(rec) == sorted(f.name for f in fields(Episode)) and rec["index"] == index and _count(rec["steps"])
            and all(isinstance(t, list) and len(t) == rec["steps"] and all(map(_real, t)) for t in traces)
            and isinstance(rec["success"], bool) and isinstance(rec["truncated"], bool) and _real(rec["heat"], 0.0)
            and all(_real(rec[k]) for k in ("work", "dissipation", "displacement")))


class AgentCacheWarning(UserWarning):
    """Cached per-state results were damaged, altered, misplaced or of an earlier format, and are
    being recomputed."""


def _canonical(rec) -> bytes:
    return json.dumps(rec, sort_keys=True, separators=(",", ":")).encode()


def seal(key: str, rec) -> str:
    """The cache file's text of result ``rec`` under ``key`` (module docstring)."""
    return json.dumps({"key": key, "sha256": hashlib.sha256(_canonical(rec)).hexdigest(), "record": rec})


def _read(path: Path, job: str, index: int, payload) -> tuple:
    """(the cached result, None) if ``path`` holds a sound one (module docstring), else (None,
    why: None for a missing file, else what is wrong with it)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None, None
    except OSError as e:
        return None, f"unreadable ({e.strerror or e})"
    try:
        d = json.loads(text)
    except ValueError:
        return None, "not JSON (truncated?)"
    if not (isinstance(d, dict) and set(d) == {"key", "sha256", "record"}):
        return None, "of an earlier format, without a checksum" if isinstance(d, dict) and "key" not in d \
            else "not a sealed record"
    if d["key"] != path.stem:
        return None, f"the record of another key ({str(d['key'])[:20]!r})"
    if hashlib.sha256(_canonical(d["record"])).hexdigest() != d["sha256"]:
        return None, "its checksum does not match its record (altered)"
    if not _valid(job, d["record"], index, payload):
        return None, "a record without its job's fields, lengths, types or finite values"
    return d["record"], None


def _state_chunk(item) -> list:
    """Worker: a job on a chunk of requests (bank, index, payload, env kwargs, cache path), each
    result written to its cache file; one env per env kwargs, one policy per (env, spec)."""
    job, task, requests = item
    envs, policies, out = {}, {}, []
    try:
        for bank, i, payload, env_kwargs, path in requests:
            ek = json.dumps(env_kwargs, sort_keys=True)
            if ek not in envs:
                envs[ek] = make_env(task, **env_kwargs)
            env = envs[ek]

            def policy(spec):
                k = (ek, json.dumps(spec, sort_keys=True))
                if k not in policies:
                    policies[k] = make_policy(spec, env, task)
                return policies[k]

            out.append(JOBS[job](env, bank, i, payload, policy))
            tmp = f"{path}.{os.getpid()}.tmp"
            try:
                Path(tmp).write_text(seal(Path(path).stem, out[-1]))
                os.replace(tmp, path)
            except OSError:  # a read-only or full cache: the result is still returned
                Path(tmp).unlink(missing_ok=True)
        return out
    finally:
        for env in envs.values():
            env.close()


def state_results(job: str, task: str, requests: Sequence[tuple], workers=None, use_cache: bool = True,
                  progress: bool = False, desc: str = "") -> list:
    """The results of ``job`` for ``requests`` = (bank, index, payload, env kwargs) tuples, in
    order: cached ones read, the others computed in parallel (module docstring)."""
    spec, d = task_spec(task), cache_dir() / job
    d.mkdir(exist_ok=True)
    reqs, paths = [], []
    for bank, i, payload, env_kwargs in requests:
        b = banks_of(task, env_kwargs)[bank]
        if not 0 <= int(i) < len(b):
            raise ValueError(f"bank {bank!r} has entries 0..{len(b) - 1}, not {i!r}")
        reqs.append((bank, int(i), payload, dict(env_kwargs or {})))
        paths.append(d / f"{cache_key(job, spec.env_id, spec.kwargs, reqs[-1][3], bank, b.fingerprint([i]), payload)}.json")
    read = [_read(p, job, r[1], r[2]) if use_cache else (None, None) for p, r in zip(paths, reqs)]
    out = [r for r, _ in read]
    bad = [(p, why) for p, (_, why) in zip(paths, read) if why is not None]
    if bad:
        warnings.warn(f"{len(bad)} cached {job} result(s) in {str(bad[0][0].parent)!r} are damaged, altered or of "
                      f"an earlier format (first: {bad[0][0].name}: {bad[0][1]}); recomputing them",
                      AgentCacheWarning, stacklevel=2)
    todo = [k for k, r in enumerate(out) if r is None]
    if todo:
        w = agent_workers(workers)
        n = max(math.ceil(len(todo) / CHUNK[job]), min(len(todo), 4 * w))
        parts = [p for p in np.array_split(np.array(todo), n) if len(p)]
        items = [(job, task, [(*reqs[k], str(paths[k])) for k in p]) for p in parts]
        try:
            res = parallel_map(_state_chunk, items, workers=w, progress=progress, unit="chunk",
                               desc=desc or f"{job}: {len(todo)} states ({task})")
        except ParallelMapError as e:
            err = e.errors[0]
            raise ValueError(f"{desc or job}: {err.type}: {err.message}") from None
        for p, r in zip(parts, res):
            for k, v in zip(p, r):
                out[k] = v
    return out
