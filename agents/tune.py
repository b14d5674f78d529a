"""Hyperparameter tuning with Optuna: short training runs scored on the monitoring entries.

    slider-chain tune --algo sac --task random_unjam_v1 --trials 6 --timesteps 20000 --out slider-chain-out/tune

Each trial trains one model (``train.train``) from the task's hyperparameter file with the
trial's values on top (``SPACES``), for ``timesteps`` steps, and is scored at its end on the
learning curve's entries (eval entries 384-511 of a varying context: never the reported ones):
the mean heat, plus 1 (a heat unit of 1, i.e. 100 swings of 0.01) per point of success rate below
the best possible 1, so that a cheaper but failing policy never wins. Optuna's TPE sampler, seeded;
trials in order in this process (one core each: the caller's NUMBA/torch threads). The study
(every trial's values and score) goes to ``<out>/study.json`` and the best values to
``<out>/best.yml``, a hyperparameter file usable with ``slider-chain train --hyperparams`` and
rl-zoo3's ``-conf``; each trial's run in ``<out>/trial<n>/``.

A study is not resumed: Optuna's study lives in this process only, so a second ``tune`` into a
directory that holds a study (study.json, best.yml or trial directories) is refused, unless
``force``: then those files are removed first and the new study replaces the old one. ``out`` is
locked while the study runs (``outputs.DirectoryLock``); its files are written atomically.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from . import task_spec
from .config import Args, clear_run_dir, hyperparams_path, load_hyperparams
from .outputs import DirectoryLock, refusal, write_file

#: The search space of each algorithm: name -> (kind, arguments).
SPACES = {
    "sac": {"learning_rate": ("log", 1e-4, 1e-3), "target_entropy": ("float", -6.0, -1.0),
            "batch_size": ("cat", [128, 256, 512]), "gamma": ("cat", [0.9, 0.99]),
            "net": ("cat", ["[64, 64]", "[128, 128]", "[256, 256]"])},
    "ppo": {"learning_rate": ("log", 1e-4, 1e-3), "log_std_init": ("float", -4.0, -2.0),
            "n_steps": ("cat", [32, 64, 128]), "ent_coef": ("cat", [0.0, 1e-3]),
            "net": ("cat", ["[64, 64]", "[128, 128]"])},
}


def _suggest(trial, algo: str) -> dict:
    out = {}
    for name, (kind, *a) in SPACES[algo].items():
        if kind == "log":
            out[name] = trial.suggest_float(name, a[0], a[1], log=True)
        elif kind == "float":
            out[name] = trial.suggest_float(name, a[0], a[1])
        else:
            out[name] = trial.suggest_categorical(name, a[0])
    return out


def overrides_of(algo: str, values: dict, base: dict) -> dict:
    """The hyperparameter overrides of a trial's values (the network and SAC's log_std /
    PPO's log_std_init go into policy_kwargs)."""
    o = {k: v for k, v in values.items() if k not in ("net", "log_std_init")}
    net = values["net"]
    if algo == "ppo":
        o["policy_kwargs"] = (f"dict(log_std_init={values['log_std_init']!r}, ortho_init=True, activation_fn=nn.Tanh, "
                              f"net_arch=dict(pi={net}, vf={net}))")
    else:
        o["policy_kwargs"] = f"dict(net_arch={net})"
    return o


def score(last_eval: dict) -> float:
    """Mean heat + (1 - success rate) (module docstring)."""
    return float(last_eval["mean_heat"]) + (1.0 - float(last_eval["success_rate"]))


def study_files(out) -> list[Path]:
    """The files and trial directories of a study in ``out`` (what ``tune`` writes there)."""
    out = Path(out)
    if not out.is_dir():
        return []
    return sorted(p for p in out.iterdir() if p.name in ("study.json", "best.yml")
                  or (p.is_dir() and re.fullmatch(r"trial\d+", p.name)))


def tune(algo: str, task: str, trials: int, timesteps: int, out: str, seed: int = 0, observation: str = "full",
         log=print, force: bool = False) -> dict:
    """Run the study (module docstring); ``out`` holding a study is refused unless ``force``."""
    if algo not in SPACES:
        raise ValueError(f"algo must be one of {tuple(SPACES)}, got {algo!r}")
    with DirectoryLock(out, "--out"):
        old = study_files(out)
        if old and not force:
            raise ValueError(refusal("--out", out, f"a tuning study ({', '.join(p.name for p in old)}); a study "
                                                  "is not resumed"))
        for p in old:
            if p.is_dir():
                clear_run_dir(p)
                try:
                    p.rmdir()
                except OSError:
                    pass  # holds files that are not a run's: kept (the new trial's run replaces its run files)
            else:
                p.unlink()
        return _study(algo, task, trials, timesteps, Path(out), seed, observation, log)


def _study(algo: str, task: str, trials: int, timesteps: int, out_dir: Path, seed: int, observation: str,
           log) -> dict:
    import optuna
    import yaml

    from .train import train

    spec = task_spec(task)
    base_file = hyperparams_path(algo, task, observation)
    base = load_hyperparams(base_file, spec.env_id)
    records = []

    def objective(trial):
        values = _suggest(trial, algo)
        o = overrides_of(algo, values, base)
        run = train(Args(algo=algo, task=task, observation=observation, seed=seed, total_timesteps=timesteps,
                         overrides=o, out=str(out_dir / f"trial{trial.number}"), eval_freq=timesteps,
                         checkpoint_freq=0, progress_bar=False, force=True,
                         torch_threads=1, numba_threads=1))
        s = score(run["last_eval"])
        records.append({"trial": trial.number, "values": values, "overrides": o, "score": s,
                        "last_eval": run["last_eval"], "wall_s": run["wall_s"]})
        log(f"  trial {trial.number}: score {s:.5f} (heat {1e3 * run['last_eval']['mean_heat']:.3f}e-3, success "
            f"{100 * run['last_eval']['success_rate']:.1f} %) {values}")
        write_file(out_dir / "study.json", json.dumps(records, indent=1))
        return s

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed))
    study.optimize(objective, n_trials=trials)
    best = min(records, key=lambda r: r["score"])
    hp = {**base, **best["overrides"]}
    text = (f"# {algo.upper()} on {spec.env_id}: the task's file ({base_file.name}) with the best of {trials} Optuna "
            f"trials of {timesteps} steps (slider-chain tune; study.json beside it)\n")
    write_file(out_dir / "best.yml", text + yaml.safe_dump({spec.env_id: hp}, sort_keys=False))
    return {"best": best, "trials": records, "file": str(out_dir / "best.yml")}
