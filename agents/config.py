"""The configuration of a training run: its arguments, its hyperparameter file and the record a
run directory keeps of what it holds (no SB3 import: the command line's parser uses it).

* ``Args``: the arguments of ``train.train`` (and of ``slider-chain train``: ``add_arguments``,
  ``args_from_namespace``; each field's docstring is its flag's help).
* Hyperparameters: ``agents/hyperparams/<algo>_<task>[_partial].yml`` (rl-baselines3-zoo style:
  a mapping of env ids to sections, each a mapping: ``n_envs``, ``n_timesteps``, ``policy``,
  ``normalize``, ``policy_kwargs``, ``env_kwargs`` and the algorithm's keyword arguments).
  ``load_hyperparams`` reads the section of the env id being trained (a file without one is
  refused, whatever its other sections). The files are parsed, never evaluated: an expression
  string (``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``) is read by ``parse_literal``
  (numbers, strings, booleans, None, lists, tuples, ``{...}`` and ``dict(k=v, ...)`` of them, and
  ``nn.<name>`` for the activations of ``ACTIVATIONS``), and ``check_hyperparams`` checks every
  key of a section for its type and range (``HYPERPARAMS``: a closed list per algorithm; an
  unknown key, VecNormalize argument, policy keyword or env kwarg is refused) before anything is
  built; ``check_overrides`` does the same for ``--set``. Each is a one-line ``ValueError`` naming
  the file or flag, the key and what was expected. Values the algorithm's constructor refuses
  beyond these are caught by ``train`` when it builds the model, before anything is written.
* The run record (``run_record``): algo, task, env id, observation, seed, the resolved env kwargs
  and hyperparameters (without the budget ``n_timesteps``). ``train`` writes it to
  ``<out>/config.json`` before training and into ``run.json``; ``check_run_dir`` compares a
  directory's record (``config.json``, else derived from an older ``run.json``) with a new run's:
  a directory that holds another run (or run files without a record) is refused, and so is
  training without ``resume`` into a directory that holds this run, unless ``force`` (then
  ``clear_run_dir`` removes the old run's files first).
"""

from __future__ import annotations

import argparse
import ast
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path


from . import TASKS
from .hyperparams import (  # noqa: F401
    ACTIVATIONS,
    ALGOS,
    RUN_KEYS,
    FILE_ENV_KWARGS,
    HYPERPARAMS,
    MAX_EXPRESSION,
    NORMALIZE_KEYS,
    POLICIES,
    POLICY_KWARGS,
    RUN_CHECKS,
    Activation,
    check_env_kwargs,
    check_hyperparams,
    check_normalize,
    check_policy_kwargs,
    parse_literal,
)

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
#: First eval entry of the monitoring evaluations (learning curves, tuning) of a task whose
#: context varies: the reported held-out entries are 0-383, so monitoring never sees them.
EVAL_START_VARYING = 384
#: Default parent of the output directories (under the current directory).
OUT_ROOT = "slider-chain-out"
#: What a run writes in its directory (``clear_run_dir`` removes these).
RUN_FILES = ("config.json", "run.json", "model.zip", "vecnormalize.json", "vecnormalize.pkl", "resume", "resume.old",
             "resume.tmp", "checkpoints", "eval", "best", "tb")


