"""The loader of saved SB3 models, read as data (``model_dir``), and the policy it returns.

``load_sb3_policy(path)``: a saved model's manifest (``<model>.run.json`` or ``run.json``
beside it) checked first, then the digests of the files it names, then the model rebuilt
without unpickling (``model_dir.load_model``) for the env of the manifest's task and env
kwargs, its probe and frame stack, with its ``VecNormalize`` statistics: an ``SB3Policy``
(``predict`` normalises the raw observation, acts deterministically) or, for a run trained
with a probe, a ``probe_first.ProbeFirstPolicy``. ``run_summary``, ``algo_of``,
``find_vecnormalize``: what a model file's manifest says; ``learning_curves(dirs)``: the
evaluation history of run directories (``eval/heat.npz``).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
from stable_baselines3.common.vec_env import VecMonitor

from slider_env.sb3 import SB3VecEnv

from . import components, task_spec
from .config import check_env_kwargs
from .model_dir import (
    MAX_JSON_BYTES,
    TRUST,
    check_manifest,
    load_model,
    load_vecnormalize,
    manifest_candidates,
    norm_candidates,
    parse_json,
    read_bytes,
    read_manifest,
    read_named,
)


def check_env_kwargs_of(task: str, env_kwargs: dict, where: str) -> None:
    """Env kwargs of ``config.FILE_ENV_KWARGS`` whose values the task's env accepts (the bank file
    is not opened); one-line ``ValueError`` naming ``where``."""
    check_env_kwargs(env_kwargs, where)
    kw = {k: v for k, v in env_kwargs.items() if k not in ("bank_file", "max_episode_steps")}
    try:
        components(task, kw)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {' '.join(str(e).split())}") from None


def probing(venv, probe: float | None, pair_view: bool = False, log_start: bool = False):
    """``venv`` in ``ProbeFirstVecEnv`` when a probe is given or ``pair_view`` (the last two
    views, nothing forced; ``log_start``: the first action on a log scale)."""
    if probe is None and not pair_view:
        return venv
    from .probe_first import ProbeFirstVecEnv

    base = venv.venv if isinstance(venv, VecMonitor) else venv
    return ProbeFirstVecEnv(venv, probe, base.venv.two_amp_max, log_start)


class SB3Policy:
    """An SB3 model whose ``predict`` normalises the raw observation with the saved
    ``VecNormalize`` statistics (training off) and acts deterministically.

    ``frame_stack`` k > 1 (a run.json's "frame_stack"): the model reads the last k normalised
    observations concatenated, oldest first, zeros before the episode's first (SB3's
    ``VecFrameStack``); the stack is the SB3 ``state`` that ``predict`` returns and takes back
    ([K, k x dim], cleared on ``episode_start``)."""

    def __init__(self, model, vecnormalize=None, path: str = "", frame_stack: int = 1):
        self.model, self.vecnormalize, self.path = model, vecnormalize, path
        self.name = type(model).__name__.lower()
        if isinstance(frame_stack, bool) or not isinstance(frame_stack, int) or frame_stack < 1:
            raise ValueError(f"frame_stack must be an integer >= 1, got {frame_stack!r}")
        self.frame_stack = frame_stack

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        o = np.asarray(obs, dtype=np.float32)
        if self.vecnormalize is not None:
            o = self.vecnormalize.normalize_obs(o).astype(np.float32)
        if self.frame_stack == 1:
            return self.model.predict(o, state=state, episode_start=episode_start, deterministic=deterministic)
        single = o.ndim == 1
        ob = o[None, :] if single else o
        K, d = ob.shape
        width = self.frame_stack * d
        buf = np.zeros((K, width), np.float32) if state is None else \
            np.array(state, dtype=np.float32).reshape(K, width)
        if state is not None and episode_start is not None:
            buf[np.asarray(episode_start, dtype=bool).reshape(K)] = 0.0
        buf = np.concatenate([buf[:, d:], ob], axis=1)
        action, _ = self.model.predict(buf[0] if single else buf, deterministic=deterministic)
        return action, buf


def find_vecnormalize(model_path: str) -> str | None:
    """The normalisation file of a model: the one its manifest names, else (no valid manifest) the
    first of ``model_dir.norm_candidates`` that exists, else None. Nothing is checked or read:
    ``load_sb3_policy`` does that."""
    try:
        run, _ = read_manifest(model_path)
    except ValueError:
        return next((str(c) for c in norm_candidates(model_path) if c.is_file()), None)
    entry = run["files"].get("vecnormalize")
    return None if entry is None else str(Path(model_path).with_name(entry["path"]))


def run_summary(path: str | Path) -> dict:
    """The run.json beside a model file (``model_dir.manifest_candidates``) or in a run directory,
    checked (``model_dir.check_manifest``; its digests are checked when the model loads); {} if
    there is none; one-line ``ValueError`` if it is malformed."""
    p = Path(path)
    m = next((c for c in ([p / "run.json"] if p.is_dir() else manifest_candidates(p)) if c.is_file()), None)
    if m is None:
        return {}
    return check_manifest(parse_json(read_bytes(m, MAX_JSON_BYTES, "manifest"), str(m)), str(m), need_files=False)


def algo_of(path: str) -> str | None:
    """The algorithm of a model file: its run.json's, else (none) read from the archive's JSON
    (RecurrentPPO's policy module), else None."""
    algo = run_summary(path).get("args", {}).get("algo")
    if algo:
        return algo
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
        return "ppo_lstm" if "recurrent" in str(data.get("policy_class", {}).get("__module__", "")) else None
    except (OSError, KeyError, ValueError, AttributeError, zipfile.BadZipFile):
        return None


def load_sb3_policy(path: str, task: str | None = None, env_kwargs: dict | None = None,
                    frame_stack: int | None = None, trust_pickle: bool = False):
    """A saved model with its ``VecNormalize`` statistics, read as data (``model_dir``): its
    manifest (``<model>.run.json`` or ``run.json`` beside it) checked first, then the digests of
    the files it names, then the model rebuilt without unpickling (``model_dir.load_model``) for
    the env of the manifest's task and env kwargs (``bank_file`` left out), its probe and frame
    stack. ``task``, ``env_kwargs`` and ``frame_stack``, when given, must be the manifest's (a
    one-line ``ValueError`` names both otherwise), and so must the observation layout. A
    normalisation file beside the model that the manifest does not name is refused; a pickled one
    (an earlier version's) is read only with ``trust_pickle``. Returns an ``SB3Policy``, or a
    ``probe_first.ProbeFirstPolicy`` for a run trained with a probe (its args.probe) or on the
    last two views (its args.pair_view)."""
    from stable_baselines3.common.vec_env import VecFrameStack

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"no such model file {str(path)!r}")
    run, mpath = read_manifest(p)
    args = run["args"]
    own = {k: v for k, v in run["env_kwargs"].items() if k != "bank_file"}
    if task is not None and task != args["task"]:
        raise ValueError(f"{p}: a model of the task {args['task']!r} (its {mpath.name}), not of {task!r}")
    if env_kwargs is not None:
        kw = {k: v for k, v in env_kwargs.items() if k != "bank_file"}
        if kw.get("observation", "full") != own.get("observation", "full"):
            raise ValueError(f"{p}: a model of the {own.get('observation', 'full')!r} observation (its {mpath.name}), "
                             f"not of the {kw.get('observation', 'full')!r} one")
        if kw != own:
            raise ValueError(f"{p}: a model of the env kwargs {own} (its {mpath.name}), not of {kw}")
    fs = run.get("frame_stack", 1)
    if frame_stack is not None and frame_stack != fs:
        raise ValueError(f"{p}: a model of {fs} stacked observations (its {mpath.name}), not of {frame_stack!r}")
    norm = run["files"].get("vecnormalize")
    stray = next((c for c in norm_candidates(p) if c.exists() and (norm is None or c.name != norm["path"])), None)
    if stray is not None:
        raise ValueError(f"{stray}: a normalisation file beside the model that {mpath.name} does not name "
                         "(a leftover, or a file of another model?), refused")
    if norm is not None and norm["path"].endswith(".pkl") and not trust_pickle:
        raise ValueError(f"{p.with_name(norm['path'])}: a pickle file, refused: {TRUST}")
    model_bytes = read_named(p.parent, run, "model", str(mpath))
    norm_bytes = None if norm is None else read_named(p.parent, run, "vecnormalize", str(mpath), MAX_JSON_BYTES)
    check_env_kwargs_of(args["task"], own, f"{mpath}: env_kwargs")
    probe, pair_view, log_start = args.get("probe"), args.get("pair_view", False), args.get("log_start", False)
    venv = SB3VecEnv.from_id(task_spec(args["task"]).env_id, 1, **own)
    if probe is not None:
        from .probe_policies import check_probe

        try:
            check_probe(probe, venv.venv.two_amp_max)
        except ValueError as e:
            raise ValueError(f"{mpath}: args.probe: {e}") from None
    seen = probing(venv, probe, pair_view, log_start)
    space = seen.observation_space if fs == 1 else VecFrameStack(seen, fs).observation_space
    model = load_model(model_bytes, args["algo"], space, venv.action_space, str(p))
    vn = None
    if norm_bytes is not None:
        vn = load_vecnormalize(p.with_name(norm["path"]), seen, training=False, trust_pickle=trust_pickle,
                               data=norm_bytes)
        vn.training = vn.norm_reward = False
    if probe is not None or pair_view:
        from .probe_first import ProbeFirstPolicy

        return ProbeFirstPolicy(model, vn, probe, venv.venv.two_amp_max, str(path), log_start)
    if vn is None:
        venv.close()
    return SB3Policy(model, vn, str(path), fs)


def learning_curves(run_dirs) -> list[dict]:
    """The evaluation history of run directories (``<run>/eval/heat.npz`` and ``run.json``)."""
    out = []
    for d in sorted(run_dirs):
        f = Path(d) / "eval" / "heat.npz"
        if not f.is_file():
            continue
        z, run = np.load(f, allow_pickle=False), run_summary(d)
        args, kw = run.get("args", {}), run.get("env_kwargs", {})
        out.append({"run": str(d), "algo": args.get("algo", "?"), "task": args.get("task", "?"),
                    "seed": args.get("seed"), "observation": kw.get("observation", "full"),
                    "bank": Path(kw["bank_file"]).stem if kw.get("bank_file") else "",
                    "wall_s": run.get("wall_s"), "timesteps": z["timesteps"].tolist(),
                    "mean_heat": z["heat"].mean(axis=1).tolist(), "success_rate": z["success"].mean(axis=1).tolist()})
        if args.get("probe") is not None:
            out[-1]["probe"] = args["probe"]
        for k in ("pair_view", "log_start"):
            if args.get(k):
                out[-1][k] = True
        if args.get("init_from"):
            out[-1]["init_from"] = args["init_from"]
    return out
