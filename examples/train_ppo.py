"""Train PPO on the "unjam" task for a small budget and compare it with a fixed amplitude.

    NUMBA_NUM_THREADS=1 python examples/train_ppo.py [--timesteps 4096] [--out runs/example_ppo_unjam]

4096 half-cycles take about a minute on one core (after the first-run numba compilation). The
committed models of agents/models/ use the same code (``slider-chain train``) with the budgets of
agents/hyperparams/*.yml; see agents/README.md for the exact commands.
"""

import argparse

from slider_chain_agents.evaluate import evaluate
from slider_chain_agents.train import Args, train

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--timesteps", type=int, default=4096, help="training half-cycles")
parser.add_argument("--out", default="runs/example_ppo_unjam", help="output directory")
parser.add_argument("--eval-states", type=int, default=32, help="eval-bank states of the comparison")
cli = parser.parse_args()

# 1. train: PPO on the native vector env (16 chains), VecNormalize, EvalCallback on the eval bank
summary = train(Args(algo="ppo", task="unjam", total_timesteps=cli.timesteps, seed=0, out=cli.out,
                     eval_freq=max(cli.timesteps // 2, 128), n_eval_episodes=32, checkpoint_freq=0,
                     progress_bar=False))
print(f"trained {summary['total_timesteps']} steps in {summary['wall_s']:.0f} s "
      f"({summary['steps_per_s']:.0f} steps/s); saved model.zip and vecnormalize.json in {cli.out}/")

# 2. evaluate: the model (with its saved statistics) and the paper's fixed protocol, same states
res = evaluate("unjam", ["fixed:0.011", f"PPO={cli.out}/model.zip"], out=cli.out, n_states=cli.eval_states,
               reference="fixed:0.011", n_boot=2000)
print(res["table_markdown"])
print(f"plots: {cli.out}/unjam_heat.png, {cli.out}/unjam_traces.png")
