"""The reproduction: its plan is consistent, and (slow) the quick reproduction runs end to end."""

import subprocess
import sys

import pytest

from slider_env.reproduce.plan import FIGURES, build_plan, cost_estimate


@pytest.mark.parametrize("mode", ["quick", "full"])
def test_plan_has_every_figure_and_no_conflicting_runs(mode):
    plan = build_plan(mode)
    runs = plan.all_runs()              # raises if two figures want one run with two lengths
    assert set(plan.runs) == set(FIGURES)
    assert all(plan.runs[f] for f in FIGURES)
    if mode == "full":
        # fig. 6 uses the paper's 1e6 half-cycles per amplitude
        assert all(s.half_cycles == 1_000_000 for s in plan.runs[6].values())
    else:
        # the quick reproduction must fit in a few minutes on 2 cores
        assert sum(cost_estimate(s) for s in runs) < 2 * 200


def test_plan_rejects_unknown_figures_and_modes():
    with pytest.raises(ValueError, match="figures"):
        build_plan("quick", [1])
    with pytest.raises(ValueError, match="mode"):
        build_plan("medium")


def test_cli_rejects_bad_figure_list():
    r = subprocess.run([sys.executable, "-m", "slider_env.cli", "reproduce", "--figs", "4,x"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--figs" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_quick_reproduction_end_to_end(tmp_path):
    r = subprocess.run([sys.executable, "-m", "slider_env.cli", "reproduce", "--quick", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    report = (tmp_path / "REPRODUCTION.md").read_text()
    for f in FIGURES:
        assert (tmp_path / f"fig_{f}.png").stat().st_size > 10_000
        assert f"| {f} |" in report
    # the figures the quick lengths can settle agree with the paper
    for line in report.splitlines():
        if line.startswith("| 7 |") and "key sliders" in line:
            assert line.rstrip().endswith("agrees |")
    # rerunning resumes from the store: no simulation, seconds
    r2 = subprocess.run([sys.executable, "-m", "slider_env.cli", "reproduce", "--quick", "--figs", "7",
                         "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert r2.returncode == 0


def test_draw_only_draws_complete_figures_and_lists_pending_ones(tmp_path):
    from slider_env.reproduce import run_reproduction
    from slider_env.reproduce.run import figure_status
    from slider_env.sweep.store import SweepStore

    with pytest.raises(ValueError, match="--draw-only needs an existing store"):
        run_reproduction("quick", (7,), tmp_path / "none", simulate=False)
    run_reproduction("quick", (7,), tmp_path, workers=1, progress=False)   # 4 runs of 1000 hc
    report = run_reproduction("quick", (7, 8), tmp_path, simulate=False).read_text()
    with SweepStore(tmp_path / "store.zarr", mode="r") as st:
        ready, pending = figure_status(build_plan("quick", (7, 8)), st)
    assert ready == [7] and [p.number for p in pending] == [8]
    assert pending[0].runs_complete == 0 and pending[0].half_cycles_done == 0
    assert "## Figures not drawn yet" in report and "| 8 | 0 of 1 |" in report
    assert "| 7 |" in report and "drawing only" in report and "| 8 | fig." not in report
    assert (tmp_path / "fig_7.png").exists() and not (tmp_path / "fig_8.png").exists()


# ------------------------------------------------------------------ verdicts and the header
def test_ks_verdict_nan_is_not_measured_never_agrees():
    from slider_env.reproduce.figures import _ks_verdict

    v = _ks_verdict(float("nan"), 40, 3)
    assert v.startswith("not measured") and "agrees" not in v and "3 vs 40 in the reference run" in v
    assert _ks_verdict(0.32, 40, 30).startswith("agrees")
    assert _ks_verdict(0.003, 40, 30).startswith("differs")


def test_fig_3_with_too_few_creep_jumps_is_not_measured(tmp_path):
    """The row of a time step whose run has 2 creep jumps reads "not measured" in both the
    value and the verdict (it printed "nan" and "agrees")."""
    from types import SimpleNamespace

    import numpy as np

    from slider_env.reproduce.figures import fig_3

    runs = build_plan("quick", (3,)).runs[3]
    rng = np.random.default_rng(0)
    jumps = {"exact": np.r_[np.zeros(400), rng.uniform(1, 5, 60)],
             "0.005": np.r_[np.zeros(300), rng.uniform(1, 5, 50)],
             "0.001": np.r_[np.zeros(100), [2.0, 3.0]]}
    load = lambda spec: SimpleNamespace(jump=jumps[str(spec.params.dt) if spec.params.solver != "exact" else "exact"])
    rows = {r.quantity: r for r in fig_3(runs, load, tmp_path).rows}
    few = rows["fig. 3: jump distribution, Verlet dt=0.001 vs exact"]
    assert "nan" not in few.ours and "(|s| >= 0.7) not measured" in few.ours
    assert few.verdict.startswith("not measured") and "agrees" not in few.verdict
    assert rows["fig. 3: jump distribution, Verlet dt=0.005 vs exact"].verdict.split(" ")[0] in ("agrees", "differs")


def test_fig_6_verdict_is_a_sentence():
    from types import SimpleNamespace

    from slider_env.reproduce.figures import _tau_verdict

    inf = float("inf")
    fit = lambda t, lo, hi: SimpleNamespace(tau_cut=t, tau_cut_ci=(lo, hi))  # noqa: E731
    fits = [fit(243, 116, 878), fit(33, 13.6, 295), fit(1750, 328, inf), fit(957, 161, inf), fit(57, 7, inf),
            fit(1.66, 0.6, 82.6), fit(0.4, 0.15, 3.6)]
    assert _tau_verdict(fits) == ("partly: 205 inside a bounded CI at 2 amplitudes, outside it at 2, CI unbounded "
                                  "(pure power law not rejected) at 3; 7 amplitudes in all; finite estimates "
                                  "0.4 ... 1.75e+03")
    one = _tau_verdict([fit(243, 116, 878), fit(57, 7, inf)])
    assert one.startswith("agrees where bounded: 205 inside a bounded CI at 1 amplitude, outside it at 0, ")
    nan = float("nan")
    v = _tau_verdict([fit(nan, nan, nan), fit(700, 600, 900)])
    assert v.startswith("differs: ") and "no CI (not measured) at 1" in v and "2 amplitudes in all" in v
    assert _tau_verdict([fit(nan, nan, nan)]).startswith("not measured")


def test_peak_at_the_grids_edge_is_said_so():
    from slider_env.reproduce.figures import _peak, _range_verdict

    grid = [0.95, 1.02, 1.1, 1.25]
    rising = _peak(grid, [0.0, 2.3, 4.2, 5.4])            # fig. 11b of the quick runs: rises to the end
    assert rising.at == 1.25 and rising.at_edge and rising.hi_cut and not rising.lo_cut
    assert rising.describe(3) == "peak 1.25 (at the grid's edge: the peak may lie beyond), range [1.1, >= 1.25]"
    v = _range_verdict({30: rising, 60: _peak(grid, [0.1, 23, 28, 31])}, increasing=False, name="N")
    assert v.startswith("not measured: the range above half maximum reaches the grid's edge at N=30, N=60")
    assert v.endswith("; peak at the grid's edge (the peak may lie beyond) at N=30, N=60")
    # peaks and ranges inside the grid: the trend is judged
    grid = [0.95, 1.02, 1.1, 1.25, 1.4]
    wide, narrow = _peak(grid, [0, 8, 10, 8, 1]), _peak(grid, [0, 1, 10, 1, 0])
    assert not (wide.at_edge or wide.cut) and (wide.lo, wide.hi) == (1.02, 1.25)
    assert _range_verdict({30: wide, 60: narrow}, increasing=False, name="N") == "agrees"
    assert _range_verdict({30: narrow, 60: wide}, increasing=False, name="N").startswith("partly")
    # one range cut by the edge: compared where inside, the others named
    cut = _peak(grid, [0, 1, 5, 9, 10])
    v = _range_verdict({30: wide, 60: narrow, 120: cut}, increasing=False, name="N")
    assert v.startswith("agrees for N=30, N=60, whose range lies inside the grid (at N=120 it reaches the grid's edge)")
    assert v.endswith("peak at the grid's edge (the peak may lie beyond) at N=120")
    assert _peak(grid, [float("nan")] * 5) is None


def test_header_says_resumed_only_when_something_was_resumed(tmp_path):
    from slider_env.reproduce.report import StoreBefore, describe_invocation, write_report

    fresh = describe_invocation(True, StoreBefore(0, 0, 55))
    assert fresh.startswith("simulated all 55 runs") and "resumed" not in fresh
    nothing = describe_invocation(True, StoreBefore(55, 0, 0))
    assert nothing.startswith("simulated nothing") and "resumed" not in nothing and "drew the figures from the store" in nothing
    resumed = describe_invocation(True, StoreBefore(40, 3, 12))
    assert resumed.startswith("resumed the simulation from the store (40 of 55 runs complete before, 3 continued")
    assert "drawing only" in describe_invocation(False, None)
    path = write_report(tmp_path, [], "quick", 312.0, "slider-chain reproduce --quick", 55, 100_630,
                        before=StoreBefore(0, 0, 55))
    head = path.read_text().splitlines()[4]
    assert head.startswith("- this invocation simulated all 55 runs (the store held none of them) and drew the figures: 5.2 min")


def test_the_header_of_a_rerun_says_nothing_was_simulated(tmp_path):
    from slider_env.reproduce import run_reproduction

    run_reproduction("quick", (7,), tmp_path, workers=1, progress=False)
    first = (tmp_path / "REPRODUCTION.md").read_text()
    assert "simulated all 4 runs (the store held none of them)" in first and "resumed" not in first
    again = run_reproduction("quick", (7,), tmp_path, workers=1, progress=False).read_text()
    assert "simulated nothing (all 4 runs were complete in the store)" in again and "resumed" not in again
