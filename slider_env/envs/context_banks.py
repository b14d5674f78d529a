"""Banks of (context, jammed state) pairs for the randomised environments.

An entry is a context (tan_alpha, l0, mu_s, mu_d; ``context.Context``) and a jammed state of the
chain with that context, made by the bank procedure of ``banks`` (``banks.make_entry``: 2A0
drawn from (0.0070, 0.0074) x 2A*(context) / 2A*(paper), i.e. 0.962-1.017 x the context's own
2A*; 400 half-cycles at 2A0 from a seeded initial state, then half-cycles until 10 consecutive
ones are quiescent; the exact solver). Each entry has its own entropy, so it regenerates alone,
bit for bit on the same platform (numba/LLVM and libm):

1. the context: ``rng = numpy.random.default_rng([seed, set_id, index, CONTEXT_STREAM])`` and
   ``ContextSpace.sample(rng)`` ("train", "eval") or ``ContextSpace.sample_extrap(rng)``
   ("extrap"), with set_id 10, 11, 12 for "train", "eval", "extrap" (distinct from the v0
   banks' 0 and 1, so no entropy is shared) and ``CONTEXT_STREAM`` = 2**32 - 1;
2. the state: ``banks.make_entry(context params, (seed, set_id, index, attempt))`` for attempt
   = 0, 1, ... until one becomes quiescent (at most ``MAX_ATTEMPTS`` = 16; the context is kept,
   so a hard context is not dropped and the contexts stay uniform; a context that fails 16
   times stops the generation with an error naming it). With the default ranges every one of
   the 60 entries measured succeeded at its first attempt; 16 matters for mu_s = mu_d ranges,
   where the ~30 % of the 2A0 draws above 2A* never jam.

``regenerate_entry(space, bank, i)`` redoes both steps for entry i of a bank.

Sets: "train" (the default of ``reset``), "eval" (held out: other seeds by construction, and so
other contexts, disjoint with probability 1 and checked), "extrap" (contexts just outside the
training ranges: uniform in the envelope of ``context.ContextSpace`` minus the training box, i.e.
at least one parameter outside its range by up to ``extrap_margin`` (25 %) of its width).

The shipped file ``slider_env/data/context_banks.npz`` (N = 30, the default ranges of
``context``, seed 0; 4096 train + 512 eval + 512 extrap entries) is made by ``MAKE_COMMAND``::

    slider-chain make-context-banks --out slider_env/data/context_banks.npz --seed 0 \\
        --n-train 4096 --n-eval 512 --n-extrap 512 --workers 2

on the local process pool (``--engine ray [--address ...]`` for a cluster; the file is the same
bit for bit whatever the engine and the number of workers). Measured cost (this 2-core machine,
2026-12-16, ``make-context-banks --n-train 20 --n-eval 20 --n-extrap 20 --workers 2``, the
solver of that date): 0.30 s per entry on one worker on average (train 0.32, eval 0.27, extrap
0.30; medians 0.17-0.23 s, the slowest 1.45 s: small l0 with a small gap), every entry at its
first attempt; i.e. ~26 core-minutes for the 5120 entries, ~13-15 minutes on 2 workers (the
solver's speed-up under way will shorten it; remeasure then: the command prints its per-entry
cost). Until that file exists (and for other ranges or another N), a bank of ``CACHED_SIZES``
(256 + 64 + 64 entries, seed 0; ~2 core-minutes) is generated on first use on the local pool with a progress bar, and
cached on disk as ``context-banks-<hash>.npz`` beside the v0 banks' cache (``banks.cache_dir``);
a damaged cache file is detected on any read error, reported with a ``banks.BankCacheWarning``
and regenerated.

Pinned contexts (``reset(options={"context": ...})``) whose exact context is in none of the
env's banks get a jammed state generated on the fly by the same procedure with the entropy
(state_seed, 13, b(tan_alpha), b(l0), b(mu_s), b(mu_d), attempt), b(x) the 64 bits of the float
x (``pinned_state``): 0.05-4 s once (0.3 s typically; the hardest corner of the default
envelope, l0 = 687.5, tan_alpha = 0.175, mu_s - mu_d = 0.0125, takes ~4 s), then cached in memory and on disk
(``context-state-<hash>.npz``), so every later reset with that context is free.

File format (``numpy.savez_compressed``): for each set S the arrays ``S_context`` [M, 4]
(tan_alpha, l0, mu_s, mu_d), ``S_u`` [M, N], ``S_theta``, ``S_offset``, ``S_two_amp0`` [M]
float64, ``S_entropy`` [M, 4] int64 (seed, set_id, index, attempt), ``S_half_cycles`` [M] int64,
and ``space`` and ``meta`` (JSON strings: the ``ContextSpace``; version, seed, sizes, procedure).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..chain import ChainState
from ..physics.layout import EXACT_SOLVER_VERSION
from . import banks as B
from .context import Context, ContextSpace

#: Version of the generation procedure of context banks (enters the cache hashes).
CONTEXT_BANK_VERSION = 1
SET_IDS = {"train": 10, "eval": 11, "extrap": 12}
SET_NAMES = tuple(SET_IDS)
#: Entropy id of the states of pinned contexts.
PIN_ID = 13
#: Last entropy word of the context draw (never an attempt number).
CONTEXT_STREAM = 2**32 - 1
#: Attempts per entry before its context is declared non-jamming.
MAX_ATTEMPTS = 16
DEFAULT_SEED = 0
DEFAULT_SIZES = {"train": 4096, "eval": 512, "extrap": 512}
#: Sizes of the banks generated on first use (other ranges, other N, or no shipped file yet).
CACHED_SIZES = {"train": 256, "eval": 64, "extrap": 64}
SHIPPED_PATH = Path(__file__).resolve().parent.parent / "data" / "context_banks.npz"
MAKE_COMMAND = ("slider-chain make-context-banks --out slider_env/data/context_banks.npz --seed 0 "
                "--n-train 4096 --n-eval 512 --n-extrap 512 --workers 2")
_ARRAYS = ("context", "u", "theta", "offset", "two_amp0", "entropy", "half_cycles")


@dataclass(frozen=True)
class ContextBank:
    """The entries of one set (read-only arrays): ``context(i)``, ``state(i)``."""

    name: str
    context: np.ndarray      # [M, 4]: tan_alpha, l0, mu_s, mu_d
    u: np.ndarray
    theta: np.ndarray
    offset: np.ndarray
    two_amp0: np.ndarray
    entropy: np.ndarray      # [M, 4]: seed, set_id, index, attempt
    half_cycles: np.ndarray

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def context_of(self, i: int) -> Context:
        return Context.from_array(self.context[i])

    def state(self, i: int) -> ChainState:
        return ChainState(self.u[i].copy(), float(self.theta[i]), float(self.offset[i]))

    def arrays(self) -> dict:
        return {f"{self.name}_{k}": getattr(self, k) for k in _ARRAYS}


def _freeze(bank: ContextBank) -> ContextBank:
    for k in _ARRAYS:
        getattr(bank, k).setflags(write=False)
    return bank


# ---------------------------------------------------------------------------- one entry
def draw_context(space: ContextSpace, name: str, seed: int, index: int) -> Context:
    """The context of entry ``index`` of set ``name`` (step 1 of the module docstring)."""
    rng = np.random.default_rng([int(seed), SET_IDS[name], int(index), CONTEXT_STREAM])
    return space.sample_extrap(rng) if name == "extrap" else space.sample(rng)


def jammed_state(space: ContextSpace, ctx: Context, prefix: tuple, proc: dict | None = None):
    """(state, 2A0, half-cycles, attempt): the first quiescent attempt of ``banks.make_entry``
    for ``ctx`` with entropy ``prefix + (attempt,)``; ``ValueError`` after ``MAX_ATTEMPTS``."""
    params = ctx.params(space.n_sliders)
    for attempt in range(MAX_ATTEMPTS):
        res = B.make_entry(params, tuple(prefix) + (attempt,), proc)
        if res is not None:
            st, a, nh = res
            return st, a, nh, attempt
    raise ValueError(f"no jammed state for the context {ctx} in {MAX_ATTEMPTS} attempts (entropy "
                     f"{tuple(prefix)} + attempt): no attempt became quiescent within "
                     f"{(proc or B.procedure())['max_extra_half_cycles']} half-cycles at 2A0 in "
                     f"{B.two_amp0_range(params, (proc or B.procedure())['two_amp0_range'])}")


def make_context_entry(space: ContextSpace, name: str, seed: int, index: int, proc: dict | None = None):
    """Entry ``index`` of set ``name``: (context [4], u, theta, offset, 2A0, entropy [4], half-cycles)."""
    ctx = draw_context(space, name, seed, index)
    prefix = (int(seed), SET_IDS[name], int(index))
    st, a, nh, attempt = jammed_state(space, ctx, prefix, proc)
    return (np.array(ctx.as_tuple()), st.u, st.theta, st.offset, a,
            np.array(prefix + (attempt,), dtype=np.int64), nh)


def _entry_task(args):
    """Worker body of ``make_context_banks`` (top-level, picklable: ``sweep.parallel``)."""
    space, name, seed, index, proc = args
    t0 = time.perf_counter()
    res = make_context_entry(space, name, seed, index, proc)
    return res + (time.perf_counter() - t0,)


def regenerate_entry(space: ContextSpace, bank: ContextBank, i: int):
    """Entry i of ``bank`` made again from its entropy: (context, state, 2A0, half-cycles).

    The context from (seed, set_id, index) and the ranges; the state from the stored context and
    the full entropy (seed, set_id, index, attempt)."""
    seed, set_id, index, attempt = (int(x) for x in bank.entropy[i])
    name = {v: k for k, v in SET_IDS.items()}[set_id]
    ctx = draw_context(space, name, seed, index)
    st, a, nh = B.make_entry(bank.context_of(i).params(space.n_sliders), (seed, set_id, index, attempt))
    return ctx, st, a, nh


# ---------------------------------------------------------------------------- banks
def check_sizes(sizes: dict, space: ContextSpace) -> dict:
    unknown = set(sizes) - set(SET_NAMES)
    if unknown:
        raise ValueError(f"unknown set(s) {sorted(unknown)}; allowed: {SET_NAMES}")
    out = {}
    for name in SET_NAMES:
        n = sizes.get(name, 0)
        minimum = 1 if name in ("train", "eval") else 0
        B._check_count(f"n_{name}", n, minimum, 10_000_000)
        out[name] = int(n)
    if out["extrap"] and not space.has_extrapolation:
        raise ValueError("n_extrap must be 0: these ranges have no extrapolation contexts "
                         "(extrap_margin is 0 or every range is fixed)")
    return out


def make_context_banks(space: ContextSpace, sizes: dict | None = None, seed: int = DEFAULT_SEED,
                       engine: str = "local", workers: int | None = 1, address: str | None = None,
                       progress: bool | None = None, desc: str = "context banks",
                       timings: list | None = None) -> dict:
    """Generate the sets of ``sizes`` (default ``DEFAULT_SIZES``) for ``space`` with master seed
    ``seed``, one ``sweep.parallel.parallel_map`` over all entries (ordered: the result does not
    depend on the engine or the number of workers). ``timings``: a list that receives
    (set, seconds) per entry (the cost of one entry on one worker)."""
    from ..sweep.parallel import ParallelMapError, parallel_map

    sizes = check_sizes(dict(DEFAULT_SIZES if sizes is None else sizes), space)
    seed = B._check_count("seed", seed, 0, 2**31 - 1)
    proc = B.procedure()
    items = [(space, name, seed, i, proc) for name in SET_NAMES for i in range(sizes[name])]
    try:
        res = parallel_map(_entry_task, items, engine=engine, workers=workers, address=address,
                           progress=progress, desc=desc, unit="entry")
    except ParallelMapError as e:
        first = e.errors[0]
        _, name, _, index, _ = first.item
        raise ValueError(f"could not make {len(e.errors)} of {len(items)} context bank entries; first: "
                         f"{name}[{index}]: {first.type}: {first.message}") from None
    N = space.n_sliders
    out = {}
    k = 0
    for name in SET_NAMES:
        m = sizes[name]
        if m == 0:
            continue
        rows = res[k:k + m]
        k += m
        bank = ContextBank(
            name, np.array([r[0] for r in rows]).reshape(m, 4), np.array([r[1] for r in rows]).reshape(m, N),
            np.array([r[2] for r in rows], dtype=np.float64), np.array([r[3] for r in rows], dtype=np.float64),
            np.array([r[4] for r in rows], dtype=np.float64),
            np.array([r[5] for r in rows], dtype=np.int64).reshape(m, 4),
            np.array([r[6] for r in rows], dtype=np.int64))
        out[name] = _freeze(bank)
        if timings is not None:
            timings.extend((name, r[7]) for r in rows)
    return out


def _meta(space: ContextSpace, seed: int, sizes: dict) -> dict:
    return {"version": CONTEXT_BANK_VERSION, "seed": int(seed), "sizes": sizes,
            "procedure": {k: (list(v) if isinstance(v, tuple) else v) for k, v in B.procedure().items()},
            "max_attempts": MAX_ATTEMPTS, "set_ids": SET_IDS, "context_stream": CONTEXT_STREAM,
            "bank_version": B.BANK_VERSION, "solver_version": EXACT_SOLVER_VERSION,
            "command": MAKE_COMMAND}


def save_context_banks(path, banks: dict, space: ContextSpace, seed: int) -> None:
    """Write the sets atomically (temporary file + rename) as a compressed .npz."""
    arrays = {}
    for b in banks.values():
        arrays.update(b.arrays())
    arrays["space"] = np.array(json.dumps(space.to_dict()))
    arrays["meta"] = np.array(json.dumps(_meta(space, seed, {k: len(b) for k, b in banks.items()})))
    B.atomic_savez(path, arrays)


def load_context_banks(path) -> tuple[dict, ContextSpace, dict]:
    """(sets by name, ``ContextSpace``, meta) from a file written by ``save_context_banks``;
    ``ValueError`` (naming the file) if it is not one, or its arrays are inconsistent."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"context bank file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "space" not in z or "meta" not in z:
                raise ValueError(f"{str(path)!r} is not a context bank file (no 'space'/'meta')")
            space = ContextSpace.from_dict(json.loads(str(z["space"])))
            meta = json.loads(str(z["meta"]))
            banks = {}
            for name in SET_NAMES:
                if f"{name}_u" not in z:
                    if name in ("train", "eval"):
                        raise ValueError(f"context bank file {str(path)!r} has no {name!r} set")
                    continue
                banks[name] = _freeze(ContextBank(name, *(np.array(z[f"{name}_{k}"]) for k in _ARRAYS)))
    except ValueError:
        raise
    except Exception as e:  # noqa: BLE001 - a damaged file: zip, zlib, CRC, JSON or key errors
        raise ValueError(f"context bank file {str(path)!r} is unreadable ({type(e).__name__}: {e})") from None
    for name, b in banks.items():
        m = len(b)
        shapes = {"context": (m, 4), "u": (m, space.n_sliders), "offset": (m,), "two_amp0": (m,),
                  "entropy": (m, 4), "half_cycles": (m,)}
        for k, shape in shapes.items():
            if getattr(b, k).shape != shape:
                raise ValueError(f"context bank file {str(path)!r}: {name}_{k} has shape "
                                 f"{getattr(b, k).shape}, expected {shape}")
        if m == 0:
            raise ValueError(f"context bank file {str(path)!r}: set {name!r} is empty")
    return banks, space, meta


