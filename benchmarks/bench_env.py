"""Environment benchmark: env steps (half-cycles) per second, raw simulator to SB3 adapter.

    python benchmarks/bench_env.py [--quick] [--seconds S] [--rounds R] [--json out.json]

Rows, all for SliderChain-v0 (unjam, default parameters, exact solver) in one run:

* raw: ``Chain.half_cycle`` replaying exactly the half-cycles (start states and targets) that the
  single env went through, with ``Chain.set_state`` at each episode start;
* single: ``gym.make("SliderChain-v0")`` (TimeLimit, OrderEnforcing, PassiveEnvChecker), reset on
  episode end;
* SyncVectorEnv / AsyncVectorEnv over ``gym.make`` (``vectorization_mode="sync"/"async"``,
  AsyncVectorEnv forks its workers before anything runs in parallel in this process);
* native: ``gym.make_vec("SliderChain-v0", num_envs=K)`` (``SliderChainVectorEnv``, one
  ``run_batch`` call per step, numba prange over the chains);
* SB3: ``slider_env.sb3.SB3VecEnv`` (SB3's ``VecEnv`` over the native env);

at num_envs = 1, 2, 8, 64. Actions are uniform in [-1, 1] (2A uniform in [0, 0.02]) from a seeded
generator, the same stream (and reset seed) in every round and for every row at the same
num_envs; the "light" overhead row uses 2A uniform in [0, 0.008] (cheap half-cycles near the
jammed range), where the env's fixed costs weigh most. A step counts when it is a half-cycle
transition: the autoreset steps of NEXT_STEP vector envs (reset observation, reward 0) are not
counted, and the single env spends the action after an episode end on its reset as they do, so
at num_envs = 1 the raw, single, Sync, Async and native rows run the very same half-cycles.
Configurations are measured in interleaved rounds and the median over rounds is reported; the
single env's overhead over the raw half-cycle is also given in CPU time (``time.process_time``),
which other processes on the machine do not distort.
Compile time: the in-process first calls (numba's cache or compilation), and, unless --quick, a
fresh subprocess with an empty numba cache. The script refuses to run with numba's JIT disabled.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np

from common import assert_jit_active

KS = (1, 2, 8, 64)
MODES = ("raw", "single", "sync", "async", "native", "sb3")
LABELS = {"raw": "raw half-cycle (Chain.half_cycle)", "single": "gym.make single env (wrappers)",
          "sync": "SyncVectorEnv", "async": "AsyncVectorEnv", "native": "native SliderChainVectorEnv",
          "sb3": "SB3VecEnv adapter"}


_COMPILE_CODE = """
import time, numpy as np
t = time.perf_counter()
from slider_env.chain import warm_up
from slider_env import ChainParams
warm_up(ChainParams())
t1 = time.perf_counter()
from slider_env.envs import SliderChainVectorEnv
v = SliderChainVectorEnv(num_envs=2)
v.reset(seed=0)
t2 = time.perf_counter()
v.step(np.zeros((2, 1), np.float32))
t3 = time.perf_counter()
print(t1 - t, t3 - t2)
"""


def cold_compile_seconds():
    """(single-env kernels, run_batch) seconds in a fresh process with an empty numba cache."""
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        out = subprocess.run([sys.executable, "-c", _COMPILE_CODE], env=env, capture_output=True,
                             text=True, check=True).stdout.split()
    return float(out[-2]), float(out[-1])


def action_stream(seed, n, k, light=False):
    rng = np.random.default_rng(seed)
    hi = -1.0 + 2.0 * 0.008 / 0.02 if light else 1.0
    return rng.uniform(-1.0, hi, (n, k, 1)).astype(np.float32)


# ---------------------------------------------------------------------------- measurements
def run_single(env, acts, seed):
    """Steps env over acts (n, 1, 1) like a NEXT_STEP vector env would (the action after an
    episode end is spent on the reset), so it does the very half-cycles of the K = 1 vector rows;
    returns (seconds, transitions, replay log for the raw row)."""
    log = []
    n = 0
    c0 = time.process_time()
    t0 = time.perf_counter()
    env.reset(seed=seed)
    log.append(("reset", env.unwrapped.chain.state))
    done = False
    for a in acts:
        if done:
            env.reset()
            log.append(("reset", env.unwrapped.chain.state))
            done = False
            continue
        _, _, term, trunc, info = env.step(a[0])
        log.append(("step", info["theta"]))
        n += 1
        done = term or trunc
    return time.perf_counter() - t0, n, log, time.process_time() - c0


def run_raw(chain, log):
    n = 0
    c0 = time.process_time()
    t0 = time.perf_counter()
    for kind, x in log:
        if kind == "reset":
            chain.set_state(x, validate=False)
        else:
            chain.half_cycle(x)
            n += 1
    return time.perf_counter() - t0, n, time.process_time() - c0


def run_gym_vec(venv, acts, seed):
    """Sync/Async/native (NEXT_STEP): counts transitions, not autoreset steps."""
    t0 = time.perf_counter()
    venv.reset(seed=seed)
    prev = np.zeros(venv.num_envs, dtype=bool)
    n = 0
    for a in acts:
        _, _, term, trunc, _ = venv.step(a)
        n += int((~prev).sum())
        prev = term | trunc
    return time.perf_counter() - t0, n


def run_sb3(venv, acts, seed):
    t0 = time.perf_counter()
    venv.seed(seed)
    venv.reset()
    for a in acts:
        venv.step(a)
    return time.perf_counter() - t0, acts.shape[0] * acts.shape[1]


#: (label, env id, how 2A is chosen) for the table at the amplitudes the agents use
AGENT_ROWS = (
    ("SliderChain-v0, 2A = 0.0107 (best fixed amplitude, unjam)", "SliderChain-v0", 0.0107),
    ("SliderChain-v0, 2A = 0.0126 (single-swing position amplitude)", "SliderChain-v0", 0.0126),
    ("SliderChainRandom-v0, 2A = 1.44 x 2A* of the episode's context", "SliderChainRandom-v0", None),
)


def agent_amplitude_rates(seconds):
    """Env steps per second of the single env (and the native vector env, num_envs = 8) at the
    amplitudes the agents use: episodes end after one or two swings, so resets weigh in."""
    import gymnasium as gym

    out = []
    for label, env_id, two in AGENT_ROWS:
        row = [label]
        for k in (1, 8):
            env = gym.make(env_id) if k == 1 else gym.make_vec(env_id, num_envs=k)
            _obs, info = env.reset(seed=0)
            un = env.unwrapped

            def actions(info):
                if two is not None:
                    amps = np.full(k, two)
                else:
                    ctx = info["context"]["two_amp_critical"]
                    amps = 1.44 * np.atleast_1d(np.asarray(ctx, dtype=float))
                a = np.clip(2.0 * amps / un.two_amp_max - 1.0, -1.0, 1.0).astype(np.float32)
                return a.reshape(k, 1) if k > 1 else a.reshape(1)

            n = 0
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                _obs, _r, term, trunc, info = env.step(actions(info))
                if k == 1:
                    n += 1
                    if term or trunc:
                        _obs, info = env.reset()
                else:
                    n += k
            row.append(n / (time.perf_counter() - t0))
            env.close()
        out.append(row)
    return out


def steps_for(seconds, k, rate_guess=130.0):
    return max(4, int(seconds * rate_guess * (1.6 if k > 1 else 1.0) / k))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short measurements, no cold compile")
    ap.add_argument("--seconds", type=float, default=None, help="target seconds per measurement")
    ap.add_argument("--rounds", type=int, default=None)
    ap.add_argument("--ks", default=",".join(map(str, KS)), help="num_envs values")
    ap.add_argument("--json", help="also write the raw figures to this file")
    a = ap.parse_args(argv)
    ks = tuple(int(x) for x in a.ks.split(","))
    secs = a.seconds or (1.0 if a.quick else 3.0)
    rounds = a.rounds or (1 if a.quick else 3)

    import gymnasium as gym

    from slider_env import Chain, ChainParams
    from slider_env.chain import warm_up
    from slider_env.envs import register_envs
    from slider_env.sb3 import SB3VecEnv

    register_envs()
    t = time.perf_counter()
    warm_up(ChainParams())
    compile_single = time.perf_counter() - t
    # AsyncVectorEnv forks its workers now, before any parallel region runs in this process
    envs = {("async", k): gym.make_vec("SliderChain-v0", num_envs=k, vectorization_mode="async")
            for k in ks}
    for k in ks:
        envs[("sync", k)] = gym.make_vec("SliderChain-v0", num_envs=k, vectorization_mode="sync")
        envs[("native", k)] = gym.make_vec("SliderChain-v0", num_envs=k)
        envs[("sb3", k)] = SB3VecEnv(num_envs=k)
    single = gym.make("SliderChain-v0")
    raw_chain = Chain(ChainParams())
    t = time.perf_counter()
    envs[("native", ks[0])].reset(seed=0)
    envs[("native", ks[0])].step(np.zeros((ks[0], 1), np.float32))
    compile_batch = time.perf_counter() - t
    assert_jit_active()
    for (mode, k), e in envs.items():  # first steps (worker start-up, kernel loading) untimed
        acts = action_stream(99, 2, k)
        if mode == "sb3":
            run_sb3(e, acts, 99)
        else:
            run_gym_vec(e, acts, 99)
    cold = None if a.quick else cold_compile_seconds()

    load0 = os.getloadavg()
    cpu_ratio = {}
    results = {}
    n1 = steps_for(secs, 1)
    light_res = {"raw": [], "single": []}
    for r in range(rounds):
        order = [("single", 1)] + [(m, k) for k in ks for m in ("sync", "async", "native", "sb3")]
        if r % 2:
            order.reverse()
        for mode, k in order:
            if mode == "single":
                for light, store in ((False, results), (True, None)):
                    acts = action_stream(100 + 1, n1 if not light else 4 * n1, 1, light)
                    dt, n, log, cpu = run_single(single, acts, seed=7)
                    dtr, nr, cpur = run_raw(raw_chain, log)
                    cpu_ratio.setdefault("light" if light else "uniform", []).append(cpu / cpur)
                    if store is None:
                        light_res["single"].append(n / dt)
                        light_res["raw"].append(nr / dtr)
                    else:
                        results.setdefault(("single", 1), []).append(n / dt)
                        results.setdefault(("raw", 1), []).append(nr / dtr)
                continue
            acts = action_stream(100 + k, n1 if k == 1 else steps_for(secs, k), k)
            e = envs[(mode, k)]
            dt, n = run_sb3(e, acts, 7) if mode == "sb3" else run_gym_vec(e, acts, 7)
            results.setdefault((mode, k), []).append(n / dt)
        print(f"round {r + 1}/{rounds} done", file=sys.stderr)
    for e in envs.values():
        e.close()

    med = {key: float(np.median(v)) for key, v in results.items()}
    light = {key: float(np.median(v)) for key, v in light_res.items()}
    base = med[("single", 1)]
    lines = ["| env steps/s (median of %d rounds) | " % rounds + " | ".join(f"num_envs={k}" for k in ks) + " |",
             "|---|" + "---:|" * len(ks)]
    for mode in MODES:
        cells = []
        for k in ks:
            v = med.get((mode, k))
            cells.append("" if v is None else f"{v:,.0f} ({v / base:.2f}x)")
        lines.append(f"| {LABELS[mode]} | " + " | ".join(cells) + " |")
    print("\n".join(lines))
    ov = med[("raw", 1)] / base - 1.0
    ovl = light["raw"] / light["single"] - 1.0
    print(f"\nsingle-env overhead over the raw half-cycle: {100 * ov:+.1f}% (uniform actions, "
          f"{med[('raw', 1)]:,.0f} vs {base:,.0f} steps/s); {100 * ovl:+.1f}% with light actions "
          f"(2A <= 0.008: {light['raw']:,.0f} vs {light['single']:,.0f} steps/s)")
    cr = {k: float(np.median(v)) - 1.0 for k, v in cpu_ratio.items()}
    print(f"the same overhead in CPU time (insensitive to other processes): {100 * cr['uniform']:+.1f}% "
          f"(uniform), {100 * cr['light']:+.1f}% (light)")
    best = max((med[("native", k)], k) for k in ks)
    print(f"native vector env: {best[0] / base:.2f}x the single env at num_envs={best[1]} "
          f"({numba.get_num_threads()} numba threads, threading layer {numba.threading_layer()})")
    print(f"compile/load in this process: single-env kernels {compile_single:.1f} s, run_batch "
          f"{compile_batch:.1f} s" + ("" if cold is None else
                                       f"; cold (empty cache): {cold[0]:.1f} s + {cold[1]:.1f} s"))
    agents = agent_amplitude_rates(secs)
    print("\n| env steps/s at the agents' amplitudes | single env | native vector env, num_envs=8 |")
    print("|---|---:|---:|")
    for label, r1, r8 in agents:
        print(f"| {label} | {r1:,.0f} | {r8:,.0f} |")
    print(f"numba.config.DISABLE_JIT = {numba.config.DISABLE_JIT}; {os.cpu_count()} CPUs; load average "
          f"{load0[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the end (other processes "
          "share the cores: rates are only comparable within one run)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rates": {f"{m}@{k}": v for (m, k), v in med.items()},
                       "rounds": {f"{m}@{k}": v for (m, k), v in results.items()},
                       "light": light, "overhead": ov, "overhead_light": ovl, "overhead_cpu": cr,
                       "compile_in_process": [compile_single, compile_batch], "compile_cold": cold,
                       "threads": numba.get_num_threads(), "loadavg": [load0[0], os.getloadavg()[0]],
                       "agent_amplitudes": agents},
                      f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
