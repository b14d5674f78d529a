"""``slider-chain train`` and ``slider-chain evaluate`` (registered by ``slider_env.cli``).

As every ``slider-chain`` subcommand, a ``ValueError`` (bad input) becomes a one-line message on
stderr and exit status 2 (``slider_env.cli.main``).
"""

from __future__ import annotations

import argparse
import json


def _cmd_train(a) -> int:
    from .train import args_from_namespace, train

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
    if not a.policy:
        raise ValueError("give at least one --policy (or --curves)")
    if a.n_boot < 100:
        raise ValueError(f"--n-boot must be >= 100, got {a.n_boot}")
    res = evaluate(a.task, a.policy, out=a.out, n_states=a.n_states, trace_index=a.trace_index,
                   reference=a.reference or None, use_cache=not a.no_cache, progress=not a.quiet,
                   plots=not a.no_plots, n_boot=a.n_boot)
    print(res["table_markdown"])
    if a.out:
        print(f"\nwrote {a.out}/{a.task}_eval.json, {a.task}_table.md"
              + ("" if a.no_plots else f", {a.task}_heat.png, {a.task}_traces.png"))
    return 0


def _curves(a) -> int:
    import glob
    from pathlib import Path

    from .evaluate import learning_curves, plot_learning_curves

    dirs = sorted({d for pat in a.curves for d in glob.glob(pat)})
    curves = learning_curves(dirs)
    if not curves:
        raise ValueError(f"no training runs (with eval/heat.npz) match {a.curves}")
    out = Path(a.out or ".")
    out.mkdir(parents=True, exist_ok=True)
    name = f"learning_curves_{a.task}"
    plot_learning_curves(curves, str(out / f"{name}.png"), f"{a.task}: EvalCallback on the eval bank")
    (out / f"{name}.json").write_text(json.dumps(curves))
    for c in curves:
        print(f"{c['run']}: {c['timesteps'][-1]} steps, wall {c['wall_s'] or 0:.0f} s, last success "
              f"{100 * c['success_rate'][-1]:.1f} %, last mean heat {1e3 * c['mean_heat'][-1]:.3f}e-3")
    print(f"wrote {out / name}.png, .json")
    return 0


def register(sub) -> None:
    from .train import add_arguments

    p = sub.add_parser("train", help="train PPO or SAC (stable-baselines3) on a slider-chain task",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="evaluate policies on the held-out eval bank (fixed order)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--task", default="unjam", choices=["unjam", "position"])
    p.add_argument("--policy", action="append", default=[],
                   help="fixed:<2A> | best-fixed[:<tol>] | eq11[:<safety>] | tension[:<gain>:<safety>] | per-state | "
                        "PATH.zip (a glob pools seeds); LABEL=SPEC sets the label; repeatable")
    p.add_argument("--out", default="agents/results", help="directory of the table, JSON and plots ('' for none)")
    p.add_argument("--n-states", type=int, default=None, help="first n entries of the eval bank (default: all)")
    p.add_argument("--trace-index", type=int, default=0, help="eval state of the trace plot")
    p.add_argument("--reference", default="best-fixed", help="spec of the reference row of the Δ heat column")
    p.add_argument("--n-boot", type=int, default=10_000, help="bootstrap resamples")
    p.add_argument("--no-cache", action="store_true", help="recompute the searches instead of using their cache")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--curves", action="append", default=[], metavar="GLOB",
                   help="instead: plot the EvalCallback learning curves of training run directories")
    p.set_defaults(func=_cmd_evaluate)
