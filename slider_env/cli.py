"""The ``slider-chain`` command: thin subcommands over the library.

Every subcommand turns a ``ValueError`` (bad input) into a one-line message on stderr and exit
status 2, without a traceback; a ``RearrangementError`` exits with status 3.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from .params import ChainParams, validate_two_amp


def _add_chain_args(p: argparse.ArgumentParser, solver_default: str = "exact") -> None:
    g = p.add_argument_group("chain (defaults: the paper's)")
    g.add_argument("--n-sliders", type=int, default=30, help="N, number of sliders")
    g.add_argument("--l0", type=float, default=1000.0, help="spring rest length at theta = 0")
    g.add_argument("--tan-alpha", type=float, default=0.25, help="slope of the incline")
    g.add_argument("--mu-s", type=float, default=0.6, help="static friction coefficient")
    g.add_argument("--mu-d", type=float, default=0.5, help="dynamic friction coefficient")
    g.add_argument("--solver", default=solver_default, choices=["exact", "verlet", "plain"],
                   help="rearrangement solver (exact: no time step)")
    g.add_argument("--dt", type=float, default=1e-3, help="Verlet time step (verlet/plain only)")


def params_from_args(a) -> ChainParams:
    return ChainParams(n_sliders=a.n_sliders, l0=a.l0, tan_alpha=a.tan_alpha, mu_s=a.mu_s,
                       mu_d=a.mu_d, dt=a.dt, solver=a.solver)


# ---------------------------------------------------------------------------- argument checks
# Every subcommand checks its numeric flags and its output paths before doing any work, so that
# a bad value or an unwritable path is a one-line error (exit 2) naming the flag, never a
# traceback after minutes of computation.

#: Largest seed accepted on the command line (numpy's legacy seeding, used by SB3, takes 32 bits).
SEED_MAX = 2**32 - 1


def check_int(flag: str, value, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int within [minimum, maximum], else ``ValueError`` naming ``flag``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{flag} must be an integer, got {value!r}")
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        if maximum is None:
            rng = f">= {minimum}"
        elif minimum is None:
            rng = f"<= {maximum}"
        else:
            rng = f"with {minimum} <= {flag} <= {maximum}"
        raise ValueError(f"{flag} must be an integer {rng}, got {value}")
    return value


def check_seed(flag: str, value) -> int:
    return check_int(flag, value, 0, SEED_MAX)


def _probe_dir(flag: str, d: Path, what: str) -> None:
    from .sweep.store import check_writable_dir

    try:
        check_writable_dir(d)
    except OSError as e:
        raise ValueError(f"{flag}: cannot write {what} in {str(d)!r} ({e.strerror or e})") from None


def check_output_file(flag: str, path, suffixes: tuple | None = None, add_suffix: str | None = None,
                      create_parent: bool = False) -> str:
    """The file an output flag will write, checked before any work: a known suffix (a path
    without one gets ``add_suffix``), not a directory, and a parent directory that exists (or,
    with ``create_parent``, can be created) in which a file can be created. Returns the path
    that will be written."""
    if path is None or not str(path).strip():
        raise ValueError(f"{flag}: give a file name")
    p = Path(path)
    if add_suffix and not p.suffix:
        p = p.with_name(p.name + add_suffix)
    if suffixes and p.suffix.lower() not in suffixes:
        raise ValueError(f"{flag} must end in {' or '.join(suffixes)}, got {str(path)!r}")
    if p.is_dir():
        raise ValueError(f"{flag}: {str(p)!r} is a directory")
    parent = p.parent
    if create_parent:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ValueError(f"{flag}: cannot create the directory {str(parent)!r} "
                             f"({e.strerror or e})") from None
    elif not parent.is_dir():
        raise ValueError(f"{flag}: the directory {str(parent)!r} does not exist")
    _probe_dir(flag, parent, f"{str(p.name)!r}")
    return str(p)


def check_output_dir(flag: str, path) -> Path:
    """An output directory, created if missing and probed for writing, before any work."""
    if path is None or not str(path).strip():
        raise ValueError(f"{flag}: give a directory")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{flag}: {str(p)!r} exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{flag}: cannot create the directory {str(p)!r} ({e.strerror or e})") from None
    _probe_dir(flag, p, "files")
    return p


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_memory(flag: str, value: int, bytes_each: int, hint: str = "") -> None:
    """Refuse a count whose arrays (``value`` x ``bytes_each`` bytes) exceed the free memory."""
    need = value * bytes_each
    avail = _available_memory()
    if avail is not None and need > avail:
        raise ValueError(f"{flag} {value} needs {need / 2**30:.3g} GiB of memory for its records, "
                         f"more than the {avail / 2**30:.3g} GiB available{hint}")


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
    out = check_output_file("--out", a.out, suffixes=(".npz",), add_suffix=".npz") if a.out else None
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


def build_parser() -> argparse.ArgumentParser:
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
    _add_chain_args(p)
    p.set_defaults(func=_cmd_simulate)

    for register in _EXTRA_COMMANDS:
        register(sub)
    return parser


_EXTRA_COMMANDS: list = []


def _register_optional():
    """Subcommands living in other modules (reproduce, sweep, env, agents) register here."""
    import importlib

    if _EXTRA_COMMANDS:
        return
    for mod in ("slider_env.reproduce.cli", "slider_env.sweep.cli", "slider_env.envs.cli",
                "slider_env.envs.context_cli", "agents.cli", "slider_env.demo"):
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name and (e.name == mod or mod.startswith(e.name + ".")):
                continue
            raise
        _EXTRA_COMMANDS.append(m.register)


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


def main(argv=None) -> int:
    from .chain import RearrangementError

    _register_optional()
    parser = build_parser()
    a = parser.parse_args(argv)
    show = warnings.showwarning
    warnings.showwarning = _one_line_warnings(a.command)
    try:
        return int(a.func(a) or 0)
    except ValueError as e:
        print(f"slider-chain {a.command}: error: {e}", file=sys.stderr)
        return 2
    except RearrangementError as e:
        print(f"slider-chain {a.command}: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"slider-chain {a.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = show


if __name__ == "__main__":
    sys.exit(main())
