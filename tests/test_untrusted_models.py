"""Files from elsewhere run no code, and a mismatched file is refused: model directories (the
run.json manifest, model.zip, vecnormalize.json; the pickles of earlier versions), the supervised
baseline's model and hyperparameter files (``agents/model_dir.py``, ``agents/config.py``).

* The committed SB3 models, read without unpickling, act as they did when read by SB3's own
  ``load`` with the pickled statistics: ``ACTIONS`` was recorded from that code, on this
  project's reference CPU (torch capability ``RECORDED_CPU``; float32 kernels may differ in the
  last bit on another one, where the comparison is to 1e-6), and the same process's SB3 ``load``
  of the committed archive gives the same actions bit for bit on any CPU. ``STATISTICS``: digests
  of the pickled statistics before their conversion to JSON, recomputed from the JSON
  (``JSON_STATISTICS``: of the directories written as JSON from the start, as committed).
* A matrix of tampered directories (truncated, deleted, foreign and crafted files of each kind):
  each is a one-line ``ValueError`` naming the file and what was expected, and no crafted pickle
  or expression runs (``MARKER``: the directory a payload would create does not appear).
* The committed hyperparameter files parse to exactly what the earlier evaluating parser gave
  (``OLD_PARSE``, recorded from it); crafted and out-of-range values are refused before anything
  is built.
"""

from __future__ import annotations

import base64
import io
import json
import os
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

import torch  # noqa: E402
import torch.nn as nn  # noqa: E402

from slider_chain_agents import baselines as B  # noqa: E402
from slider_chain_agents import make_env  # noqa: E402
from slider_chain_agents import model_dir as M  # noqa: E402
from slider_chain_agents.config import Args, load_hyperparams, parse_literal  # noqa: E402
from slider_chain_agents.train import (ALGO_CLASSES, check_overrides, load_sb3_policy,  # noqa: E402
                                       resolve_hyperparams, run_summary, train)

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "agents" / "models"
HYPERPARAMS = ROOT / "agents" / "hyperparams"
RECORDED_CPU = "AVX2"
#: The model of the tampering matrix (a probe, a record, normalisation) and a foreign one.
SUBJECT, FOREIGN = "random_unjam_v1_sac_probe_s2", "random_unjam_v1_sac_probe_s1"


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("SLIDER_CHAIN_AGENT_WORKERS", raising=False)


