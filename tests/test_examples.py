"""Every script in examples/ runs (smoke tests with small sizes), so none goes stale."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run(script, *args, cwd, timeout=900):
    r = subprocess.run([sys.executable, str(EXAMPLES / script), *args], cwd=cwd,
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_quickstart(tmp_path):
    out = run("quickstart.py", cwd=tmp_path)
    assert "return" in out and "terminated=True" in out


def test_fixed_amplitude_replay(tmp_path):
    out = run("fixed_amplitude.py", "0.0076", "600", cwd=tmp_path)
    assert "mean jump per half-cycle" in out
    assert (tmp_path / "fixed_amplitude_run.npz").exists()


def test_figure(tmp_path):
    run("figure_jump_distribution.py", "200", cwd=tmp_path)
    assert (tmp_path / "jump_distribution.png").stat().st_size > 10_000


def test_training_example(tmp_path):
    if not (EXAMPLES / "train_ppo.py").exists():
        pytest.fail("examples/train_ppo.py is missing")
    out = run("train_ppo.py", "--timesteps", "256", "--out", str(tmp_path / "run"), "--eval-states", "4", cwd=tmp_path)
    assert "saved" in out.lower()
    assert (tmp_path / "run" / "model.zip").is_file() and (tmp_path / "run" / "vecnormalize.json").is_file()


def test_score_a_function(tmp_path):
    out = run("score_function.py", cwd=tmp_path)
    assert "| **one-swing tension rule** |" in out and "| context oracle (1.48 x 2A*) |" in out
    assert "normalised score (held-out)" in out and "mean heat vs SAC" in out


def test_cleanrl_style_torch_agent_trained_and_scored(tmp_path):
    out = run("cleanrl_ppo.py", "--total-timesteps", "1024", "--n-states", "32", cwd=tmp_path)
    assert "mean episode return" in out and "| **CleanRL-style PPO (1024 steps, seed 1)** |" in out
    assert "normalised score" in out


def test_every_example_is_tested():
    tested = {"quickstart.py", "fixed_amplitude.py", "figure_jump_distribution.py", "train_ppo.py",
              "score_function.py", "cleanrl_ppo.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} <= tested
