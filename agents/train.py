"""Train PPO or SAC (stable-baselines3) on a slider-chain task. CleanRL style: one dataclass of
arguments, then one function that reads top to bottom.

    slider-chain train --algo ppo --task unjam --timesteps 200000 --seed 1 --out runs/ppo_unjam_s1
    python -m agents.train --algo sac --task position --seed 2 --out runs/sac_position_s2

What it does:

1. Hyperparameters come from ``agents/hyperparams/<algo>_<task>.yml`` (rl-baselines3-zoo style:
   one top-level key, the env id, holding ``n_envs``, ``n_timesteps``, ``policy``,
   ``normalize``, ``policy_kwargs``, ``env_kwargs`` and the algorithm's keyword arguments;
   ``lin_<x>`` is a linear schedule from x to 0), then ``overrides`` on top.
2. The training env is the native batched vector env through ``slider_env.sb3.SB3VecEnv`` (all
   chains stepped in one compiled call), starts drawn from the "train" bank, wrapped in
   ``VecMonitor`` and ``VecNormalize`` (observations and rewards).
3. The eval env is the held-out "eval" bank in fixed order (``BankOrderVecEnv``: sub-env i of K
   plays entries i, i + K, ...; every evaluation replays the same 128 episodes), wrapped the
   same way, with the training statistics copied in at each evaluation (SB3's
   ``sync_envs_normalization``), ``training=False`` and ``norm_reward=False`` (raw returns).
   ``EvalCallback`` runs it deterministically every ``eval_freq`` steps and also logs the mean
   heat and success rate; it is for monitoring: the model reported in the results is the
   *final* one (``model.zip``), not the best on the eval bank (that would select on the test
   set; ``best/best_model.zip`` is kept for inspection only).
4. Checkpoints (model + VecNormalize statistics) every ``checkpoint_freq`` steps, TensorBoard
   logs under ``<out>/tb``, a progress bar (tqdm + rich).
5. At the end: ``<out>/model.zip``, ``<out>/vecnormalize.pkl`` (the statistics the model needs
   at evaluation: ``agents.evaluate.load_sb3_policy`` loads both) and ``<out>/run.json``
   (arguments, resolved hyperparameters, wall time, versions, final evaluation).

Threads: torch uses ``torch_threads`` (default 1); numba's thread count is set from
``NUMBA_NUM_THREADS`` by the caller (set it to 1 on a shared machine); ``numba_threads`` (default
None: leave it) calls ``numba.set_num_threads`` for the native vector env's parallel step.

Randomised tasks and resumable runs (issue 12; ``agents.grid`` runs the whole grid):

* ``task`` "random_unjam" / "random_position" trains on ``SliderChainRandom-v0`` /
  ``SliderChainRandomPosition-v0`` (``SB3VecEnv.from_id``: the native vector env with one
  context per chain), hyperparameters ``agents/hyperparams/<algo>_<task>[_partial].yml``;
  ``algo`` "ppo_lstm" is sb3-contrib's ``RecurrentPPO`` (``MlpLstmPolicy``; the zoo's name).
* ``resume=True``: every ``checkpoint_freq`` steps the run's whole learning state is saved
  atomically in ``<out>/resume/`` (model with optimiser, VecNormalize statistics, SAC's replay
  buffer, the learning curve so far, the step count and the wall time so far; written to
  ``resume.tmp`` then swapped in). A run started again with the same ``out`` continues from
  there: the model, statistics and buffer are loaded and ``learn`` goes on with
  ``reset_num_timesteps=False`` until ``total_timesteps`` (the in-flight rollout of a killed
  run is lost; the env is reset and the RNGs re-seeded with seed + steps done, so a resumed run
  is a valid continuation, not a bit-for-bit copy of an uninterrupted one). A finished run
  (``run.json`` with ``"completed": true``) is not trained again, unless ``total_timesteps`` is
  now larger than what it did: then it continues from its last checkpoint (the final state is
  checkpointed at the end) to the new budget (the old ``run.json`` kept as ``run.<steps>.json``). The checkpoints are taken at the
  start of a rollout (after the previous update), so every step counted has been learned from.
  ``stop_after`` stops an invocation early (after a checkpoint), as a kill would.
* The learning curve (``CurveCallback``) evaluates the policy deterministically every
  ``eval_freq`` steps (by step count, so a resumed run keeps the same evaluation points) on
  ``n_eval_episodes`` entries of ``eval_bank`` starting at ``eval_start`` in fixed order; it is
  for monitoring only (no best-model selection), written to ``<out>/eval/heat.npz`` and
  ``evaluations.npz`` in the format of the v0 runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .baselines import ALL_TASK_ENV_IDS, RANDOM_TASK_ENV_IDS, env_task

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
#: "ppo_lstm" is sb3-contrib's RecurrentPPO (the rl-baselines3-zoo name).
ALGOS = ("ppo", "sac", "ppo_lstm")


@dataclass
class Args:
    algo: str = "ppo"
    """the algorithm: "ppo", "sac" (stable-baselines3) or "ppo_lstm" (sb3-contrib RecurrentPPO)"""
    task: str = "unjam"
    """the task: "unjam" (SliderChain-v0), "position" (SliderChainPosition-v0), "random_unjam"
    (SliderChainRandom-v0) or "random_position" (SliderChainRandomPosition-v0)"""
    total_timesteps: int | None = None
    """environment steps (half-cycles) to train for; None: ``n_timesteps`` of the hyperparameter file"""
    num_envs: int | None = None
    """parallel chains of the native vector env; None: ``n_envs`` of the hyperparameter file"""
    seed: int = 0
    """seed of torch, numpy, the policy and the env's start-state draws (sub-env i gets seed + i)"""
    env_kwargs: dict = field(default_factory=dict)
    """keyword arguments of the env (e.g. {"observation": "partial"}, {"success_bonus": 20.0}),
    on top of ``env_kwargs`` of the hyperparameter file; the eval env gets the same"""
    observation: str = "full"
    """the observation: "full" or "partial" (history of jumps); picks the default hyperparameter
    file and is passed to the env"""
    hyperparams: str | None = None
    """YAML hyperparameter file; None: agents/hyperparams/<algo>_<task>.yml (_partial.yml for
    observation "partial")"""
    overrides: dict = field(default_factory=dict)
    """hyperparameters that replace the file's (e.g. {"learning_rate": 1e-4, "gamma": 0.9})"""
    out: str = "runs/run"
    """log directory: model.zip, vecnormalize.pkl, run.json, tb/, checkpoints/, eval/, best/"""
    eval_freq: int = 10_000
    """evaluate on the eval bank every this many environment steps (0: never)"""
    eval_envs: int = 16
    """parallel chains of the eval env (must divide n_eval_episodes for a fixed order)"""
    n_eval_episodes: int = 128
    """episodes per evaluation: n entries of the eval bank from eval_start on, in order"""
    eval_bank: str = "eval"
    """bank of the evaluations (learning curve)"""
    eval_start: int = 0
    """first entry of eval_bank the evaluations play (randomised tasks: 384, so that the
    curves never touch entries 0-383 of the eval bank, on which the results are reported)"""
    resume: bool = False
    """resumable run: checkpoints of the whole learning state in <out>/resume every
    checkpoint_freq steps, continued when started again; a completed run is skipped"""
    stop_after: int | None = None
    """stop this invocation at the first rollout start with at least this many steps done, after
    a checkpoint there (as a kill would, minus the lost rollout); resume=True only"""
    numba_threads: int | None = None
    """numba.set_num_threads for the vector env's parallel step (None: leave it)"""
    checkpoint_freq: int = 50_000
    """save a checkpoint (model + VecNormalize) every this many environment steps (0: never)"""
    progress_bar: bool = True
    """show a progress bar (tqdm + rich)"""
    torch_threads: int = 1
    """torch.set_num_threads (1 on a shared machine)"""
    device: str = "cpu"
    """torch device"""
    verbose: int = 0
    """SB3 verbosity (0: quiet, 1: training/evaluation summaries)"""


