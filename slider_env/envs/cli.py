"""``slider-chain make-banks`` and ``slider-chain render`` (registered by ``slider_env.cli``)."""

from __future__ import annotations

import argparse
import time


def _range(text: str):
    """'lo:hi' or a single value 'v' (a fixed parameter) -> (lo, hi)."""
    parts = text.split(":")
    if len(parts) not in (1, 2):
        raise argparse.ArgumentTypeError(f"expected LO:HI or a single value, got {text!r}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers LO:HI, got {text!r}") from None
    return (vals[0], vals[-1])


def _space(a):
    from ..checks import params_from_args
    from .context import ContextPoint, ContextSpace

    if a.context == "paper":
        return ContextPoint.of(params_from_args(a)), params_from_args(a)
    return ContextSpace(n_sliders=a.n_sliders, tan_alpha_range=a.tan_alpha_range, l0_range=a.l0_range,
                        friction_gap_range=a.friction_gap_range, mu_d_range=a.mu_d_range,
                        extrap_margin=a.extrap_margin), None


def _cmd_make_banks(a) -> int:
    import numpy as np

    from ..checks import check_int, check_output_file
    from . import banks as B

    space, params = _space(a)
    point = params is not None
    defaults = B.DEFAULT_SIZES if point else B.CONTEXT_DEFAULT_SIZES
    sizes = {k: (defaults[k] if getattr(a, f"n_{k}") is None else getattr(a, f"n_{k}")) for k in defaults}
    if point:
        if a.n_extrap:
            raise ValueError("--n-extrap is for --context random (a one-point space has no extrapolation set)")
        for name, n in sizes.items():
            check_int(f"--n-{name}", n, 1, 1_000_000)
    else:
        sizes = B.check_sizes(sizes, space)
    check_int("--seed", a.seed, 0, 2**31 - 1 if not point else 2**63 - 1)
    if a.workers is not None:
        check_int("--workers", a.workers, 1, 4096)
    out = check_output_file("--out", a.out, suffixes=(".npz",), create_parent=True)
    t0 = time.perf_counter()
    timings: list = []
    if a.from_file:
        if a.start != "settled":
            raise ValueError("--from settles the jammed banks of a file: it needs --start settled")
        banks, sp, meta = B.load_banks(a.from_file)
        if sp != space or B.file_start(meta) != "jammed":
            raise ValueError(f"--from {a.from_file!r} holds {B.file_start(meta)!r} banks of {sp.to_dict()}, "
                             f"not jammed banks of {space.to_dict()}")
        banks = B.settle_banks(space, banks)
        seed = int(meta["seed"])
    elif point:
        banks = B.make_banks(params, sizes, a.seed, progress=False if a.no_progress else True,
                             workers=a.workers or 1, start=a.start)
        seed = a.seed
    else:
        banks = B.make_context_banks(space, sizes, a.seed, engine=a.engine, workers=a.workers, address=a.address,
                                     progress=False if a.no_progress else True, timings=timings, start=a.start)
        seed = a.seed
    B.save_banks(out, banks, space, seed, a.start)
    wall = time.perf_counter() - t0
    for name, b in banks.items():
        t = np.array([s for n, s in timings if n == name])
        cost = f", {t.mean():.3f} s per entry on one worker (max {t.max():.3f})" if t.size else ""
        print(f"{name:6s}: {len(b)} entries, 2A0 in [{b.two_amp0.min():.6f}, {b.two_amp0.max():.6f}], "
              f"{int(b.half_cycles.sum())} half-cycles, attempts up to {int(b.entropy[:, -1].max()) + 1}{cost}")
    print(f"wrote {out} ({a.start} starts) in {wall:.1f} s")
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
    import stable_baselines3 as sb3

    errors = []
    for name in ("PPO", "SAC", "TD3", "A2C", "DDPG"):
        try:
            return getattr(sb3, name).load(path, device="cpu")
        except Exception as e:  # noqa: BLE001 - try the next algorithm
            errors.append(f"{name}: {type(e).__name__}")
    raise ValueError(f"--policy {path!r} is not a loadable SB3 model ({'; '.join(errors)})")


