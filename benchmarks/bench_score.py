"""Scoring benchmark: seconds to score one policy on the 384 held-out states of a v1 id.

    python benchmarks/bench_score.py [--quick] [--rounds R] [--json out.json]

Rows, measured in interleaved rounds in one run (median and range over rounds):

* ``score``: ``slider_env.benchmark.score`` of a one-swing policy (2A = 0.0138, the best fixed
  amplitude's neighbourhood: one or two half-cycles per episode) on SliderChainRandom-v1's
  held-out set (384 entries, one replica), the whole set as one batch on the native vector env,
  numba threads = the machine's cores;
* ``score, batch 1``: the same with one chain at a time (what the tables' evaluation does per
  state);
* ``plain loop``: the same policy in a plain Python loop over ``gym.make`` (reset to each entry,
  step until the episode ends), as a researcher would write it without the benchmark;
* ``score, probe then swing``: a two-step stateful policy (probe 2A = 5e-4, then 0.0138).

Every row plays the very same episodes (checked: equal heat per state). The first call of each
kind is made before the rounds (numba's cache), and its time is reported as the warm-up.
Refuses to run with numba's JIT disabled.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np

from common import assert_jit_active

ENV = "SliderChainRandom-v1"
A1 = np.float32(2 * 0.0138 / 0.03 - 1)
AP = np.float32(2 * 5e-4 / 0.03 - 1)


def one_swing(obs):
    return np.full((obs.shape[0], 1), A1, np.float32)


def probe_then_swing(obs, episode_start):
    return np.where(episode_start, AP, A1).astype(np.float32)[:, None]


def plain_loop(n):
    import gymnasium as gym

    env = gym.make(ENV)
    heat = []
    for i in range(n):
        obs, _ = env.reset(options={"bank": "eval", "index": i})
        while True:
            obs, _, term, trunc, info = env.step(one_swing(obs[None])[0])
            if term or trunc:
                heat.append(info["heat_total"])
                break
    env.close()
    return np.array(heat)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="2 rounds")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    import slider_env  # noqa: F401
    from slider_env.benchmark import score

    rounds = 2 if a.quick else a.rounds
    n = 384
    kinds = {
        "score": lambda: score(one_swing, ENV, n_extrap=0).outcomes["eval"]["heat"][0, 0],
        "score, batch 1": lambda: score(one_swing, ENV, n_extrap=0, batch=1).outcomes["eval"]["heat"][0, 0],
        "plain loop": lambda: plain_loop(n),
        "score, probe then swing": lambda: score(probe_then_swing, ENV, n_extrap=0).outcomes["eval"]["heat"][0, 0],
    }
    warm, times, heats = {}, {k: [] for k in kinds}, {}
    for k, f in kinds.items():
        t = time.perf_counter()
        heats[k] = f()
        warm[k] = time.perf_counter() - t
    from slider_env.physics.driving import run_batch

    assert_jit_active(run_batch)
    assert np.array_equal(heats["score"], heats["score, batch 1"]) and np.array_equal(heats["score"],
                                                                                      heats["plain loop"])
    for _ in range(rounds):
        for k, f in kinds.items():
            t = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t)
    print(f"{ENV}, {n} held-out states, one replica, {rounds} rounds (median [min, max] s); same episodes in every row\n")
    print("| row | seconds | episodes/s | vs plain loop | first call (warm-up) |")
    print("|---|---|---|---|---|")
    base = statistics.median(times["plain loop"])
    out = {}
    for k, ts in times.items():
        m = statistics.median(ts)
        out[k] = {"median_s": m, "min_s": min(ts), "max_s": max(ts), "warmup_s": warm[k]}
        print(f"| {k} | {m:.2f} [{min(ts):.2f}, {max(ts):.2f}] | {n / m:.0f} | {base / m:.1f}x | {warm[k]:.1f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
