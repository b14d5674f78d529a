"""The wheel: both packages, the shipped banks and the hyperparameter files; no committed models,
results or caches (they stay in the checkout), and no top-level package other than the two."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def build_wheel(tmp_path) -> Path:
    """The wheel of a copy of the tracked tree (nothing of the working tree's build/ or caches
    can leak in)."""
    src = tmp_path / "src"
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        p = ROOT / rel
        if p.is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            (src / rel).write_bytes(p.read_bytes())
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(tmp_path / "dist"), str(src)], check=True, capture_output=True)
    (whl,) = (tmp_path / "dist").glob("slider_chain-*.whl")
    return whl


def test_wheel_ships_the_banks_and_not_the_models(tmp_path):
    pytest.importorskip("setuptools")
    pytest.importorskip("wheel")
    whl = build_wheel(tmp_path)
    names = zipfile.ZipFile(whl).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"slider_env", "slider_chain_agents"}
    for f in ("banks.npz", "context_banks.npz", "context_banks_settled.npz"):
        assert f"slider_env/data/{f}" in names
    assert "slider_chain_agents/hyperparams/sac_random_unjam_v1.yml" in names
    assert not [n for n in names if "/models/" in n or "/results/" in n]
    # the banks (2.8 MB) and the benchmark's reference data (3.4 MB, every committed row's per-state outcomes)
    assert "slider_env/benchmark/reference/SliderChainRandom-v1/index.json" in names
    assert whl.stat().st_size < 9e6


SCORE_SCRIPT = r'''
import sys
import numpy as np
import torch
from slider_env.benchmark import best_fixed_policy, oracle_policy, reference_row, score

env = "SliderChainRandom-v1"
res = score(lambda obs: np.full((obs.shape[0], 1), 2 * 0.0125 / 0.03 - 1, np.float32), env, n_extrap=0)
print("function", res.normalized(n_boot=200)["normalized"])
net = torch.nn.Sequential(torch.nn.Linear(33, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1), torch.nn.Tanh())
print("torch", score(net, env, n_extrap=0).normalized(n_boot=200)["normalized"])
for pol, spec, kw, want in ((best_fixed_policy(env), "best-fixed", {}, 0.0),
                            (oracle_policy(env), "oracle", {"context_obs": True}, 100.0)):
    r = score(pol, env, replicas=3, env_kwargs=kw)
    ref = reference_row(env, spec)
    assert all(np.array_equal(r.outcomes[b][k], ref.outcomes[b][k]) for b in r.sets for k in ref.outcomes[b])
    assert all(r.normalized(b, n_boot=200)["normalized"] == want for b in r.sets)
assert "stable_baselines3" not in sys.modules and "slider_chain_agents" not in sys.modules
import slider_env
assert "site-packages" in slider_env.__file__, slider_env.__file__
print("ok")
'''


@pytest.mark.slow
def test_score_in_a_fresh_venv_from_the_wheel_alone(tmp_path):
    """The wheel with its base dependencies only (and torch, for the torch module), no checkout:
    a function and a torch module are scored in one call each, and the reference policies come
    back at exactly 0 and 100 with the shipped per-state numbers bit for bit."""
    whl = build_wheel(tmp_path)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    pip = [str(py), "-m", "pip", "install", "-q"]
    subprocess.run([*pip, "torch==2.13.0"], check=True, capture_output=True, timeout=1800)
    subprocess.run([*pip, "-c", str(ROOT / "constraints.txt"), str(whl)], check=True, capture_output=True,
                   timeout=1800)
    work = tmp_path / "elsewhere"
    work.mkdir()
    (work / "s.py").write_text(SCORE_SCRIPT)
    r = subprocess.run([str(py), "s.py"], cwd=work, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
