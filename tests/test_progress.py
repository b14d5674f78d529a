"""Progress without a terminal: one-line records with a rate and an ETA at a fixed interval,
from updates and from the heartbeat when no update comes; labelled by what runs."""

import re
import time

import pytest

from slider_env import parallel as P

#: After the label: "12/20 runs (60 %), 19.9 runs/s, ETA 0.4 s, elapsed 0.6 s"
RECORD = re.compile(r"^(?P<n>[\d,]+)/(?P<total>[\d,]+) (?P<unit>\w+) \(\d+ %\), (?P<rest>.+)$")


def _records(err: str, desc: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith(desc + ":")]


def test_records_every_interval_with_rate_and_eta(capsys):
    """A slow iterable (20 items, 50 ms each) with a 0.2 s interval: several one-line records,
    each with the count, a rate and an ETA (or "none done yet" before the first item), and a
    last one with the total time."""
    bar = P.progress_bar(20, None, "reproduce --quick: figure runs", "runs", interval=0.2)
    assert isinstance(bar, P.LogProgress)  # stderr is captured: not a terminal
    for _ in range(20):
        time.sleep(0.05)
        bar.update(1)
    bar.close()
    err = capsys.readouterr().err
    recs = _records(err, "reproduce --quick: figure runs")
    assert len(recs) >= 3, err
    assert "\r" not in err                       # lines for a log, not a redrawn bar
    for line in recs[:-1]:
        m = RECORD.match(line[len("reproduce --quick: figure runs: "):])
        assert m and m["total"] == "20" and m["unit"] == "runs", line
        if m["n"] == "0":  # a record before the first item (nothing in the log for an interval)
            assert "none done yet" in line, line
            continue
        assert re.search(r"[\d.]+ runs/s", line) and re.search(r"ETA [\d.]+ (s|min|h)", line), line
    assert "20/20 runs (100 %), done in" in recs[-1]


def test_heartbeat_writes_while_one_item_runs_long(capsys):
    """No update for 0.7 s (one long item): the heartbeat writes records anyway."""
    bar = P.progress_bar(3, None, "training PPO unjam", "steps", interval=0.2)
    bar.update(1)
    time.sleep(0.7)
    bar.close()
    recs = _records(capsys.readouterr().err, "training PPO unjam")
    assert len(recs) >= 3
    assert all("1/3 steps" in r for r in recs)
    assert "ETA" in recs[0] and "done in" in recs[-1]


def test_short_runs_stay_quiet_unless_forced(capsys):
    """Under one interval: nothing by default; with progress=True the last record only;
    progress=False: nothing at all."""
    for progress, expected in ((None, 0), (True, 1), (False, 0)):
        bar = P.progress_bar(5, progress, "bank train", "states", interval=30.0)
        bar.update(5)
        bar.close()
        recs = _records(capsys.readouterr().err, "bank train")
        assert len(recs) == expected, (progress, recs)
    assert P.parallel_map(abs, [-1, 2], workers=1, progress=True, desc="evaluate x", unit="chunks") == [1, 2]
    assert "evaluate x: 2/2 chunks (100 %), done in" in capsys.readouterr().err


def test_sweep_records_are_labelled_by_the_caller(tmp_path, capsys, monkeypatch):
    """run_sweep's records carry the caller's label, in half-cycles, not 'sweep'."""
    from slider_env.params import ChainParams
    from slider_env.sweep.engines import run_sweep
    from slider_env.sweep.grid import RunSpec

    monkeypatch.setattr(P, "LOG_INTERVAL", 1e-3)
    spec = RunSpec(params=ChainParams(), two_amp=0.009, seed=0, half_cycles=40, warmup=0, chunk=10)
    run_sweep(spec, tmp_path / "s.zarr", workers=1, desc="reproduce --quick: figure runs")
    recs = _records(capsys.readouterr().err, "reproduce --quick: figure runs")
    assert recs and all(" hc " in r for r in recs)
    assert "40/40 hc (100 %), done in" in recs[-1] and "runs 1/1" in recs[-1]


def test_training_callback_logs_steps(tmp_path, capsys):
    """The training's records (SB3's progress bar writes nothing to a log file)."""
    pytest.importorskip("stable_baselines3")
    from slider_chain_agents.train import ProgressLogCallback

    cb = ProgressLogCallback("training PPO unjam", total=100, interval=0.05)
    cb._on_training_start()

    for k in range(1, 11):
        cb.num_timesteps = 10 * k  # what SB3 sets before each _on_step
        time.sleep(0.02)
        cb._on_step()
    cb._on_training_end()
    recs = _records(capsys.readouterr().err, "training PPO unjam")
    assert len(recs) >= 2 and "100/100 steps (100 %), done in" in recs[-1]
    assert any(re.search(r"steps/s, ETA", r) for r in recs[:-1])


def test_format_duration():
    assert P.format_duration(4.2) == "4.2 s"
    assert P.format_duration(45) == "45 s"
    assert P.format_duration(96) == "1.6 min"
    assert P.format_duration(3 * 3600) == "3.0 h"