# ---------------------------------------------------------------------------------- hyperparameters
def hyperparams_path(algo: str, task: str, observation: str = "full") -> Path:
    """agents/hyperparams/<algo>_<task>.yml (``observation`` "partial": <algo>_<task>_partial.yml)."""
    return HYPERPARAMS_DIR / (f"{algo}_{task}.yml" if observation == "full" else f"{algo}_{task}_{observation}.yml")


def load_hyperparams(path: str | Path, env_id: str) -> dict:
    """The env id's section of a zoo-style YAML file (a file with a single section is used
    whatever its key)."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"no hyperparameter file {str(p)!r}")
    doc = yaml.safe_load(p.read_text()) or {}
    if not isinstance(doc, dict):
        raise ValueError(f"{p}: expected a mapping of env ids to hyperparameters")
    if env_id in doc:
        return dict(doc[env_id])
    if len(doc) == 1:
        return dict(next(iter(doc.values())))
    raise ValueError(f"{p}: no section {env_id!r} (sections: {sorted(doc)})")


def _eval_expr(s: str) -> Any:
    """A zoo-style expression string ("dict(net_arch=[64, 64], activation_fn=nn.Tanh)")."""
    import torch.nn as nn

    return eval(s, {"__builtins__": {}}, {"dict": dict, "list": list, "nn": nn})  # noqa: S307 - our own files


def _schedule(v):
    """"lin_<x>": linear from x to 0 over training (zoo convention)."""
    if isinstance(v, str) and v.startswith("lin_"):
        x0 = float(v[4:])
        return lambda progress_remaining: progress_remaining * x0
    return v


def resolve_hyperparams(hp: dict, algo: str) -> tuple[dict, dict]:
    """Split a zoo section into (run settings, algorithm kwargs)."""
    hp = dict(hp)
    run = {k: hp.pop(k) for k in ("n_envs", "n_timesteps", "policy", "normalize", "env_kwargs") if k in hp}
    if "policy_kwargs" in hp and isinstance(hp["policy_kwargs"], str):
        hp["policy_kwargs"] = _eval_expr(hp["policy_kwargs"])
    if isinstance(hp.get("policy_kwargs"), dict) and isinstance(hp["policy_kwargs"].get("activation_fn"), str):
        import torch.nn as nn

        hp["policy_kwargs"]["activation_fn"] = getattr(nn, hp["policy_kwargs"]["activation_fn"])
    for k in ("learning_rate", "clip_range"):
        if k in hp:
            hp[k] = _schedule(hp[k])
    if "train_freq" in hp and isinstance(hp["train_freq"], list):
        hp["train_freq"] = tuple(hp["train_freq"])
    norm = run.get("normalize", True)
    if isinstance(norm, str):
        norm = _eval_expr(norm)
    if norm is True:
        norm = {"norm_obs": True, "norm_reward": True}
    elif norm is False:
        norm = {"norm_obs": False, "norm_reward": False}
    run["normalize"] = dict(norm)
    return run, hp


# ---------------------------------------------------------------------------------- envs
def _bank_order_env_class():
    from slider_env.sb3 import SB3VecEnv, _split_infos

    class BankOrderVecEnv(SB3VecEnv):
        """``SB3VecEnv`` whose sub-env i of K plays bank entries start + i, start + i + K, ...
        (mod the bank size) in order, restarting at every ``reset()``: SB3's ``evaluate_policy``
        with n_eval_episodes = m K then plays entries start .. start + m K - 1 exactly once each."""

        def __init__(self, num_envs: int = 1, bank: str = "eval", start: int = 0, **kwargs):
            super().__init__(num_envs=num_envs, bank=bank, **kwargs)
            self.bank = bank
            self.bank_size = len(self.venv.banks[bank])
            if not (0 <= int(start) < self.bank_size):
                raise ValueError(f"eval_start must be in 0..{self.bank_size - 1}, got {start!r}")
            self.start = int(start)
            self._next = np.arange(num_envs)

        def _opts(self, i: int) -> dict:
            idx = int((self.start + self._next[i]) % self.bank_size)
            self._next[i] += self.num_envs
            return {"bank": self.bank, "index": idx}

        def reset(self):
            self._next = np.arange(self.num_envs)
            self.set_options([self._opts(i) for i in range(self.num_envs)])
            return super().reset()

        def step_wait(self):
            K = self.num_envs
            obs, rew, term, trunc, info = self.venv.step(self._actions)
            done = term | trunc
            infos = _split_infos(info, K)
            for i in range(K):
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = obs[i].copy()
                mask = np.zeros(K, dtype=bool)
                mask[i] = True
                o, rinfo = self.venv.reset(options={"reset_mask": mask, **self._opts(int(i))})
                obs[i] = o[i]
                self.reset_infos[i] = _split_infos(rinfo, K)[i]
            return obs, rew.astype(np.float32), done, infos

    return BankOrderVecEnv


def _sb3_kwargs(task: str, env_kwargs: dict) -> dict:
    """SB3VecEnv keyword arguments of a task (the randomised ids' vector class and task)."""
    if task in RANDOM_TASK_ENV_IDS:
        from slider_env.envs.random_vector import RandomChainVectorEnv

        return {"task": env_task(task), "vector_class": RandomChainVectorEnv, **env_kwargs}
    return {"task": task, **env_kwargs}


def make_train_monitor(task: str, num_envs: int, seed: int, env_kwargs: dict):
    """The training env before normalisation: ``VecMonitor(SB3VecEnv)`` on the train bank."""
    from stable_baselines3.common.vec_env import VecMonitor

    from slider_env.sb3 import SB3VecEnv

    from .baselines import register

    register()
    venv = SB3VecEnv(num_envs=num_envs, bank="train", **_sb3_kwargs(task, env_kwargs))
    venv.seed(seed)
    return VecMonitor(venv)


def make_train_env(task: str, num_envs: int, seed: int, env_kwargs: dict, normalize: dict, gamma: float):
    from stable_baselines3.common.vec_env import VecNormalize

    return VecNormalize(make_train_monitor(task, num_envs, seed, env_kwargs), gamma=gamma, **normalize)


def make_eval_env(task: str, num_envs: int, env_kwargs: dict, normalize: dict, bank: str = "eval", start: int = 0):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = _bank_order_env_class()(num_envs=num_envs, bank=bank, start=start, **_sb3_kwargs(task, env_kwargs))
    venv = VecMonitor(venv)
    norm = dict(normalize)
    norm["norm_reward"] = False
    return VecNormalize(venv, training=False, **norm)


# ---------------------------------------------------------------------------------- callbacks
def _callbacks():
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class HeatEvalCallback(EvalCallback):
        """``EvalCallback`` that also records each evaluation episode's heat (info
        ``heat_total`` at its end) and success (unjam: terminated; position: ``is_success``),
        logged as eval/mean_heat and eval/success_rate and written to ``<log_path>/heat.npz``."""

        def __init__(self, *args, task: str = "unjam", **kwargs):
            super().__init__(*args, **kwargs)
            self.task = task
            self._heat: list[float] = []
            self._succ: list[bool] = []
            self.heat_history: list[list[float]] = []
            self.success_history: list[list[bool]] = []

        def _log_success_callback(self, locals_, globals_):
            super()._log_success_callback(locals_, globals_)
            if locals_["done"]:
                info = locals_["info"]
                self._heat.append(float(info["heat_total"]))
                if self.task == "position":
                    self._succ.append(bool(info["is_success"]))
                else:
                    self._succ.append(not info.get("TimeLimit.truncated", False))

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
                             timesteps=np.array(self.evaluations_timesteps),
                             heat=np.array(self.heat_history), success=np.array(self.success_history))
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

    return HeatEvalCallback, SaveVecNormalizeCallback


