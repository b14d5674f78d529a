"""Which runs each figure of the paper needs, at reduced ("quick") or the paper's ("full") length.

Every run is a ``sweep.RunSpec`` (parameters, 2A, seed, warm-up, length); the union of the
figures' runs is executed by ``sweep.run_sweep`` into one resumable zarr store, so a killed
reproduction restarts where it stopped and a figure can be redrawn without rerunning.

Lengths (half-cycles recorded after the warm-up), and why:

* fig. 6 (--full): 1e6 per amplitude, the paper's; quiescent periods near threshold last up to
  ~1e4 half-cycles, so shorter runs hold too few complete periods for the cut-off tau_cut.
* figs. 4-5 reuse the fig. 6 runs where the amplitudes coincide (0.0073 ... 0.0079).
* figs. 10-11 (--full): 1e4 per point for N = 30 (5e3 for mu_s = 0.51, ten times costlier:
  rearrangements scale like 1/(mu_s - mu_d)), 4e3 for N = 60 and 1e3 for N = 120 (the cost per
  half-cycle grows about tenfold per doubling of N at equal distance from 2A*).
* figs. 2-3 run the Verlet solver at the paper's three time steps (1e-4 at --full only).
* figs. 10-11 (--quick): 2A/2A* up to 1.4 for the N scan, so that the quick runs' variance peak
  (near 1.25 at their lengths) lies inside the grid; a peak or a range above half maximum at
  the grid's edge is reported as such (``figures._range_verdict``), in either mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..params import ChainParams
from ..sweep.grid import RunSpec

BASE = ChainParams()
#: One seed per group of figures, so that no two figures ask for the same run (identity =
#: parameters, 2A, seed, warm-up) with different lengths.
SEED = 1          # figs. 3, 4b, 5, 6
SEED_FIG4A = 4
SEED_FIG7 = 2
SEED_FIG89 = 3
SEED_FIG1011 = 5
FIGURES = (2, 3, 4, 5, 6, 7, 8, 9, 10, 11)

FIG4_A = (0.007, 0.008, 0.009, 0.010, 0.011, 0.012, 0.013)
FIG4_B = tuple(round(0.0071 + 0.0001 * i, 4) for i in range(10))
FIG6_AMPS = (0.0073, 0.0074, 0.0075, 0.0076, 0.0077, 0.0078, 0.0079)
FIG7_AMPS = (0.0074, 0.0076, 0.0078, 0.009)
FIG10_MUS = (0.51, 0.55, 0.6, 0.65, 0.7, 0.8)
FIG10_N = (30, 60, 120)
FIG10_NL0 = 30000.0


@dataclass
class Plan:
    """The runs of every requested figure; ``runs[fig]`` maps a role to a RunSpec."""

    mode: str
    figures: tuple
    runs: dict = field(default_factory=dict)

    def all_runs(self) -> list[RunSpec]:
        seen, out = {}, []
        for fig in self.figures:
            for spec in self.runs[fig].values():
                if spec.run_id in seen:
                    if seen[spec.run_id] != spec:
                        raise ValueError(f"two figures need run {spec.run_id} with different lengths")
                    continue
                seen[spec.run_id] = spec
                out.append(spec)
        # the costliest first, for the balance of the process pool
        return sorted(out, key=cost_estimate, reverse=True)


def cost_estimate(spec: RunSpec) -> float:
    """Rough CPU seconds of a run (orders of magnitude measured with the exact solver)."""
    p = spec.params
    rel = spec.two_amp / p.two_amp_critical
    per_hc = 1e-3 * (1.0 + 12.0 * max(rel - 1.0, 0.0))           # ~1 ms near 2A*, ~14 ms at 1.8 2A*
    per_hc *= (p.n_sliders / 30.0) ** 3
    if p.mu_s > p.mu_d:
        per_hc *= max(1.0, 0.1 / (p.mu_s - p.mu_d))
    if p.solver != "exact":
        per_hc *= 50.0 * (1e-3 / p.dt)
    return spec.total * per_hc


def _spec(two_amp, n, warmup=400, springs=False, params=BASE, seed=SEED, chunk=None):
    chunk = chunk or int(min(max(n // 10, 100), 20000))
    return RunSpec(params=params, two_amp=float(two_amp), seed=seed, half_cycles=int(n),
                   warmup=int(warmup), record_springs=bool(springs), chunk=chunk)


def build_plan(mode: str = "quick", figures=FIGURES) -> Plan:
    if mode not in ("quick", "full"):
        raise ValueError(f"mode must be 'quick' or 'full', got {mode!r}")
    figures = tuple(sorted(set(int(f) for f in figures)))
    bad = [f for f in figures if f not in FIGURES]
    if bad:
        raise ValueError(f"figures must be among {FIGURES}, got {bad}")
    full = mode == "full"
    plan = Plan(mode, figures)
    n6 = 1_000_000 if full else 6000
    fig6 = {f"2A={a}": _spec(a, n6, chunk=50_000 if full else 2000) for a in FIG6_AMPS}
    for fig in figures:
        runs = {}
        if fig == 2:
            lengths = ({"exact": 2000, 5e-3: 2000, 1e-3: 1000, 1e-4: 200} if full
                       else {"exact": 100, 5e-3: 100, 1e-3: 40})
            for a in (0.0074, 0.008):
                for solver, n in lengths.items():
                    p = BASE if solver == "exact" else BASE.replace(solver="verlet", dt=solver)
                    runs[f"2A={a} {solver}"] = _spec(a, n, warmup=0, params=p, chunk=max(n // 4, 10))
        elif fig == 3:
            lengths = ({"exact": 200_000, 5e-3: 20_000, 1e-3: 4000, 1e-4: 500} if full
                       else {"exact": 5000, 5e-3: 600, 1e-3: 150})
            for solver, n in lengths.items():
                p = BASE if solver == "exact" else BASE.replace(solver="verlet", dt=solver)
                runs[f"{solver}"] = _spec(0.0073, n, warmup=200, params=p, chunk=max(n // 10, 10))
        elif fig == 4:
            na = 20_000 if full else 300
            for a in FIG4_A:
                runs[f"a 2A={a}"] = _spec(a, na, seed=SEED_FIG4A)
            for a in FIG4_B:
                key = f"2A={a}"
                runs[f"b 2A={a}"] = fig6[key] if key in fig6 else _spec(a, 100_000 if full else 2000)
        elif fig in (5, 6):
            runs = dict(fig6)
        elif fig == 7:
            for a in FIG7_AMPS:
                runs[f"2A={a}"] = _spec(a, 1000, springs=True, seed=SEED_FIG7)
        elif fig == 8:
            runs["2A=0.0074"] = _spec(0.0074, 200_000 if full else 8000, springs=True, seed=SEED_FIG89)
        elif fig == 9:
            runs["2A=0.0076"] = _spec(0.0076, 200_000 if full else 8000, springs=True, seed=SEED_FIG89)
        elif fig in (10, 11):
            if full:
                mus_list, amps = FIG10_MUS, np.round(np.arange(0.0068, 0.00961, 0.0002), 5)
                n_list, rel = FIG10_N, np.round(np.arange(0.93, 1.31, 0.03), 3)
            else:
                mus_list, amps = (0.55, 0.6, 0.8), (0.0068, 0.0072, 0.0076, 0.008, 0.0088)
                n_list, rel = (30, 60), (0.95, 1.02, 1.1, 1.25, 1.4)
            for mus in mus_list:
                p = BASE.replace(mu_s=mus)
                n = (5000 if mus < 0.52 else 10_000) if full else 300
                for a in amps:
                    runs[f"mu_s={mus} 2A={a}"] = _spec(a, n, params=p, seed=SEED_FIG1011)
            for nsl in n_list:
                p = BASE.replace(n_sliders=int(nsl), l0=FIG10_NL0 / nsl)
                n = {30: 10_000, 60: 4000, 120: 1000}[int(nsl)] if full else {30: 300, 60: 100}[int(nsl)]
                for r in rel:
                    a = float(r) * p.two_amp_critical
                    runs[f"N={nsl} 2A/2A*={r}"] = _spec(a, n, warmup=400 if nsl == 30 else 200, params=p,
                                                       seed=SEED_FIG1011)
        plan.runs[fig] = runs
    return plan
