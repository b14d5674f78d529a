"""Train PPO, SAC or RecurrentPPO (stable-baselines3, sb3-contrib) on a slider-chain task, and load
the models back. CleanRL style: one dataclass of arguments (``config.Args``), then one function
that reads top to bottom.

    slider-chain train --algo ppo --task unjam --timesteps 200000 --seed 1 --out runs/ppo_unjam_s1

What ``train`` does:

1. Hyperparameters: the task's file (``config.hyperparams_path``) or ``hyperparams``, then
   ``overrides`` on top (``lin_<x>``: a linear schedule from x to 0); the run's record
   (``config.run_record``) is checked against what ``out`` holds (``config.check_run_dir``).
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
   and success, ``<out>/eval/heat.npz``) every ``eval_freq`` steps and checkpoints (model +
   VecNormalize) every ``checkpoint_freq`` steps in ``<out>/checkpoints``.
5. ``resume=True``: every ``checkpoint_freq`` steps the whole learning state is saved atomically in
   ``<out>/resume/`` (model with optimiser, VecNormalize statistics, SAC's replay buffer, the
   learning curve, the step count and wall/CPU time; ``resume.tmp`` swapped in by renames). A run
   started again with the same ``out`` continues from there (``reset_num_timesteps=False``; the
   env reset and the RNGs re-seeded with seed + steps done: a valid continuation, not a bit-for-bit
   copy). A completed run (``run.json`` ``"completed": true``) is skipped, unless
   ``total_timesteps`` is now larger: then it continues from its final checkpoint (the old
   run.json kept as ``run.<steps>.json``). Checkpoints are taken at rollout starts, so every step
   counted has been learned from. ``stop_after`` stops an invocation after a checkpoint, as a
   kill would. The learning curve (``CurveCallback``) evaluates every ``eval_freq`` steps by step
   count, so a resumed run keeps the same evaluation points.
6. At the end: ``<out>/model.zip``, ``<out>/vecnormalize.pkl`` and ``<out>/run.json`` (arguments,
   record, resolved hyperparameters, wall time, versions, last evaluation).

``probe`` (2A): every episode of the training and eval envs starts with a forced probing
half-cycle and the observation is the last two views (``probe_first.ProbeFirstVecEnv``); the
run.json's ``args.probe`` makes ``load_sb3_policy`` return a ``probe_first.ProbeFirstPolicy``,
which plays the same in the plain env.

Threads: torch uses ``torch_threads`` (default 1); ``numba_threads`` (default None: leave it)
calls ``numba.set_num_threads`` for the vector env's parallel step.

``load_sb3_policy(path)``: a saved model (its algorithm from the run.json beside it, else from
the zip: RecurrentPPO's policy class, else PPO then SAC) with its ``VecNormalize`` statistics
(``vecnormalize.pkl`` beside it, or a checkpoint's ``<prefix>_vecnormalize_<n>_steps.pkl``), as
an ``SB3Policy`` whose ``predict`` normalises the raw observation. ``learning_curves(dirs)``: the
curves of run directories (``eval/heat.npz``).
"""

from __future__ import annotations

import inspect
import json
import os
import platform
import shutil
import sys
import time
import zipfile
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
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize, sync_envs_normalization

from slider_env.sb3 import BankOrder, SB3VecEnv

from . import components, task_spec
from .config import (ALGOS, EVAL_START_VARYING, RUN_KEYS, Args, check_run_dir, clear_run_dir, hyperparams_path,
                     is_complete, latest_checkpoint, load_hyperparams, run_record)

ALGO_CLASSES = {"ppo": PPO, "sac": SAC, "ppo_lstm": RecurrentPPO}
#: Smallest values of integer hyperparameters (SB3 asserts on some, fails later on others).
INT_MINIMUM = {"n_envs": 1, "n_timesteps": 1, "n_steps": 1, "batch_size": 1, "n_epochs": 1, "buffer_size": 1,
               "learning_starts": 0}


# ---------------------------------------------------------------------------------- hyperparameters
def _eval_expr(s: str):
    """A zoo-style expression string ("dict(net_arch=[64, 64], activation_fn=nn.Tanh)")."""
    return eval(s, {"__builtins__": {}}, {"dict": dict, "list": list, "nn": nn})  # noqa: S307 - our own files


