"""The ``slider-chain`` command line: thin subcommands over the library.

``main(argv, registrars)`` builds the parser from the physics commands of this package
(``simulate`` and ``warm`` here; ``reproduce``, ``sweep``, ``make-banks``, ``render`` registered
by their packages' ``cli`` modules) and the ``register(subparsers)`` callables of a higher layer (the
agents' ``train``, ``evaluate``, ``train-grid``, ``demo``: ``slider_chain_agents.cli.main`` is the
installed ``slider-chain`` script). Every subcommand turns a ``ValueError`` (bad input) into a
one-line message on stderr and exit status 2, a missing optional dependency into one line naming
the extra to install (exit 2), a ``RearrangementError`` into exit status 3; a failed command
leaves no empty directory its output checks created (``checks``), and a closed pipe on stdout
(``| head``) ends it quietly, as the Python documentation recommends. ``--version`` prints the
package's version; the help texts are plain text (``plain_text`` strips the reST markup of the
docstrings and help strings they are made from, in every subcommand).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import warnings

from .checks import (add_chain_args, check_int, check_memory, check_output_dir, check_output_file, check_seed,
                     params_from_args)
from .params import validate_two_amp

#: Optional dependencies -> the extra that installs them (``pyproject.toml``).
EXTRAS = {"zarr": "store", "google_crc32c": "store", "ray": "cluster", "stable_baselines3": "rl",
          "sb3_contrib": "rl", "torch": "rl", "yaml": "rl", "tensorboard": "rl", "rich": "rl",
          "matplotlib": "plot", "PIL": "plot", "imageio": "plot", "rl_zoo3": "zoo"}
# ---------------------------------------------------------------------------- simulate
def _cmd_simulate(a) -> int:
    import time

    from .physics.layout import R_SIZE
    from .simulate import simulate

    check_int("--half-cycles", a.half_cycles, 1)
    check_int("--warmup", a.warmup, 0)
    check_seed("--seed", a.seed)
    check_int("--chunk", a.chunk, 1)
    params = params_from_args(a)
    validate_two_amp(a.two_amp)
    # the records are held in memory (with --store: loaded back for the summary)
    check_memory("--half-cycles", a.half_cycles, 8 * (R_SIZE + params.n_sliders - 1),
                 hint="; record fewer half-cycles (long runs belong in a sweep store, read in parts "
                      "with load_run(..., half_cycles=...))")
    out = check_output_file("--out", a.out, suffixes=(".npz",), add_suffix=".npz") if a.out is not None else None
    if a.store:
        check_output_dir("--store", a.store)
        # resumable: chunks are committed to the store as they are produced; rerunning the same
        # command after an interruption (even SIGKILL) continues from the last commit
        from .chain import warm_up
        from .sweep.store import load_run
        from .sweep.engines import run_to_store

        compile_s = warm_up(params)
        t0 = time.perf_counter()
        info = run_to_store(a.store, params, a.two_amp, a.half_cycles, warmup=a.warmup,
                            seed=a.seed, chunk=a.chunk, progress=None if not a.json else False)
        wall = time.perf_counter() - t0
        records = load_run(a.store, info.run_id, require_complete=True, half_cycles=a.half_cycles)
        summ = records.summary()
        summ.update({"half_cycles_per_s": len(records) / wall if wall > 0 else float("inf"),
                     "compile_s": compile_s, "wall_s": wall, "store": a.store, "run_id": info.run_id})
    else:
        res = simulate(params, a.two_amp, a.half_cycles, warmup=a.warmup, seed=a.seed,
                       record_springs=True, progress=None if not a.json else False, chunk=a.chunk)
        records = res.records
        summ = res.summary()
    if out:
        records.save(out)
        summ["out"] = out
    summ.update({"two_amp": a.two_amp, "seed": a.seed, "warmup": a.warmup,
                 "two_amp_critical": params.two_amp_critical,
                 "eq11_jump": params.eq11_creep(a.two_amp), "params": params.to_dict()})
    if a.json:
        print(json.dumps(summ))
    else:
        print(f"2A = {a.two_amp:g} (2A* = {params.two_amp_critical:.6g}), {summ['half_cycles']} "
              f"half-cycles after {a.warmup} of warm-up, solver {params.solver}")
        for k in ("jump_mean", "jump_std", "rest_fraction", "events_per_half_cycle",
                  "rearrangements_per_half_cycle", "energy_balance_relative",
                  "half_cycles_per_s", "compile_s"):
            print(f"  {k:32s} {summ[k]:.6g}")
        if out:
            print(f"  wrote {out}")
    return 0


# ---------------------------------------------------------------------------- warm
def warm_up_all() -> dict:
    """Compile (or load from numba's cache) every kernel the environments and the simulator use:
    one reset and one step of each registered env id in both observation modes, one of the
    native vector env in both, and a short run of the simulator. Returns the seconds spent and
    whether anything compiled (``physics.compile_notice``)."""
    import time

    import gymnasium as gym

    from .chain import warm_up
    from .envs.registration import ENV_IDS
    from .physics import compile_notice

    t0 = time.perf_counter()
    warm_up()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # Gymnasium's notice that the v0 ids have a v1
        for env_id in ENV_IDS:
            for obs in ("full", "partial"):
                env = gym.make(env_id, observation=obs)
                env.reset(seed=0)
                env.step(env.unwrapped.action_for_two_amp(0.5 * env.unwrapped.two_amp_max))
                env.close()
        for obs in ("full", "partial"):
            venv = gym.make_vec("SliderChainRandom-v1", num_envs=2, observation=obs)
            venv.reset(seed=0)
            venv.step(venv.action_space.sample() * 0)
            venv.close()
    return {"seconds": time.perf_counter() - t0, "compiled": compile_notice.shown(), "env_ids": len(ENV_IDS)}


def _cmd_warm(a) -> int:
    r = warm_up_all()
    what = "compiled" if r["compiled"] else "loaded from numba's cache (nothing to compile)"
    print(f"slider-chain warm: the kernels of {r['env_ids']} env ids, the vector env and the simulator "
          f"{what} in {r['seconds']:.1f} s")
    return 0


# ---------------------------------------------------------------------------- help texts
#: reST markup of the docstrings -> plain text for ``--help``: (pattern, replacement).
_MARKUP = [
    # :func:`x`, :class:`~a.B` (-> B), :ref:`text <target>` (-> text)
    (re.compile(r":[a-z]+(?::[a-z]+)?:`(~?)([^`<]*?)\s*(?:<[^`>]*>)?`"),
     lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2)),
    (re.compile(r"``([^`]+)``"), r"\1"),           # ``code`` -> code
    (re.compile(r"`([^`]+)`__?"), r"\1"),          # `link`_ -> link
    (re.compile(r"`([^`]+)`"), r"'\1'"),           # `a command` -> 'a command'
    (re.compile(r"\*\*([^*]+)\*\*"), r"\1"),       # **bold** -> bold
]


def plain_text(text):
    """``text`` without reST markup (double backticks, roles such as :func:, single backticks,
    bold); anything but a string is returned as it is."""
    if not isinstance(text, str):
        return text
    for pat, rep in _MARKUP:
        text = pat.sub(rep, text)
    return text


class PlainHelpParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose help is plain text (``plain_text``); its subcommands' parsers
    are of its class too (``add_subparsers`` makes them so)."""

    def format_help(self) -> str:
        return plain_text(super().format_help())


def build_parser(registrars=()) -> argparse.ArgumentParser:
    from .envs.cli import register as register_envs
    from .reproduce.cli import register as register_reproduce
    from .sweep.cli import register as register_sweep

    from .version import __version__

    parser = PlainHelpParser(
        prog="slider-chain", description=__doc__.splitlines()[0],
        epilog="The first command after an install compiles the numba kernels (~20 s idle, minutes on a loaded "
               "machine, once): 'slider-chain warm' does it ahead. 'slider-chain COMMAND --help' describes a command.")
    parser.add_argument("--version", action="version", version=f"slider-chain {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="run the fixed-amplitude protocol and report statistics")
    p.add_argument("--two-amp", type=float, required=True, help="peak-to-peak dilation 2A")
    p.add_argument("--half-cycles", type=int, default=2000, help="recorded half-cycles")
    p.add_argument("--warmup", type=int, default=400, help="half-cycles run before recording")
    p.add_argument("--seed", type=int, default=1, help="seed of the initial perturbation")
    p.add_argument("--out", help="write the records to this .npz file (.npz is added to a name "
                   "without a suffix)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--store", help="resumable run: commit chunks to this zarr store as they are "
                   "produced (rerun the same command to continue after an interruption)")
    p.add_argument("--chunk", type=int, default=2000, help="half-cycles per compiled call / commit")
    add_chain_args(p)
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("warm", help="compile the numba kernels ahead (once after an install; later runs "
                       "load them from numba's cache)",
                       description="Compile (or load from numba's cache) every kernel of the environments and "
                                   "the simulator: one step of each registered env id and of the vector env; "
                                   "prints the seconds spent.")
    p.set_defaults(func=_cmd_warm)

    for register in (register_reproduce, register_sweep, register_envs, *registrars):
        register(sub)
    return parser


def _one_line_warnings(command: str):
    """Show the store's warnings (repairs, legacy runs) as one line each on stderr."""
    from .sweep.store import StoreWarning

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, StoreWarning):
            print(f"slider-chain {command}: warning: {message}", file=sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    return show


def missing_extra(e: ModuleNotFoundError) -> str | None:
    """The one-line message for a missing optional dependency (None if it is not one)."""
    top = (e.name or "").split(".")[0]
    extra = EXTRAS.get(top)
    if extra is None:
        return None
    return f"this command needs the {top!r} package: pip install 'slider-chain[{extra}]'"


def main(argv=None, registrars=()) -> int:
    from . import checks
    from .chain import RearrangementError

    parser = build_parser(registrars)
    a = parser.parse_args(argv)
    show = warnings.showwarning
    warnings.showwarning = _one_line_warnings(a.command)
    checks.forget_created_dirs()
    ok = False
    try:
        status = int(a.func(a) or 0)
        ok = status == 0
        sys.stdout.flush()
        return status
    except ValueError as e:
        print(f"slider-chain {a.command}: error: {e}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as e:
        msg = missing_extra(e)
        if msg is None:
            raise
        print(f"slider-chain {a.command}: error: {msg}", file=sys.stderr)
        return 2
    except RearrangementError as e:
        print(f"slider-chain {a.command}: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"slider-chain {a.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (e.g. `| head`): point stdout at devnull so that the
        # interpreter's final flush does not raise again (Python docs, "Note on SIGPIPE")
        ok = True
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    finally:
        warnings.showwarning = show
        if not ok:
            checks.remove_created_dirs()


if __name__ == "__main__":
    sys.exit(main())
