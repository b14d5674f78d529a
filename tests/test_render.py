"""Rendering: rgb_array frames, ansi lines, the human window's headless error, `slider-chain render`."""

import time
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.passive_env_checker import env_render_passive_checker

import slider_env.cli as cli
from slider_env.envs import SliderChainEnv, register_envs
from slider_env.envs.render import DisplayUnavailableError, _mp4_plugin

register_envs()

@pytest.fixture
def main(monkeypatch):
    """slider_env.cli.main (in this process)."""
    def run(argv):
        return cli.main(argv)
    return run



@pytest.mark.parametrize("mode", ["rgb_array", "ansi"])
@pytest.mark.parametrize("env_id", ["SliderChain-v0", "SliderChainPosition-v0"])
def test_render_modes_pass_the_passive_checker(mode, env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id, render_mode=mode)
        env.reset(seed=0)
        first = env_render_passive_checker(env.unwrapped)
        env.step(env.unwrapped.action_for_two_amp(0.0105))
        second = env_render_passive_checker(env.unwrapped)
        env.close()
    if mode == "rgb_array":
        assert first.shape == (400, 640, 3) and first.dtype == np.uint8
        assert not np.array_equal(first, second)
        # the sliders are coloured: both blue-ish and red-ish pixels are present
        r, g, b = (second[..., k].astype(int) for k in range(3))
        assert np.any((r - b) > 60) and np.any((b - r) > 60)
    else:
        assert "reset" in first and "\n" not in first
        assert "theta=" in second and "jump=" in second and "\n" not in second


def test_rgb_frames_are_fast():
    env = SliderChainEnv(render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    t = time.perf_counter()
    for _ in range(20):
        env.render()
    assert (time.perf_counter() - t) / 20 < 0.05


def test_human_mode_needs_a_display():
    try:
        env = SliderChainEnv(render_mode="human")
    except DisplayUnavailableError as e:
        assert "display" in str(e) and "rgb_array" in str(e)
    else:  # a display is available: the window opens and closes
        env.reset(seed=0)
        env.close()


def test_render_without_mode_warns():
    env = SliderChainEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning):
        assert env.render() is None


def test_cli_render_gif(tmp_path, capsys, main):
    import imageio.v3 as iio

    out = tmp_path / "ep.gif"
    rc = main(["render", "--env", "SliderChain-v0", "--policy", "fixed:0.011", "--episodes", "2", "--out", str(out)])
    assert rc == 0 and out.is_file()
    frames = iio.imread(out, index=None)
    assert frames.shape[0] >= 4 and frames.shape[1:3] == (400, 640)
    text = capsys.readouterr().out
    assert "episode 1" in text and "wrote" in text


def test_cli_render_mp4_or_fallback(tmp_path, capsys, main):
    out = tmp_path / "ep.mp4"
    rc = main(["render", "--env", "SliderChainPosition-v0", "--policy", "random", "--out", str(out), "--max-steps", "3"])
    assert rc == 0
    if _mp4_plugin() is None:
        assert (tmp_path / "ep.gif").is_file() and "imageio-ffmpeg" in capsys.readouterr().err
    else:
        assert out.is_file()


@pytest.mark.parametrize("args", [["--policy", "fixed:x"], ["--policy", "nope"], ["--policy", "fixed:0.5"],
                                  ["--policy", "missing.zip"], ["--out", "x.png"], ["--episodes", "0"],
                                  ["--index", "999"]])
def test_cli_render_bad_input_exits_2(tmp_path, args, capsys, main):
    argv = ["render", "--out", str(tmp_path / "e.gif")] + args
    if "--out" in args:
        argv = ["render"] + args
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("slider-chain render: error:") and err.count("\n") == 1


def test_cli_render_sb3_policy(tmp_path, main):
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", SliderChainEnv(), n_steps=8, batch_size=8, seed=0, device="cpu")
    path = tmp_path / "ppo.zip"
    model.save(path)
    rc = main(["render", "--policy", str(path), "--out", str(tmp_path / "p.gif"), "--max-steps", "3"])
    assert rc == 0 and (tmp_path / "p.gif").is_file()