def resolve_hyperparams(hp: dict, algo: str) -> tuple[dict, dict]:
    """Split a zoo section into (run settings, algorithm kwargs), expressions evaluated."""
    hp = dict(hp)
    run = {k: hp.pop(k) for k in RUN_KEYS if k in hp}
    try:
        if isinstance(hp.get("policy_kwargs"), str):
            hp["policy_kwargs"] = _eval_expr(hp["policy_kwargs"])
        if isinstance(hp.get("policy_kwargs"), dict) and isinstance(hp["policy_kwargs"].get("activation_fn"), str):
            hp["policy_kwargs"]["activation_fn"] = getattr(nn, hp["policy_kwargs"]["activation_fn"])
        norm = run.get("normalize", True)
        norm = _eval_expr(norm) if isinstance(norm, str) else norm
    except Exception as e:  # noqa: BLE001 - a bad expression of the file
        raise ValueError(f"hyperparameters: cannot evaluate an expression ({type(e).__name__}: {e})") from None
    for k in ("learning_rate", "clip_range"):
        v = hp.get(k)
        if isinstance(v, str) and v.startswith("lin_"):
            hp[k] = (lambda x0: lambda progress_remaining: progress_remaining * x0)(float(v[4:]))
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    run["normalize"] = dict(norm) if isinstance(norm, dict) else {"norm_obs": bool(norm), "norm_reward": bool(norm)}
    return run, hp


def check_overrides(algo: str, overrides: dict) -> None:
    """Every ``--set`` key is a run setting or an argument of the algorithm's constructor, with a
    value of the default's kind and integers within ``INT_MINIMUM``."""
    sig = inspect.signature(ALGO_CLASSES[algo].__init__).parameters
    own = ("self", "policy", "env", "seed", "device", "tensorboard_log", "verbose")  # train() passes these
    known = {k: v.default for k, v in sig.items() if k not in own and not k.startswith("_")}
    num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)  # noqa: E731
    for k, val in overrides.items():
        if k not in known and k not in RUN_KEYS:
            raise ValueError(f"--set {k}: unknown hyperparameter of {algo.upper()} (known: "
                             f"{', '.join(sorted(set(known) | set(RUN_KEYS)))})")
        default = known.get(k, inspect.Parameter.empty)
        if num(default) and not num(val) and not (isinstance(val, str) and val.startswith("lin_")
                                                  and k in ("learning_rate", "clip_range")):
            raise ValueError(f"--set {k}: expected a number (default {default!r}), got {val!r}")
        if isinstance(default, bool) and not isinstance(val, bool):
            raise ValueError(f"--set {k}: expected true or false, got {val!r}")
        if k in INT_MINIMUM and not (isinstance(val, (int, float)) and not isinstance(val, bool)
                                     and val == int(val) and val >= INT_MINIMUM[k]):
            raise ValueError(f"--set {k}: expected an integer >= {INT_MINIMUM[k]}, got {val!r}")


# ---------------------------------------------------------------------------------- envs
def _probing(venv, probe: float | None):
    """``venv`` in ``ProbeFirstVecEnv`` when a probe is given."""
    if probe is None:
        return venv
    from .probe_first import ProbeFirstVecEnv

    base = venv.venv if isinstance(venv, VecMonitor) else venv
    return ProbeFirstVecEnv(venv, probe, base.venv.two_amp_max)


def make_train_monitor(task: str, num_envs: int, seed: int, env_kwargs: dict, probe: float | None = None):
    venv = SB3VecEnv.from_id(task_spec(task).env_id, num_envs, bank="train", **env_kwargs)
    venv.seed(seed)
    return _probing(VecMonitor(venv), probe)


def make_eval_env(task: str, num_envs: int, env_kwargs: dict, normalize: dict, bank: str = "eval",
                  start: int = 0, probe: float | None = None) -> VecNormalize:
    venv = SB3VecEnv.from_id(task_spec(task).env_id, num_envs, **env_kwargs)
    size = len(venv.venv.banks[bank])
    if not 0 <= start < size:
        raise ValueError(f"eval_start must be in 0..{size - 1}, got {start!r}")
    venv.start_order = BankOrder(bank, start, size, num_envs)
    return VecNormalize(_probing(VecMonitor(venv), probe), training=False, **{**normalize, "norm_reward": False})