def _cmd_render(a) -> int:
    import gymnasium as gym

    from ..checks import check_float, check_int, check_output_file, check_seed
    from .registration import ENV_IDS, register_envs
    from .render import write_animation

    check_int("--episodes", a.episodes, 1, 10_000)
    check_float("--fps", a.fps, 0.0, 1000.0, low_open=True)
    check_seed("--seed", a.seed)
    if a.index is not None:
        check_int("--index", a.index, 0)
    if a.env not in ENV_IDS:
        raise ValueError(f"--env must be one of {tuple(ENV_IDS)}, got {a.env!r}")
    out = check_output_file("--out", a.out, suffixes=(".gif", ".mp4"), create_parent=True)
    register_envs()
    kw = {}
    if a.max_steps is not None:
        check_int("--max-steps", a.max_steps, 1, 1_000_000)
        kw["max_episode_steps"] = a.max_steps
    env = gym.make(a.env, render_mode="rgb_array", **kw)
    try:
        if a.bank not in env.unwrapped.banks:
            raise ValueError(f"--bank must be one of {tuple(env.unwrapped.banks)} for {a.env}, got {a.bank!r}")
        policy = _parse_policy(a.policy, env)
        env.action_space.seed(a.seed)
        frames, lines = [], []
        for ep in range(a.episodes):
            options = {"bank": a.bank}
            if a.index is not None:
                options["index"] = a.index
            obs, info = env.reset(seed=a.seed + ep, options=options)
            frames.append(env.render())
            done, ret, n = False, 0.0, 0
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
    written = write_animation(out, frames, a.fps)
    for line in lines:
        print(line)
    print(f"wrote {written} ({len(frames)} frames)")
    return 0


def register(subparsers) -> None:
    from ..checks import add_chain_args
    from . import banks as B
    from .context import DEFAULT_EXTRAP_MARGIN, DEFAULT_RANGES

    def fmt(r):
        return f"{r[0]:g}:{r[1]:g}"

    p = subparsers.add_parser(
        "make-banks", help="generate the banks of jammed start states of the environments",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Generate the train, eval (and, for a box of contexts, extrap) sets of (context, "
                    "jammed state) pairs (see slider_env/envs/banks.py). The shipped files: "
                    + "; ".join(B.MAKE_COMMANDS.values()))
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--context", choices=("paper", "random"), default="paper",
                   help="paper: one chain (--n-sliders, --l0, ...); random: a box of contexts (the ranges)")
    p.add_argument("--start", choices=B.START_KINDS, default="jammed",
                   help="jammed: theta left at +-A0; settled: then carried by the physics to theta = 0")
    p.add_argument("--from", dest="from_file", default=None,
                   help="with --start settled: settle the jammed banks of this file instead of generating")
    p.add_argument("--seed", type=int, default=B.DEFAULT_SEED, help="master seed")
    p.add_argument("--n-train", type=int, default=None, help="train entries (default: 256, random 4096)")
    p.add_argument("--n-eval", type=int, default=None, help="eval entries (default: 128, random 512)")
    p.add_argument("--n-extrap", type=int, default=None, help="extrapolation entries (random; default 512)")
    add_chain_args(p)
    g = p.add_argument_group("box of contexts (--context random)")
    g.add_argument("--tan-alpha-range", type=_range, default=DEFAULT_RANGES["tan_alpha"], metavar="LO:HI",
                   help=f"range of tan(alpha) (default {fmt(DEFAULT_RANGES['tan_alpha'])})")
    g.add_argument("--l0-range", type=_range, default=DEFAULT_RANGES["l0"], metavar="LO:HI",
                   help=f"range of l0 (default {fmt(DEFAULT_RANGES['l0'])})")
    g.add_argument("--friction-gap-range", type=_range, default=DEFAULT_RANGES["friction_gap"], metavar="LO:HI",
                   help=f"range of mu_s - mu_d (default {fmt(DEFAULT_RANGES['friction_gap'])})")
    g.add_argument("--mu-d-range", type=_range, default=DEFAULT_RANGES["mu_d"], metavar="LO:HI",
                   help=f"range of mu_d (default {fmt(DEFAULT_RANGES['mu_d'])}: fixed)")
    g.add_argument("--extrap-margin", type=float, default=DEFAULT_EXTRAP_MARGIN,
                   help="extrapolation envelope: each range widened by this fraction of its width")
    p.add_argument("--engine", choices=["local", "ray"], default="local", help="local process pool or Ray")
    p.add_argument("--workers", type=int, default=None,
                   help="processes (local; default: one per CPU, paper: 1) or Ray tasks in flight")
    p.add_argument("--address", default=None, help="Ray cluster address (engine ray)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_make_banks)

    p = subparsers.add_parser(
        "render", help="write an animation (GIF/MP4) of an episode of an environment",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--env", default="SliderChain-v0", help="registered id")
    p.add_argument("--policy", default="fixed:0.011",
                   help="fixed:<2A> (a fixed amplitude), random, or PATH to an SB3 .zip")
    p.add_argument("--episodes", type=int, default=1, help="episodes (seeds seed, seed + 1, ...)")
    p.add_argument("--out", default="episode.gif", help=".gif or .mp4 (mp4 needs imageio-ffmpeg; "
                   "falls back to GIF)")
    p.add_argument("--seed", type=int, default=0, help="reset seed of the first episode")
    p.add_argument("--bank", default="eval", help="start-state set (train, eval, extrap)")
    p.add_argument("--index", type=int, default=None, help="bank entry (None: drawn with the seed)")
    p.add_argument("--max-steps", type=int, default=None, help="max_episode_steps (None: the registration's 200)")
    p.add_argument("--fps", type=float, default=4.0, help="frames (half-cycles) per second")
    p.set_defaults(func=_cmd_render)
