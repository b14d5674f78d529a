"""Simulator benchmark: half-cycles per second of the exact, Verlet and plain Verlet solvers.

    python benchmarks/bench_simulator.py [--quick] [--json out.json]

All figures of one table come from one run of this script, interleaved in rounds (the median
over rounds is reported), from the same warmed-up chain state per amplitude, so the ratios are
measured under the same machine load. Compile time is measured in a fresh subprocess with an
empty numba cache (true compilation) and with the warm cache (loading). The script refuses to
run if numba's JIT is disabled (no silent pure-Python fallback).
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

from slider_env import Chain, ChainParams, fixed_amplitude_targets
from slider_env.chain import warm_up
from slider_env.physics import layout as L
from slider_env.physics.driving import run_half_cycles
from slider_env.simulate import next_target_sign, simulate

from common import assert_jit_active


def measure(params, state, two_amp, min_seconds, max_half_cycles):
    """(half-cycles/s, mean record) over at least min_seconds of simulation from ``state``."""
    c = Chain(params, state=state)
    n = 1
    done = 0
    recs = []
    t0 = time.perf_counter()
    while True:
        rec, _ = c.run(fixed_amplitude_targets(two_amp, n, next_target_sign(c.state)), record_springs=False)
        recs.append(rec)
        done += n
        el = time.perf_counter() - t0
        if el >= min_seconds or done >= max_half_cycles:
            break
        n = min(max(1, int(done * (min_seconds / max(el, 1e-6) - 1))), max_half_cycles - done, 4 * n)
    return done / el, np.concatenate(recs).mean(axis=0), done


def compile_seconds():
    """Seconds to compile all kernels from scratch, and to load them from numba's cache."""
    code = ("import time; t=time.perf_counter(); from slider_env.chain import warm_up; "
            "from slider_env import ChainParams; warm_up(ChainParams()); print(time.perf_counter()-t)")
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                    text=True, check=True).stdout.split()[-1])
        warm = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                    text=True, check=True).stdout.split()[-1])
    return cold, warm


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter measurements (~2 minutes)")
    ap.add_argument("--rounds", type=int, default=None)
    ap.add_argument("--json", help="also write the raw figures to this file")
    a = ap.parse_args(argv)
    warm_up(ChainParams())
    assert_jit_active(run_half_cycles)
    rounds = a.rounds or (1 if a.quick else 3)
    secs = 2.0 if a.quick else 6.0
    plain_secs = 6.0 if a.quick else 30.0  # the plain Verlet at N = 60, 120: a few half-cycles/s
    cold, warm = compile_seconds()

    configs = []
    for two_amp in (0.0074, 0.013):
        configs.append(("exact", None, two_amp))
        for dt in (1e-3, 5e-3):
            configs.append(("verlet", dt, two_amp))
            configs.append(("plain", dt, two_amp))
    base = ChainParams()
    states = {two: simulate(base, two, 0, warmup=300, seed=1).final_state for two in (0.0074, 0.013)}
    results = {c: [] for c in configs}
    for r in range(rounds):
        for cfg in configs:
            solver, dt, two = cfg
            p = base.replace(solver=solver, dt=dt or 1e-3)
            hcs, mean, done = measure(p, states[two], two, secs, 10**7)
            results[cfg].append((hcs, mean, done))

    rows = []
    for cfg in configs:
        solver, dt, two = cfg
        hcs = float(np.median([x[0] for x in results[cfg]]))
        mean = np.mean([x[1] for x in results[cfg]], axis=0)
        rows.append({"solver": solver, "dt": dt, "two_amp": two, "half_cycles_per_s": hcs,
                     "rearrangements": mean[L.R_NREARR], "events": mean[L.R_NEVENT],
                     "steps": mean[L.R_NSTEP], "builds": mean[L.R_NBUILD],
                     "build_m2": mean[L.R_NBUILDW] / max(mean[L.R_NBUILD], 1e-300),
                     "root_iter_per_build": mean[L.R_NROOT] / max(mean[L.R_NBUILD], 1e-300),
                     "measured": int(sum(x[2] for x in results[cfg]))})
    plain = {(r["two_amp"], r["dt"]): r["half_cycles_per_s"] for r in rows if r["solver"] == "plain"}
    for r in rows:
        r["x_plain_dt1e-3"] = r["half_cycles_per_s"] / plain[(r["two_amp"], 1e-3)]

    print(f"numba {numba.__version__}, numpy {np.__version__}, compile (cold cache) {cold:.1f} s, "
          f"load (warm cache) {warm:.2f} s, {rounds} round(s) x >= {secs:.0f} s per figure\n")
    print("| solver | dt | 2A | half-cycles/s | x plain (dt=1e-3) | rearrangements/hc | events/hc | Verlet steps/hc | builds/hc | mean m^2 per build | root iterations per build |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        dt = "-" if r["solver"] == "exact" else f"{r['dt']:g}"
        exact_only = r["solver"] == "exact"
        print(f"| {r['solver']} | {dt} | {r['two_amp']:g} | {r['half_cycles_per_s']:.1f} | "
              f"{r['x_plain_dt1e-3']:.1f} | {r['rearrangements']:.1f} | {r['events']:.0f} | "
              f"{r['steps']:.3g} | {r['builds']:.0f} | {r['build_m2']:.1f} | "
              f"{r['root_iter_per_build']:.2f} |" if exact_only else
              f"| {r['solver']} | {dt} | {r['two_amp']:g} | {r['half_cycles_per_s']:.1f} | "
              f"{r['x_plain_dt1e-3']:.1f} | {r['rearrangements']:.1f} | {r['events']:.0f} | "
              f"{r['steps']:.3g} | - | - | - |")
    ex = [r for r in rows if r["solver"] == "exact" and r["two_amp"] == 0.0074][0]
    print(f"\n1e6 half-cycles at 2A = 0.0074 with the exact solver on one core: "
          f"{1e6 / ex['half_cycles_per_s'] / 60:.1f} minutes")

    # growth with N at N l0 = 30000 (fig. 10b/11b), the same distances above 2A*; near threshold
    # the plain Verlet (dt = 1e-3) is measured beside the exact solver, from the same state
    print("\n| N | l0 | 2A/2A* | 2A | exact half-cycles/s | plain (dt=1e-3) half-cycles/s | x plain | events/hc | mean m^2 per build |")
    print("|---|---|---|---|---|---|---|---|---|")
    scaling = []
    for n in (30, 60, 120):
        p = ChainParams(n_sliders=n, l0=30000.0 / n)
        for ratio in (0.0074 / base.two_amp_critical, 0.013 / base.two_amp_critical):
            two = ratio * p.two_amp_critical
            st = simulate(p, two, 0, warmup=100, seed=1).final_state
            near = ratio < 1.5
            ex, pl = [], []
            for r in range(rounds):
                hcs, mean, done = measure(p, st, two, secs, 10**6)
                ex.append(hcs)
                if near and n > 30:  # N = 30 is in the table above
                    pl.append(measure(p.replace(solver="plain"), st, two, plain_secs, 10**6)[0])
            hcs = float(np.median(ex))
            ph = float(np.median(pl)) if pl else None
            scaling.append({"N": n, "l0": p.l0, "two_amp": two, "half_cycles_per_s": hcs,
                            "plain_half_cycles_per_s": ph, "events": mean[L.R_NEVENT]})
            pcell = "-" if ph is None else f"{ph:.2f}"
            xcell = "-" if ph is None else f"{hcs / ph:.1f}"
            print(f"| {n} | {p.l0:g} | {ratio:.3f} | {two:.4g} | {hcs:.1f} | {pcell} | {xcell} | "
                  f"{mean[L.R_NEVENT]:.0f} | {mean[L.R_NBUILDW] / max(mean[L.R_NBUILD], 1e-300):.1f} |")

    # where the exact solver's time goes (benchmarks/profile_solver.py)
    from profile_solver import CASES, print_profile, profile_case, tick_rate

    print("\n### Profile of the exact solver (per event)")
    hz = tick_rate()
    profiles = {}
    for label, n_sl, l0, two, warm, n, nq in CASES:
        p = ChainParams(n_sliders=n_sl, l0=l0)
        st = simulate(p, two, 0, warmup=warm, seed=1).final_state
        profiles[label] = profile_case(p, st, two, nq if a.quick else n, hz)
        print_profile(label, profiles[label])
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"compile_cold_s": cold, "compile_warm_s": warm, "rows": rows,
                       "scaling": scaling, "profiles": profiles}, f, indent=1)


if __name__ == "__main__":
    main()