def _episode_end(task: str, info: dict) -> tuple[float, bool]:
    """(heat, success) of a finished evaluation episode (unjam: not truncated; position: landed)."""
    ok = info["is_success"] if task_spec(task).env_task == "position" else not info.get("TimeLimit.truncated", False)
    return float(info["heat_total"]), bool(ok)


# ---------------------------------------------------------------------------------- callbacks
class HeatEvalCallback(EvalCallback):
    """``EvalCallback`` that also records each episode's heat and success, logged as
    eval/mean_heat and eval/success_rate and written to ``<log_path>/heat.npz``."""

    def __init__(self, *args, task: str = "unjam", **kwargs):
        super().__init__(*args, **kwargs)
        self.task = task
        self._heat, self._succ = [], []
        self.heat_history, self.success_history = [], []

    def _log_success_callback(self, locals_, globals_):
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            h, ok = _episode_end(self.task, locals_["info"])
            self._heat.append(h)
            self._succ.append(ok)

    def _on_step(self) -> bool:
        evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if evaluating:
            self._heat, self._succ = [], []
        cont = super()._on_step()
        if evaluating and self._heat:
            self.heat_history.append(self._heat)
            self.success_history.append(self._succ)
            self.logger.record("eval/mean_heat", float(np.mean(self._heat)))
            self.logger.record("eval/success_rate", float(np.mean(self._succ)))
            self.logger.dump(self.num_timesteps)
            if self.log_path is not None:
                np.savez(os.path.join(os.path.dirname(self.log_path), "heat.npz"),
                         timesteps=np.array(self.evaluations_timesteps), heat=np.array(self.heat_history),
                         success=np.array(self.success_history))
        return cont


class SaveVecNormalizeCallback(BaseCallback):
    """Saves the VecNormalize statistics next to the best model (``callback_on_new_best``)."""

    def __init__(self, path: str):
        super().__init__()
        self.path = path

    def _on_step(self) -> bool:
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            vn.save(self.path)
        return True


class CurveCallback(BaseCallback):
    """Deterministic evaluation every ``eval_freq`` steps (by step count) on a fixed set of bank
    entries; ``history`` (timesteps, returns, lengths, heat, success; preloaded on resume) is
    written to ``<log_dir>/evaluations.npz`` (SB3's layout) and ``heat.npz`` after each one."""

    def __init__(self, eval_env, task: str, n_eval_episodes: int, eval_freq: int, log_dir: str,
                 history: dict | None = None):
        super().__init__()
        self.eval_env, self.task = eval_env, task
        self.n_eval_episodes, self.eval_freq, self.log_dir = n_eval_episodes, eval_freq, log_dir
        self.history = {k: list(v) for k, v in (history or {}).items()} or {
            "timesteps": [], "results": [], "ep_lengths": [], "heat": [], "success": []}
        ts = self.history["timesteps"]
        self._next = (ts[-1] // eval_freq + 1) * eval_freq if ts else eval_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
            self.evaluate()
        return True

    def evaluate(self) -> None:
        sync_envs_normalization(self.training_env, self.eval_env)
        ends = []

        def grab(locals_, globals_):
            if locals_["done"]:
                ends.append(_episode_end(self.task, locals_["info"]))

        rets, lens = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.n_eval_episodes,
                                     deterministic=True, return_episode_rewards=True, callback=grab)
        h = self.history
        h["timesteps"].append(int(self.num_timesteps))
        h["results"].append([float(r) for r in rets])
        h["ep_lengths"].append([int(n) for n in lens])
        h["heat"].append([e[0] for e in ends])
        h["success"].append([e[1] for e in ends])
        self.logger.record("eval/mean_reward", float(np.mean(rets)))
        self.logger.record("eval/mean_heat", float(np.mean(h["heat"][-1])))
        self.logger.record("eval/success_rate", float(np.mean(h["success"][-1])))
        self.logger.dump(self.num_timesteps)
        self.save()

    def save(self) -> None:
        os.makedirs(self.log_dir, exist_ok=True)
        h = self.history
        np.savez(os.path.join(self.log_dir, "evaluations.npz"), timesteps=np.array(h["timesteps"]),
                 results=np.array(h["results"]), ep_lengths=np.array(h["ep_lengths"]))
        np.savez(os.path.join(self.log_dir, "heat.npz"), timesteps=np.array(h["timesteps"]),
                 heat=np.array(h["heat"]), success=np.array(h["success"]))