def cache_key(space: ContextSpace, sizes: dict, seed: int) -> str:
    key = {"space": space.to_dict(), "sizes": sizes, "seed": seed, "version": CONTEXT_BANK_VERSION,
           "bank_version": B.BANK_VERSION, "solver_version": EXACT_SOLVER_VERSION,
           "max_attempts": MAX_ATTEMPTS, "procedure": {k: (list(v) if isinstance(v, tuple) else v) for k, v in B.procedure().items()}}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


_MEMORY: dict = {}


def get_context_banks(space: ContextSpace, path=None) -> dict:
    """The sets for ``space`` (memory-cached per file / space).

    ``path``: a context bank file (its ``ContextSpace`` must equal ``space``); None picks the
    shipped file when ``space`` is the default one and the file exists, else the on-disk cache
    (generated on first use, ``CACHED_SIZES``; see the module docstring).
    """
    if path is not None:
        key = ("file", str(Path(path).resolve()))
        if key not in _MEMORY:
            banks, sp, _ = load_context_banks(path)
            _MEMORY[key] = (banks, sp)
        banks, sp = _MEMORY[key]
        if sp != space:
            raise ValueError(f"context bank file {str(path)!r} was made for {sp.to_dict()}, not for "
                             f"{space.to_dict()}")
        return banks
    if space.is_default() and space.n_sliders == 30 and SHIPPED_PATH.is_file():
        key = ("shipped",)
        if key not in _MEMORY:
            try:
                banks, sp, _ = load_context_banks(SHIPPED_PATH)
            except ValueError as e:
                raise ValueError(f"{e}; restore the shipped file (`git checkout "
                                 f"slider_env/data/context_banks.npz`) or make it again with "
                                 f"`{MAKE_COMMAND}`") from None
            if sp != space:
                raise ValueError(f"the shipped context bank file was made for {sp.to_dict()}; "
                                 f"regenerate it with `{MAKE_COMMAND}`")
            _MEMORY[key] = banks
        return _MEMORY[key]
    sizes = dict(CACHED_SIZES)
    if not space.has_extrapolation:
        sizes["extrap"] = 0
    ck = cache_key(space, sizes, DEFAULT_SEED)
    key = ("cache", ck)
    if key in _MEMORY:
        return _MEMORY[key]
    fpath = B.cache_dir() / f"context-banks-{ck}.npz"

    def read(p):
        banks, sp, meta = load_context_banks(p)
        if sp != space:
            raise ValueError(f"it was made for {sp.to_dict()}")
        got = {k: len(b) for k, b in banks.items()}
        if got != {k: v for k, v in sizes.items() if v}:
            raise ValueError(f"its sets have {got} entries, not {sizes}")
        return banks

    banks = B.read_cache_file(fpath, read)
    if banks is None:
        banks = make_context_banks(space, sizes, DEFAULT_SEED, workers=B.bank_workers(), progress=True,
                                   desc=f"generating context banks (cached in {fpath.name})")
        try:
            save_context_banks(fpath, banks, space, DEFAULT_SEED)
        except OSError:
            pass  # read-only cache: keep the banks in memory only
    _MEMORY[key] = banks
    return banks


