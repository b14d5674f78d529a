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
