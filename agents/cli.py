"""The ``slider-chain`` command: the physics commands of ``slider_env.cli`` and the agents'
``train``, ``evaluate``, ``train-grid`` and ``demo``.

Every argument is checked before any work (one-line ``ValueError``: exit status 2, and the
directories the checks created are removed again when the command fails). Nothing is written
into the current directory unless asked: outputs go to ``--out``, by default under
``slider-chain-out/``. No command replaces another command's output unless ``--force``, nor
writes into a directory another process is writing (``outputs``: a lock, a one-line refusal
naming that process), and the result files are written atomically.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import json
import sys
from pathlib import Path

from slider_env.checks import check_int, check_output_dir, check_seed
from slider_env.cli import main as slider_main
from slider_env.envs.slider_chain import ENV_KWARGS
from slider_env.envs.vector import MAX_NUM_ENVS

from . import TASKS, config, registry, task_spec
from .demo import register as register_demo
from .grid import register as register_grid
from .outputs import DirectoryLock, refusal


def check_train_args(a) -> None:
    """Every numeric flag, the hyperparameter file, ``--set`` keys and values, ``--env-kwargs``
    keys and the output directory of ``train``, checked before anything is built."""
    from .train import check_overrides

    if a.total_timesteps is not None:
        check_int("--timesteps", a.total_timesteps, 1, 10**12)
    if a.num_envs is not None:
        check_int("--num-envs", a.num_envs, 1, MAX_NUM_ENVS)
    check_seed("--seed", a.seed)
    check_int("--eval-freq", a.eval_freq, 0)
    check_int("--eval-envs", a.eval_envs, 1, MAX_NUM_ENVS)
    check_int("--n-eval-episodes", a.n_eval_episodes, 1, 100_000)
    if a.n_eval_episodes % a.eval_envs:
        raise ValueError(f"--eval-envs ({a.eval_envs}) must divide --n-eval-episodes ({a.n_eval_episodes}) "
                         "for a fixed order")
    check_int("--checkpoint-freq", a.checkpoint_freq, 0)
    check_int("--torch-threads", a.torch_threads, 1, 1024)
    check_int("--verbose", a.verbose, 0, 2)
    if a.eval_start is not None:
        check_int("--eval-start", a.eval_start, 0, 10**7)
    if a.stop_after is not None:
        check_int("--stop-after", a.stop_after, 1, 10**12)
        if not a.resume:
            raise ValueError("--stop-after needs --resume (the stopped run continues from its checkpoint)")
    if a.resume and a.checkpoint_freq < 1:
        raise ValueError(f"--resume needs --checkpoint-freq >= 1, got {a.checkpoint_freq}")
    if a.numba_threads is not None:
        check_int("--numba-threads", a.numba_threads, 1, 1024)
    if not isinstance(a.env_kwargs, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {a.env_kwargs!r}")
    allowed = set(ENV_KWARGS) - {"task", "context", "bank"} | {"max_episode_steps"}
    bad = sorted(set(a.env_kwargs) - allowed)
    if bad:
        raise ValueError(f"--env-kwargs: unknown key(s) {bad} (known: {', '.join(sorted(allowed))})")
    args = config.args_from_namespace(a)
    path = args.hyperparams or config.hyperparams_path(args.algo, args.task, args.observation)
    config.load_hyperparams(path, task_spec(args.task).env_id)
    check_overrides(args.algo, args.overrides)
    check_output_dir("--out", args.out)


def _cmd_train(a) -> int:
    from .train import train

    check_train_args(a)
    s = train(config.args_from_namespace(a))
    msg = {"out": s["args"]["out"], "total_timesteps": s["total_timesteps"], "wall_s": round(s["wall_s"], 1),
           "steps_per_s": round(s["steps_per_s"], 1)}
    print(json.dumps(msg | ({"last_eval": s["last_eval"]} if "last_eval" in s else {})
                     | ({"skipped": True} if s.get("skipped") else {})))
    return 0


def _cmd_evaluate(a) -> int:
    check_int("--n-boot", a.n_boot, 100, 1_000_000)
    check_int("--replicas", a.replicas, 1, 100)
    if a.curves:
        if a.policy:
            raise ValueError("--curves plots learning curves and evaluates no policy: give --curves or --policy, "
                             "not both")
        return _curves(a)
    from .evaluate import check_policy_spec, evaluate

    if not a.policy:
        raise ValueError("give at least one --policy (or --curves)")
    if a.n_states is not None:
        check_int("--n-states", a.n_states, 1, 100_000)
    if a.n_extrap is not None:
        if not task_spec(a.task).varies:
            raise ValueError(f"--n-extrap: the task {a.task} has no extrapolation set (its context does not vary)")
        check_int("--n-extrap", a.n_extrap, 0, 100_000)
    if a.workers is not None:
        check_int("--workers", a.workers, 1, 4096)
    check_int("--trace-index", a.trace_index, 0)
    for spec in a.policy:
        check_policy_spec(spec, a.task, "--policy")
    if a.reference is not None:
        check_policy_spec(a.reference, a.task, "--reference")
    if a.out:
        check_output_dir("--out", a.out)
    if a.rows_dir:
        if not a.out:
            raise ValueError("--rows-dir needs --out (the result that names the rows)")
        check_output_dir("--rows-dir", a.rows_dir)
    if a.add:
        from .evaluate import add_rows

        if not a.out:
            raise ValueError("--add needs --out (the result to add the rows to)")
        if a.n_states is not None or a.n_extrap is not None or a.reference is not None:
            raise ValueError("--add evaluates on the sets and reference of the result it adds to: "
                             "drop --n-states, --n-extrap and --reference")
        res = add_rows(a.task, a.policy, a.out, a.rows_dir, use_cache=not a.no_cache, progress=not a.quiet,
                       n_boot=a.n_boot, workers=a.workers, replicas=a.replicas, force=a.force)
        print(res["table_markdown"])
        print(f"\nadded {len(a.policy)} row(s) to {a.out}/{a.task}_eval.json, {a.task}_table.md (plots not redrawn)")
        return 0
    res = evaluate(a.task, a.policy, out=a.out or None, n_states=a.n_states, n_extrap=a.n_extrap,
                   reference=a.reference, trace_index=a.trace_index, use_cache=not a.no_cache, progress=not a.quiet,
                   plots=not a.no_plots, n_boot=a.n_boot, workers=a.workers, replicas=a.replicas,
                   rows_dir=a.rows_dir)
    print(res["table_markdown"])
    if a.out:
        rows = a.rows_dir or f"{a.out}/{a.task}_rows"
        print(f"\nwrote {a.out}/{a.task}_eval.json, {a.task}_table.md"
              + ("" if a.no_plots else f", {a.task}_heat.png, {a.task}_traces.png") + f"; the rows' outcomes in {rows}/")
    return 0


def _curves(a) -> int:
    from .evaluate import plot_learning_curves
    from .sb3_policy import learning_curves

    curves = learning_curves(sorted({d for pat in a.curves for d in glob.glob(pat)}))
    if not curves:
        raise ValueError(f"--curves: no training run directory (with eval/heat.npz) matches {a.curves}")
    out = check_output_dir("--out", a.out or config.OUT_ROOT)
    name = f"learning_curves_{a.task}"
    for f in (out / f"{name}.png", out / f"{name}.json"):
        if f.exists() and not a.force:
            raise ValueError(refusal("--out", out, f"the learning curves {f.name}"))
    plot_learning_curves(curves, str(out / f"{name}.png"), f"{a.task}: evaluations during training (monitoring only)")
    (out / f"{name}.json").write_text(json.dumps(curves))
    for c in curves:
        print(f"{c['run']}: {c['timesteps'][-1]} steps, wall {c['wall_s'] or 0:.0f} s, last success "
              f"{100 * c['success_rate'][-1]:.1f} %, last mean heat {1e3 * c['mean_heat'][-1]:.3f}e-3")
    print(f"wrote {out / name}.png, .json")
    return 0


def register_train(sub) -> None:
    p = sub.add_parser("train", help="train PPO, SAC or RecurrentPPO on a slider-chain task",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    config.add_arguments(p)
    p.set_defaults(func=_cmd_train)


def register_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="evaluate policies on the held-out bank entries (fixed order)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--task", default="unjam", choices=tuple(TASKS))
    p.add_argument("--policy", action="append", default=[],
                   help=registry.grammar_help() + "; LABEL=SPEC sets the label; repeatable (the kinds: the docs' "
                        "policy table, agents/kinds.py)")
    p.add_argument("--out", default=config.OUT_ROOT, help="directory of the table, JSON and plots ('' for none)")
    p.add_argument("--n-states", type=int, default=None,
                   help="first n eval entries (default: all; a varying context: 384)")
    p.add_argument("--n-extrap", type=int, default=None,
                   help="a varying context: first n entries of the extrap bank (default all; 0: none)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes of the searches and episodes (default $SLIDER_CHAIN_AGENT_WORKERS or 1)")
    p.add_argument("--trace-index", type=int, default=0, help="eval entry of the trace plot")
    p.add_argument("--reference", default=None,
                   help="spec of the reference row of the Δ column (default: best-fixed if evaluated, else the first)")
    p.add_argument("--n-boot", type=int, default=10_000, help="bootstrap resamples")
    p.add_argument("--rows-dir", default=None,
                   help="folder of the rows' per-state outcomes (default OUT/<task>_rows; the committed tables: "
                        "slider_env/benchmark/reference/<env id>)")
    p.add_argument("--replicas", type=int, default=1,
                   help="run every (state, policy) also at replicas - 1 perturbed-action replicas (statistics on the "
                        "per-state means: tables that reproduce on another machine within their CIs)")
    p.add_argument("--no-cache", action="store_true", help="recompute instead of reading the caches")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--quiet", action="store_true", help="no progress records")
    p.add_argument("--curves", action="append", default=[], metavar="GLOB",
                   help="instead: plot the learning curves of training run directories")
    p.add_argument("--add", action="store_true",
                   help="add the --policy rows to the result in --out, keeping its rows as they are")
    p.add_argument("--force", action="store_true", help="with --add: replace a row of the same label; with --curves: replace the learning "
                        "curves the --out folder holds")
    p.set_defaults(func=_cmd_evaluate)


# ---------------------------------------------------------------------------------- v1 tools
def _varying_tasks() -> list[str]:
    """The tasks whose context varies (the choices of leak, fit-model and imitate)."""
    return [t for t in TASKS if task_spec(t).varies]


def register_leak(sub) -> None:
    """``slider-chain leak``: ``leak.leak_report`` of tasks, as one markdown table."""

    def cmd(a) -> int:
        from .leak import TARGETS, check_report_dir, leak_report, markdown, write_report

        check_int("--n-train", a.n_train, 10, 10**6)
        amp = set(a.task if a.amplitude == [] else a.amplitude or ())
        if amp - set(a.task):
            raise ValueError(f"--amplitude names tasks not given with --task: {sorted(amp - set(a.task))}")
        which = {t: TARGETS if t in amp else ("two_amp_critical",) for t in a.task}
        if a.out:
            check_output_dir("--out", a.out)
        with DirectoryLock(a.out, "--out") if a.out else contextlib.nullcontext():
            if a.out:
                check_report_dir(a.out, [(t, a.n_train, which[t]) for t in a.task], a.force)
            reps = [leak_report(t, a.n_train, which[t], a.workers, progress=not a.quiet) for t in a.task]
            text = markdown(reps)
            print(text)
            if a.out:
                write_report(a.out, reps, text)
        return 0

    varying = _varying_tasks()
    p = sub.add_parser("leak", help="how much the reset observation tells about the hidden context (R^2)")
    p.add_argument("--task", action="append", choices=varying, required=True, help="repeatable")
    p.add_argument("--n-train", type=int, default=2048, help="first train entries")
    p.add_argument("--amplitude", nargs="*", choices=varying, default=None, metavar="TASK",
                   help="also the per-state unjam amplitude target (runs the per-state bound: minutes), of the "
                        "tasks named (none named: every --task)")
    p.add_argument("--workers", type=int, default=None, help="processes of the per-state bound")
    p.add_argument("--out", default="", help="directory of leak.md and leak.json ('' for none)")
    p.add_argument("--force", action="store_true",
                   help="replace a report in --out of other measurements (other tasks, --n-train or targets)")
    p.add_argument("--quiet", action="store_true", help="no progress records")
    p.set_defaults(func=cmd)


def register_tune(sub) -> None:
    """``slider-chain tune``: ``tune.tune`` (Optuna)."""
    spaces = ("sac", "ppo")

    def cmd(a) -> int:
        from .tune import tune

        check_int("--trials", a.trials, 1, 1000)
        check_int("--timesteps", a.timesteps, 100, 10**9)
        check_seed("--seed", a.seed)
        check_output_dir("--out", a.out)
        r = tune(a.algo, a.task, a.trials, a.timesteps, a.out, a.seed, a.observation, force=a.force)
        print(f"best trial {r['best']['trial']}: score {r['best']['score']:.5f}; wrote {r['file']}")
        return 0

    p = sub.add_parser("tune", help="tune an algorithm's hyperparameters with Optuna (short runs)")
    p.add_argument("--algo", choices=spaces, required=True)
    p.add_argument("--task", choices=tuple(TASKS), required=True)
    p.add_argument("--observation", choices=("full", "partial"), default="full")
    p.add_argument("--trials", type=int, default=6)
    p.add_argument("--timesteps", type=int, default=20_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=f"{config.OUT_ROOT}/tune",
                   help="directory of study.json, best.yml and the trials' runs (a study there is not resumed)")
    p.add_argument("--force", action="store_true", help="replace the study that --out holds")
    p.set_defaults(func=cmd)


def register_model(sub) -> None:
    """``slider-chain fit-model``: ``model_based.fit``."""

    def cmd(a) -> int:
        from . import components
        from .model_based import N_TUNE, fit

        n_train = len(components(a.task).start.banks["train"])
        check_int("--n-states", a.n_states, 10, n_train)
        check_int("--episodes", a.episodes, 1, 1000)
        if a.n_tune is None:
            a.n_tune = min(N_TUNE, a.n_states)
        check_int("--n-tune", a.n_tune, 1, a.n_states)
        if a.workers is not None:
            check_int("--workers", a.workers, 1, 4096)
        r = fit(a.task, a.n_states, n_tune=a.n_tune, episodes=a.episodes, workers=a.workers, progress=not a.quiet,
                force=a.force)
        s = r["search"]
        print(f"model-based agent of {a.task}: {r['n_samples']} samples; selected {json.dumps(s.best)} "
              f"(on {a.n_tune} train entries: success {100 * s.best_success_rate:.1f} %, mean heat "
              f"{1e3 * s.best_mean_heat:.3f}e-3)")
        return 0

    p = sub.add_parser("fit-model", help="collect data, fit and tune the model-based agent of a task")
    p.add_argument("--task", choices=_varying_tasks(), required=True)
    p.add_argument("--n-states", type=int, default=2048, help="first train entries of the data")
    p.add_argument("--episodes", type=int, default=6, help="random-amplitude episodes per entry")
    p.add_argument("--n-tune", type=int, default=None,
                   help="first train entries the policy's quantile (kappa) is selected on (default: 128, at most "
                        "--n-states)")
    p.add_argument("--force", action="store_true",
                   help="fit again and replace the cached model of these arguments (a cached model file without "
                        "its record is otherwise refused; a complete one reused)")
    p.add_argument("--workers", type=int, default=None, help="processes")
    p.add_argument("--quiet", action="store_true", help="no progress records")
    p.set_defaults(func=cmd)


def _fit_and_curve(a, stem: str, fit, data_curve, curve_markdown) -> int:
    """The body of a fit command with a learning curve: refuse the curve's files in ``--out``
    unless ``--force``, fit (``fit(use_cache, progress)``, cached), print its spec, and with
    ``--curve`` write ``stem``.json and .md."""
    import json

    from .outputs import write_file

    if a.curve:
        check_output_dir("--out", a.out)
        for f in (f"{stem}.json", f"{stem}.md"):
            if (Path(a.out) / f).exists() and not a.force:
                raise ValueError(f"--out {a.out} already holds {f} (--force replaces it)")
    r = fit(not a.no_cache, not a.quiet)
    print(f"{r.best} (train: success {r.best_success_rate:.4f}, mean heat {1e3 * r.best_mean_heat:.4f}e-3)")
    if a.curve:
        c = data_curve(a.task, r, use_cache=not a.no_cache, progress=not a.quiet)
        Path(a.out).mkdir(parents=True, exist_ok=True)
        write_file(Path(a.out) / f"{stem}.json", json.dumps(c, indent=1) + "\n")
        write_file(Path(a.out) / f"{stem}.md", curve_markdown(c))
        print(curve_markdown(c))
    return 0


def _curve_args(p, cmd) -> None:
    """The options of ``_fit_and_curve``'s commands."""
    p.add_argument("--curve", action="store_true", help="also the learning curve over the train entries (into --out)")
    p.add_argument("--out", default=config.OUT_ROOT, help="directory of the curve's JSON and markdown")
    p.add_argument("--force", action="store_true", help="replace the curve files --out holds")
    p.add_argument("--no-cache", action="store_true", help="fit again instead of reading the cache")
    p.add_argument("--quiet", action="store_true", help="no progress records")
    p.set_defaults(func=cmd)


