"""The slider-chain command line: output contract and error handling."""

import json
import subprocess
import sys

import numpy as np
import pytest


def run_cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "slider_env.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_simulate_json_and_npz(tmp_path):
    out = tmp_path / "run.npz"
    r = run_cli("simulate", "--two-amp", "0.0074", "--half-cycles", "200", "--warmup", "50",
                "--seed", "1", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("jump_mean", "jump_std", "rest_fraction", "events_per_half_cycle",
                "half_cycles_per_s", "compile_s"):
        assert isinstance(d[key], float)
    assert 0.0 <= d["rest_fraction"] <= 1.0 and d["half_cycles"] == 200
    z = np.load(out)
    assert z["xg"].dtype == np.float64 and z["xg"].shape == (200,)
    assert z["springs"].shape == (200, 29)
    for key in ("theta", "heat", "work", "dissipation", "params"):
        assert key in z
    assert json.loads(str(z["params"]))["solver"] == "exact"
    np.testing.assert_allclose(np.mean(np.abs(z["jump"]) < 0.7), d["rest_fraction"])


def test_simulate_verlet_text_output():
    r = run_cli("simulate", "--two-amp", "0.009", "--half-cycles", "3", "--warmup", "0",
                "--solver", "verlet", "--dt", "0.005", "--n-sliders", "10", "--l0", "300")
    assert r.returncode == 0, r.stderr
    assert "jump_mean" in r.stdout and "solver verlet" in r.stdout


@pytest.mark.parametrize("args, words", [
    (["--two-amp", "-0.1"], ["two_amp", "0 <= two_amp"]),
    (["--two-amp", "nan"], ["two_amp", "finite"]),
    (["--two-amp", "0.007", "--mu-d", "0.7"], ["mu_d", "mu_s"]),
    (["--two-amp", "0.007", "--tan-alpha", "0.6"], ["tan_alpha", "never stops"]),
    (["--two-amp", "0.007", "--n-sliders", "1"], ["n_sliders"]),
    (["--two-amp", "0.007", "--solver", "verlet", "--dt", "1.0"], ["dt"]),
    (["--two-amp", "0.007", "--half-cycles", "-5"], ["--half-cycles", ">= 1", "-5"]),
])
def test_bad_input_exits_nonzero_with_message_and_no_traceback(args, words):
    r = run_cli("simulate", *args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in r.stderr


def test_simulate_with_store_is_resumable_and_equal(tmp_path):
    """--store commits chunks as they come; a second call finds the run complete (no rework)
    and both equal the plain run bit for bit."""
    args = ["simulate", "--two-amp", "0.0076", "--half-cycles", "300", "--warmup", "20",
            "--chunk", "100", "--json"]
    plain = json.loads(run_cli(*args).stdout)
    store = str(tmp_path / "s.zarr")
    first = json.loads(run_cli(*args, "--store", store).stdout)
    again = run_cli(*args, "--store", store, "--out", str(tmp_path / "r.npz"))
    assert again.returncode == 0, again.stderr
    assert first["jump_mean"] == plain["jump_mean"] and first["jump_std"] == plain["jump_std"]
    z = np.load(tmp_path / "r.npz")
    assert z["jump"].mean() == plain["jump_mean"]