class ProgressLogCallback(BaseCallback):
    """One-line progress records of the training for a log file, where SB3's own progress bar
    (tqdm + rich, drawn for a terminal) writes nothing useful: ``label: 12000/20000 steps (60 %),
    85 steps/s, ETA 1.6 min, elapsed 2.4 min`` every ``interval`` seconds (``LOG_INTERVAL``:
    30) and a last record at the end (``slider_env.parallel.LogProgress``)."""

    def __init__(self, label: str, total: int, done: int = 0, interval: float | None = None):
        super().__init__()
        self.label, self.total, self.done, self.interval = label, int(total), int(done), interval
        self.bar = None

    def _on_training_start(self) -> None:
        from slider_env.parallel import LogProgress

        self.bar = LogProgress(self.total, self.label, "steps", interval=self.interval, initial=self.done,
                               final=True)

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class ResumeCallback(BaseCallback):
    """Saves the whole learning state in ``<out>/resume`` every ``freq`` steps, at rollout starts:
    model.zip (with optimiser), vecnormalize.pkl, replay_buffer.pkl (off-policy), state.json
    (steps, wall and CPU time, sessions, curve); written to ``resume.tmp`` and swapped in by
    renames, so a kill at any moment leaves a complete ``resume`` (or ``resume.old``)."""

    def __init__(self, out: Path, freq: int, curve=None, wall_before: float = 0.0, sessions=None,
                 stop_after: int | None = None, cpu_before: float = 0.0):
        super().__init__()
        self.out, self.freq, self.curve, self.stop_after = Path(out), int(freq), curve, stop_after
        self.stopping = False
        self.wall_before, self.cpu_before = wall_before, cpu_before
        self.sessions = list(sessions or [])
        self.t0, self.c0 = time.perf_counter(), time.process_time()
        self._last = self.start_steps = None

    def _on_training_start(self) -> None:
        self._last = self.start_steps = self.num_timesteps

    def _on_step(self) -> bool:
        return not self.stopping

    def _on_rollout_start(self) -> None:
        stop = self.stop_after is not None and self.num_timesteps >= self.stop_after
        if stop or self.num_timesteps - self._last >= self.freq:
            self.save()
        if stop:  # end this invocation at the next step (the checkpoint is this one)
            self.stopping, self.stopped_at = True, self.num_timesteps

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self.t0

    def cpu(self) -> float:
        """CPU time of this process over all invocations (one core: numba and torch on one thread)."""
        return self.cpu_before + time.process_time() - self.c0

    def session(self) -> dict:
        start = self.num_timesteps if self.start_steps is None else self.start_steps
        return {"start_steps": int(start), "end_steps": int(self.num_timesteps),
                "wall_s": time.perf_counter() - self.t0, "cpu_s": time.process_time() - self.c0}

    def save(self) -> None:
        tmp, cur, old = self.out / "resume.tmp", self.out / "resume", self.out / "resume.old"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        self.model.save(tmp / "model.zip")
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            vn.save(str(tmp / "vecnormalize.pkl"))
        if getattr(self.model, "replay_buffer", None) is not None:
            self.model.save_replay_buffer(tmp / "replay_buffer.pkl")
        state = {"num_timesteps": int(self.num_timesteps), "wall_s": self.wall(), "cpu_s": self.cpu(),
                 "sessions": self.sessions + [self.session()],
                 "curve": self.curve.history if self.curve is not None else None}
        (tmp / "state.json").write_text(json.dumps(state))
        if cur.exists():
            if old.exists():
                shutil.rmtree(old)
            cur.rename(old)
        tmp.rename(cur)
        if old.exists():
            shutil.rmtree(old)
        self._last = self.num_timesteps