def register_land(sub) -> None:
    """``slider-chain fit-land``: ``lander_fit.fit_lander`` (and its data curve)."""

    def cmd(a) -> int:
        from .lander_fit import curve_markdown, data_curve, fit_lander

        stem = f"land_curve_{a.task}" if a.dagger_rounds == 0 else f"land_dagger{a.dagger_rounds}_curve_{a.task}"
        return _fit_and_curve(a, stem, lambda c, p: fit_lander(a.task, use_cache=c, progress=p,
                                                               dagger_rounds=a.dagger_rounds),
                              data_curve, curve_markdown)

    p = sub.add_parser("fit-land", help="fit the learned lander of a v1 position task (cached), and its data curve")
    p.add_argument("--task", choices=[t for t in _varying_tasks() if task_spec(t).kwargs.get("start") == "settled"
                                      and task_spec(t).env_task == "position"], required=True)
    p.add_argument("--dagger-rounds", type=int, choices=(0, 1, 2, 3), default=0,
                   help="DAgger rounds of the next reader on the lander's own states (default none: the committed "
                        "lander's; its curve files then carry _dagger<n>)")
    _curve_args(p, cmd)


def register_adapt(sub) -> None:
    """``slider-chain fit-adapt``: ``adapt_fit.fit_adaptive`` (and its data curve)."""

    def cmd(a) -> int:
        from .adapt_fit import curve_markdown, data_curve, fit_adaptive

        stem = f"adapt_curve_{a.task}" if a.base == "trees" else f"adapt_{a.base}_curve_{a.task}"
        return _fit_and_curve(a, stem, lambda c, p: fit_adaptive(a.task, use_cache=c, progress=p, base=a.base),
                              data_curve, curve_markdown)

    p = sub.add_parser("fit-adapt", help="fit the adaptive (RMA) agent of a v1 unjam task (cached), and its data curve")
    p.add_argument("--task", choices=[t for t in _varying_tasks() if task_spec(t).kwargs.get("start") == "settled"
                                      and task_spec(t).env_task == "unjam"], required=True)
    p.add_argument("--base", choices=("trees", "linear"), default="trees",
                   help="the context estimators' and the base's regressor: trees (spec adapt) or a ridge "
                        "regression plus trees on its residual (spec adapt-linear)")
    _curve_args(p, cmd)


