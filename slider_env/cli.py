"""The ``slider-chain`` command: thin subcommands over the library.

Every subcommand turns a ``ValueError`` (bad input) into a one-line message on stderr and exit
status 2, without a traceback; a ``RearrangementError`` exits with status 3.
"""

from __future__ import annotations

import argparse
import json
import sys

from .params import ChainParams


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


# ---------------------------------------------------------------------------- simulate
def _cmd_simulate(a) -> int:
    import time

    from .simulate import simulate

    params = params_from_args(a)
    if a.store:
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
        records = load_run(a.store, info.run_id, require_complete=True)
        summ = records.summary()
        summ.update({"half_cycles_per_s": len(records) / wall if wall > 0 else float("inf"),
                     "compile_s": compile_s, "wall_s": wall, "store": a.store, "run_id": info.run_id})
    else:
        res = simulate(params, a.two_amp, a.half_cycles, warmup=a.warmup, seed=a.seed,
                       record_springs=True, progress=None if not a.json else False, chunk=a.chunk)
        records = res.records
        summ = res.summary()
    if a.out:
        records.save(a.out)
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
        if a.out:
            print(f"  wrote {a.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slider-chain", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="run the fixed-amplitude protocol and report statistics")
    p.add_argument("--two-amp", type=float, required=True, help="peak-to-peak dilation 2A")
    p.add_argument("--half-cycles", type=int, default=2000, help="recorded half-cycles")
    p.add_argument("--warmup", type=int, default=400, help="half-cycles run before recording")
    p.add_argument("--seed", type=int, default=1, help="seed of the initial perturbation")
    p.add_argument("--out", help="write the records to this .npz file")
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


def main(argv=None) -> int:
    from .chain import RearrangementError

    _register_optional()
    parser = build_parser()
    a = parser.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
