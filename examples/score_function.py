"""Score a plain Python function on the v1 benchmark, beside the shipped reference rows.

    python examples/score_function.py [--n-states 384]

The policy reads the full view: the first 29 entries are the spring tensions over their bounds.
This one swings once, harder when the chain's lowest springs are more compressed (a made-up
rule, for the example); any function obs [n, 33] -> actions [n, 1] in [-1, 1] is scored the same
way, and so is a torch module or an SB3 model. About 10 s on 2 cores.
"""

import argparse

import numpy as np

from slider_env.benchmark import score

TWO_AMP_MAX = 0.03  # of SliderChainRandom-v1: action a -> 2A = (a + 1) / 2 x TWO_AMP_MAX


def one_swing(obs: np.ndarray) -> np.ndarray:
    """2A = 0.0135 (1 + 0.1 x the mean scaled tension of the last five springs), every half-cycle."""
    two_amp = 0.0135 * (1.0 + 0.1 * obs[:, 24:29].mean(axis=1))
    return (2.0 * two_amp / TWO_AMP_MAX - 1.0).astype(np.float32)[:, None]


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--n-states", type=int, default=None, help="first held-out entries (default: all 384)")
parser.add_argument("--n-extrap", type=int, default=None, help="first extrapolation entries (default: all 512)")
cli = parser.parse_args()

res = score(one_swing, "SliderChainRandom-v1", label="one-swing tension rule", n_states=cli.n_states,
            n_extrap=cli.n_extrap)
print(res.table(n_boot=2000))
n, d = res.normalized(n_boot=2000), res.compare("SAC full", n_boot=2000)  # paired with a reference row
print(f"\nnormalised score (held-out): {n['normalized']:.1f} [{n['normalized_ci'][0]:.1f}, {n['normalized_ci'][1]:.1f}]"
      f" (0 = best fixed, 100 = context oracle); mean heat vs SAC: {100 * d['rel_mean_heat']:+.1f} % "
      f"[{100 * d['rel_mean_heat_ci'][0]:+.1f}, {100 * d['rel_mean_heat_ci'][1]:+.1f}]")
print(f"scored in {res.wall_s:.1f} s")
