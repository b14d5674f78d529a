"""``slider-chain make-banks`` and ``slider-chain render`` (registered by ``slider_env.cli``)."""

from __future__ import annotations

import argparse
import time


def _cmd_make_banks(a) -> int:
    from ..cli import check_int, check_output_file, params_from_args
    from . import banks as B

    params = params_from_args(a)
    sizes = {"train": a.n_train, "eval": a.n_eval}
    for name, n in sizes.items():
        check_int(f"--n-{name}", n, 1, 1_000_000)
    check_int("--seed", a.seed, 0, 2**63 - 1)
    check_output_file("--out", a.out, create_parent=True)
    t0 = time.perf_counter()
    banks = B.make_banks(params, sizes, a.seed, progress=None)
    B.save_banks(a.out, banks, params, a.seed)
    wall = time.perf_counter() - t0
    for name, b in banks.items():
        print(f"{name:5s}: {len(b)} states, 2A0 in [{b.two_amp0.min():.6f}, {b.two_amp0.max():.6f}], "
              f"{int(b.half_cycles.sum())} half-cycles, attempts up to {int(b.entropy[:, 2].max()) + 1}")
    print(f"wrote {a.out} in {wall:.1f} s")
    return 0


def _parse_policy(spec: str, env):
    """'fixed:<2A>' | 'random' | path to an SB3 .zip -> callable(obs) -> action."""
    import numpy as np

    u = env.unwrapped
    if spec == "random":
        space = env.action_space
        return lambda obs: space.sample()
    if spec.startswith("fixed:"):
        try:
            two_amp = float(spec.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"--policy fixed:<2A> needs a number, got {spec!r}") from None
        a = u.action_for_two_amp(two_amp)
        return lambda obs: a.copy()
    if spec.endswith(".zip"):
        import os

        if not os.path.isfile(spec):
            raise ValueError(f"--policy: no such file {spec!r}")
        model = _load_sb3(spec)
        return lambda obs: np.asarray(model.predict(obs, deterministic=True)[0], dtype=np.float32)
    raise ValueError(f"--policy must be fixed:<2A>, random or a path to an SB3 .zip, got {spec!r}")


def _load_sb3(path):
    try:
        import stable_baselines3 as sb3
    except ImportError:
        raise ValueError("--policy PATH.zip needs stable-baselines3 (pip install slider-chain[rl])") from None
    errors = []
    for name in ("PPO", "SAC", "TD3", "A2C", "DDPG"):
        try:
            return getattr(sb3, name).load(path, device="cpu")
        except Exception as e:  # noqa: BLE001 - try the next algorithm
            errors.append(f"{name}: {type(e).__name__}")
    raise ValueError(f"--policy {path!r} is not a loadable SB3 model ({'; '.join(errors)})")


def _cmd_render(a) -> int:
    import gymnasium as gym

    import math

    from ..cli import check_int, check_output_file, check_seed
    from .registration import register_envs
    from .render import write_animation

    check_int("--episodes", a.episodes, 1, 10_000)
    if not (math.isfinite(a.fps) and 0 < a.fps <= 1000):
        raise ValueError(f"--fps must be a number with 0 < fps <= 1000, got {a.fps}")
    check_seed("--seed", a.seed)
    if a.index is not None:
        check_int("--index", a.index, 0)
    check_output_file("--out", a.out, suffixes=(".gif", ".mp4"), create_parent=True)
    register_envs()
    env_id = {"unjam": "SliderChain-v0", "position": "SliderChainPosition-v0"}[a.task]
    kw = {}
    if a.max_steps is not None:
        check_int("--max-steps", a.max_steps, 1, 1_000_000)
        kw["max_episode_steps"] = a.max_steps
    env = gym.make(env_id, render_mode="rgb_array", **kw)
    try:
        policy = _parse_policy(a.policy, env)
        env.action_space.seed(a.seed)
        frames = []
        lines = []
        for ep in range(a.episodes):
            options = {"bank": a.bank}
            if a.index is not None:
                options["index"] = a.index
            obs, info = env.reset(seed=a.seed + ep, options=options)
            frames.append(env.render())
            done = False
            ret = 0.0
            n = 0
            while not done:
                obs, r, term, trunc, info = env.step(policy(obs))
                frames.append(env.render())
                ret += r
                n += 1
                done = term or trunc
            for _ in range(max(1, int(a.fps))):  # hold the last frame ~1 s
                frames.append(frames[-1])
            u = env.unwrapped
            line = (f"episode {ep}: start {u.start_bank}[{u.start_index}], {n} half-cycles, return "
                    f"{ret:+.3f}, displacement {info['displacement']:.3f}, heat {info['heat_total']:.5f}")
            if "is_success" in info:
                line += f", success {info['is_success']}"
            lines.append(line)
    finally:
        env.close()
    written = write_animation(a.out, frames, a.fps)
    for line in lines:
        print(line)
    print(f"wrote {written} ({len(frames)} frames)")
    return 0


def register(subparsers) -> None:
    from ..cli import _add_chain_args
    from . import banks as B

    p = subparsers.add_parser(
        "make-banks", help="generate the banks of jammed start states of the environments",
        description="Generate the train and eval banks of jammed start states (see "
                    "slider_env/envs/banks.py). The shipped file: " + B.MAKE_COMMAND)
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--seed", type=int, default=B.DEFAULT_SEED, help="master seed")
    p.add_argument("--n-train", type=int, default=B.DEFAULT_SIZES["train"], help="train states")
    p.add_argument("--n-eval", type=int, default=B.DEFAULT_SIZES["eval"], help="eval states")
    _add_chain_args(p)
    p.set_defaults(func=_cmd_make_banks)

    p = subparsers.add_parser(
        "render", help="write an animation (GIF/MP4) of an episode of an environment",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--task", choices=["unjam", "position"], default="unjam")
    p.add_argument("--policy", default="fixed:0.011",
                   help="fixed:<2A> (a fixed amplitude), random, or PATH to an SB3 .zip")
    p.add_argument("--episodes", type=int, default=1, help="episodes (seeds seed, seed + 1, ...)")
    p.add_argument("--out", default="episode.gif", help=".gif or .mp4 (mp4 needs imageio-ffmpeg; "
                   "falls back to GIF)")
    p.add_argument("--seed", type=int, default=0, help="reset seed of the first episode")
    p.add_argument("--bank", choices=["train", "eval"], default="eval", help="start-state bank")
    p.add_argument("--index", type=int, default=None, help="bank entry (None: drawn with the seed)")
    p.add_argument("--max-steps", type=int, default=None,
                   help="max_episode_steps (None: the registration's 200)")
    p.add_argument("--fps", type=float, default=4.0, help="frames (half-cycles) per second")
    p.set_defaults(func=_cmd_render)