# ---------------------------------------------------------------------------------- train
def train(args: Args) -> dict:
    """Train one model; returns the run summary written to ``<out>/run.json``."""
    # -- arguments, hyperparameters and the run directory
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
    hp_file = args.hyperparams or hyperparams_path(args.algo, args.task, args.observation)
    raw = load_hyperparams(hp_file, env_id)
    check_overrides(args.algo, args.overrides)
    raw.update(args.overrides)
    run, algo_kwargs = resolve_hyperparams(raw, args.algo)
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
    env_kwargs = {**run.get("env_kwargs", {}), **args.env_kwargs}
    if args.observation != "full":
        env_kwargs["observation"] = args.observation
    if args.probe is not None:
        from .probe_policies import check_probe

        check_probe(args.probe, components(args.task, env_kwargs).action.two_amp_max)
    gamma = float(algo_kwargs.get("gamma", 0.99))
    out = Path(args.out)
    record = run_record(args, env_id, env_kwargs, raw)
    replace = check_run_dir(out, record, args.resume, args.force)
    if args.resume and not replace and is_complete(out):
        done = json.loads((out / "run.json").read_text())
        if total <= int(done.get("num_timesteps", 0)):
            return done | {"skipped": True}
        # a larger budget than the completed run's: continue it from its last checkpoint
        (out / "run.json").rename(out / f"run.{int(done.get('num_timesteps', 0))}.json")
    ckpt = latest_checkpoint(out) if args.resume and not replace else None
    state = json.loads((ckpt / "state.json").read_text()) if ckpt is not None else {}
    done_steps = int(state.get("num_timesteps", 0))

    # -- seeding, threads (a resumed run re-seeds with seed + steps done)
    torch.set_num_threads(args.torch_threads)
    if args.numba_threads is not None:
        numba.set_num_threads(int(args.numba_threads))
    set_random_seed(args.seed + done_steps)

    # -- envs and model, built before anything is written
    Algo = ALGO_CLASSES[args.algo]
    mon = make_train_monitor(args.task, num_envs, args.seed + done_steps, env_kwargs, args.probe)
    if ckpt is None:
        env = VecNormalize(mon, gamma=gamma, **run["normalize"])
        try:
            model = Algo(run.get("policy", "MlpPolicy"), env, seed=args.seed, device=args.device,
                         tensorboard_log=str(out / "tb"), verbose=args.verbose, **algo_kwargs)
        except (AssertionError, TypeError, ValueError) as e:
            raise ValueError(f"hyperparameters of {hp_file} refused by {Algo.__name__}: "
                             f"{' '.join(str(e).split())}") from None
    else:
        env = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), mon) if (ckpt / "vecnormalize.pkl").is_file() \
            else VecNormalize(mon, gamma=gamma, **run["normalize"])
        model = Algo.load(ckpt / "model.zip", env=env, device=args.device, tensorboard_log=str(out / "tb"),
                          verbose=args.verbose)
        model.set_random_seed(args.seed + done_steps)
        if (ckpt / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(ckpt / "replay_buffer.pkl")
    eval_env = make_eval_env(args.task, args.eval_envs, env_kwargs, run["normalize"], args.eval_bank, args.eval_start,
                             args.probe)
    if replace:
        clear_run_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(record, indent=2))

    # -- callbacks: evaluation on the eval bank, checkpoints (the progress bar is learn's)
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
                callback_on_new_best=SaveVecNormalizeCallback(str(out / "best" / "vecnormalize.pkl"))))
        if args.checkpoint_freq > 0:
            callbacks.append(CheckpointCallback(max(args.checkpoint_freq // num_envs, 1), str(out / "checkpoints"),
                                                name_prefix=f"{args.algo}_{args.task}", save_vecnormalize=True))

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
    model.save(out / "model.zip")
    env.save(str(out / "vecnormalize.pkl"))
    tmp = out / "run.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, default=str))
    os.replace(tmp, out / "run.json")
    env.close()
    eval_env.close()
    return summary


def _versions() -> dict:
    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
            "gymnasium": gymnasium.__version__, "numpy": np.__version__, "python": platform.python_version()}


