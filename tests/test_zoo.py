"""rl-baselines3-zoo as a client: ``rl_zoo3.train`` trains SAC on a registered id for a few
hundred steps with the project's own hyperparameter file (``-conf``) and saves a model."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

# not imported here: importing rl_zoo3 replaces Gymnasium's TimeLimit for the whole process (its
# PatchedTimeLimit adds "TimeLimit.truncated" to every info), which would change other tests' envs
pytestmark = pytest.mark.skipif(importlib.util.find_spec("rl_zoo3") is None,
                                reason="the [zoo] extra is not installed")
ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("algo, env_id, conf", [("sac", "SliderChainRandom-v1", "sac_random_unjam.yml"),
                                                ("ppo", "SliderChain-v0", "ppo_unjam.yml")])
def test_rl_zoo3_trains_on_a_registered_id(tmp_path, algo, env_id, conf):
    hp = (ROOT / "agents" / "hyperparams" / conf).read_text()
    key = hp.split(":\n", 1)[0].splitlines()[-1]
    (tmp_path / conf).write_text(hp.replace(f"{key}:\n", f"{env_id}:\n", 1))  # the file's section, for this id
    params = ["learning_starts:100", "n_envs:2", "gradient_steps:2"] if algo == "sac" else ["n_envs:2", "n_steps:64"]
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env_id, "--gym-packages", "slider_env",
           "-conf", str(tmp_path / conf), "-n", "256", "--log-folder", str(tmp_path / "logs"), "--seed", "1",
           "--eval-freq", "-1", "-params", *params]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    (run,) = (tmp_path / "logs" / algo).iterdir()
    assert (run / f"{env_id}.zip").is_file()