class Payload:
    """Unpickled, it creates the directory ``marker`` (what a crafted file would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.mkdir, (self.marker,)


@pytest.fixture
def marker(tmp_path):
    m = tmp_path / "MARKER"
    yield m
    assert not m.exists(), "a crafted file ran code"


def one_line(excinfo, *words):
    msg = str(excinfo.value)
    assert "\n" not in msg and "Traceback" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)
    return msg


ACTIONS = {
    "ppo_unjam_s1": (
        "0x1.771b96p-4 0x1.3e5becp-4 0x1.5dfcfep-4 0x1.5793cap-5 0x1.b21d0cp-5 0x1.c30972p-4 -0x1.de4e0ep-4 "
        "0x1.3af168p-5 0x1.20066ep-5 0x1.9559b8p-8 0x1.89af38p-8"),
    "sac_position_s1": (
        "-0x1.eb2e9cp-1 0x1.e9216p-3 -0x1.e94b72p-1 0x1.eb7eep-3 -0x1.e9d48p-1 0x1.e45c5p-3 -0x1.7df79ep-1 "
        "0x1.b279dp-3 -0x1.ffd45ep-1 -0x1.eebeaap-1 -0x1.ffe1fp-1 -0x1.b530b4p-1 -0x1p+0 -0x1.ffc0eep-1 "
        "-0x1.f1b0fap-1 -0x1.ffb834p-1"),
    "random_unjam_ppo_lstm_partial_s1": (
        "0x1.cf25bcp-4 0x1.a6310cp-5 0x1.8e2ecp-4 0x1.87b402p-5 0x1.a2d012p-5 0x1.5d275p-4 0x1.7667acp-4 "
        "-0x1.28c7bcp-6 0x1.6e81dcp-5 0x1.d05288p-4 0x1.7bb72p-9"),
    "random_unjam_v1_sac_probe_s2": (
        "-0x1.eeeeeep-1 -0x1.1992d8p-3 -0x1.eeeeeep-1 0x1.063b2p-4 -0x1.eeeeeep-1 -0x1.a36f3cp-2 0x1.1277fp-3 "
        "-0x1.53212p-4 0x1.0d206p-3 0x1.7e45p-4 0x1.0d4f18p-1 0x1.c75a6p-4 -0x1.d0abbp-3 -0x1.0501e2p-1"),
    "random_position_v1_imitate_probe_s1": (
        "-0x1.dbda3ap-2 -0x1.f0eeb6p-1 -0x1.d51b78p-2 -0x1.edae92p-1 -0x1.d88adap-2 -0x1.fa6f78p-1 "
        "-0x1.b676ep-2 -0x1.f1470ep-1 -0x1.de918ep-2 -0x1p+0 -0x1.26b454p-1 -0x1.f84e9cp-1 -0x1.5b192ep-1 "
        "-0x1.302158p-1 -0x1.bdace4p-1 -0x1.654cd2p-1 -0x1.366e26p-2 -0x1.29cfbp-1 -0x1.78e77cp-1 "
        "-0x1.fc10c8p-2"),
    "random_position_v1_imitate_bc_s1": (
        "-0x1.78c1acp-2 -0x1.5d6ecep-2 -0x1.7e83c8p-1 -0x1.e18266p-3 -0x1.c0928ep-2 -0x1.b7f1dap-3 "
        "-0x1.6fcc3ep-1 -0x1.c51484p-3 -0x1.1ebd84p-1 -0x1.9d0bccp-4 0x1.76a896p-1 0x1.3fe27cp-3 0x1p+0 "
        "-0x1.cca6aep-1 0x1p+0 0x1.d371fep-1 0x1.a4d7bap-4 0x1.e036bep-1"),
    "random_unjam_v1_ppo_partial_s3": (
        "-0x1.dec9e8p-4 -0x1.dec9e8p-4 -0x1.708d28p-7 -0x1.dec9e8p-4 -0x1.d7c6b8p-6 0x1.63213p-8 "
        "-0x1.52133ep-4 -0x1.6782c8p-5 -0x1.d0fa2cp-5 -0x1.1a107ep-5 -0x1.278924p-6 0x1.7a2abp-8"),
    "random_unjam_sac_full_pairs512_s1": (
        "-0x1.fbda6p-4 -0x1.4be6cp-4 -0x1.e804p-2 -0x1.f6d5p-7 -0x1.c4da62p-1 -0x1.49d824p-2 -0x1.129d1ep-1 "
        "-0x1.a28aaep-1 0x1.136cfp-1 -0x1.b1c53p-3 -0x1.397eb2p-1"),
}

#: Digests of the statistics of each committed directory, recorded from its vecnormalize.pkl before
#: the conversion (``_stats_digest`` of the pickled VecNormalize's fields).
STATISTICS = {
    "ppo_position_s1": "65dd47b69f7e0e67",
    "ppo_position_s2": "b33ab3ba481ba159",
    "ppo_position_s3": "ab4e3eafd4b01f6a",
    "ppo_unjam_s1": "e1b8acff44300c91",
    "ppo_unjam_s2": "735a7d5007c65851",
    "ppo_unjam_s3": "79cf40d5f95e2b7c",
    "random_position_ppo_full_s1": "9f291d3097527f55",
    "random_position_ppo_full_s2": "290b8e17e6e4e8a8",
    "random_position_ppo_full_s3": "c9587f21d89ccbe2",
    "random_position_sac_full_s1": "12c221859b21ee54",
    "random_position_sac_full_s2": "742dec5b5548f009",
    "random_position_sac_full_s3": "778b7f2a3cf81d11",
    "random_position_v1_imitate_probe_s1": "ab60850ada3514fc",
    "random_position_v1_imitate_probe_s2": "ab60850ada3514fc",
    "random_position_v1_imitate_probe_s3": "ab60850ada3514fc",
    "random_position_v1_sac_full_s1": "ec7746df0d9cff41",
    "random_position_v1_sac_full_s2": "687f8d0403bf69ae",
    "random_position_v1_sac_full_s3": "37784b9778ca1240",
    "random_position_v1_sac_probe_s1": "f05f10e4ac6ca25a",
    "random_position_v1_sac_probe_s2": "0d7cf4c7cc70d76e",
    "random_position_v1_sac_probe_s3": "8f8d4d8ffba74563",
    "random_unjam_ppo_full_s1": "f371a800ef049ad8",
    "random_unjam_ppo_full_s2": "c950c6157d4de934",
    "random_unjam_ppo_full_s3": "a5d692539fa1a7f7",
    "random_unjam_ppo_lstm_partial_s1": "445b3e5eb28d2d6a",
    "random_unjam_ppo_lstm_partial_s2": "f67ae73bb572b699",
    "random_unjam_ppo_lstm_partial_s3": "f274071b1fd28bb0",
    "random_unjam_ppo_partial_s1": "0702646f2b861d7d",
    "random_unjam_ppo_partial_s2": "a8018adbbcc8f863",
    "random_unjam_ppo_partial_s3": "f35da3dedce192d5",
    "random_unjam_sac_full_pairs512_s1": "6e9f235864b050fc",
    "random_unjam_sac_full_s1": "bddd4b86ffcbc8a2",
    "random_unjam_sac_full_s2": "2f148802e97dedd7",
    "random_unjam_sac_full_s3": "3f44526aef78b10a",
    "random_unjam_sac_partial_s1": "9517c6359f8acc1f",
    "random_unjam_sac_partial_s2": "7df5923738aad9b5",
    "random_unjam_sac_partial_s3": "c1ac92e595e5dcdd",
    "random_unjam_v1_ppo_partial_s1": "0a46df3445ce9936",
    "random_unjam_v1_ppo_partial_s2": "bca5ee496803502d",
    "random_unjam_v1_ppo_partial_s3": "7f253a896f7c3cde",
    "random_unjam_v1_sac_full_s1": "e0c29ae3ff0d3018",
    "random_unjam_v1_sac_full_s2": "dd4d8abae450a772",
    "random_unjam_v1_sac_full_s3": "9c4be856303aa9be",
    "random_unjam_v1_sac_partial_s1": "cda0958b93361691",
    "random_unjam_v1_sac_partial_s2": "1871dbab9d0b555b",
    "random_unjam_v1_sac_partial_s3": "2a54fbe3b1eb7c46",
    "random_unjam_v1_sac_probe_s1": "c4f00632635daf40",
    "random_unjam_v1_sac_probe_s2": "b1c66e2b82001a03",
    "random_unjam_v1_sac_probe_s3": "4a749f5b84a9c1ef",
    "sac_position_s1": "13fec68974c763ef",
    "sac_position_s2": "4922244423392fa9",
    "sac_position_s3": "3d768b086e3d3355",
    "sac_unjam_s1": "56669a6e488906dc",
    "sac_unjam_s2": "1bf4f0403b12ca02",
    "sac_unjam_s3": "6496f9b34ca854fa",
}

#: Digests of the statistics of the model directories written as JSON from the start (no pickle
#: ever), recorded when they were committed.
JSON_STATISTICS = {
    "random_position_v1_sac_free_probe_s1": "7b2de8105eba318e",
    "random_position_v1_sac_free_probe_s2": "b54c1a0f917c42b9",
    "random_position_v1_sac_free_probe_s3": "e41e3e8b074d4f1c",
    "random_position_v1_sac_released_s1": "4b449b372fe247b6",
    "random_position_v1_sac_released_s2": "58e11a167cbf1f77",
    "random_position_v1_sac_released_s3": "612887cd8fdde76f",
    "random_unjam_v1_sac_free_probe_s1": "f2970391e967f621",
    "random_unjam_v1_sac_free_probe_s2": "b03234bacdad8c2c",
    "random_unjam_v1_sac_free_probe_s3": "9d3f42342b16b6fd",
    "random_unjam_v1_sac_log_start_s1": "ddf7a4ccc1df63f7",
    "random_unjam_v1_sac_released_s1": "b936680864bfd041",
    "random_unjam_v1_sac_released_s2": "dad777253bee7b84",
    "random_unjam_v1_sac_released_s3": "64c66cd616dab79f",
}

#: What the evaluating parser gave for each committed hyperparameter file: (run settings, algorithm kwargs).
OLD_PARSE = {
    "ppo_lstm_random_unjam_partial.yml": ({"n_envs": 16, "n_timesteps": 150000.0, "policy": "MlpLstmPolicy",
        "normalize": {"norm_obs": True, "norm_reward": True}, "env_kwargs": {"observation": "partial"}},
        {"n_steps": 64, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate":
        0.0003, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "policy_kwargs":
        {"log_std_init": -3.5, "ortho_init": True, "lstm_hidden_size": 64, "n_lstm_layers": 1, "shared_lstm": False,
        "enable_critic_lstm": True, "net_arch": {"pi": [64], "vf": [64]}}}),
    "ppo_position.yml": ({"n_envs": 16, "n_timesteps": 300000.0, "policy": "MlpPolicy", "normalize": {"norm_obs":
        True, "norm_reward": True}},
        {"n_steps": 128, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate":
        0.0003, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "policy_kwargs":
        {"log_std_init": -2.0, "ortho_init": True, "activation_fn": nn.Tanh, "net_arch": {"pi": [64, 64], "vf": [64,
        64]}}}),
    "ppo_random_position.yml": ({"n_envs": 16, "n_timesteps": 150000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}},
        {"n_steps": 128, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate":
        0.0003, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "policy_kwargs":
        {"log_std_init": -2.0, "ortho_init": True, "activation_fn": nn.Tanh, "net_arch": {"pi": [128, 128], "vf":
        [128, 128]}}}),
    "ppo_random_unjam.yml": ({"n_envs": 16, "n_timesteps": 150000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}},
        {"n_steps": 64, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate":
        0.0003, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "policy_kwargs":
        {"log_std_init": -3.5, "ortho_init": True, "activation_fn": nn.Tanh, "net_arch": {"pi": [128, 128], "vf":
        [128, 128]}}}),
    "ppo_random_unjam_partial.yml": ({"n_envs": 16, "n_timesteps": 150000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}, "env_kwargs": {"observation": "partial"}},
        {"n_steps": 64, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate":
        0.0003, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "policy_kwargs":
        {"log_std_init": -3.5, "ortho_init": True, "activation_fn": nn.Tanh, "net_arch": {"pi": [128, 128], "vf":
        [128, 128]}}}),
    "ppo_random_unjam_v1_partial.yml": ({"n_envs": 16, "n_timesteps": 40000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}, "env_kwargs": {"observation": "partial"}},
        {"n_steps": 128, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate":
        0.0002418, "clip_range": 0.2, "ent_coef": 0.001, "vf_coef": 0.5, "max_grad_norm": 0.5, "policy_kwargs":
        {"log_std_init": -2.417, "ortho_init": True, "activation_fn": nn.Tanh, "net_arch": {"pi": [128, 128], "vf":
        [128, 128]}}}),
    "ppo_unjam.yml": ({"n_envs": 16, "n_timesteps": 50000.0, "policy": "MlpPolicy", "normalize": {"norm_obs": True,
        "norm_reward": True}},
        {"n_steps": 64, "batch_size": 256, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate":
        0.0003, "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "policy_kwargs":
        {"log_std_init": -3.5, "ortho_init": True, "activation_fn": nn.Tanh, "net_arch": {"pi": [64, 64], "vf": [64,
        64]}}}),
    "sac_position.yml": ({"n_envs": 8, "n_timesteps": 50000.0, "policy": "MlpPolicy", "normalize": {"norm_obs":
        True, "norm_reward": True}},
        {"learning_rate": 0.0003, "buffer_size": 100000, "learning_starts": 1000, "batch_size": 256, "tau": 0.005,
        "gamma": 0.99, "train_freq": 1, "gradient_steps": 8, "ent_coef": "auto", "target_entropy": -3.0,
        "policy_kwargs": {"net_arch": [64, 64]}}),
    "sac_random_position.yml": ({"n_envs": 8, "n_timesteps": 100000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}},
        {"learning_rate": 0.0003, "buffer_size": 100000, "learning_starts": 1000, "batch_size": 256, "tau": 0.005,
        "gamma": 0.99, "train_freq": 1, "gradient_steps": 8, "ent_coef": "auto", "target_entropy": -3.0,
        "policy_kwargs": {"net_arch": [128, 128]}}),
    "sac_random_position_v1.yml": ({"n_envs": 8, "n_timesteps": 50000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}},
        {"learning_rate": 0.0003, "buffer_size": 100000, "learning_starts": 1000, "batch_size": 256, "tau": 0.005,
        "gamma": 0.99, "train_freq": 1, "gradient_steps": 8, "ent_coef": "auto", "target_entropy": -3.0,
        "policy_kwargs": {"net_arch": [128, 128]}}),
    "sac_random_unjam.yml": ({"n_envs": 8, "n_timesteps": 100000.0, "policy": "MlpPolicy", "normalize": {"norm_obs":
        True, "norm_reward": True}},
        {"learning_rate": 0.0003, "buffer_size": 100000, "learning_starts": 1000, "batch_size": 256, "tau": 0.005,
        "gamma": 0.99, "train_freq": 1, "gradient_steps": 8, "ent_coef": "auto", "target_entropy": -3.0,
        "policy_kwargs": {"net_arch": [128, 128]}}),
    "sac_random_unjam_partial.yml": ({"n_envs": 8, "n_timesteps": 100000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}, "env_kwargs": {"observation": "partial"}},
        {"learning_rate": 0.0003, "buffer_size": 100000, "learning_starts": 1000, "batch_size": 256, "tau": 0.005,
        "gamma": 0.99, "train_freq": 1, "gradient_steps": 8, "ent_coef": "auto", "target_entropy": -3.0,
        "policy_kwargs": {"net_arch": [128, 128]}}),
    "sac_random_unjam_v1.yml": ({"n_envs": 8, "n_timesteps": 30000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}},
        {"learning_rate": 0.000952, "buffer_size": 100000, "learning_starts": 1000, "batch_size": 256, "tau": 0.005,
        "gamma": 0.9, "train_freq": 1, "gradient_steps": 8, "ent_coef": "auto", "target_entropy": -2.0,
        "policy_kwargs": {"net_arch": [64, 64]}}),
    "sac_random_unjam_v1_partial.yml": ({"n_envs": 8, "n_timesteps": 30000.0, "policy": "MlpPolicy", "normalize":
        {"norm_obs": True, "norm_reward": True}, "env_kwargs": {"observation": "partial"}},
        {"learning_rate": 0.000952, "buffer_size": 100000, "learning_starts": 1000, "batch_size": 256, "tau": 0.005,
        "gamma": 0.9, "train_freq": 1, "gradient_steps": 8, "ent_coef": "auto", "target_entropy": -2.0,
        "policy_kwargs": {"net_arch": [64, 64]}}),
    "sac_unjam.yml": ({"n_envs": 8, "n_timesteps": 40000.0, "policy": "MlpPolicy", "normalize": {"norm_obs": True,
        "norm_reward": True}},
        {"learning_rate": 0.0003, "buffer_size": 100000, "learning_starts": 1000, "batch_size": 256, "tau": 0.005,
        "gamma": 0.99, "train_freq": 1, "gradient_steps": 8, "ent_coef": "auto", "target_entropy": -3.0,
        "policy_kwargs": {"net_arch": [64, 64]}}),
}


# ---------------------------------------------------------------------------------- committed models
def actions_of(pol, task: str, kw: dict) -> np.ndarray:
    """The recording's actions: 4 half-cycles (or the episode) of eval entries 0-2, then one batch
    of 8 observations uniform in [-1, 1] (probe policies: with a random previous view)."""
    env = make_env(task, **kw)
    acts = []
    for i in (0, 1, 2):
        obs, _ = env.reset(options={"bank": "eval", "index": i})
        state, start = None, True
        for _ in range(4):
            a, state = pol.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
            a = np.asarray(a, dtype=np.float32).reshape(-1)
            acts.append(a.copy())
            obs, _, term, trunc, _ = env.step(a)
            start = False
            if term or trunc:
                break
    d = env.observation_space.shape[0]
    rng = np.random.default_rng(7)
    X = rng.uniform(-1, 1, (8, d)).astype(np.float32)
    if type(pol).__name__ == "ProbeFirstPolicy":
        a, _ = pol.predict(X, state=rng.uniform(-1, 1, (8, d)).astype(np.float32), episode_start=np.zeros(8, bool))
    else:
        a, _ = pol.predict(X, state=None, episode_start=np.ones(8, bool))
    acts.append(np.asarray(a, dtype=np.float32).reshape(-1))
    env.close()
    return np.concatenate(acts).astype(np.float32)


@pytest.mark.parametrize("name", sorted(ACTIONS))
def test_a_committed_model_acts_as_before(name):
    torch.set_num_threads(1)
    path = MODELS / name / "model.zip"
    run = run_summary(path)
    task, kw = run["args"]["task"], {k: v for k, v in run["env_kwargs"].items() if k != "bank_file"}
    pol = load_sb3_policy(str(path), task, kw)
    got = actions_of(pol, task, kw)
    want = np.array([float.fromhex(x) for x in ACTIONS[name].split()], dtype=np.float32)
    if torch.backends.cpu.get_cpu_capability() == RECORDED_CPU:
        assert got.tobytes() == want.tobytes(), name
    else:
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-8)
    # SB3's own (unpickling) load of the same archive, with the same statistics: bit for bit
    pol.model = ALGO_CLASSES[run["args"]["algo"]].load(str(path), device="cpu")  # our own committed file
    assert actions_of(pol, task, kw).tobytes() == got.tobytes(), name


def _stats_digest(st: dict) -> str:
    import hashlib

    h = hashlib.sha256()
    h.update(repr((bool(st["norm_obs"]), bool(st["norm_reward"]))).encode())
    for k in ("clip_obs", "clip_reward", "gamma", "epsilon"):
        h.update(float(st[k]).hex().encode())
    for k in ("obs_rms", "ret_rms"):
        r = st[k]
        for v in (r["mean"], r["var"]):
            a = np.array(v, dtype=np.float64).reshape(r["shape"])
            h.update(f"{a.shape}{a.dtype}".encode() + a.tobytes())
        h.update(float(r["count"]).hex().encode())
    return h.hexdigest()[:16]


def test_every_committed_model_directory_is_in_the_new_format():
    """No pickle; every manifest checks and names its files with their digests; the statistics
    are the pickled ones bit for bit (``STATISTICS``: recorded from the pickles), or the committed
    ones (``JSON_STATISTICS``)."""
    dirs = sorted(p.parent for p in MODELS.glob("*/model.zip"))
    assert len(dirs) == 61 + len(JSON_STATISTICS) and not list(MODELS.glob("*/vecnormalize.pkl"))
    seen = set()
    for d in dirs:
        run, man = M.read_manifest(d / "model.zip")
        for role in run["files"]:
            M.read_named(d, run, role, str(man))
        if "vecnormalize" in run["files"]:
            st = M.check_vecnormalize_state(json.loads((d / "vecnormalize.json").read_text()), d.name)
            assert _stats_digest(st) == {**STATISTICS, **JSON_STATISTICS}[d.name], d.name
            seen.add(d.name)
    assert seen == set(STATISTICS) | set(JSON_STATISTICS)


# ---------------------------------------------------------------------------------- the tampering matrix
@pytest.fixture
def subject(tmp_path):
    d = tmp_path / SUBJECT
    shutil.copytree(MODELS / SUBJECT, d, ignore=shutil.ignore_patterns("eval"))
    return d


def _manifest(d: Path) -> dict:
    return json.loads((d / "run.json").read_text())


def _write_manifest(d: Path, run: dict) -> None:
    (d / "run.json").write_text(json.dumps(run, indent=2))


def _resign(d: Path, role: str = "model") -> None:
    """Update the manifest's digest of a file (as someone who crafted both would)."""
    run = _manifest(d)
    run["files"][role]["sha256"] = M.sha256_file(d / run["files"][role]["path"])
    _write_manifest(d, run)