# ---------------------------------------------------------------------------------- loading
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
    p = Path(model_path)
    cands = [p.with_name("vecnormalize.pkl"), p.with_name(p.stem + "_vecnormalize.pkl")]
    if p.stem.endswith("_steps"):  # CheckpointCallback: <prefix>_<n>_steps.zip -> <prefix>_vecnormalize_<n>_steps.pkl
        head, n, _ = p.stem.rsplit("_", 2)
        cands.append(p.with_name(f"{head}_vecnormalize_{n}_steps.pkl"))
    return next((str(c) for c in cands if c.is_file()), None)


def run_summary(path: str | Path) -> dict:
    """The run.json beside a model, or in a run directory ({} if none or unreadable)."""
    p = Path(path)
    p = p / "run.json" if p.is_dir() else p.with_name("run.json")
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return {}


def algo_of(path: str) -> str | None:
    algo = run_summary(path).get("args", {}).get("algo")
    if algo:
        return algo
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
        return "ppo_lstm" if "recurrent" in str(data.get("policy_class", {}).get("__module__", "")) else None
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def load_sb3_policy(path: str, task: str | None = None, env_kwargs: dict | None = None,
                    frame_stack: int | None = None):
    """A saved model with its ``VecNormalize`` statistics (module docstring), for the env kwargs it
    was trained with (its run.json's) unless given, reading ``frame_stack`` observations (its
    run.json's "frame_stack", default 1, unless given): an ``SB3Policy``, or a
    ``probe_first.ProbeFirstPolicy`` for a run trained with a probe (its run.json's args.probe)."""
    if not os.path.isfile(path):
        raise ValueError(f"no such model file {path!r}")
    algo = algo_of(path)
    model, errors = None, []
    for a in [algo] if algo in ALGO_CLASSES else ["ppo", "sac"]:
        try:
            model = ALGO_CLASSES[a].load(path, device="cpu")
            break
        except Exception as e:  # noqa: BLE001 - try the next algorithm
            errors.append(f"{a}: {type(e).__name__}: {e}")
    if model is None:
        raise ValueError(f"{path!r} is not a loadable PPO/SAC/RecurrentPPO model ({'; '.join(errors)})")
    vn_path, vn, run = find_vecnormalize(path), None, run_summary(path)
    probe = run.get("args", {}).get("probe")
    kw = {k: v for k, v in (run.get("env_kwargs", {}) if env_kwargs is None else env_kwargs).items()
          if k != "bank_file"}
    venv = None if vn_path is None and probe is None else \
        SB3VecEnv.from_id(task_spec(task or run.get("args", {}).get("task", "unjam")).env_id, 1, **kw)
    if vn_path is not None:
        vn = VecNormalize.load(vn_path, _probing(venv, probe))
        vn.training = vn.norm_reward = False
    if probe is not None:
        from .probe_first import ProbeFirstPolicy

        return ProbeFirstPolicy(model, vn, probe, venv.venv.two_amp_max, path)
    return SB3Policy(model, vn, path, run.get("frame_stack", 1) if frame_stack is None else frame_stack)


def learning_curves(run_dirs) -> list[dict]:
    """The evaluation history of run directories (``<run>/eval/heat.npz`` and ``run.json``)."""
    out = []
    for d in sorted(run_dirs):
        f = Path(d) / "eval" / "heat.npz"
        if not f.is_file():
            continue
        z, run = np.load(f), run_summary(d)
        args, kw = run.get("args", {}), run.get("env_kwargs", {})
        out.append({"run": str(d), "algo": args.get("algo", "?"), "task": args.get("task", "?"),
                    "seed": args.get("seed"), "observation": kw.get("observation", "full"),
                    "bank": Path(kw["bank_file"]).stem if kw.get("bank_file") else "",
                    "wall_s": run.get("wall_s"), "timesteps": z["timesteps"].tolist(),
                    "mean_heat": z["heat"].mean(axis=1).tolist(), "success_rate": z["success"].mean(axis=1).tolist()})
        if args.get("probe") is not None:
            out[-1]["probe"] = args["probe"]
    return out
