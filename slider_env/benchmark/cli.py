"""``slider-chain score`` (also ``python -m slider_env.benchmark``): score an agent by the protocol.

    slider-chain score --env SliderChainRandom-v1 --policy mypkg.agents:policy --out my_score.json
    slider-chain score --env SliderChainRandom-v1 --policy runs/sac_s1 --policy runs/sac_s2

``--policy`` (repeat it for seeds: one row pooling them, with per-seed scores and their IQM):

* ``module:name``: the object ``name`` of an importable module (the current directory is on the
  path), a policy as ``slider_env.benchmark.policy`` accepts; ``module:name()`` calls ``name``
  with no arguments and scores what it returns (a factory);
* ``path/to/file.py:name`` (or ``...:name()``): the same from a file;
* an SB3 run directory or its ``model.zip`` (the agents' loader, with the ``rl`` extra).

Prints the row beside the shipped reference rows in the tables' format and writes the result
(per-state outcomes, JSON) to ``--out`` (an existing file is refused unless ``--force``).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import sys
from pathlib import Path

from .protocol import SETS


def load_object(spec: str):
    """The object of ``module:name`` or ``file.py:name`` (a trailing ``()`` calls it)."""
    if ":" not in spec:
        raise ValueError(f"--policy {spec!r}: use module:name, file.py:name or a model directory")
    where, _, name = spec.rpartition(":")
    call = name.endswith("()")
    name = name[:-2] if call else name
    if not name.isidentifier():
        raise ValueError(f"--policy {spec!r}: {name!r} is not a Python name")
    if where.endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise ValueError(f"--policy {spec!r}: no such file {where!r}")
        mod_name = f"_slider_chain_policy_{abs(hash(str(path.resolve())))}"
        s = importlib.util.spec_from_file_location(mod_name, path)
        mod = importlib.util.module_from_spec(s)
        sys.modules[mod_name] = mod
        s.loader.exec_module(mod)
    else:
        if os.getcwd() not in sys.path:
            sys.path.insert(0, os.getcwd())
        try:
            mod = importlib.import_module(where)
        except ModuleNotFoundError as e:
            raise ValueError(f"--policy {spec!r}: cannot import {where!r} ({e})") from None
    if not hasattr(mod, name):
        raise ValueError(f"--policy {spec!r}: {where} has no {name!r}")
    obj = getattr(mod, name)
    return obj() if call else obj


def is_model_path(spec: str) -> bool:
    p = Path(spec)
    return p.is_dir() or (spec.endswith(".zip") and p.is_file())


def register(sub, load_model=None) -> None:
    """Add ``score``; ``load_model(path, env_id)`` -> (policy, env kwargs) scores model paths."""

    def cmd(a):
        from . import score

        from ..checks import check_int

        check_int("--replicas", a.replicas, 1, 100)
        if a.batch is not None:
            check_int("--batch", a.batch, 1, 4096)
        try:
            kw = json.loads(a.env_kwargs)
        except ValueError:
            raise ValueError(f"--env-kwargs must be a JSON object, got {a.env_kwargs!r}") from None
        if not isinstance(kw, dict):
            raise ValueError(f"--env-kwargs must be a JSON object, got {a.env_kwargs!r}")
        if a.out and Path(a.out).exists() and not a.force:
            raise ValueError(f"--out {a.out} exists: choose another file or pass --force to replace it")
        policies, kws = [], []
        for spec in a.policy:
            if is_model_path(spec):
                if load_model is None:
                    raise ValueError(f"--policy {spec!r}: scoring a model directory needs the agents "
                                     "(pip install 'slider-chain[rl]')")
                pol, mkw = load_model(spec, a.env)
                policies.append(pol)
                kws.append(mkw)
            else:
                policies.append(load_object(spec))
                kws.append({})
        if any(k != kws[0] for k in kws):
            raise ValueError("--policy: the models were trained on different env kwargs; score them apart")
        env_kwargs = {**kws[0], **kw}
        label = a.label or (a.policy[0] if len(a.policy) == 1 else f"{a.policy[0]} ({len(a.policy)} seeds)")
        res = score(policies, a.env, label=label, replicas=a.replicas, n_states=a.n_states, n_extrap=a.n_extrap,
                    batch=a.batch, env_kwargs=env_kwargs, progress=None if not a.quiet else False)
        print(res.table(references=not a.no_references, n_boot=a.n_boot))
        print()
        for b in res.sets:
            n = res.normalized(b, n_boot=a.n_boot)
            line = f"{b}: normalised score {n['normalized']:.1f} [{n['normalized_ci'][0]:.1f}, " \
                   f"{n['normalized_ci'][1]:.1f}] (0 = best fixed, 100 = context oracle)"
            if res.n_seeds > 1:
                ag = res.aggregate(b)
                line += (f"; per seed {', '.join(f'{v:.1f}' for v in ag['per_seed_normalized'])}, IQM "
                         f"{ag['iqm']:.1f} [{ag['iqm_ci'][0]:.1f}, {ag['iqm_ci'][1]:.1f}]")
            print(line)
        print(f"scored {len(policies)} polic{'y' if len(policies) == 1 else 'ies'} x {a.replicas} replica(s) on "
              f"{sum(res.sets.values())} states in {res.wall_s:.1f} s (batch {res.batch})")
        if a.out:
            res.save(a.out, force=a.force)
            print(f"wrote {a.out}")
        return 0

    p = sub.add_parser("score", help="score an agent by the benchmark protocol, beside the reference rows",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--env", required=True, choices=sorted(SETS), help="the registered id")
    p.add_argument("--policy", action="append", required=True,
                   help="module:name, file.py:name (name() calls a factory) or a model directory; repeat for seeds")
    p.add_argument("--label", default=None, help="the row's label")
    p.add_argument("--replicas", type=int, default=1, help="replicas per state (the v1 tables use 3)")
    p.add_argument("--n-states", type=int, default=None, help="first held-out entries only (not comparable)")
    p.add_argument("--n-extrap", type=int, default=None, help="first extrapolation entries only (0: none)")
    p.add_argument("--batch", type=int, default=None, help="chains stepped together (default: a whole set)")
    p.add_argument("--env-kwargs", default="{}", help='JSON, e.g. \'{"observation": "partial"}\'')
    p.add_argument("--n-boot", type=int, default=10_000, help="bootstrap resamples")
    p.add_argument("--no-references", action="store_true", help="print this row alone")
    p.add_argument("--out", default=None, help="write the result (JSON) to this file")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--quiet", action="store_true", help="no progress records")
    p.set_defaults(func=cmd)


def main(argv=None) -> int:
    from ..cli import main as slider_main

    return slider_main(["score", *(sys.argv[1:] if argv is None else argv)], registrars=(register,))


if __name__ == "__main__":
    sys.exit(main())
