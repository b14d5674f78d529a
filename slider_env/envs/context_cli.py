"""``slider-chain make-context-banks`` (registered by ``slider_env.cli``)."""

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


def _cmd_make_context_banks(a) -> int:
    from pathlib import Path

    import numpy as np

    from . import banks as B
    from . import context_banks as CB
    from .context import ContextSpace

    space = ContextSpace(n_sliders=a.n_sliders, tan_alpha_range=a.tan_alpha_range, l0_range=a.l0_range,
                         friction_gap_range=a.friction_gap_range, mu_d_range=a.mu_d_range,
                         extrap_margin=a.extrap_margin)
    sizes = CB.check_sizes({"train": a.n_train, "eval": a.n_eval, "extrap": a.n_extrap}, space)
    B._check_count("--seed", a.seed, 0, 2**31 - 1)
    if a.workers is not None:
        B._check_count("--workers", a.workers, 1, 4096)
    out = Path(a.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out must end in .npz, got {a.out!r}")
    if out.is_dir():
        raise ValueError(f"--out {a.out!r} is a directory")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"--out: the directory {str(parent)!r} does not exist")
    import os

    if not os.access(parent, os.W_OK):
        raise ValueError(f"--out: the directory {str(parent)!r} is not writable")
    t0 = time.perf_counter()
    timings: list = []
    banks = CB.make_context_banks(space, sizes, a.seed, engine=a.engine, workers=a.workers,
                                  address=a.address, progress=False if a.no_progress else None,
                                  timings=timings)
    CB.save_context_banks(out, banks, space, a.seed)
    wall = time.perf_counter() - t0
    lo, hi = space.two_amp_critical_range("train")
    print(f"context space: N = {space.n_sliders}, ranges {space.ranges}, extrap_margin {space.extrap_margin} "
          f"(2A* in [{lo:.5g}, {hi:.5g}] on the training box)")
    for name, b in banks.items():
        t = np.array([s for n, s in timings if n == name])
        print(f"{name:6s}: {len(b)} entries, {int(b.half_cycles.sum())} half-cycles, attempts up to "
              f"{int(b.entropy[:, 3].max()) + 1}, {t.mean():.3f} s per entry on one worker "
              f"(median {np.median(t):.3f}, max {t.max():.3f})")
    total = sum(s for _, s in timings)
    print(f"wrote {out} in {wall:.1f} s ({total:.1f} worker-seconds, {total / max(len(timings), 1):.3f} s "
          f"per entry)")
    return 0


def register(subparsers) -> None:
    from . import context_banks as CB
    from .context import DEFAULT_EXTRAP_MARGIN, DEFAULT_RANGES

    def fmt(r):
        return f"{r[0]:g}:{r[1]:g}"

    p = subparsers.add_parser(
        "make-context-banks",
        help="generate the banks of (context, jammed state) pairs of the randomised environments",
        description="Generate the train, eval and extrap sets of (context, jammed state) pairs of "
                    "SliderChainRandom-v0 / SliderChainRandomPosition-v0 (see "
                    "slider_env/envs/context_banks.py). The shipped file: " + CB.MAKE_COMMAND,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--seed", type=int, default=CB.DEFAULT_SEED, help="master seed")
    p.add_argument("--n-train", type=int, default=CB.DEFAULT_SIZES["train"], help="train entries")
    p.add_argument("--n-eval", type=int, default=CB.DEFAULT_SIZES["eval"], help="held-out eval entries")
    p.add_argument("--n-extrap", type=int, default=CB.DEFAULT_SIZES["extrap"],
                   help="extrapolation entries (contexts just outside the ranges)")
    p.add_argument("--n-sliders", type=int, default=30, help="N, number of sliders")
    p.add_argument("--tan-alpha-range", type=_range, default=DEFAULT_RANGES["tan_alpha"],
                   metavar="LO:HI", help=f"range of tan(alpha) (default {fmt(DEFAULT_RANGES['tan_alpha'])})")
    p.add_argument("--l0-range", type=_range, default=DEFAULT_RANGES["l0"], metavar="LO:HI",
                   help=f"range of l0 (default {fmt(DEFAULT_RANGES['l0'])})")
    p.add_argument("--friction-gap-range", type=_range, default=DEFAULT_RANGES["friction_gap"],
                   metavar="LO:HI", help=f"range of mu_s - mu_d (default {fmt(DEFAULT_RANGES['friction_gap'])})")
    p.add_argument("--mu-d-range", type=_range, default=DEFAULT_RANGES["mu_d"], metavar="LO:HI",
                   help=f"range of mu_d (default {fmt(DEFAULT_RANGES['mu_d'])}: fixed)")
    p.add_argument("--extrap-margin", type=float, default=DEFAULT_EXTRAP_MARGIN,
                   help="extrapolation envelope: each range widened by this fraction of its width")
    p.add_argument("--engine", choices=["local", "ray"], default="local",
                   help="local process pool or Ray")
    p.add_argument("--workers", type=int, default=None,
                   help="processes (local; default: one per CPU; 1 = in this process) or Ray tasks in flight")
    p.add_argument("--address", default=None, help="Ray cluster address (engine ray; default: a private "
                   "local instance)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_make_context_banks)
