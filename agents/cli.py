"""``slider-chain train`` and ``slider-chain evaluate`` (registered by ``slider_env.cli``).

As every ``slider-chain`` subcommand, a ``ValueError`` (bad input) becomes a one-line message on
stderr and exit status 2 (``slider_env.cli.main``).
"""

from __future__ import annotations

import argparse
import json


#: Keys of ``--set`` that are run settings of the hyperparameter file, not algorithm arguments.
RUN_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "env_kwargs")


def check_train_args(a) -> None:
    """Every numeric flag, ``--set`` key and ``--env-kwargs`` key of ``train``, and its output
    directory, checked before anything is built (one-line errors naming the flag)."""
    import inspect

    from slider_env.cli import check_int, check_output_dir, check_seed

    if a.total_timesteps is not None:
        check_int("--timesteps", a.total_timesteps, 1, 10**12)
    if a.num_envs is not None:
        check_int("--num-envs", a.num_envs, 1, 4096)
    check_seed("--seed", a.seed)
    check_int("--eval-freq", a.eval_freq, 0)
    check_int("--eval-envs", a.eval_envs, 1, 4096)
    check_int("--n-eval-episodes", a.n_eval_episodes, 1, 100_000)
    if a.n_eval_episodes % a.eval_envs:
        raise ValueError(f"--eval-envs ({a.eval_envs}) must divide --n-eval-episodes "
                         f"({a.n_eval_episodes}) for a fixed order")
    check_int("--checkpoint-freq", a.checkpoint_freq, 0)
    check_int("--torch-threads", a.torch_threads, 1, 1024)
    check_int("--verbose", a.verbose, 0, 2)
    check_int("--eval-start", a.eval_start, 0, 10**7)
    if a.stop_after is not None:
        check_int("--stop-after", a.stop_after, 1, 10**12)
        if not a.resume:
            raise ValueError("--stop-after needs --resume (the stopped run continues from its checkpoint)")
    if a.resume and a.checkpoint_freq < 1:
        raise ValueError(f"--resume needs --checkpoint-freq >= 1, got {a.checkpoint_freq}")
    if a.numba_threads is not None:
        check_int("--numba-threads", a.numba_threads, 1, 1024)
    # --set KEY=VALUE: a run setting or an argument of the algorithm's constructor
    import yaml

    from .train import algo_class

    algo = algo_class(a.algo)
    sig = inspect.signature(algo.__init__).parameters
    # train() passes these itself (from their own flags): a --set of one would be a duplicate
    own = ("self", "policy", "env", "seed", "device", "tensorboard_log", "verbose")
    known = {k: v.default for k, v in sig.items() if k not in own and not k.startswith("_")}
    for kv in a.overrides:
        if "=" not in kv:
            raise ValueError(f"--set expects KEY=VALUE, got {kv!r}")
        k, v = kv.split("=", 1)
        k = k.strip()
        if k not in known and k not in RUN_KEYS:
            raise ValueError(f"--set {k}: unknown hyperparameter of {a.algo.upper()} (known: "
                             f"{', '.join(sorted(set(known) | set(RUN_KEYS)))})")
        try:
            val = yaml.safe_load(v)
        except yaml.YAMLError as e:
            raise ValueError(f"--set {k}: VALUE is not valid YAML ({' '.join(str(e).split())})") from None
        if k in ("n_envs", "n_timesteps"):
            check_int(f"--set {k}", val, 1)
        default = known.get(k, inspect.Parameter.empty)
        is_num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)  # noqa: E731
        if is_num(default) and not is_num(val) and not (
                k in ("learning_rate", "clip_range") and isinstance(val, str) and val.startswith("lin_")):
            raise ValueError(f"--set {k}: expected a number (default {default!r}), got {v.strip()!r}")
        if isinstance(default, bool) and not isinstance(val, bool):
            raise ValueError(f"--set {k}: expected true or false, got {v.strip()!r}")
    # --env-kwargs: keyword arguments of the environment
    if not isinstance(a.env_kwargs, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {a.env_kwargs!r}")
    from slider_env.envs.random_chain import RandomChainEnv
    from slider_env.envs.slider_chain import SliderChainEnv

    env_cls = RandomChainEnv if a.task.startswith("random_") else SliderChainEnv
    env_keys = {k for k, p in inspect.signature(env_cls.__init__).parameters.items()
                if p.kind == p.KEYWORD_ONLY} - {"bank", "render_mode"} | {"max_episode_steps"}
    bad = sorted(set(a.env_kwargs) - env_keys)
    if bad:
        raise ValueError(f"--env-kwargs: unknown key(s) {bad} (known: {', '.join(sorted(env_keys))})")
    check_output_dir("--out", a.out or f"runs/{a.algo}_{a.task}_s{a.seed}")


def _cmd_train(a) -> int:
    from .train import args_from_namespace, train

    check_train_args(a)
    args = args_from_namespace(a)
    s = train(args)
    msg = {"out": args.out, "total_timesteps": s["total_timesteps"], "wall_s": round(s["wall_s"], 1),
           "steps_per_s": round(s["steps_per_s"], 1)}
    if "last_eval" in s:
        msg["last_eval"] = s["last_eval"]
    print(json.dumps(msg))
    return 0


def _cmd_evaluate(a) -> int:
    from .evaluate import evaluate

    if a.curves:
        return _curves(a)
    from slider_env.cli import check_int, check_output_dir

    from .evaluate import check_policy_spec

    if not a.policy:
        raise ValueError("give at least one --policy (or --curves)")
    check_int("--n-boot", a.n_boot, 100, 1_000_000)
    if a.task.startswith("random_"):
        return _evaluate_random(a)
    if a.n_extrap is not None or a.workers is not None:
        raise ValueError("--n-extrap and --workers are for the randomised tasks (--task random_unjam | random_position)")
    if a.n_states is not None:
        check_int("--n-states", a.n_states, 1)
    check_int("--trace-index", a.trace_index, 0)
    if a.n_states is not None and a.trace_index >= a.n_states:
        raise ValueError(f"--trace-index must be < --n-states ({a.n_states}), got {a.trace_index}")
    for spec in a.policy:
        check_policy_spec(spec, "--policy")
    if a.reference:
        check_policy_spec(a.reference, "--reference")
    if a.out:
        check_output_dir("--out", a.out)
    res = evaluate(a.task, a.policy, out=a.out, n_states=a.n_states, trace_index=a.trace_index,
                   reference=a.reference or None, use_cache=not a.no_cache, progress=not a.quiet,
                   plots=not a.no_plots, n_boot=a.n_boot)
    print(res["table_markdown"])
    if a.out:
        print(f"\nwrote {a.out}/{a.task}_eval.json, {a.task}_table.md"
              + ("" if a.no_plots else f", {a.task}_heat.png, {a.task}_traces.png"))
    return 0


def _evaluate_random(a) -> int:
    from slider_env.cli import check_int, check_output_dir

    from .evaluate_random import DEFAULT_SETS, check_random_spec, evaluate_random

    if a.reference != "best-fixed":
        raise ValueError("--reference is for the v0 tasks; the randomised tables give the gap closed between "
                         "best-fixed and oracle")
    if a.n_states is not None:
        check_int("--n-states", a.n_states, 1, 512)
    if a.n_extrap is not None:
        check_int("--n-extrap", a.n_extrap, 0, 512)
    if a.workers is not None:
        check_int("--workers", a.workers, 1, 4096)
    check_int("--trace-index", a.trace_index, 0)
    if a.trace_index >= (a.n_states or DEFAULT_SETS["eval"]):
        raise ValueError(f"--trace-index must be < the number of eval entries ({a.n_states or DEFAULT_SETS['eval']}), "
                         f"got {a.trace_index}")
    for spec in a.policy:
        check_random_spec(spec, a.task, "--policy")
    if a.out:
        check_output_dir("--out", a.out)
    sets = {"eval": a.n_states or DEFAULT_SETS["eval"], "extrap": DEFAULT_SETS["extrap"] if a.n_extrap is None else a.n_extrap}
    if sets["extrap"] == 0:
        del sets["extrap"]
    res = evaluate_random(a.task, a.policy, out=a.out or None, sets=sets, trace_index=a.trace_index,
                          use_cache=not a.no_cache, progress=not a.quiet, plots=not a.no_plots, n_boot=a.n_boot,
                          workers=a.workers)
    print(res["table_markdown"])
    if a.out:
        print(f"\nwrote {a.out}/{a.task}_eval.json, {a.task}_table.md"
              + ("" if a.no_plots else f", {a.task}_heat.png, {a.task}_traces.png"))
    return 0


def _curves(a) -> int:
    import glob
    from pathlib import Path

    from .evaluate import learning_curves, plot_learning_curves

    from slider_env.cli import check_output_dir

    check_output_dir("--out", a.out or ".")
    dirs = sorted({d for pat in a.curves for d in glob.glob(pat)})
    curves = learning_curves(dirs)
    if not curves:
        raise ValueError(f"no training runs (with eval/heat.npz) match {a.curves}")
    out = Path(a.out or ".")
    name = f"learning_curves_{a.task}"
    title = (f"{a.task}: learning curves on eval entries 384-511 (monitoring only)" if a.task.startswith("random_")
             else f"{a.task}: EvalCallback on the eval bank")
    plot_learning_curves(curves, str(out / f"{name}.png"), title)
    (out / f"{name}.json").write_text(json.dumps(curves))
    for c in curves:
        print(f"{c['run']}: {c['timesteps'][-1]} steps, wall {c['wall_s'] or 0:.0f} s, last success "
              f"{100 * c['success_rate'][-1]:.1f} %, last mean heat {1e3 * c['mean_heat'][-1]:.3f}e-3")
    print(f"wrote {out / name}.png, .json")
    return 0


def register(sub) -> None:
    from .grid import register as register_grid
    from .train import add_arguments

    p = sub.add_parser("train", help="train PPO or SAC (stable-baselines3) on a slider-chain task",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="evaluate policies on the held-out eval bank (fixed order)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--task", default="unjam", choices=["unjam", "position", "random_unjam", "random_position"])
    p.add_argument("--policy", action="append", default=[],
                   help="fixed:<2A> | best-fixed[:<tol>] | eq11[:<safety>] | tension[:<gain>:<safety>] | per-state | "
                        "PATH.zip (a glob pools seeds); randomised tasks: fixed:<2A> | best-fixed[:<tol>] | "
                        "oracle[:<c>] | eq11-true[:<safety>] | probe[:<first>:<safety>] | start-theta[:<k>:<safety>] | "
                        "per-state | planner | PATH.zip; LABEL=SPEC sets the label; repeatable")
    p.add_argument("--out", default="agents/results", help="directory of the table, JSON and plots ('' for none)")
    p.add_argument("--n-states", type=int, default=None,
                   help="first n entries of the eval bank (default: all; randomised tasks: 384)")
    p.add_argument("--n-extrap", type=int, default=None,
                   help="randomised tasks: first n entries of the extrap bank (default 512; 0: none)")
    p.add_argument("--workers", type=int, default=None,
                   help="randomised tasks: processes for the searches and episodes (default $SLIDER_CHAIN_AGENT_WORKERS or 1)")
    p.add_argument("--trace-index", type=int, default=0, help="eval state of the trace plot")
    p.add_argument("--reference", default="best-fixed", help="spec of the reference row of the Δ heat column")
    p.add_argument("--n-boot", type=int, default=10_000, help="bootstrap resamples")
    p.add_argument("--no-cache", action="store_true", help="recompute the searches instead of using their cache")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--curves", action="append", default=[], metavar="GLOB",
                   help="instead: plot the EvalCallback learning curves of training run directories")
    p.set_defaults(func=_cmd_evaluate)

    register_grid(sub)