@dataclass
class Args:
    algo: str = "ppo"
    """the algorithm: "ppo", "sac" (stable-baselines3) or "ppo_lstm" (sb3-contrib RecurrentPPO)"""
    task: str = "unjam"
    """the task (agents.TASKS): unjam, position, random_unjam, random_position"""
    total_timesteps: int | None = None
    """environment steps (half-cycles) to train for; None: ``n_timesteps`` of the hyperparameter file"""
    num_envs: int | None = None
    """parallel chains of the native vector env; None: ``n_envs`` of the hyperparameter file"""
    seed: int = 0
    """seed of torch, numpy, the policy and the env's start-state draws (sub-env i gets seed + i)"""
    env_kwargs: dict = field(default_factory=dict)
    """keyword arguments of the env on top of the hyperparameter file's (the eval env gets the same)"""
    observation: str = "full"
    """the observation: "full" or "partial"; picks the default hyperparameter file"""
    hyperparams: str | None = None
    """YAML hyperparameter file; None: agents/hyperparams/<algo>_<task>[_partial].yml"""
    overrides: dict = field(default_factory=dict)
    """hyperparameters that replace the file's (e.g. {"learning_rate": 1e-4})"""
    probe: float | None = None
    """2A of a probing half-cycle forced at the start of every episode, the observation then the
    last two views (agents/probe_first.py); None: the plain env"""
    pair_view: bool = False
    """the observation is the last two views, as with a probe, but no half-cycle is forced: the
    agent's first swings are its own, so whether, when and how much to probe is its choice, paid
    for only through the task's heat (the probe as an action; exclusive with probe)"""
    init_from: str | None = None
    """a saved model (model.zip with its run.json, checked as model_dir reads it) whose weights,
    optimiser state and normalisation statistics start this run (same algo, task and observation
    width; the replay buffer starts empty, the step count at 0): e.g. SAC trained with a forced
    probe, continued with the probe released (pair_view)"""
    log_start: bool = False
    """with pair_view: the episode's first action read on a log scale, 2A from 1e-6 to 2A_max, so
    that a swing far below every threshold is as reachable as a large one (agents/probe_first.py)"""
    out: str = f"{OUT_ROOT}/run"
    """run directory: model.zip, vecnormalize.json, run.json, config.json, tb/, checkpoints/, eval/, best/;
    locked while the run writes there (a second train of it is refused, naming this one's pid)"""
    eval_freq: int = 10_000
    """evaluate on the eval bank every this many environment steps (0: never)"""
    eval_envs: int = 16
    """parallel chains of the eval env (must divide n_eval_episodes for a fixed order)"""
    n_eval_episodes: int = 128
    """episodes per evaluation: n entries of eval_bank from eval_start on, in order"""
    eval_bank: str = "eval"
    """bank of the evaluations (learning curve)"""
    eval_start: int | None = None
    """first entry of eval_bank the evaluations play; None: EVAL_START_VARYING (384, off the
    reported entries 0-383) for a task whose context varies, else 0"""
    resume: bool = False
    """resumable run: checkpoints of the whole learning state in <out>/resume every checkpoint_freq
    steps, continued when started again; a completed run is skipped (or continued to a larger budget)"""
    force: bool = False
    """replace what --out holds (another run, or this run without --resume) instead of refusing"""
    stop_after: int | None = None
    """stop this invocation at the first rollout start with at least this many steps done, after a
    checkpoint there; resume=True only"""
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
    return HYPERPARAMS_DIR / (f"{algo}_{task}.yml" if observation == "full" else f"{algo}_{task}_{observation}.yml")


