"""The wheel: both packages, the shipped banks and the hyperparameter files; no committed models,
results or caches (they stay in the checkout), and no top-level package other than the two."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_ships_the_banks_and_not_the_models(tmp_path):
    pytest.importorskip("setuptools")
    pytest.importorskip("wheel")
    # a copy of the tracked tree: nothing of the working tree's build/ or caches can leak in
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
    names = zipfile.ZipFile(whl).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"slider_env", "slider_chain_agents"}
    for f in ("banks.npz", "context_banks.npz", "context_banks_settled.npz"):
        assert f"slider_env/data/{f}" in names
    assert "slider_chain_agents/hyperparams/sac_random_unjam_v1.yml" in names
    assert not [n for n in names if "/models/" in n or "/results/" in n]
    assert whl.stat().st_size < 5e6
