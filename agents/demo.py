"""``slider-chain demo``: the main job of a fresh machine.

1. a quick reproduction of the paper (figures 2-11 at reduced length, REPRODUCTION.md);
2. a short PPO run on the unjam task (the native vector env through the SB3 adapter);
3. an evaluation of it beside the fixed-amplitude and eq.-11 baselines on the held-out bank,
   written as a markdown table.

Everything goes under ``--out`` (default ``demo_out``); rerunning resumes the reproduction's
store and trains the short agent again.

Progress: each phase starts with a line ``demo: phase k/3: ...`` on stderr; within a phase, a bar
on a terminal, and one-line records (count, rate, ETA) at least every 30 s when stderr is not a
terminal (``make demo > log 2>&1``; ``slider_env.parallel.progress_bar``).
"""

from __future__ import annotations

import time
from pathlib import Path

from slider_env.checks import check_int, check_output_dir

#: PPO budget of the demo (environment steps): enough to see learning, not a converged agent.
DEMO_TIMESTEPS = 20_000
#: Held-out states evaluated by the demo (the full eval bank has 128).
DEMO_EVAL_STATES = 64


def run_demo(out="demo_out", timesteps: int = DEMO_TIMESTEPS, eval_states: int = DEMO_EVAL_STATES,
             skip_reproduction: bool = False) -> dict:
    from slider_env.parallel import log_line
    from slider_env.reproduce import run_reproduction

    from .config import Args
    from .evaluate import evaluate
    from .train import train

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    report = None
    if not skip_reproduction:
        log_line(f"demo: phase 1/3: quick reproduction of the paper's figures 2-11 into {out / 'reproduction'}")
        report = run_reproduction("quick", out_dir=out / "reproduction", command=f"slider-chain demo --out {out}")
    t1 = time.perf_counter()
    run_dir = out / "agents" / "ppo_unjam_demo"
    log_line(f"demo: phase 2/3: PPO training on the unjam task, {int(timesteps)} steps, into {run_dir}")
    train(Args(algo="ppo", task="unjam", total_timesteps=int(timesteps), seed=1, out=str(run_dir), eval_freq=0,
               checkpoint_freq=0, progress_bar=True, force=True))
    t2 = time.perf_counter()
    log_line(f"demo: phase 3/3: evaluation of PPO, fixed 2A = 0.011 and eq. 11 on {int(eval_states)} held-out states")
    res = evaluate("unjam", ["fixed:0.011", "eq11", f"PPO ({timesteps} steps)={run_dir / 'model.zip'}"],
                   out=str(out / "agents"), n_states=int(eval_states), reference="fixed:0.011", progress=True)
    t3 = time.perf_counter()
    summary = (f"# slider-chain demo\n\n- reproduction: {report} ({(t1 - t0) / 60:.1f} min)\n"
               f"- PPO training, {timesteps} steps: {(t2 - t1) / 60:.1f} min\n"
               f"- evaluation on the first {eval_states} held-out states: {(t3 - t2) / 60:.1f} min\n\n"
               f"{res['table_markdown']}\n")
    (out / "DEMO.md").write_text(summary)
    return {"reproduction": str(report), "agents_table": str(out / "agents" / "unjam_table.md"),
            "summary": str(out / "DEMO.md")}


def register(sub) -> None:
    p = sub.add_parser("demo", help="quick paper reproduction + a short agent run (the README's main job)")
    p.add_argument("--out", default="demo_out", help="output folder")
    p.add_argument("--timesteps", type=int, default=DEMO_TIMESTEPS, help="PPO environment steps")
    p.add_argument("--eval-states", type=int, default=DEMO_EVAL_STATES, help="held-out states evaluated")
    p.add_argument("--skip-reproduction", action="store_true", help="only the agent part")
    p.set_defaults(func=_cmd)


def _cmd(a) -> int:
    check_int("--timesteps", a.timesteps, 1)
    check_int("--eval-states", a.eval_states, 1, 128)
    check_output_dir("--out", a.out)  # before any work: an unwritable --out is a one-line error
    res = run_demo(a.out, a.timesteps, a.eval_states, a.skip_reproduction)
    print(f"wrote {res['summary']}")
    print(Path(res["summary"]).read_text())
    return 0