# ---------------------------------------------------------------------------- pinned contexts
def _bits(x: float) -> int:
    return int(np.float64(x).view(np.uint64))


def pinned_entropy_prefix(ctx: Context, state_seed: int) -> tuple:
    return (int(state_seed), PIN_ID) + tuple(_bits(v) for v in ctx.as_tuple())


_PINNED: dict = {}
#: Pinned states kept in memory per process (least recently used dropped first).
PINNED_MEMORY = 4096


def pinned_state(space: ContextSpace, ctx: Context, state_seed: int = 0) -> tuple:
    """(u, theta, offset, 2A0, half-cycles, attempt) of the jammed state of a pinned context
    (module docstring), from memory, the disk cache, or generated (and cached)."""
    prefix = pinned_entropy_prefix(ctx, state_seed)
    proc = B.procedure()
    key = (space.n_sliders, prefix, json.dumps(proc, sort_keys=True, default=list))
    if key in _PINNED:
        val = _PINNED.pop(key)
        _PINNED[key] = val  # most recently used last
        return val
    h = hashlib.sha256(json.dumps({"n": space.n_sliders, "prefix": prefix, "proc": key[2],
                                   "version": CONTEXT_BANK_VERSION, "bank_version": B.BANK_VERSION,
                                   "solver_version": EXACT_SOLVER_VERSION,
                                   "max_attempts": MAX_ATTEMPTS}, sort_keys=True).encode()).hexdigest()[:20]
    fpath = B.cache_dir() / f"context-state-{h}.npz"

    def read(p):
        with np.load(p, allow_pickle=False) as z:
            u = np.array(z["u"])
            if u.shape != (space.n_sliders,) or tuple(int(x) for x in z["prefix"]) != prefix:
                raise ValueError("it holds another state")
            return (u, float(z["theta"]), float(z["offset"]), float(z["two_amp0"]),
                    int(z["half_cycles"]), int(z["attempt"]))

    val = B.read_cache_file(fpath, read)
    if val is None:
        st, a, nh, attempt = jammed_state(space, ctx, prefix, proc)
        val = (st.u, st.theta, st.offset, a, nh, attempt)
        try:
            B.atomic_savez(fpath, {"u": st.u, "theta": np.array(st.theta), "offset": np.array(st.offset),
                                  "two_amp0": np.array(a), "half_cycles": np.array(nh),
                                  "attempt": np.array(attempt), "prefix": np.array(prefix, dtype=np.uint64)})
        except OSError:
            pass  # read-only cache: memory only
    val[0].setflags(write=False)
    _PINNED[key] = val
    while len(_PINNED) > PINNED_MEMORY:
        _PINNED.pop(next(iter(_PINNED)))
    return val
