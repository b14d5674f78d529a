"""The benchmark protocol as data: for each registered id, the evaluation sets and their order.

Sets (``SETS``), each a bank of the id and the number of its first entries, in index order:

* the randomised ids: ``"eval"`` entries 0-383 (held out: 384-511 of that bank monitor training
  and the ``"train"`` bank is for training and tuning) and the ``"extrap"`` entries (contexts
  outside the training box; SliderChainRandomPosition-v1 its first 128, as its tables);
* the paper ids (one known context): their ``"eval"`` bank (128 entries).

An entry is a (context, start state) pair fixed bit for bit by its bank, so every policy meets
the same chains in the same order. ``fingerprint(env_id)`` hashes what a score depends on: the
id's constructor arguments, the exact solver's version and the bits of every evaluated entry.
The shipped reference data records the fingerprint it was made on; a change of an id's physics
or bank changes it, and ``reference`` refuses data of another fingerprint (a new version of the
reference data is then due).
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache

#: Version of the protocol (the sets, the replicas' perturbation, the statistics).
PROTOCOL_VERSION = 1
#: The evaluation sets: env id -> {bank: number of entries from 0}.
SETS = {
    "SliderChain-v0": {"eval": 128},
    "SliderChainPosition-v0": {"eval": 128},
    "SliderChainRandom-v0": {"eval": 384, "extrap": 512},
    "SliderChainRandomPosition-v0": {"eval": 384, "extrap": 512},
    "SliderChainRandom-v1": {"eval": 384, "extrap": 512},
    "SliderChainRandomPosition-v1": {"eval": 384, "extrap": 128},
}
#: What each set is called in the tables.
SET_TITLES = {"eval": "held-out", "extrap": "extrapolation"}


def check_env_id(env_id: str) -> str:
    if env_id not in SETS:
        raise ValueError(f"env_id must be one of {sorted(SETS)}, got {env_id!r}")
    return env_id


def sets_of(env_id: str, n_states: int | None = None, n_extrap: int | None = None) -> dict:
    """{bank: n} of the id's sets, the held-out set cut to ``n_states`` and the extrapolation
    set to ``n_extrap`` entries when given (a shorter run is not comparable with the tables
    unless the reference rows are cut the same way: ``score`` does that)."""
    sets = dict(SETS[check_env_id(env_id)])
    for b, n in (("eval", n_states), ("extrap", n_extrap)):
        if n is None:
            continue
        if b not in sets:
            if n:
                raise ValueError(f"n_extrap: {env_id} has no extrapolation set")
            continue
        lo = 1 if b == "eval" else 0
        if isinstance(n, bool) or not isinstance(n, int) or not lo <= n <= sets[b]:
            raise ValueError(f"{'n_states' if b == 'eval' else 'n_extrap'} must be an integer in {lo}..{sets[b]}, "
                             f"got {n!r}")
        sets[b] = n
    return {b: n for b, n in sets.items() if n}


def entries(env_id: str, bank: str, n: int) -> list:
    """[(bank, index)] of a set, in order."""
    return [(bank, i) for i in range(n)]


def env_kwargs_of(env_id: str) -> dict:
    """The id's constructor arguments (its registration)."""
    from ..envs.registration import ENV_IDS

    return dict(ENV_IDS[check_env_id(env_id)])


@lru_cache(maxsize=None)
def fingerprint(env_id: str) -> str:
    """SHA-256 (first 16 hex digits) of the id's arguments, the exact solver's version and the
    bits of every entry of its sets (module docstring)."""
    from ..envs.slider_chain import make_components
    from ..physics.layout import EXACT_SOLVER_VERSION

    banks = make_components(**env_kwargs_of(env_id)).start.banks
    parts = {"env": env_kwargs_of(env_id), "solver": EXACT_SOLVER_VERSION, "protocol": PROTOCOL_VERSION,
             "sets": {b: [n, banks[b].fingerprint(range(n))] for b, n in SETS[env_id].items()}}
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]
