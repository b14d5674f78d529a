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
``NUMBA_NUM_THREADS`` by the caller (set it to 1 on a shared machine).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .baselines import TASK_ENV_IDS

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ALGOS = ("ppo", "sac")


@dataclass
class Args:
    algo: str = "ppo"
    """the algorithm: "ppo" or "sac" (stable-baselines3)"""
    task: str = "unjam"
    """the task: "unjam" (SliderChain-v0) or "position" (SliderChainPosition-v0)"""
    total_timesteps: int | None = None
    """environment steps (half-cycles) to train for; None: ``n_timesteps`` of the hyperparameter file"""
    num_envs: int | None = None
    """parallel chains of the native vector env; None: ``n_envs`` of the hyperparameter file"""
    seed: int = 0
    """seed of torch, numpy, the policy and the env's start-state draws (sub-env i gets seed + i)"""
    env_kwargs: dict = field(default_factory=dict)
    """keyword arguments of the env (e.g. {"observation": "partial"}, {"success_bonus": 20.0}),
    on top of ``env_kwargs`` of the hyperparameter file; the eval env gets the same"""
    hyperparams: str | None = None
    """YAML hyperparameter file; None: agents/hyperparams/<algo>_<task>.yml"""
    overrides: dict = field(default_factory=dict)
    """hyperparameters that replace the file's (e.g. {"learning_rate": 1e-4, "gamma": 0.9})"""
    out: str = "runs/run"
    """log directory: model.zip, vecnormalize.pkl, run.json, tb/, checkpoints/, eval/, best/"""
    eval_freq: int = 10_000
    """evaluate on the eval bank every this many environment steps (0: never)"""
    eval_envs: int = 16
    """parallel chains of the eval env (must divide n_eval_episodes for a fixed order)"""
    n_eval_episodes: int = 128
    """episodes per evaluation: the first n entries of the eval bank, in order"""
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
def hyperparams_path(algo: str, task: str) -> Path:
    return HYPERPARAMS_DIR / f"{algo}_{task}.yml"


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
        """``SB3VecEnv`` whose sub-env i of K plays bank entries i, i + K, i + 2K, ... (mod the
        bank size) in order, restarting at i at every ``reset()``: SB3's ``evaluate_policy``
        with n_eval_episodes = m K then plays entries 0 .. m K - 1 exactly once each."""

        def __init__(self, num_envs: int = 1, bank: str = "eval", **kwargs):
            super().__init__(num_envs=num_envs, bank=bank, **kwargs)
            self.bank = bank
            self.bank_size = len(self.venv.banks[bank])
            self._next = np.arange(num_envs)

        def _opts(self, i: int) -> dict:
            idx = int(self._next[i] % self.bank_size)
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


def make_train_env(task: str, num_envs: int, seed: int, env_kwargs: dict, normalize: dict, gamma: float):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from slider_env.sb3 import SB3VecEnv

    from .baselines import register

    register()
    venv = SB3VecEnv(num_envs=num_envs, task=task, bank="train", **env_kwargs)
    venv.seed(seed)
    venv = VecMonitor(venv)
    return VecNormalize(venv, gamma=gamma, **normalize)


def make_eval_env(task: str, num_envs: int, env_kwargs: dict, normalize: dict):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = _bank_order_env_class()(num_envs=num_envs, bank="eval", task=task, **env_kwargs)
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


# ---------------------------------------------------------------------------------- train
def train(args: Args) -> dict:
    """Train one model; returns the run summary written to ``<out>/run.json``."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.utils import set_random_seed

    # -- arguments and hyperparameters
    if args.algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {args.algo!r}")
    if args.task not in TASK_ENV_IDS:
        raise ValueError(f"task must be one of {tuple(TASK_ENV_IDS)}, got {args.task!r}")
    env_id = TASK_ENV_IDS[args.task]
    hp_file = args.hyperparams or hyperparams_path(args.algo, args.task)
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
    env_kwargs = {**run.get("env_kwargs", {}), **args.env_kwargs}
    gamma = float(algo_kwargs.get("gamma", 0.99))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # -- seeding, threads
    torch.set_num_threads(args.torch_threads)
    set_random_seed(args.seed)

    # -- envs
    env = make_train_env(args.task, num_envs, args.seed, env_kwargs, run["normalize"], gamma)
    eval_env = make_eval_env(args.task, args.eval_envs, env_kwargs, run["normalize"])

    # -- model
    Algo = {"ppo": PPO, "sac": SAC}[args.algo]
    model = Algo(run.get("policy", "MlpPolicy"), env, seed=args.seed, device=args.device,
                 tensorboard_log=str(out / "tb"), verbose=args.verbose, **algo_kwargs)

    # -- callbacks: evaluation on the eval bank, checkpoints (the progress bar is learn's)
    HeatEvalCallback, SaveVecNormalizeCallback = _callbacks()
    callbacks = []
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
    model.learn(total_timesteps=total, callback=CallbackList(callbacks), progress_bar=args.progress_bar,
                tb_log_name=f"{args.algo}_{args.task}_s{args.seed}")
    wall = time.perf_counter() - t0

    # -- save the model and its normalisation statistics
    model.save(out / "model.zip")
    env.save(str(out / "vecnormalize.pkl"))
    summary = {
        "args": asdict(args), "env_id": env_id, "hyperparams_file": str(hp_file),
        "hyperparams": {k: v for k, v in raw.items()}, "num_envs": num_envs, "total_timesteps": total,
        "env_kwargs": env_kwargs, "wall_s": wall, "steps_per_s": model.num_timesteps / wall,
        "num_timesteps": int(model.num_timesteps),
        "versions": _versions(), "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    if args.eval_freq > 0 and callbacks[0].heat_history:
        cb = callbacks[0]
        summary["last_eval"] = {"timesteps": int(cb.evaluations_timesteps[-1]),
                                "mean_reward": float(np.mean(cb.evaluations_results[-1])),
                                "mean_heat": float(np.mean(cb.heat_history[-1])),
                                "success_rate": float(np.mean(cb.success_history[-1]))}
    (out / "run.json").write_text(json.dumps(summary, indent=2, default=str))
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
    p.add_argument("--task", default=d.task, choices=tuple(TASK_ENV_IDS), help=_doc("task"))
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
                env_kwargs=a.env_kwargs, hyperparams=a.hyperparams, overrides=overrides, out=out,
                eval_freq=a.eval_freq, eval_envs=a.eval_envs, n_eval_episodes=a.n_eval_episodes,
                checkpoint_freq=a.checkpoint_freq, progress_bar=a.progress_bar, torch_threads=a.torch_threads,
                verbose=a.verbose)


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
