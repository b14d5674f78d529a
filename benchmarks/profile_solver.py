"""Where the exact solver's time goes: a per-event breakdown at the issue's three cases.

    python benchmarks/profile_solver.py [--quick]        # what `make profile` runs

Each case starts from the same warmed-up state and runs twice over the same targets: once with
normal records (its rate is the "unprofiled" figure) and once with records wide enough to switch
on the kernels' profiling counters (``slider_env.physics.profiling``: CPU time-stamp ticks per
part, calibrated against ``time.perf_counter``). The two trajectories are checked to be the same
bit for bit (the counters are written, never read, by the physics). Reading the counter costs
~20 ns, so profiled rates are a little lower; the parts are reported as fractions of the
profiled total and in microseconds per event scaled to the unprofiled rate.

Parts (per event = per start, stop or reversal of a slider):

* build: projecting a cluster's state onto its modes, O(m^2), and its bounds;
* search: the cluster's next event, i.e. its first stop or the first start of a resting
  neighbour it alone drives (safe steps over all its sliders; each iterate evaluates every mode);
* start (2 sides): starts of resting sliders between two clusters, searched on their own;
* select: the choice of the earliest event; advance: moving clusters to it, the transition;
* other: the rest of the rearrangement loop and the driving between rearrangements.

The *floor* column is what any exact event-driven solver of this formulation must spend per
event: one build and one advance of the cluster the event changes (both measured) plus two
evaluations of its modes for its next event (a bracket and its confirmation; measured as 2 /
iterations of the search's own cost). Above it is root finding and bookkeeping.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from slider_env import Chain, ChainParams, fixed_amplitude_targets
from slider_env.physics import layout as L
from slider_env.physics import profiling as P
from slider_env.simulate import next_target_sign, simulate

#: (label, N, l0, 2A, warm-up, half-cycles measured; quick half-cycles)
CASES = (
    ("N = 30, 2A = 0.0074", 30, 1000.0, 0.0074, 300, 3000, 600),
    ("N = 30, 2A = 0.013", 30, 1000.0, 0.013, 300, 300, 60),
    ("N = 120, 2A = 0.1184 (1.017 2A*)", 120, 250.0, 0.1184, 100, 30, 6),
)
M_BINS = ((1, 1), (2, 2), (3, 4), (5, 8), (9, 16), (17, 32), (33, 64), (65, P.P_MMAX))


def tick_rate() -> float:
    """Time-stamp-counter ticks per second (calibrated over 0.2 s)."""
    t0, c0 = P.ticks(), time.perf_counter()
    time.sleep(0.2)
    return (P.ticks() - t0) / (time.perf_counter() - c0)


def _run(params, state, two_amp, n, width):
    chain = Chain(params, state=state)
    rec = np.zeros((n, width))
    targets = fixed_amplitude_targets(two_amp, n, next_target_sign(chain.state))
    t = time.perf_counter()
    chain.run(targets, record_springs=False, rec=rec)
    return time.perf_counter() - t, rec


def profile_case(params: ChainParams, state, two_amp: float, n: int, hz: float) -> dict:
    """Rates and the per-event breakdown of ``n`` half-cycles from ``state``."""
    _run(params, state, two_amp, 2, L.R_SIZE)  # compile / load
    _run(params, state, two_amp, 2, P.profile_record_width())
    t_plain, rec0 = _run(params, state, two_amp, n, L.R_SIZE)
    t_prof, rec = _run(params, state, two_amp, n, P.profile_record_width())
    if not np.array_equal(rec[:, :L.R_SIZE], rec0):
        raise SystemExit("profiling changed the trajectory: a bug in the counters")
    tot = rec.sum(axis=0)
    pr = tot[L.R_SIZE:]
    events = tot[L.R_NEVENT]
    half = pr[P.P_T_HALF]
    parts = {"build": pr[P.P_T_BUILD], "search": pr[P.P_T_STOP], "start (2 sides)": pr[P.P_T_START],
             "select": pr[P.P_T_SELECT], "advance": pr[P.P_T_ADVANCE]}
    parts["other"] = half - sum(parts.values())
    us_event = t_plain / events * 1e6          # unprofiled cost per event
    frac = {k: v / half for k, v in parts.items()}
    iters = tot[L.R_NROOT] / max(tot[L.R_NBUILD], 1.0)
    floor = frac["build"] + frac["advance"] + frac["search"] * min(1.0, 2.0 / max(iters, 1e-9))
    bins = []
    for lo, hi in M_BINS:
        idx = [P.P_M + 4 * m for m in range(lo, hi + 1)]
        nb = sum(pr[i] for i in idx)
        if nb == 0:
            continue
        tb = sum(pr[i + 1] for i in idx)
        ts = sum(pr[i + 2] for i in idx)
        it = sum(pr[i + 3] for i in idx)
        label = f">= {lo}" if hi == P.P_MMAX else (f"{lo}" if lo == hi else f"{lo}-{hi}")
        bins.append({"m": label,
                     "builds_per_hc": nb / n, "build_us": tb / hz / nb * 1e6,
                     "search_us": ts / hz / nb * 1e6, "iterations": it / nb,
                     "share": (tb + ts) / half})
    return {"hc_per_s": n / t_plain, "hc_per_s_profiled": n / t_prof, "events_per_hc": events / n,
            "builds_per_hc": tot[L.R_NBUILD] / n, "us_per_event": us_event, "fractions": frac,
            "floor_fraction": floor, "iterations_per_build": iters,
            "starts_2sided_per_event": pr[P.P_N_START] / events,
            "select_visits_per_event": pr[P.P_N_SELECT] / events, "bins": bins}


def print_profile(label: str, r: dict) -> None:
    print(f"\n**{label}**: {r['hc_per_s']:.1f} half-cycles/s ({r['hc_per_s_profiled']:.1f} "
          f"profiled), {r['events_per_hc']:.0f} events and {r['builds_per_hc']:.0f} builds per "
          f"half-cycle, {r['us_per_event']:.3f} us per event; {r['iterations_per_build']:.2f} "
          f"search iterations per build, {r['starts_2sided_per_event']:.2f} two-sided start "
          f"searches and {r['select_visits_per_event']:.1f} sliders visited by the choice per event\n")
    print("| part | us per event | share |")
    print("|---|---:|---:|")
    for k, f in r["fractions"].items():
        print(f"| {k} | {f * r['us_per_event']:.3f} | {100 * f:.1f} % |")
    fl = r["floor_fraction"]
    print(f"| *floor (build + advance + 2 mode evaluations)* | {fl * r['us_per_event']:.3f} | "
          f"{100 * fl:.1f} % |")
    print("\n| cluster size m | builds/hc | build us | search us | search iterations | share of time |")
    print("|---|---:|---:|---:|---:|---:|")
    for b in r["bins"]:
        print(f"| {b['m']} | {b['builds_per_hc']:.1f} | {b['build_us']:.3f} | {b['search_us']:.3f} | "
              f"{b['iterations']:.2f} | {100 * b['share']:.1f} % |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer half-cycles (~1 minute)")
    a = ap.parse_args(argv)
    from common import assert_jit_active
    from slider_env.chain import warm_up

    warm_up(ChainParams())
    assert_jit_active()
    hz = tick_rate()
    print(f"time-stamp counter {hz / 1e9:.3f} GHz")
    for label, n_sl, l0, two, warm, n, nq in CASES:
        p = ChainParams(n_sliders=n_sl, l0=l0)
        st = simulate(p, two, 0, warmup=warm, seed=1).final_state
        print_profile(label, profile_case(p, st, two, nq if a.quick else n, hz))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