def _edit_archive(d: Path, edit) -> None:
    """Rewrite model.zip with ``edit(members)`` applied to {name: bytes}, and re-sign it."""
    with zipfile.ZipFile(d / "model.zip") as z:
        members = {n: z.read(n) for n in z.namelist()}
    edit(members)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    (d / "model.zip").write_bytes(buf.getvalue())
    _resign(d)


def _edit_data(edit):
    def apply(members):
        data = json.loads(members["data"])
        edit(data)
        members["data"] = json.dumps(data).encode()
    return apply


def _pickled(obj) -> dict:
    return {":type:": "<class 'object'>", ":serialized:": base64.b64encode(pickle.dumps(obj)).decode()}


def _edit_run(edit):
    def apply(d, marker):
        run = _manifest(d)
        edit(run)
        _write_manifest(d, run)
    return apply


def _set(path: str, value):
    def edit(run):
        *head, last = path.split(".")
        x = run
        for k in head:
            x = x[k]
        x[last] = value
    return edit


def _del(path: str):
    def edit(run):
        *head, last = path.split(".")
        x = run
        for k in head:
            x = x[k]
        del x[last]
    return edit


def _truncate(name):
    def apply(d, marker):
        b = (d / name).read_bytes()
        (d / name).write_bytes(b[:len(b) // 2])
    return apply


def _delete(name):
    return lambda d, marker: (d / name).unlink()


def _foreign(name):
    return lambda d, marker: shutil.copy2(MODELS / FOREIGN / name, d / name)


def _foreign_resigned(name, role, src=FOREIGN):
    def apply(d, marker):
        shutil.copy2(MODELS / src / name, d / name)
        _resign(d, role)
    return apply


def _crafted_field(key):
    return lambda d, marker: _edit_archive(d, _edit_data(lambda data: data.__setitem__(key, _pickled(Payload(marker)))))


def _crafted_readable(key):
    """A pickled field whose readable copy is SB3's but whose pickle is a payload."""
    def apply(d, marker):
        def edit(data):
            data[key] = {**data[key], ":serialized:": _pickled(Payload(marker))[":serialized:"]}
        _edit_archive(d, _edit_data(edit))
    return apply


def _crafted_weights(d, marker):
    def edit(members):
        buf = io.BytesIO()
        torch.save({"x": Payload(marker)}, buf)
        members["policy.pth"] = buf.getvalue()
    _edit_archive(d, edit)


def _crafted_pickle_beside(d, marker):
    (d / "vecnormalize.pkl").write_bytes(pickle.dumps(Payload(marker)))


def _crafted_pickle_named(d, marker):
    (d / "vecnormalize.json").unlink()
    (d / "vecnormalize.pkl").write_bytes(pickle.dumps(Payload(marker)))
    run = _manifest(d)
    run["files"]["vecnormalize"] = {"path": "vecnormalize.pkl", "sha256": M.sha256_file(d / "vecnormalize.pkl")}
    _write_manifest(d, run)


def _stats_edit(edit):
    def apply(d, marker):
        st = json.loads((d / "vecnormalize.json").read_text())
        edit(st)
        (d / "vecnormalize.json").write_text(json.dumps(st))
        _resign(d, "vecnormalize")
    return apply


def _stats_text(text):
    def apply(d, marker):
        (d / "vecnormalize.json").write_text(text)
        _resign(d, "vecnormalize")
    return apply


def _raw_run(text):
    return lambda d, marker: (d / "run.json").write_text(text)


CASES = {
    # the manifest
    "run.json deleted": (_delete("run.json"), ["no manifest", "model.zip"]),
    "run.json truncated": (_truncate("run.json"), ["run.json", "not valid JSON", "truncated"]),
    "run.json invalid": (_raw_run("{'args': 1}"), ["run.json", "not valid JSON"]),
    "run.json a list": (_raw_run("[1, 2]"), ["run.json", "expected a JSON object", "list"]),
    "run.json NaN": (_edit_run(_set("wall_s", float("nan"))), ["run.json", "NaN"]),
    "run.json unknown key": (_edit_run(_set("exec", "x")), ["run.json", "unknown key 'exec'"]),
    "args not a mapping": (_edit_run(_set("args", "x")), ["run.json", "args: expected a mapping"]),
    "args unknown": (_edit_run(_set("args.payload", 1)), ["run.json", "unknown argument 'payload'"]),
    "args.seed a string": (_edit_run(_set("args.seed", "1")), ["args.seed", "an integer"]),
    "args.task unknown": (_edit_run(_set("args.task", "nope")), ["args.task", "expected one of"]),
    "args.algo unknown": (_edit_run(_set("args.algo", "dqn")), ["args.algo", "expected one of"]),
    "env_kwargs a string": (_edit_run(_set("env_kwargs", "abc")), ["run.json", "env_kwargs: expected a mapping"]),
    "env_kwargs unknown": (_edit_run(_set("env_kwargs", {"nope": 1})), ["env_kwargs", "unknown env kwarg 'nope'"]),
    "env_kwargs bad value": (_edit_run(lambda r: (r["env_kwargs"].update(history=0), r["record"]["env_kwargs"].update(
        history=0))), ["env_kwargs", "history"]),
    "env_id of another task": (_edit_run(_set("env_id", "SliderChain-v0")), ["env_id", "random_unjam_v1"]),
    "task without its env_id": (_edit_run(_set("args.task", "random_position_v1")), ["env_id", "random_position_v1"]),
    "layout edited": (_edit_run(_set("env_kwargs", {"observation": "partial"})), ["observation", "partial"]),
    "probe edited": (_edit_run(_set("args.probe", 0.02)), ["record.probe", "0.02"]),
    "probe out of range": (_edit_run(lambda r: (r["args"].update(probe=1.0), r["record"].update(probe=1.0))),
                           ["args.probe", "probe must satisfy"]),
    "probe a string": (_edit_run(_set("args.probe", "5e-4")), ["args.probe", "a number"]),
    "frame_stack out of range": (_edit_run(_set("frame_stack", 0)), ["frame_stack", "1..64"]),
    "hyperparams crafted": (_edit_run(_set("hyperparams.policy_kwargs", "__import__('os').mkdir('MARKER')")),
                            ["hyperparams", "policy_kwargs", "not a literal"]),
    "no digests": (_edit_run(_del("files")), ["missing files", "convert"]),
    "digest malformed": (_edit_run(_set("files.model.sha256", "abc")), ["files.model", "sha256"]),
    "file outside the directory": (_edit_run(_set("files.model.path", "../model.zip")), ["files.model", "file name"]),
    "another model named": (_edit_run(_set("files.model.path", "other.zip")), ["names the model", "other.zip"]),
    "unknown role": (_edit_run(_set("files.code", {"path": "x.py", "sha256": "0" * 64})), ["unknown role 'code'"]),
    # the archive
    "model.zip deleted": (_delete("model.zip"), ["no such model file"]),
    "model.zip truncated": (_truncate("model.zip"), ["model.zip", "sha256 differs"]),
    "model.zip foreign": (_foreign("model.zip"), ["model.zip", "sha256 differs"]),
    "model.zip truncated, re-signed": (lambda d, m: (_truncate("model.zip")(d, m), _resign(d)),
                                       ["model.zip", "a truncated file?"]),
    "model.zip of another task, re-signed": (_foreign_resigned("model.zip", "model", "random_position_v1_sac_full_s1"),
                                             ["observation_space", "shape"]),
    "crafted pickled field": (_crafted_field("_last_obs"), ["_last_obs", "posix.mkdir", "refused"]),
    "crafted pickle behind SB3's readable copy": (_crafted_readable("policy_class"), ["policy_class", "mkdir"]),
    "crafted unknown pickled field": (_crafted_field("action_noise"), ["action_noise", "pickled object", "refused"]),
    "crafted plain field": (lambda d, m: _edit_archive(d, _edit_data(lambda x: x.__setitem__("predict", "x"))),
                            ["'predict'", "not one of"]),
    "crafted policy keyword": (lambda d, m: _edit_archive(d, _edit_data(
        lambda x: x["policy_kwargs"].__setitem__("features_extractor_class", "os.system"))),
                               ["policy_kwargs", "unknown policy keyword"]),
    "crafted space shape": (lambda d, m: _edit_archive(d, _edit_data(
        lambda x: x["observation_space"].__setitem__("_shape", [10]))), ["observation_space", "(10,)"]),
    "crafted weights": (_crafted_weights, ["model.zip", "not a loadable SAC model", "Weights only"]),
    "data not JSON": (lambda d, m: _edit_archive(d, lambda mem: mem.__setitem__("data", b"\x80{")),
                      ["data", "not UTF-8"]),
    # the statistics
    "vecnormalize.json deleted": (_delete("vecnormalize.json"), ["vecnormalize.json", "missing"]),
    "vecnormalize.json truncated": (_truncate("vecnormalize.json"), ["vecnormalize.json", "sha256 differs"]),
    "vecnormalize.json foreign": (_foreign("vecnormalize.json"), ["vecnormalize.json", "sha256 differs"]),
    "vecnormalize.json of another layout, re-signed": (
        _foreign_resigned("vecnormalize.json", "vecnormalize", "random_unjam_v1_sac_full_s1"), ["shape [33]", "[66]"]),
    "vecnormalize.json not JSON": (_stats_text("{nan"), ["vecnormalize.json", "not valid JSON"]),
    "statistics NaN": (_stats_text('{"gamma": NaN}'), ["vecnormalize.json", "NaN"]),
    "statistics a list": (_stats_text("[]"), ["vecnormalize.json", "expected a mapping"]),
    "statistics unknown key": (_stats_edit(lambda s: s.__setitem__("code", 1)), ["unknown ['code']"]),
    "statistics negative variance": (_stats_edit(lambda s: s["obs_rms"]["var"].__setitem__(0, -1.0)), ["var", ">= 0"]),
    "statistics short": (_stats_edit(lambda s: s["obs_rms"]["mean"].pop()), ["obs_rms: mean", "66 finite numbers"]),
    "statistics clip 0": (_stats_edit(lambda s: s.__setitem__("clip_obs", 0)), ["clip_obs", "> 0"]),
    "statistics unnamed": (_edit_run(lambda r: r["files"].pop("vecnormalize")), ["vecnormalize.json", "does not name"]),
    "crafted pickle beside": (_crafted_pickle_beside, ["vecnormalize.pkl", "does not name"]),
    "crafted pickle named": (_crafted_pickle_named, ["vecnormalize.pkl", "pickle", "runs any code", "trust_pickle"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_tampered_model_directory_is_refused_in_one_line(case, subject, marker):
    tamper, words = CASES[case]
    tamper(subject, marker)
    with pytest.raises(ValueError) as e:
        load_sb3_policy(str(subject / "model.zip"), "random_unjam_v1")
    one_line(e, *words)


def test_the_untampered_copy_loads(subject):
    pol = load_sb3_policy(str(subject / "model.zip"), "random_unjam_v1", {})
    assert type(pol).__name__ == "ProbeFirstPolicy" and pol.probe == 5e-4


@pytest.mark.parametrize("kwargs, words", [
    ({"task": "random_position_v1"}, ["task 'random_unjam_v1'", "not of 'random_position_v1'"]),
    ({"task": "random_unjam_v1", "env_kwargs": {"observation": "partial"}}, ["'full' observation", "'partial'"]),
    ({"task": "random_unjam_v1", "env_kwargs": {"history": 4}}, ["env kwargs {}", "{'history': 4}"]),
    ({"task": "random_unjam_v1", "frame_stack": 2}, ["1 stacked", "not of 2"]),
])
def test_a_model_is_not_evaluated_on_another_task_or_layout(kwargs, words):
    with pytest.raises(ValueError) as e:
        load_sb3_policy(str(MODELS / SUBJECT / "model.zip"), **kwargs)
    one_line(e, *words)


def test_a_malformed_run_json_is_a_one_line_error_for_the_evaluation_too(subject):
    """run_summary (the evaluation's reading of a model's env kwargs) checks it as the loader does."""
    (subject / "run.json").write_text('{"args": "x"')
    with pytest.raises(ValueError) as e:
        run_summary(subject / "model.zip")
    one_line(e, "run.json", "not valid JSON")
    _write_manifest(subject, {**_manifest(MODELS / SUBJECT), "env_kwargs": "abc"})
    with pytest.raises(ValueError) as e:
        run_summary(subject)
    one_line(e, "env_kwargs", "mapping")


# ---------------------------------------------------------------------------------- pickles: trusted only
def _pickle_of_json(d: Path) -> None:
    """An earlier version's ``vecnormalize.pkl`` of a model directory, made from its JSON."""
    from slider_env.sb3 import SB3VecEnv
    from slider_chain_agents.probe_first import ProbeFirstVecEnv

    venv = ProbeFirstVecEnv(SB3VecEnv.from_id("SliderChainRandom-v1", 1), 5e-4, 0.03)
    vn = M.load_vecnormalize(d / "vecnormalize.json", venv, training=True)
    vn.save(str(d / "vecnormalize.pkl"))


def test_a_pickle_is_read_only_when_trusted(subject):
    want = actions_of(load_sb3_policy(str(subject / "model.zip")), "random_unjam_v1", {})
    _pickle_of_json(subject)
    (subject / "vecnormalize.json").unlink()
    run = _manifest(subject)
    run["files"]["vecnormalize"] = {"path": "vecnormalize.pkl", "sha256": M.sha256_file(subject / "vecnormalize.pkl")}
    _write_manifest(subject, run)
    with pytest.raises(ValueError) as e:
        load_sb3_policy(str(subject / "model.zip"))
    one_line(e, "a pickle runs any code", "only if you made it yourself", "trust_pickle=True")
    pol = load_sb3_policy(str(subject / "model.zip"), trust_pickle=True)
    assert actions_of(pol, "random_unjam_v1", {}).tobytes() == want.tobytes()


def _old_format(d: Path) -> None:
    """The directory as an earlier version wrote it: a pickle, no digests."""
    _pickle_of_json(d)
    (d / "vecnormalize.json").unlink()
    run = _manifest(d)
    del run["files"]
    _write_manifest(d, run)


def test_the_converter_checks_the_statistics_and_needs_trust(subject, capsys):
    committed = (MODELS / SUBJECT / "vecnormalize.json").read_bytes()
    _old_format(subject)
    with pytest.raises(ValueError) as e:
        load_sb3_policy(str(subject / "model.zip"))
    one_line(e, "missing files", "convert the directory")
    with pytest.raises(ValueError) as e:
        M.convert_dir(subject)
    one_line(e, "vecnormalize.pkl", "a pickle runs any code", "--trust-pickle")
    assert M.main([str(subject)]) == 2 and "runs any code" in capsys.readouterr().err
    assert M.main(["--trust-pickle", str(subject)]) == 0
    assert (subject / "vecnormalize.json").read_bytes() == committed and not (subject / "vecnormalize.pkl").exists()
    assert _manifest(subject) == _manifest(MODELS / SUBJECT)  # the committed run.json: the same conversion
    assert M.main(["--trust-pickle", str(subject)]) == 0 and "already converted" in capsys.readouterr().out


def test_the_converter_refuses_a_crafted_pickle_without_trust(subject, marker):
    _old_format(subject)
    (subject / "vecnormalize.pkl").write_bytes(pickle.dumps(Payload(marker)))
    with pytest.raises(ValueError) as e:
        M.convert_dir(subject)
    one_line(e, "refused", "runs any code")


def test_the_statistics_round_trip_bit_for_bit(tmp_path):
    from slider_env.sb3 import SB3VecEnv
    from stable_baselines3.common.vec_env import VecNormalize

    vn = VecNormalize(SB3VecEnv.from_id("SliderChain-v0", 4), gamma=0.9, clip_obs=5.0)
    vn.reset()
    for _ in range(3):
        vn.step(np.random.default_rng(0).uniform(-1, 1, (4, 1)).astype(np.float32))
    M.save_vecnormalize(vn, tmp_path / "s.json")
    back = M.load_vecnormalize(tmp_path / "s.json", SB3VecEnv.from_id("SliderChain-v0", 1), training=True)
    assert M.same_statistics(vn, back) and back.gamma == 0.9 and back.clip_obs == 5.0
    vn.obs_rms.var[0] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        M.save_vecnormalize(vn, tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()


def test_a_replay_buffer_is_saved_without_pickle_and_checked(tmp_path):
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    box = spaces.Box(-1, 1, (3,), np.float32)
    rb = ReplayBuffer(16, box, spaces.Box(-1, 1, (1,), np.float32), n_envs=2)
    for i in range(5):
        o = np.full((2, 3), i, np.float32)
        rb.add(o, o + 1, np.zeros((2, 1), np.float32), np.ones(2), np.zeros(2), [{}, {}])
    M.save_replay_buffer(rb, tmp_path / "rb.npz")
    fresh = ReplayBuffer(16, box, spaces.Box(-1, 1, (1,), np.float32), n_envs=2)
    M.load_replay_buffer(fresh, tmp_path / "rb.npz")
    assert fresh.pos == rb.pos and np.array_equal(fresh.observations, rb.observations)
    small = ReplayBuffer(8, box, spaces.Box(-1, 1, (1,), np.float32), n_envs=2)
    with pytest.raises(ValueError) as e:
        M.load_replay_buffer(small, tmp_path / "rb.npz")
    one_line(e, "rb.npz", "observations", "shape")
    np.savez(tmp_path / "obj.npz", observations=np.array([Payload(tmp_path / "x")], dtype=object))
    with pytest.raises(ValueError) as e:
        M.load_replay_buffer(fresh, tmp_path / "obj.npz")
    one_line(e, "obj.npz")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("kind", ["supervised", "model", "probe-read"])
@pytest.mark.parametrize("suffix", [".pkl", ".npz"])
def test_the_learned_baselines_read_no_pickle_even_of_the_right_digest(tmp_path, marker, kind, suffix):
    """The model file of a supervised, model-based or probe-and-read spec is arrays: a crafted
    pickle there, under either name and with the digest its spec names, is refused in one line
    and runs nothing; a wrong digest is refused before the file is parsed."""
    from slider_chain_agents.probe_policies import ProbeReader

    cls = {"supervised": B.Supervised, "model": B.ModelPolicy, "probe-read": ProbeReader}[kind]
    dec = B.ObservationDecoder.for_task("random_unjam_v1")
    p = tmp_path / f"model{suffix}"
    p.write_bytes(pickle.dumps(Payload(marker)))
    with pytest.raises(ValueError) as e:
        cls(dec, str(p), digest=B.file_digest(p))
    one_line(e, str(p), "pickle", "never read")
    with pytest.raises(ValueError) as e:
        cls(dec, str(p), digest="0" * 20)
    one_line(e, str(p), "digest")


def test_the_learned_baselines_refuse_array_files_of_another_shape(tmp_path):
    """An array file of the wrong ensembles or widths: one line naming the file."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    from slider_chain_agents.probe_policies import ProbeReader
    from slider_chain_agents.trees import TreeEnsemble, save_ensembles

    dec = B.ObservationDecoder.for_task("random_unjam_v1")
    r = np.random.default_rng(0)
    t = TreeEnsemble.from_sklearn(HistGradientBoostingRegressor(max_iter=5).fit(r.normal(size=(64, 4)), r.normal(size=64)))
    p = tmp_path / "m.npz"
    save_ensembles(p, {"model": t})
    for cls in (B.Supervised, ProbeReader):
        with pytest.raises(ValueError) as e:
            cls(dec, str(p))
        one_line(e, str(p), "reads 4 features")
    with pytest.raises(ValueError) as e:
        B.ModelPolicy(dec, str(p))
    one_line(e, str(p), "q<level>")
    save_ensembles(p, {"q0.1": t, "q0.5": t})
    with pytest.raises(ValueError) as e:
        B.ModelPolicy(dec, str(p))
    one_line(e, str(p), "at least 3")


# ---------------------------------------------------------------------------------- training writes data
def test_training_writes_no_pickle_and_its_checkpoints_load(tmp_path):
    out = tmp_path / "run"
    train(Args(algo="ppo", task="unjam", total_timesteps=128, num_envs=4, seed=1, out=str(out),
               overrides={"n_steps": 16, "batch_size": 32, "n_epochs": 1}, eval_freq=64, eval_envs=4,
               n_eval_episodes=4, checkpoint_freq=64, progress_bar=False))
    assert not list(out.rglob("*.pkl"))
    run, _ = M.read_manifest(out / "model.zip")
    assert set(run["files"]) == {"model", "vecnormalize"}
    models = [out / "model.zip", *sorted((out / "checkpoints").glob("*_steps.zip")), out / "best" / "best_model.zip"]
    assert len(models) == 4
    for model in models:
        pol = load_sb3_policy(str(model), "unjam", {})
        assert pol.vecnormalize is not None and pol.predict(np.zeros(33, np.float32))[0].shape == (1,)


# ---------------------------------------------------------------------------------- hyperparameter files
def _same(a, b) -> bool:
    """Equal, with the same types all the way down (1.5e5 is not 150000, a tuple not a list)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def test_the_committed_hyperparameter_files_parse_as_before():
    import yaml

    files = sorted(p.name for p in HYPERPARAMS.glob("*.yml"))
    assert files == sorted(OLD_PARSE)
    for name in files:
        algo = "ppo_lstm" if name.startswith("ppo_lstm") else name.split("_")[0]
        env_id = next(iter(yaml.safe_load((HYPERPARAMS / name).read_text())))
        got = resolve_hyperparams(load_hyperparams(HYPERPARAMS / name, env_id), algo)
        assert _same(got, OLD_PARSE[name]), name


CRAFTED = [
    "dict(x=nn.Module.__init__.__globals__['sys'].modules['os'].mkdir('MARKER'))",
    "__import__('os').mkdir('MARKER')",
    "dict(net_arch=[64], activation_fn=(lambda: __import__('os').mkdir('MARKER'))())",
    "dict(activation_fn=nn.Module)",
    "dict(net_arch=[64]) if __import__('os').mkdir('MARKER') else {}",
    "{**{'a': 1}}",
    "dict(**{'net_arch': [64]})",
    "[x for x in ().__class__.__base__.__subclasses__()]",
    "dict(net_arch=[64])[0]",
    "f'{1}'",
]


@pytest.mark.parametrize("text", CRAFTED)
def test_a_crafted_expression_is_parsed_never_run(text, tmp_path, monkeypatch, marker):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError) as e:
        parse_literal(text, "policy_kwargs")
    one_line(e, "policy_kwargs")
    with pytest.raises(ValueError) as e:
        check_overrides("ppo", {"policy_kwargs": text})
    one_line(e, "--set policy_kwargs")
    with pytest.raises(ValueError):
        check_overrides("sac", {"normalize": text})
    assert not (tmp_path / "MARKER").exists()


def test_literals_parse():
    assert parse_literal("dict(net_arch=dict(pi=[64, 64], vf=[64]), activation_fn=nn.ReLU, log_std_init=-2.5)") == {
        "net_arch": {"pi": [64, 64], "vf": [64]}, "activation_fn": parse_literal("nn.ReLU"), "log_std_init": -2.5}
    assert parse_literal("{'a': (1, None, True, 'x')}") == {"a": (1, None, True, "x")}


SECTION = "SliderChain-v0"
BASE = (HYPERPARAMS / "ppo_unjam.yml").read_text()


@pytest.mark.parametrize("edit, words", [
    (("gamma: 0.99", "gamma: .nan"), ["gamma", "expected a number > 0 and <= 1", "nan"]),
    (("gamma: 0.99", "gamma: 5.0"), ["gamma", "<= 1", "5.0"]),
    (("net_arch=dict(pi=[64, 64], vf=[64, 64])", "net_arch=[0]"), ["net_arch", "integers >= 1", "[0]"]),
    (("learning_rate: !!float 3e-4", "learning_rate: -1"), ["learning_rate", "> 0"]),
    (("learning_rate: !!float 3e-4", "learning_rate: lin_abc"), ["learning_rate", "lin_<x>"]),
    (("n_epochs: 10", "n_epochs: 2.5"), ["n_epochs", "an integer"]),
    (("n_epochs: 10", "n_epochs: true"), ["n_epochs", "an integer", "True"]),
    (("n_envs: 16", "n_envs: 100000000"), ["n_envs", "<= 4096"]),
    (("gamma: 0.99", "gamma: 0.99\n  env_kwargs: x"), ["env_kwargs", "expected a mapping"]),
    (("gamma: 0.99", "gamma: 0.99\n  env_kwargs: {nope: 1}"), ["env_kwargs", "unknown env kwarg 'nope'"]),
    (("gamma: 0.99", "gamma: 0.99\n  env_kwargs: {history: 0}"), ["env kwargs", "history"]),
    (("gamma: 0.99", "gamma: 0.99\n  env_kwargs: {bank: eval}"), ["unknown env kwarg 'bank'"]),
    (("gamma: 0.99", "gamma: 0.99\n  env_kwargs: {observation: partial}"), ["observation", "'partial'", "'full'"]),
    (("gamma: 0.99", "gamma: 0.99\n  replay_buffer_class: x"), ["replay_buffer_class", "unknown hyperparameter"]),
    (("gamma: 0.99", "gamma: 0.99\n  seed: 3"), ["seed", "unknown hyperparameter"]),
    (('"dict(norm_obs=True, norm_reward=True)"', '"dict(norm_obs=True, gamma=0.5)"'),
     ["normalize", "unknown VecNormalize argument 'gamma'"]),
    (('"dict(norm_obs=True, norm_reward=True)"', '"dict(norm_obs=True, clip_obs=-1)"'), ["clip_obs", "> 0"]),
    (("policy: 'MlpPolicy'", "policy: 'CnnPolicy'"), ["policy", "'MlpPolicy'"]),
    (("ortho_init=True", "ortho_init=True, optimizer_class=nn.Tanh"), ["unknown policy keyword 'optimizer_class'"]),
    (("activation_fn=nn.Tanh", "activation_fn=nn.Identity"), ["not a literal", "nn.Identity"]),
    ((f"{SECTION}:", "SliderChainPosition-v0:"), ["no section 'SliderChain-v0'", "SliderChainPosition-v0"]),
])
def test_a_bad_hyperparameter_file_is_refused_before_anything_is_built(edit, words, tmp_path):
    old, new = edit
    assert old in BASE
    (tmp_path / "hp.yml").write_text(BASE.replace(old, new, 1))
    out = tmp_path / "run"
    with pytest.raises(ValueError) as e:
        train(Args(algo="ppo", task="unjam", total_timesteps=64, hyperparams=str(tmp_path / "hp.yml"), out=str(out),
                   progress_bar=False))
    one_line(e, *words)
    assert not out.exists()


def test_a_crafted_hyperparameter_file_runs_no_code(tmp_path, monkeypatch, marker):
    monkeypatch.chdir(tmp_path)
    text = BASE.replace('"dict(log_std_init', '"dict(x=nn.Module.__init__.__globals__[\'sys\'].modules[\'os\']'
                        '.mkdir(\'MARKER\'), log_std_init', 1)
    (tmp_path / "hp.yml").write_text(text)
    with pytest.raises(ValueError) as e:
        train(Args(algo="ppo", task="unjam", total_timesteps=64, hyperparams=str(tmp_path / "hp.yml"),
                   out=str(tmp_path / "run"), progress_bar=False))
    one_line(e, "hp.yml", "policy_kwargs", "not a literal")
    assert not (tmp_path / "MARKER").exists()