def _resume_callbacks():
    """(CurveCallback, ResumeCallback): the callbacks of resumable runs."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import sync_envs_normalization

    class CurveCallback(BaseCallback):
        """Deterministic evaluation every ``eval_freq`` steps (by step count) on a fixed set of
        bank entries; monitoring only. ``history`` holds (timesteps, returns, lengths, heat,
        success) lists, written to ``<log_dir>/evaluations.npz`` (SB3's layout) and
        ``<log_dir>/heat.npz`` (v0's) after each evaluation; ``history`` may be preloaded (resume)."""

        def __init__(self, eval_env, task: str, n_eval_episodes: int, eval_freq: int, log_dir: str,
                     history: dict | None = None):
            super().__init__()
            self.eval_env, self.task = eval_env, task
            self.n_eval_episodes, self.eval_freq, self.log_dir = n_eval_episodes, eval_freq, log_dir
            self.history = {k: list(v) for k, v in (history or {}).items()} or {
                "timesteps": [], "results": [], "ep_lengths": [], "heat": [], "success": []}
            self._next = (self.history["timesteps"][-1] // eval_freq + 1) * eval_freq if self.history["timesteps"] \
                else eval_freq

        def _on_step(self) -> bool:
            if self.num_timesteps >= self._next:
                self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
                self.evaluate()
            return True

        def evaluate(self) -> None:
            sync_envs_normalization(self.training_env, self.eval_env)
            heat, succ = [], []
            position = env_task(self.task) == "position"

            def grab(locals_, globals_):
                if locals_["done"]:
                    info = locals_["info"]
                    heat.append(float(info["heat_total"]))
                    succ.append(bool(info["is_success"]) if position else not info.get("TimeLimit.truncated", False))

            rets, lens = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.n_eval_episodes,
                                         deterministic=True, return_episode_rewards=True, callback=grab)
            h = self.history
            h["timesteps"].append(int(self.num_timesteps))
            h["results"].append([float(r) for r in rets])
            h["ep_lengths"].append([int(n) for n in lens])
            h["heat"].append(heat)
            h["success"].append(succ)
            self.logger.record("eval/mean_reward", float(np.mean(rets)))
            self.logger.record("eval/mean_heat", float(np.mean(heat)))
            self.logger.record("eval/success_rate", float(np.mean(succ)))
            self.logger.dump(self.num_timesteps)
            self.save()

        def save(self) -> None:
            os.makedirs(self.log_dir, exist_ok=True)
            h = self.history
            np.savez(os.path.join(self.log_dir, "evaluations.npz"), timesteps=np.array(h["timesteps"]),
                     results=np.array(h["results"]), ep_lengths=np.array(h["ep_lengths"]))
            np.savez(os.path.join(self.log_dir, "heat.npz"), timesteps=np.array(h["timesteps"]),
                     heat=np.array(h["heat"]), success=np.array(h["success"]))

    class ResumeCallback(BaseCallback):
        """Saves the whole learning state in ``<out>/resume`` every ``freq`` steps, at the start
        of a rollout (after the previous update): model.zip (with optimiser), vecnormalize.pkl,
        replay_buffer.pkl (off-policy), state.json (steps, wall time, curve). Written to
        ``resume.tmp`` and swapped in by renames, so a kill at any moment leaves a complete
        ``resume`` (or ``resume.old`` during the swap)."""

        def __init__(self, out: Path, freq: int, curve=None, wall_before: float = 0.0, sessions=None,
                     stop_after: int | None = None, cpu_before: float = 0.0):
            super().__init__()
            self.out, self.freq, self.curve = Path(out), int(freq), curve
            self.stop_after = stop_after
            self.stopping = False
            self.wall_before, self.cpu_before = wall_before, cpu_before
            self.sessions = list(sessions or [])
            self.t0, self.c0 = time.perf_counter(), time.process_time()
            self._last = None
            self.start_steps = None

        def _on_training_start(self) -> None:
            self._last = self.num_timesteps
            self.start_steps = self.num_timesteps

        def _on_step(self) -> bool:
            return not self.stopping

        def _on_rollout_start(self) -> None:
            stop = self.stop_after is not None and self.num_timesteps >= self.stop_after
            if stop or self.num_timesteps - self._last >= self.freq:
                self.save()
            if stop:  # ``stop_after``: end this invocation at the next step (the checkpoint is this one)
                self.stopping = True
                self.stopped_at = self.num_timesteps

        def wall(self) -> float:
            return self.wall_before + time.perf_counter() - self.t0

        def cpu(self) -> float:
            """CPU time of this process over all invocations (a run is one core: numba and torch
            on one thread each), insensitive to other jobs sharing the cores."""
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
            if hasattr(self.model, "replay_buffer") and self.model.replay_buffer is not None:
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

    return CurveCallback, ResumeCallback


def latest_checkpoint(out: str | Path) -> Path | None:
    """``<out>/resume`` if complete, else ``<out>/resume.old`` (a kill during the swap), else None."""
    for name in ("resume", "resume.old"):
        d = Path(out) / name
        if (d / "state.json").is_file() and (d / "model.zip").is_file():
            return d
    return None


def is_complete(out: str | Path) -> bool:
    """True if ``<out>/run.json`` records a completed run."""
    p = Path(out) / "run.json"
    if not p.is_file():
        return False
    try:
        return bool(json.loads(p.read_text()).get("completed"))
    except (OSError, ValueError):
        return False


def algo_class(algo: str):
    if algo == "ppo_lstm":
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


# ---------------------------------------------------------------------------------- train
def train(args: Args) -> dict:
    """Train one model; returns the run summary written to ``<out>/run.json``."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    # -- arguments and hyperparameters
    if args.algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {args.algo!r}")
    if args.task not in ALL_TASK_ENV_IDS:
        raise ValueError(f"task must be one of {tuple(ALL_TASK_ENV_IDS)}, got {args.task!r}")
    env_id = ALL_TASK_ENV_IDS[args.task]
    if args.observation not in ("full", "partial"):
        raise ValueError(f"observation must be 'full' or 'partial', got {args.observation!r}")
    hp_file = args.hyperparams or hyperparams_path(args.algo, args.task, args.observation)
    raw = load_hyperparams(hp_file, env_id)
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
    gamma = float(algo_kwargs.get("gamma", 0.99))
    out = Path(args.out)
    if args.resume and is_complete(out):
        done = json.loads((out / "run.json").read_text())
        if total <= int(done.get("num_timesteps", 0)):
            return done | {"skipped": True}
        # a larger budget than the completed run's: continue it from its last checkpoint
        (out / "run.json").rename(out / f"run.{int(done.get('num_timesteps', 0))}.json")
    out.mkdir(parents=True, exist_ok=True)
    ckpt = latest_checkpoint(out) if args.resume else None
    state = json.loads((ckpt / "state.json").read_text()) if ckpt is not None else {}
    done_steps = int(state.get("num_timesteps", 0))

    # -- seeding, threads (a resumed run re-seeds with seed + steps done)
    torch.set_num_threads(args.torch_threads)
    if args.numba_threads is not None:
        import numba

        numba.set_num_threads(int(args.numba_threads))
    set_random_seed(args.seed + done_steps)

    # -- envs
    Algo = algo_class(args.algo)
    if ckpt is None:
        env = make_train_env(args.task, num_envs, args.seed, env_kwargs, run["normalize"], gamma)
        model = Algo(run.get("policy", "MlpPolicy"), env, seed=args.seed, device=args.device,
                     tensorboard_log=str(out / "tb"), verbose=args.verbose, **algo_kwargs)
    else:
        mon = make_train_monitor(args.task, num_envs, args.seed + done_steps, env_kwargs)
        env = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), mon) if (ckpt / "vecnormalize.pkl").is_file() \
            else VecNormalize(mon, gamma=gamma, **run["normalize"])
        model = Algo.load(ckpt / "model.zip", env=env, device=args.device, tensorboard_log=str(out / "tb"),
                          verbose=args.verbose)
        model.set_random_seed(args.seed + done_steps)
        if (ckpt / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(ckpt / "replay_buffer.pkl")
    eval_env = make_eval_env(args.task, args.eval_envs, env_kwargs, run["normalize"], args.eval_bank, args.eval_start)

    # -- callbacks: evaluation on the eval bank, checkpoints (the progress bar is learn's)
    callbacks = []
    curve = resume_cb = None
    if args.resume:
        CurveCallback, ResumeCallback = _resume_callbacks()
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
        HeatEvalCallback, SaveVecNormalizeCallback = _callbacks()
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

    # -- learn
    t0 = time.perf_counter()
    remaining = total - done_steps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=CallbackList(callbacks), progress_bar=args.progress_bar,
                    tb_log_name=f"{args.algo}_{args.task}_s{args.seed}", reset_num_timesteps=ckpt is None)
    wall = time.perf_counter() - t0
    stopped = resume_cb is not None and resume_cb.stopping

    # -- save the model and its normalisation statistics
    summary = {
        "args": asdict(args), "env_id": env_id, "hyperparams_file": str(hp_file),
        "hyperparams": {k: v for k, v in raw.items()}, "num_envs": num_envs, "total_timesteps": total,
        "env_kwargs": env_kwargs, "wall_s": wall, "steps_per_s": (model.num_timesteps - done_steps) / max(wall, 1e-9),
        "num_timesteps": int(model.num_timesteps),
        "versions": _versions(), "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    if args.resume:
        summary["wall_s"] = resume_cb.wall()
        summary["cpu_s"] = resume_cb.cpu()
        summary["sessions"] = resume_cb.sessions + [resume_cb.session()]
        summary["resumed_from"] = done_steps
        summary["steps_per_s"] = model.num_timesteps / max(summary["wall_s"], 1e-9)
        summary["completed"] = not stopped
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
    model.save(out / "model.zip")
    env.save(str(out / "vecnormalize.pkl"))
    if not args.resume and args.eval_freq > 0 and callbacks[0].heat_history:
        cb = callbacks[0]
        summary["last_eval"] = {"timesteps": int(cb.evaluations_timesteps[-1]),
                                "mean_reward": float(np.mean(cb.evaluations_results[-1])),
                                "mean_heat": float(np.mean(cb.heat_history[-1])),
                                "success_rate": float(np.mean(cb.success_history[-1]))}
    tmp = out / "run.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2, default=str))
    os.replace(tmp, out / "run.json")
    env.close()
    eval_env.close()
    return summary


def _versions() -> dict:
    import gymnasium
    import stable_baselines3
    import torch

    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
            "gymnasium": gymnasium.__version__, "numpy": np.__version__, "python": platform.python_version()}


# ---------------------------------------------------------------------------------- command line
def add_arguments(p: argparse.ArgumentParser) -> None:
    d = Args()
    p.add_argument("--algo", default=d.algo, choices=ALGOS, help=_doc("algo"))
    p.add_argument("--task", default=d.task, choices=tuple(ALL_TASK_ENV_IDS), help=_doc("task"))
    p.add_argument("--observation", default=d.observation, choices=("full", "partial"), help=_doc("observation"))
    p.add_argument("--timesteps", dest="total_timesteps", type=int, default=None, help=_doc("total_timesteps"))
    p.add_argument("--num-envs", type=int, default=None, help=_doc("num_envs"))
    p.add_argument("--seed", type=int, default=d.seed, help=_doc("seed"))
    p.add_argument("--env-kwargs", type=json.loads, default={}, help='JSON, e.g. \'{"observation": "partial"}\'')
    p.add_argument("--hyperparams", default=None, help=_doc("hyperparams"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one hyperparameter (VALUE parsed as YAML), repeatable")
    p.add_argument("--out", default=None, help="log directory (default runs/<algo>_<task>_s<seed>)")
    p.add_argument("--eval-freq", type=int, default=d.eval_freq, help=_doc("eval_freq"))
    p.add_argument("--eval-envs", type=int, default=d.eval_envs, help=_doc("eval_envs"))
    p.add_argument("--n-eval-episodes", type=int, default=d.n_eval_episodes, help=_doc("n_eval_episodes"))
    p.add_argument("--checkpoint-freq", type=int, default=d.checkpoint_freq, help=_doc("checkpoint_freq"))
    p.add_argument("--eval-bank", default=d.eval_bank, choices=("train", "eval", "extrap"), help=_doc("eval_bank"))
    p.add_argument("--eval-start", type=int, default=d.eval_start, help=_doc("eval_start"))
    p.add_argument("--resume", action="store_true", help=_doc("resume"))
    p.add_argument("--stop-after", type=int, default=None, help=_doc("stop_after"))
    p.add_argument("--numba-threads", type=int, default=None, help=_doc("numba_threads"))
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="no progress bar")
    p.add_argument("--torch-threads", type=int, default=d.torch_threads, help=_doc("torch_threads"))
    p.add_argument("--verbose", type=int, default=d.verbose, help=_doc("verbose"))


def args_from_namespace(a) -> Args:
    import yaml

    overrides = {}
    for kv in a.overrides:
        if "=" not in kv:
            raise ValueError(f"--set expects KEY=VALUE, got {kv!r}")
        k, v = kv.split("=", 1)
        overrides[k.strip()] = yaml.safe_load(v)
    if not isinstance(a.env_kwargs, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {a.env_kwargs!r}")
    out = a.out or f"runs/{a.algo}_{a.task}_s{a.seed}"
    return Args(algo=a.algo, task=a.task, total_timesteps=a.total_timesteps, num_envs=a.num_envs, seed=a.seed,
                env_kwargs=a.env_kwargs, observation=a.observation, hyperparams=a.hyperparams,
                overrides=overrides, out=out, eval_freq=a.eval_freq, eval_envs=a.eval_envs,
                n_eval_episodes=a.n_eval_episodes, checkpoint_freq=a.checkpoint_freq, eval_bank=a.eval_bank,
                eval_start=a.eval_start, resume=a.resume, stop_after=a.stop_after, numba_threads=a.numba_threads,
                progress_bar=a.progress_bar, torch_threads=a.torch_threads, verbose=a.verbose)


def _doc(name: str) -> str:
    """The docstring of an ``Args`` field (the string literal after it in the source)."""
    import ast
    import inspect

    src = inspect.getsource(Args)
    body = ast.parse(src).body[0].body
    for i, node in enumerate(body):
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", None) == name and i + 1 < len(body):
            nxt = body[i + 1]
            if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant):
                return " ".join(str(nxt.value.value).split())
    return ""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.splitlines()[0])
    add_arguments(p)
    a = p.parse_args(argv)
    s = train(args_from_namespace(a))
    print(json.dumps({k: s[k] for k in ("total_timesteps", "wall_s", "steps_per_s")} | {"out": a.out}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
