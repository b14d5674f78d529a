"""Evaluation that does not hang on the last bit: two evaluations of the same policy whose actions
carry different perturbations, far below any physical scale, agree within their stated uncertainty.

The policy is the committed SAC of SliderChainRandomPosition-v0 (seed 3): the row whose mean heat
moved by 14 % between machines when one float32 step of an action changed a long failed episode.
Each evaluation averages every state over three replicas (``evaluate(replicas=3)``): A over the
replicas 0 (unperturbed), 1, 2; B over the replicas 3, 4, 5 (other perturbations of 1e-6 of the
action range, ``baselines.ACTION_NOISE``). The states are the same, so A and B differ only by
the arithmetic; each one's mean heat must lie inside the other's 95 % bootstrap CI over states.
"""

from pathlib import Path

import numpy as np

from slider_env.benchmark.stats import summarize

from slider_chain_agents import baselines as B
from slider_chain_agents.evaluate import parse_policy
from slider_chain_agents.publish import outcomes_of

MODEL = Path(__file__).resolve().parent.parent / "agents" / "models" / "random_position_sac_full_s3" / "model.zip"
TASK = "random_position"
#: Eval entries 0-47 and the three whose episodes a perturbation of 1e-6 carries furthest (a
#: failed episode of 44-200 half-cycles; entry 301 spends 156e-3 to 1243e-3 across six replicas).
STATES = tuple(range(48)) + (301, 312, 322)


def _episodes(policy: dict, replica: int) -> list[dict]:
    p = policy if replica == 0 else {**policy, "replica": replica, "noise": B.ACTION_NOISE}
    return B.state_results("episode", TASK, [("eval", i, p, policy["env_kwargs"]) for i in STATES],
                           workers=1, use_cache=False)


def test_two_evaluations_with_different_perturbations_agree_within_their_ci():
    policy = parse_policy(str(MODEL), TASK)["policies"][0]
    reps = [_episodes(policy, k) for k in range(6)]
    a = summarize(outcomes_of([reps[0]], [[reps[1], reps[2]]]), n_boot=2000)
    b = summarize(outcomes_of([reps[3]], [[reps[4], reps[5]]]), n_boot=2000)
    # the perturbations do change trajectories (else the test would compare a table with itself)
    heats = np.array([[e["heat"] for e in r] for r in reps])
    assert (np.abs(heats - heats[0]) > 0.1 * heats[0]).any(axis=0).sum() >= 2
    for x, y in ((a, b), (b, a)):
        lo, hi = y["mean_heat_ci"]
        assert lo <= x["mean_heat"] <= hi, (x["mean_heat"], y["mean_heat_ci"])
        lo, hi = y["success_rate_ci"]
        assert lo <= x["success_rate"] <= hi, (x["success_rate"], y["success_rate_ci"])
