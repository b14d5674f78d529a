"""The ``slider-chain`` command line: thin subcommands over the library.

``main(argv, registrars)`` builds the parser from the physics commands of this package
(``simulate`` here; ``reproduce``, ``sweep``, ``make-banks``, ``render`` registered by their
packages' ``cli`` modules) and the ``register(subparsers)`` callables of a higher layer (the
agents' ``train``, ``evaluate``, ``train-grid``, ``demo``: ``slider_chain_agents.cli.main`` is the
installed ``slider-chain`` script). Every subcommand turns a ``ValueError`` (bad input) into a
one-line message on stderr and exit status 2, a missing optional dependency into one line naming
the extra to install (exit 2), a ``RearrangementError`` into exit status 3; a failed command
leaves no empty directory its output checks created (``checks``), and a closed pipe on stdout
(``| head``) ends it quietly, as the Python documentation recommends.
"""

from __future__ import annotations

import argparse
import json
import os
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


def build_parser(registrars=()) -> argparse.ArgumentParser:
    from .envs.cli import register as register_envs
    from .reproduce.cli import register as register_reproduce
    from .sweep.cli import register as register_sweep

    parser = argparse.ArgumentParser(prog="slider-chain", description=__doc__.splitlines()[0])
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
