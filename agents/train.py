"""Train PPO, SAC or RecurrentPPO (stable-baselines3, sb3-contrib) on a slider-chain task, and load
the models back. CleanRL style: one dataclass of arguments (``config.Args``), then one function
that reads top to bottom.

    slider-chain train --algo ppo --task unjam --timesteps 200000 --seed 1 --out runs/ppo_unjam_s1

What ``train`` does:

1. Hyperparameters: the task's file (``config.hyperparams_path``) or ``hyperparams``, then
   ``overrides`` on top (``lin_<x>``: a linear schedule from x to 0); the run's record
   (``config.run_record``) is checked against what ``out`` holds (``config.check_run_dir``).
   The directory is locked while the run writes there (``outputs.DirectoryLock``): a second
   ``train`` of it, ``resume`` or not, is refused naming the first one's pid; the kernel
   releases the lock when that process ends, however it ends.
2. The training env: the native batched vector env through ``SB3VecEnv`` on the "train" bank,
   in ``VecMonitor`` and ``VecNormalize``; the model is built before anything is written (a value
   its constructor refuses is a one-line ``ValueError``).
3. The eval env: ``SB3VecEnv`` with ``start_order=BankOrder(eval_bank, eval_start, ...)`` (sub-env
   i of K plays entries eval_start + i, + i + K, ...; every evaluation replays the same
   ``n_eval_episodes``; eval_start None: 384 where the context varies, so that monitoring never
   plays the reported held-out entries 0-383, else 0), with the training statistics copied in at
   each evaluation, ``training=False`` and ``norm_reward=False``. It monitors only: the reported model is the
   final one (``model.zip``); ``best/best_model.zip`` is kept for inspection.
4. Not resumable (default): ``HeatEvalCallback`` (SB3's ``EvalCallback`` with each episode's heat
   and success, ``<out>/eval/heat.npz``) every ``eval_freq`` steps and checkpoints (model,
   VecNormalize statistics as JSON and a manifest ``<prefix>_<n>_steps.run.json``: each loads as a
   model directory does) every ``checkpoint_freq`` steps in ``<out>/checkpoints``.
5. ``resume=True``: every ``checkpoint_freq`` steps the whole learning state is saved atomically in
   ``<out>/resume/`` (model with optimiser, VecNormalize statistics (JSON), SAC's replay buffer
   (``.npz``), the learning curve, the step count and wall/CPU time; ``resume.tmp`` swapped in by
   renames; read back without unpickling, ``model_dir``). A run
   started again with the same ``out`` continues from there (``reset_num_timesteps=False``; the
   env reset and the RNGs re-seeded with seed + steps done: a valid continuation, not a bit-for-bit
   copy). A completed run (``run.json`` ``"completed": true``) is skipped, unless
   ``total_timesteps`` is now larger: then it continues from its final checkpoint (the old
   run.json kept as ``run.<steps>.json``). Checkpoints are taken at rollout starts, so every step
   counted has been learned from. ``stop_after`` stops an invocation after a checkpoint, as a
   kill would. The learning curve (``CurveCallback``) evaluates every ``eval_freq`` steps by step
   count, so a resumed run keeps the same evaluation points.
6. At the end: ``<out>/model.zip``, ``<out>/vecnormalize.json`` and ``<out>/run.json``, the
   manifest (``model_dir``: arguments, record, hyperparameters, wall time, versions, last
   evaluation, and the sha256 of the model and statistics files).

``probe`` (2A): every episode of the training and eval envs starts with a forced probing
half-cycle and the observation is the last two views (``probe_first.ProbeFirstVecEnv``); the
run.json's ``args.probe`` makes ``load_sb3_policy`` return a ``probe_first.ProbeFirstPolicy``,
which plays the same in the plain env. ``pair_view``: the same observation without the forced
half-cycle (the probe as an action: the agent's first swing is its own); ``log_start``: that
first action read on a log scale. ``init_from``: a saved model (its manifest and digests checked,
nothing unpickled) of the same algo, task, hyperparameters and env kwargs whose weights,
optimisers and normalisation statistics start the run (an empty replay buffer, the step count
at 0): SAC trained with a forced probe, continued with the probe released.

Threads: torch uses ``torch_threads`` (default 1); ``numba_threads`` (default None: leave it)
calls ``numba.set_num_threads`` for the vector env's parallel step.

``load_sb3_policy(path)``: a saved model read as data (``model_dir``: its manifest checked first,
then the digests of its files; nothing unpickled) with its ``VecNormalize`` statistics, as an
``SB3Policy`` whose ``predict`` normalises the raw observation. ``learning_curves(dirs)``: the
curves of run directories (``eval/heat.npz``).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import asdict
from dataclasses import replace as _with
from pathlib import Path

import gymnasium
import numba
import numpy as np
import stable_baselines3
import torch
import torch.nn as nn
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import (
    CallbackList,
)
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import (
    VecMonitor,
    VecNormalize,
)

from slider_env.sb3 import BankOrder, SB3VecEnv

from . import components, task_spec
from .callbacks import (  # noqa: F401
    CurveCallback,
    HeatEvalCallback,
    ModelCheckpointCallback,
    ProgressLogCallback,
    ResumeCallback,
    SaveBestCallback,
)
from .config import (
    ALGOS,
    EVAL_START_VARYING,
    Activation,
    Args,
    check_env_kwargs,
    check_hyperparams,
    check_run_dir,
    clear_run_dir,
    hyperparams_path,
    is_complete,
    latest_checkpoint,
    load_hyperparams,
    run_record,
)
from .model_dir import (
    MAX_JSON_BYTES,
    NORM_FILE,
    PICKLE_FILE,
    TRUST,
    load_model,
    load_replay_buffer,
    load_vecnormalize,
    parse_json,
    read_bytes,
    read_manifest,
    read_named,
    save_vecnormalize,
    write_manifest,
)
from .outputs import DirectoryLock, save_model, write_file
from .sb3_policy import (  # noqa: F401
    SB3Policy,
    algo_of,
    check_env_kwargs_of,
    find_vecnormalize,
    learning_curves,
    load_sb3_policy,
    probing,
    run_summary,
)

ALGO_CLASSES = {"ppo": PPO, "sac": SAC, "ppo_lstm": RecurrentPPO}


# ---------------------------------------------------------------------------------- hyperparameters
def resolve_hyperparams(hp: dict, algo: str, where: str = "hyperparameters") -> tuple[dict, dict]:
    """A zoo section checked (``config.check_hyperparams``: parsed, never evaluated) and split into
    (run settings, algorithm kwargs): activations as torch.nn classes, ``lin_<x>`` as linear
    schedules from x to 0, a ``train_freq`` list as a tuple, ``normalize`` as VecNormalize kwargs
    (default: observations and rewards). ``where`` names the source in errors."""
    run, hp = check_hyperparams(hp, algo, where)
    pk = hp.get("policy_kwargs")
    if pk is not None and isinstance(pk.get("activation_fn"), Activation):
        pk["activation_fn"] = getattr(nn, pk["activation_fn"].name)
    for k in ("learning_rate", "clip_range"):
        v = hp.get(k)
        if isinstance(v, str) and v.startswith("lin_"):
            hp[k] = (lambda x0: lambda progress_remaining: progress_remaining * x0)(float(v[4:]))
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    run["normalize"] = run.get("normalize", {"norm_obs": True, "norm_reward": True})
    return run, hp


def check_overrides(algo: str, overrides: dict) -> None:
    """Every ``--set`` key is a run setting or a hyperparameter of ``config.HYPERPARAMS[algo]`` (or
    ``policy_kwargs``), with a value of its type and range (``config.check_hyperparams``)."""
    check_hyperparams(overrides, algo, "--set")


# ---------------------------------------------------------------------------------- envs


def make_train_monitor(task: str, num_envs: int, seed: int, env_kwargs: dict, probe: float | None = None,
                       pair_view: bool = False, log_start: bool = False):
    venv = SB3VecEnv.from_id(task_spec(task).env_id, num_envs, bank="train", **env_kwargs)
    venv.seed(seed)
    return probing(VecMonitor(venv), probe, pair_view, log_start)


def make_eval_env(task: str, num_envs: int, env_kwargs: dict, normalize: dict, bank: str = "eval",
                  start: int = 0, probe: float | None = None, pair_view: bool = False,
                  log_start: bool = False) -> VecNormalize:
    venv = SB3VecEnv.from_id(task_spec(task).env_id, num_envs, **env_kwargs)
    size = len(venv.venv.banks[bank])
    if not 0 <= start < size:
        raise ValueError(f"eval_start must be in 0..{size - 1}, got {start!r}")
    venv.start_order = BankOrder(bank, start, size, num_envs)
    return VecNormalize(probing(VecMonitor(venv), probe, pair_view, log_start), training=False, **{**normalize, "norm_reward": False})


# ---------------------------------------------------------------------------------- callbacks


# ---------------------------------------------------------------------------------- train
def train(args: Args) -> dict:
    """Train one model; returns the run summary written to ``<out>/run.json``. The run directory
    is locked while the run writes there (``outputs.DirectoryLock``: a second ``train`` of the same
    directory, ``--resume`` or not, is refused naming this process's pid)."""
    with DirectoryLock(args.out, "--out"):
        return _train(args)


def _resolve(args: Args) -> dict:
    """The arguments checked and resolved: the hyperparameter file and its section with the
    overrides (``raw``), run settings and algorithm kwargs, the env kwargs, the budget and the
    run's record (``config.run_record``), before anything is built or written."""
    if args.algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {args.algo!r}")
    spec = task_spec(args.task)
    env_id = spec.env_id
    if args.eval_start is None:
        args = _with(args, eval_start=EVAL_START_VARYING if spec.varies else 0)
    if args.observation not in ("full", "partial"):
        raise ValueError(f"observation must be 'full' or 'partial', got {args.observation!r}")
    if args.probe is not None and args.algo == "ppo_lstm":
        raise ValueError("probe: the probing wrapper feeds the last two views to a feed-forward policy "
                         "(algo ppo or sac), not ppo_lstm")
    if args.pair_view and (args.probe is not None or args.algo == "ppo_lstm"):
        raise ValueError("pair_view: the last two views without a forced probe, for a feed-forward policy "
                         f"(algo ppo or sac, probe None), got algo {args.algo!r}, probe {args.probe!r}")
    init = None
    if args.init_from is not None:
        init = _init_source(args)
    if args.log_start and not args.pair_view:
        raise ValueError("log_start: a log-scaled first action is the pair view's episode-start phase: "
                         "set pair_view too")
    hp_file = args.hyperparams or hyperparams_path(args.algo, args.task, args.observation)
    raw = load_hyperparams(hp_file, env_id)
    check_overrides(args.algo, args.overrides)
    raw.update(args.overrides)
    run, algo_kwargs = resolve_hyperparams(raw, args.algo, str(hp_file))
    # "is None", not "or": an explicit 0 must be refused below, not replaced by the default
    num_envs = int(args.num_envs if args.num_envs is not None else run.get("n_envs", 8))
    total = int(args.total_timesteps if args.total_timesteps is not None else run.get("n_timesteps", 100_000))
    if num_envs < 1 or total < 1:
        raise ValueError(f"num_envs and total_timesteps must be >= 1, got {num_envs}, {total}")
    if args.n_eval_episodes % args.eval_envs:
        raise ValueError(f"eval_envs ({args.eval_envs}) must divide n_eval_episodes ({args.n_eval_episodes})")
    if args.stop_after is not None and (not args.resume or args.stop_after < 1):
        raise ValueError(f"stop_after needs resume=True and must be >= 1, got {args.stop_after!r}")
    if args.resume and args.checkpoint_freq < 1:
        raise ValueError(f"resume=True needs checkpoint_freq >= 1, got {args.checkpoint_freq}")
    check_env_kwargs(args.env_kwargs, "env_kwargs")
    env_kwargs = {**run.get("env_kwargs", {}), **args.env_kwargs}
    if args.observation != "full":
        env_kwargs["observation"] = args.observation
    if env_kwargs.get("observation", "full") != args.observation:
        raise ValueError(f"the env kwargs of {hp_file} and --env-kwargs set the observation "
                         f"{env_kwargs['observation']!r}, not the run's {args.observation!r} (--observation)")
    check_env_kwargs_of(args.task, env_kwargs, "env kwargs")
    if args.probe is not None:
        from .probe_policies import check_probe

        check_probe(args.probe, components(args.task, env_kwargs).action.two_amp_max)
    return {"args": args, "spec": spec, "hp_file": hp_file, "raw": raw, "run": run, "algo_kwargs": algo_kwargs,
            "num_envs": num_envs, "total": total, "env_kwargs": env_kwargs,
            "record": _checked_init(init, run_record(args, env_id, env_kwargs, raw)), "init": init}


def _checked_init(init: dict | None, record: dict) -> dict:
    """``record``, after checking that the ``init_from`` source was trained with its hyperparameters
    and env kwargs (a loaded model keeps the archive's settings: a difference would be silent)."""
    if init is not None:
        src = init["run"].get("record", {})
        for k in ("hyperparams", "env_kwargs"):
            theirs = src.get(k) if isinstance(src.get(k), dict) else {}
            diff = sorted(n for n in set(theirs) | set(record[k]) if theirs.get(n) != record[k].get(n))
            if diff:
                raise ValueError(f"init_from: {init['manifest']} records other {k} than this run's "
                                 f"(differing: {', '.join(diff)}): train it with the same")
    return record


def _init_source(args: Args) -> dict:
    """The manifest-checked source of ``init_from`` (``model_dir``: its manifest, then the digests
    of its files when read): of ``args``'s algo and task; {"run", "manifest", "dir"}."""
    p = Path(args.init_from)
    if not p.is_file():
        raise ValueError(f"init_from: no such model file {args.init_from!r}")
    run, mpath = read_manifest(p)
    a = run["args"]
    if a["algo"] != args.algo or a["task"] != args.task or a.get("observation", "full") != args.observation:
        raise ValueError(f"init_from: {p} is a {a['algo']} model of {a['task']!r} ({a.get('observation', 'full')} "
                         f"view), not of this run's {args.algo} on {args.task!r} ({args.observation} view)")
    return {"run": run, "manifest": mpath, "dir": p.parent}


def _continued(model_bytes: bytes, where: str, env, args: Args, algo_kwargs: dict, out: Path, seed: int):
    """A saved model's archive (``model_dir.load_model``: nothing unpickled) set up to go on
    learning in ``env``: the run's schedules, device and logging, re-seeded with ``seed``."""
    schedules = {k: algo_kwargs[k] for k in ("learning_rate", "clip_range", "clip_range_vf", "train_freq")
                 if k in algo_kwargs}
    model = load_model(model_bytes, args.algo, env.observation_space, env.action_space, where, env=env,
                       device=args.device, schedules=schedules, tensorboard_log=str(out / "tb"), verbose=args.verbose)
    model.set_random_seed(seed)
    return model


def planned_record(args: Args) -> dict:
    """The record a run of ``args`` keeps in its directory (``check_run_dir`` compares it)."""
    return _resolve(args)["record"]


def _train(args: Args) -> dict:
    # -- arguments, hyperparameters and the run directory
    r = _resolve(args)
    args, spec, hp_file, raw, run, algo_kwargs = (r[k] for k in ("args", "spec", "hp_file", "raw", "run", "algo_kwargs"))
    num_envs, total, env_kwargs, record = r["num_envs"], r["total"], r["env_kwargs"], r["record"]
    env_id = spec.env_id
    gamma = float(algo_kwargs.get("gamma", 0.99))
    out = Path(args.out)
    replace = check_run_dir(out, record, args.resume, args.force)
    if args.resume and not replace and is_complete(out):
        done = run_summary(out)
        if total <= int(done.get("num_timesteps", 0)):
            return done | {"skipped": True}
        # a larger budget than the completed run's: continue it from its last checkpoint
        (out / "run.json").rename(out / f"run.{int(done.get('num_timesteps', 0))}.json")
    ckpt = latest_checkpoint(out) if args.resume and not replace else None
    state = parse_json(read_bytes(ckpt / "state.json", MAX_JSON_BYTES, "resume state"), str(ckpt / "state.json")) \
        if ckpt is not None else {}
    if not isinstance(state, dict) or not isinstance(state.get("num_timesteps", 0), int):
        raise ValueError(f"{ckpt / 'state.json'}: expected a JSON object with an integer num_timesteps")
    done_steps = int(state.get("num_timesteps", 0))

    # -- seeding, threads (a resumed run re-seeds with seed + steps done)
    torch.set_num_threads(args.torch_threads)
    if args.numba_threads is not None:
        numba.set_num_threads(int(args.numba_threads))
    set_random_seed(args.seed + done_steps)

    # -- envs and model, built before anything is written
    Algo = ALGO_CLASSES[args.algo]
    mon = make_train_monitor(args.task, num_envs, args.seed + done_steps, env_kwargs, args.probe, args.pair_view,
                             args.log_start)
    if ckpt is None and r["init"] is not None:
        src = r["init"]
        files = src["run"]["files"]
        norm = files.get("vecnormalize")
        env = VecNormalize(mon, gamma=gamma, **run["normalize"]) if norm is None else load_vecnormalize(
            src["dir"] / norm["path"], mon, training=True,
            data=read_named(src["dir"], src["run"], "vecnormalize", str(src["manifest"]), MAX_JSON_BYTES))
        model = _continued(read_named(src["dir"], src["run"], "model", str(src["manifest"])),
                           str(src["dir"] / files["model"]["path"]), env, args, algo_kwargs, out, args.seed)
    elif ckpt is None:
        env = VecNormalize(mon, gamma=gamma, **run["normalize"])
        try:
            model = Algo(run.get("policy", "MlpPolicy"), env, seed=args.seed, device=args.device,
                         tensorboard_log=str(out / "tb"), verbose=args.verbose, **algo_kwargs)
        except (AssertionError, TypeError, ValueError) as e:
            raise ValueError(f"hyperparameters of {hp_file} refused by {Algo.__name__}: "
                             f"{' '.join(str(e).split())}") from None
    else:
        for old in (PICKLE_FILE, "replay_buffer.pkl"):
            if (ckpt / old).is_file():
                raise ValueError(f"{ckpt / old}: a checkpoint of an earlier version holds a pickle, refused "
                                 f"({TRUST}); train it again with --force")
        env = load_vecnormalize(ckpt / NORM_FILE, mon, training=True) if (ckpt / NORM_FILE).is_file() \
            else VecNormalize(mon, gamma=gamma, **run["normalize"])
        model = _continued(read_bytes(ckpt / "model.zip", 2**30, "model"), str(ckpt / "model.zip"), env, args,
                           algo_kwargs, out, args.seed + done_steps)
        if (ckpt / "replay_buffer.npz").is_file():
            load_replay_buffer(model.replay_buffer, ckpt / "replay_buffer.npz")
    eval_env = make_eval_env(args.task, args.eval_envs, env_kwargs, run["normalize"], args.eval_bank, args.eval_start,
                             args.probe, args.pair_view, args.log_start)
    if replace:
        clear_run_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    write_file(out / "config.json", json.dumps(record, indent=2))

    # -- callbacks: evaluation on the eval bank, checkpoints (the progress bar is learn's)
    identity = {"args": asdict(args), "env_id": env_id, "env_kwargs": env_kwargs, "record": record}
    callbacks = []
    curve = resume_cb = None
    if args.resume:
        if args.eval_freq > 0:
            hist = state.get("curve")
            curve = CurveCallback(eval_env, args.task, args.n_eval_episodes, args.eval_freq, str(out / "eval"), hist)
            if hist:
                curve.save()  # drop evaluations made after the checkpoint by the stopped invocation
            callbacks.append(curve)
        resume_cb = ResumeCallback(out, args.checkpoint_freq, curve, float(state.get("wall_s", 0.0)),
                                   state.get("sessions"), args.stop_after, float(state.get("cpu_s", 0.0)))
        callbacks.append(resume_cb)
    else:
        if args.eval_freq > 0:
            (out / "best").mkdir(exist_ok=True)
            callbacks.append(HeatEvalCallback(
                eval_env, task=args.task, n_eval_episodes=args.n_eval_episodes,
                eval_freq=max(args.eval_freq // num_envs, 1), log_path=str(out / "eval"),
                best_model_save_path=str(out / "best"), deterministic=True, verbose=args.verbose,
                callback_on_new_best=SaveBestCallback(out / "best" / "best_model.zip", identity)))
        if args.checkpoint_freq > 0:
            callbacks.append(ModelCheckpointCallback(max(args.checkpoint_freq // num_envs, 1), str(out / "checkpoints"),
                                                     f"{args.algo}_{args.task}", identity))

    # progress: SB3's bar on a terminal, one-line records in a log (appended last: callbacks[0]
    # is read below)
    log_progress = args.progress_bar and not sys.stderr.isatty()
    if log_progress:
        callbacks.append(ProgressLogCallback(f"training {args.algo.upper()} {args.task}", total, done_steps))

    # -- learn
    t0 = time.perf_counter()
    if total > done_steps:
        model.learn(total_timesteps=total - done_steps, callback=CallbackList(callbacks),
                    progress_bar=args.progress_bar and not log_progress,
                    tb_log_name=f"{args.algo}_{args.task}_s{args.seed}",
                    reset_num_timesteps=ckpt is None)
    wall = time.perf_counter() - t0
    stopped = resume_cb is not None and resume_cb.stopping

    # -- save the model and its normalisation statistics
    summary = {
        "args": asdict(args), "env_id": env_id, "record": record, "hyperparams_file": str(hp_file),
        "hyperparams": raw, "num_envs": num_envs, "total_timesteps": total, "env_kwargs": env_kwargs,
        "wall_s": wall, "steps_per_s": (model.num_timesteps - done_steps) / max(wall, 1e-9),
        "num_timesteps": int(model.num_timesteps), "versions": _versions(),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    if args.resume:
        summary.update(wall_s=resume_cb.wall(), cpu_s=resume_cb.cpu(), resumed_from=done_steps, completed=not stopped,
                       sessions=resume_cb.sessions + [resume_cb.session()])
        summary["steps_per_s"] = model.num_timesteps / max(summary["wall_s"], 1e-9)
        if stopped:
            summary["checkpoint_steps"] = int(resume_cb.stopped_at)
            env.close()
            eval_env.close()
            return summary
        if curve is not None and (not curve.history["timesteps"] or curve.history["timesteps"][-1] < model.num_timesteps):
            if curve.model is None:  # learn did not run (the checkpoint was already at the end)
                curve.init_callback(model)
            curve.num_timesteps = model.num_timesteps
            curve.evaluate()  # the final model's point of the curve
        if resume_cb.model is None:  # learn did not run
            resume_cb.init_callback(model)
            resume_cb.start_steps = done_steps
        resume_cb.num_timesteps = model.num_timesteps
        resume_cb.save()  # the final state, so that a larger budget later continues from the end
        if curve is not None:
            h = curve.history
            summary["last_eval"] = {"timesteps": int(h["timesteps"][-1]), "mean_reward": float(np.mean(h["results"][-1])),
                                    "mean_heat": float(np.mean(h["heat"][-1])),
                                    "success_rate": float(np.mean(h["success"][-1]))}
    elif args.eval_freq > 0 and callbacks[0].heat_history:
        cb = callbacks[0]
        summary["last_eval"] = {"timesteps": int(cb.evaluations_timesteps[-1]),
                                "mean_reward": float(np.mean(cb.evaluations_results[-1])),
                                "mean_heat": float(np.mean(cb.heat_history[-1])),
                                "success_rate": float(np.mean(cb.success_history[-1]))}
    save_model(model, out / "model.zip")
    try:
        save_vecnormalize(env, out / NORM_FILE)
        (out / PICKLE_FILE).unlink(missing_ok=True)   # an earlier version's statistics of this run
        summary = write_manifest(out / "run.json", summary, {"model": out / "model.zip", "vecnormalize": out / NORM_FILE})
    except OSError as e:
        raise ValueError(f"cannot write {str(e.filename or out)!r} ({e.strerror or e})") from None
    env.close()
    eval_env.close()
    return summary


def _versions() -> dict:
    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
            "gymnasium": gymnasium.__version__, "numpy": np.__version__, "python": platform.python_version()}


# ---------------------------------------------------------------------------------- loading