def register_imitate(sub) -> None:
    """``slider-chain imitate``: ``imitate.imitate`` (behaviour cloning and DAgger of an expert)."""

    def cmd(a) -> int:
        from .imitate import EPOCHS, LABEL_STEPS, imitate

        if a.label_steps is None:
            a.label_steps = LABEL_STEPS
        if a.epochs is None:
            a.epochs = EPOCHS
        check_int("--n-states", a.n_states, 1, 10**6)
        check_int("--dagger", a.dagger, 0, 20)
        check_int("--label-steps", a.label_steps, 1, 10**6)
        check_int("--frame-stack", a.frame_stack, 1, 64)
        check_int("--epochs", a.epochs, 1, 10**5)
        check_seed("--seed", a.seed)
        if a.workers is not None:
            check_int("--workers", a.workers, 1, 4096)
        check_output_dir("--out", a.out)
        r = imitate(a.task, a.out, a.n_states, a.dagger, a.seed, a.workers, progress=not a.quiet,
                    label_steps=a.label_steps, expert=a.expert, frame_stack=a.frame_stack, norm_obs=a.norm_obs,
                    epochs=a.epochs, force=a.force)
        print(f"wrote {a.out}/model.zip ({r['imitation']['rounds'][-1]['n_samples']} labels, "
              f"{r['wall_s'] / 60:.1f} min)")
        return 0

    p = sub.add_parser("imitate", help="behaviour cloning and DAgger of an expert (an SB3 policy)")
    p.add_argument("--task", choices=_varying_tasks(), required=True)
    p.add_argument("--expert", choices=("planner", "probe"), default="planner",
                   help="the simulator planner (a ceiling) or the task's tuned probing rule (reads the observation)")
    p.add_argument("--n-states", type=int, default=512, help="first train entries")
    p.add_argument("--dagger", type=int, default=2, help="DAgger rounds after behaviour cloning")
    p.add_argument("--label-steps", type=int, default=None,
                   help="half-cycles of each student episode the expert labels in a DAgger round "
                        "(default imitate.LABEL_STEPS, 20)")
    p.add_argument("--frame-stack", type=int, default=1, help="observations the student reads, oldest first")
    p.add_argument("--norm-obs", action="store_true",
                   help="standardise each observation by the behaviour-cloning data's mean and variance")
    p.add_argument("--epochs", type=int, default=None, help="passes over the data per fit (default imitate.EPOCHS, 200)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", default=f"{config.OUT_ROOT}/imitate",
                   help="directory of the student (one holding another command's output is refused)")
    p.add_argument("--force", action="store_true",
                   help="replace what --out holds (a training run, another imitation) instead of refusing")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd)


def register_score(sub) -> None:
    """``score`` (``slider_env.benchmark.cli``) with the agents' loader of SB3 run directories."""
    from slider_env.benchmark.cli import register

    def load_model(path: str, env_id: str):
        from pathlib import Path

        from .sb3_policy import load_sb3_policy, run_summary

        task = next((t for t, i in TASKS.items() if i == env_id), None)
        model = str(Path(path) / "model.zip") if Path(path).is_dir() else path
        kw = {k: v for k, v in run_summary(model).get("env_kwargs", {}).items() if k != "bank_file"}
        return load_sb3_policy(model, task), kw

    register(sub, load_model=load_model)


REGISTRARS = (register_train, register_evaluate, register_score, register_grid, register_tune, register_leak, register_model,
              register_adapt, register_land, register_imitate, register_demo)


def main(argv=None) -> int:
    return slider_main(argv, registrars=REGISTRARS)


if __name__ == "__main__":
    sys.exit(main())