def load_hyperparams(path: str | Path, env_id: str) -> dict:
    """The ``env_id`` section of a zoo-style YAML file, as read (``check_hyperparams`` checks it);
    ``ValueError`` for a missing file, invalid YAML, no mapping, no section of that env id or a
    section that is not a mapping."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"no hyperparameter file {str(p)!r}")
    try:
        doc = yaml.safe_load(p.read_text()) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise ValueError(f"{p}: not valid YAML ({' '.join(str(e).split())})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{p}: expected a mapping of env ids to hyperparameters")
    if env_id not in doc:
        raise ValueError(f"{p}: no section {env_id!r}, the env id being trained (sections: {sorted(map(str, doc))})")
    if not isinstance(doc[env_id], dict):
        raise ValueError(f"{p}: section {env_id!r} must be a mapping of hyperparameters, got {doc[env_id]!r}")
    return dict(doc[env_id])


# ---------------------------------------------------------------------------------- run records
def run_record(args: Args, env_id: str, env_kwargs: dict, hyperparams: dict) -> dict:
    """What a run directory holds (JSON-normalised, so that records compare equal after a reload)."""
    hp = {k: v for k, v in hyperparams.items() if k != "n_timesteps"}
    rec = {"algo": args.algo, "task": args.task, "env_id": env_id, "observation": args.observation,
           "seed": args.seed, "env_kwargs": env_kwargs, "hyperparams": hp}
    if args.probe is not None:
        rec["probe"] = args.probe
    if args.pair_view:
        rec["pair_view"] = True
    if args.log_start:
        rec["log_start"] = True
    if args.init_from is not None:
        rec["init_from"] = args.init_from
    return json.loads(json.dumps(rec, sort_keys=True, default=str))


def recorded(out: Path) -> dict | None:
    """The record of a run directory: its config.json, else derived from its run.json, else None
    (also for a file that is not a JSON object of the expected shape)."""
    for name in ("config.json", "run.json"):
        try:
            d = json.loads((out / name).read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(d, dict):
            return None
        if name == "config.json":
            return d
        a = d.get("args", {})
        if not isinstance(a, dict) or not isinstance(d.get("env_kwargs", {}), dict) or \
                not isinstance(d.get("hyperparams", {}), dict):
            return None
        return run_record(Args(algo=a.get("algo"), task=a.get("task"), observation=a.get("observation", "full"),
                               seed=a.get("seed"), probe=a.get("probe"), pair_view=a.get("pair_view") is True,
                               log_start=a.get("log_start") is True), d.get("env_id"), d.get("env_kwargs", {}), d.get("hyperparams", {}))
    return None


def check_run_dir(out, record: dict, resume: bool, force: bool) -> bool:
    """Whether ``out`` holds a run to clear before this one (only with ``force``); ``ValueError``
    if it holds another run, run files without a record, or (without ``resume``) this run."""
    out = Path(out)
    if not any((out / f).exists() for f in RUN_FILES):
        return False
    old = recorded(out)
    if old is None:
        why = "files of a training run that does not record what it was"
    elif old != record:
        diff = sorted(k for k in set(old) | set(record) if old.get(k) != record.get(k))
        why = f"another run ({old.get('algo')} on {old.get('task')}; differs in {', '.join(diff)})"
    elif not resume:
        why = "this run already (continue it with --resume, e.g. with a larger --timesteps)"
    else:
        return False
    if not force:
        raise ValueError(f"--out {str(out)!r} holds {why}; use another --out, or --force to replace it")
    return True


def latest_checkpoint(out: str | Path) -> Path | None:
    """``<out>/resume`` if complete, else ``<out>/resume.old`` (a kill during the swap), else None."""
    for name in ("resume", "resume.old"):
        d = Path(out) / name
        if (d / "state.json").is_file() and (d / "model.zip").is_file():
            return d
    return None


def is_complete(out: str | Path) -> bool:
    """True if ``<out>/run.json`` records a completed run."""
    try:
        d = json.loads((Path(out) / "run.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(d, dict) and d.get("completed") is True


def clear_run_dir(out) -> None:
    for f in RUN_FILES:
        p = Path(out) / f
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


# ---------------------------------------------------------------------------------- command line
def _doc(name: str) -> str:
    """The docstring of an ``Args`` field (the string literal after it in the source)."""
    import inspect

    body = ast.parse(inspect.getsource(Args)).body[0].body
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", None) == name and \
                isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant):
            return " ".join(str(nxt.value.value).split())
    return ""


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = Args()
    p.add_argument("--algo", default=d.algo, choices=ALGOS, help=_doc("algo"))
    p.add_argument("--task", default=d.task, choices=tuple(TASKS), help=_doc("task"))
    p.add_argument("--observation", default=d.observation, choices=("full", "partial"), help=_doc("observation"))
    p.add_argument("--timesteps", dest="total_timesteps", type=int, default=None, help=_doc("total_timesteps"))
    p.add_argument("--num-envs", type=int, default=None, help=_doc("num_envs"))
    p.add_argument("--seed", type=int, default=d.seed, help=_doc("seed"))
    p.add_argument("--probe", type=float, default=None, help=_doc("probe"))
    p.add_argument("--pair-view", action="store_true", help=_doc("pair_view"))
    p.add_argument("--log-start", action="store_true", help=_doc("log_start"))
    p.add_argument("--init-from", default=None, metavar="MODEL_ZIP", help=_doc("init_from"))
    p.add_argument("--env-kwargs", type=json.loads, default={}, help='JSON, e.g. \'{"observation": "partial"}\'')
    p.add_argument("--hyperparams", default=None, help=_doc("hyperparams"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one hyperparameter (VALUE parsed as YAML), repeatable")
    p.add_argument("--out", default=None, help=f"run directory (default {OUT_ROOT}/<algo>_<task>_s<seed>)")
    for name in ("eval_freq", "eval_envs", "n_eval_episodes", "checkpoint_freq", "eval_start"):
        p.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(d, name), help=_doc(name))
    p.add_argument("--eval-bank", default=d.eval_bank, choices=("train", "eval", "extrap"), help=_doc("eval_bank"))
    p.add_argument("--resume", action="store_true", help=_doc("resume"))
    p.add_argument("--force", action="store_true", help=_doc("force"))
    p.add_argument("--stop-after", type=int, default=None, help=_doc("stop_after"))
    p.add_argument("--numba-threads", type=int, default=None, help=_doc("numba_threads"))
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="no progress bar")
    p.add_argument("--torch-threads", type=int, default=d.torch_threads, help=_doc("torch_threads"))
    p.add_argument("--verbose", type=int, default=d.verbose, help=_doc("verbose"))


def parse_overrides(pairs) -> dict:
    """``--set KEY=VALUE`` pairs -> {key: YAML value} (``ValueError`` for a malformed one)."""
    import yaml

    out = {}
    for kv in pairs:
        if "=" not in kv:
            raise ValueError(f"--set expects KEY=VALUE, got {kv!r}")
        k, v = kv.split("=", 1)
        try:
            out[k.strip()] = yaml.safe_load(v)
        except yaml.YAMLError as e:
            raise ValueError(f"--set {k.strip()}: VALUE is not valid YAML ({' '.join(str(e).split())})") from None
    return out


def args_from_namespace(a) -> Args:
    if not isinstance(a.env_kwargs, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {a.env_kwargs!r}")
    names = [f for f in Args.__dataclass_fields__ if f not in ("overrides", "out", "device")]
    return Args(overrides=parse_overrides(a.overrides), out=a.out or f"{OUT_ROOT}/{a.algo}_{a.task}_s{a.seed}",
                **{f: getattr(a, f) for f in names})
