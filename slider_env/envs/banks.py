"""Banks of (context, jammed state) pairs: where the episodes of the environments start.

A *bank entry* is a context (``context.Context``) and the state of a chain with that context
that was cycled at a fixed amplitude 2A0 in the jammed/intermittent range and then stayed
quiescent (|jump| < 0.7, ``records.REST_THRESHOLD``) for ``QUIESCENT_RUN`` = 10 consecutive
half-cycles (``make_entry``). One ``Bank`` type holds the entries of one set ("train", "eval",
"extrap") for both kinds of context space; every bank entry knows its context.

The jamming procedure (``make_entry(params, entropy)``), from its own entropy tuple:

1. ``rng = numpy.random.default_rng(entropy)``;
2. ``two_amp0 = rng.uniform(lo, hi)`` with (lo, hi) = (0.0070, 0.0074) x 2A*(params) /
   2A*(paper) (0.962-1.017 x the chain's own 2A*; 2A* = 7.276e-3 for the paper's chain);
3. ``state = chain.initial_state(params, seed=rng)`` (theta = 0, seeded spring perturbations);
4. ``WARMUP`` = 400 half-cycles of the fixed protocol +A0, -A0, ... (exact solver) in one call;
5. then half-cycles one by one (-A0 after a dilation, +A0 after a contraction) until
   ``QUIESCENT_RUN`` consecutive ones are quiescent; the entry is the state at the end of the
   last of them, with theta at +-A0. An attempt that has not got there within
   ``MAX_EXTRA_HALF_CYCLES`` = 20000 half-cycles is rejected.

What is done to the jammed state before the first step is the bank's *start kind*
(``START_KINDS``):

* ``"jammed"``: nothing; the episode starts at theta = +-A0 (the v0 ids). Since 2A0 is
  proportional to the context's 2A*, theta at reset reveals 2A* of a hidden context.
* ``"settled"``: the state is then carried by the physics to theta = 0 with one quasi-static
  half-cycle to the target 0 (``settle``): the chain at rest at the reference temperature,
  whatever its context, so nothing at reset depends on the context except the positions the
  physics made (the v1 randomised ids).

Entropy schemes (both regenerate any entry alone, bit for bit on the same platform and exact
solver version, ``layout.EXACT_SOLVER_VERSION``):

* point spaces (``make_bank``, the v0 files): entropy (seed, bank_id, attempt) with bank_id 0
  ("train") and 1 ("eval"); the attempts 0, 1, ... are run in order and the first ``n`` that
  become quiescent are the entries;
* box spaces (``make_context_banks``): entry ``index`` of set S draws its context from
  ``default_rng([seed, set_id, index, CONTEXT_STREAM])`` (``ContextSpace.sample``, or
  ``sample_extrap`` for "extrap"; set ids 10, 11, 12), then its state with entropy
  (seed, set_id, index, attempt) for attempt = 0, 1, ... up to ``MAX_ATTEMPTS`` (the context is
  kept, so the contexts stay uniform).
* pinned contexts (``reset(options={"context": ...})`` with a context in no bank):
  (state_seed, 13, b(tan_alpha), b(l0), b(mu_s), b(mu_d), attempt), b(x) the 64 bits of x
  (``pinned_state``), cached in memory and on disk.

Files (``numpy.savez_compressed``, written atomically): for each set S the arrays ``S_u``
[M, N], ``S_theta``, ``S_offset``, ``S_two_amp0`` [M], ``S_entropy`` [M, 3 or 4],
``S_half_cycles`` [M] and, for box spaces, ``S_context`` [M, 4] (tan_alpha, l0, mu_s, mu_d);
then the space as JSON (``params`` for a point, ``space`` for a box) and ``meta`` (version,
seed, sizes, procedure, solver version, start kind, the command that made the file). Shipped
files (``SHIPPED``): the paper's chain (v0), the default box jammed (randomised v0) and settled
(randomised v1). Other spaces get banks generated on first use (``CACHED_SIZES``, seed 0) on
the local process pool with a progress bar and cached as ``banks-<hash>.npz`` /
``context-banks-<hash>.npz`` under ``cache_dir()``. Every read of a cache checks its arrays and
physics (shapes, finite values, every state at rest for its context, theta as its start kind
says); a damaged or stale cache file is reported with a ``BankCacheWarning`` and made again. A
damaged shipped file is an error naming the file and how to restore it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..chain import Chain, ChainState, fixed_amplitude_targets, validate_state
from ..params import N_MAX_EXACT, ChainParams
from ..physics.layout import EXACT_SOLVER_VERSION
from ..records import REST_THRESHOLD
from .context import CONTEXT_KEYS, Context, ContextPoint, ContextSpace

#: Version of the jamming procedure (enters the cache hashes).
BANK_VERSION = 1
#: Version of the box-space generation (context draws, attempts; enters the cache hashes).
CONTEXT_BANK_VERSION = 1
#: 2A0 range for the paper's chain; scaled by 2A*(params) / 2A*(paper) otherwise.
TWO_AMP0_RANGE = (0.0070, 0.0074)
#: Fixed-amplitude half-cycles run first (one compiled call).
WARMUP = 400
#: Consecutive quiescent half-cycles required at the end.
QUIESCENT_RUN = 10
#: Half-cycles after the warm-up before an attempt is rejected.
MAX_EXTRA_HALF_CYCLES = 20_000
#: What is done to a jammed state before the first step (module docstring).
START_KINDS = ("jammed", "settled")
DEFAULT_SEED = 0
#: Entropy ids of the sets: point spaces (v0 files) and box spaces, and of pinned contexts.
BANK_IDS = {"train": 0, "eval": 1}
SET_IDS = {"train": 10, "eval": 11, "extrap": 12}
PIN_ID = 13
#: Last entropy word of a context draw (never an attempt number).
CONTEXT_STREAM = 2**32 - 1
#: Attempts per box-space entry before its context is declared non-jamming.
MAX_ATTEMPTS = 16
BANK_NAMES = tuple(BANK_IDS)
SET_NAMES = tuple(SET_IDS)
#: Sizes of the shipped files and of the banks generated on first use.
DEFAULT_SIZES = {"train": 256, "eval": 128}
CONTEXT_DEFAULT_SIZES = {"train": 4096, "eval": 512, "extrap": 512}
CACHED_SIZES = {"train": 64, "eval": 32}
CONTEXT_CACHED_SIZES = {"train": 256, "eval": 64, "extrap": 64}
#: Environment variable: processes of the pool that generates a bank on first use.
WORKERS_ENV = "SLIDER_CHAIN_BANK_WORKERS"
DATA = Path(__file__).resolve().parent.parent / "data"
#: The shipped files by (space kind, start kind) and the commands that make them.
SHIPPED = {("point", "jammed"): DATA / "banks.npz",
           ("box", "jammed"): DATA / "context_banks.npz",
           ("box", "settled"): DATA / "context_banks_settled.npz"}
MAKE_COMMANDS = {
    ("point", "jammed"): "slider-chain make-banks --out slider_env/data/banks.npz --seed 0 --n-train 256 --n-eval 128",
    ("box", "jammed"): "slider-chain make-banks --context random --out slider_env/data/context_banks.npz --seed 0 "
                       "--n-train 4096 --n-eval 512 --n-extrap 512 --workers 2",
    ("box", "settled"): "slider-chain make-banks --context random --start settled --out "
                        "slider_env/data/context_banks_settled.npz --from slider_env/data/context_banks.npz",
}
SHIPPED_PATH = SHIPPED[("point", "jammed")]
CONTEXT_SHIPPED_PATH = SHIPPED[("box", "jammed")]
MAKE_COMMAND = MAKE_COMMANDS[("point", "jammed")]
_ARRAYS = ("u", "theta", "offset", "two_amp0", "entropy", "half_cycles")


class BankCacheWarning(UserWarning):
    """A cached bank file was damaged (or stale) and is being regenerated."""


def space_kind(space) -> str:
    return "point" if isinstance(space, ContextPoint) else "box"


def as_space(space):
    """A context space from a space or a ``ChainParams`` (its one-point space)."""
    if isinstance(space, ChainParams):
        return ContextPoint.of(space)
    if not isinstance(space, (ContextPoint, ContextSpace)):
        raise ValueError(f"expected a ContextPoint, a ContextSpace or ChainParams, got {type(space).__name__}")
    return space


def check_start_kind(start) -> str:
    if not isinstance(start, str) or start not in START_KINDS:
        raise ValueError(f"start must be one of {START_KINDS}, got {start!r}")
    return start


# ---------------------------------------------------------------------------------- the bank type
@dataclass(frozen=True)
class Bank:
    """The entries of one set (read-only arrays): ``context_of(i)``, ``state(i)``."""

    name: str
    context: np.ndarray      # [M, 4]: tan_alpha, l0, mu_s, mu_d
    u: np.ndarray            # [M, N]
    theta: np.ndarray
    offset: np.ndarray
    two_amp0: np.ndarray
    entropy: np.ndarray      # [M, 3] (point scheme) or [M, 4] (box scheme)
    half_cycles: np.ndarray

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def context_of(self, i: int) -> Context:
        return Context.from_array(self.context[i])

    def state(self, i: int) -> ChainState:
        return ChainState(self.u[i].copy(), float(self.theta[i]), float(self.offset[i]))

    def arrays(self, with_context: bool = True) -> dict:
        keys = (("context",) if with_context else ()) + _ARRAYS
        return {f"{self.name}_{k}": getattr(self, k) for k in keys}

    def fingerprint(self, indices) -> str:
        """A hash of the entries ``indices`` (contexts and states): a key for caches of results."""
        h = hashlib.sha256()
        idx = np.asarray(indices, dtype=np.int64)
        for a in (self.context, self.u, self.theta):
            h.update(np.ascontiguousarray(a[idx]).tobytes())
        return h.hexdigest()[:16]


def _bank(name, context, u, theta, offset, two_amp0, entropy, half_cycles) -> Bank:
    b = Bank(name, *(np.array(a) for a in (context, u, theta, offset, two_amp0, entropy, half_cycles)))
    for k in ("context",) + _ARRAYS:
        getattr(b, k).setflags(write=False)
    return b


# ---------------------------------------------------------------------------------- one entry
def generation_params(params: ChainParams) -> ChainParams:
    """The parameters a bank for ``params`` is generated with (exact solver when possible; a
    state at rest does not depend on the solver)."""
    solver = "exact" if params.n_sliders <= N_MAX_EXACT else params.solver
    return ChainParams(solver=solver, dt=params.dt if solver != "exact" else ChainParams().dt,
                       n_sliders=params.n_sliders, l0=params.l0, tan_alpha=params.tan_alpha,
                       mu_s=params.mu_s, mu_d=params.mu_d)


def physical_dict(params: ChainParams) -> dict:
    return {k: getattr(params, k) for k in ("n_sliders", "l0", "tan_alpha", "mu_s", "mu_d")}


def two_amp0_range(params: ChainParams, base=None) -> tuple[float, float]:
    """``base`` (default ``TWO_AMP0_RANGE``) scaled by 2A*(params) / 2A*(paper's parameters)."""
    lo, hi = TWO_AMP0_RANGE if base is None else base
    ratio = params.two_amp_critical / ChainParams().two_amp_critical
    return lo * ratio, hi * ratio


def procedure() -> dict:
    """The jamming procedure's constants as they are now (they travel with each item to the
    pool's workers, so a worker runs exactly the caller's procedure)."""
    return {"two_amp0_range": tuple(TWO_AMP0_RANGE), "warmup": WARMUP, "quiescent_run": QUIESCENT_RUN,
            "max_extra_half_cycles": MAX_EXTRA_HALF_CYCLES}


def make_entry(params: ChainParams, entropy, proc: dict | None = None) -> tuple[ChainState, float, int] | None:
    """One jammed state from its entropy: (state, 2A0, half-cycles run), or None if the chain
    did not become quiescent within MAX_EXTRA_HALF_CYCLES (module docstring, steps 1-5)."""
    proc = procedure() if proc is None else proc
    warmup = proc["warmup"]
    gp = generation_params(params)
    rng = np.random.default_rng([int(e) for e in entropy])
    lo, hi = two_amp0_range(gp, proc["two_amp0_range"])
    two_amp0 = float(rng.uniform(lo, hi))
    chain = Chain(gp, state=None, seed=rng)  # initial_state(gp, seed=rng): same generator
    a0 = 0.5 * two_amp0
    chain.run(fixed_amplitude_targets(two_amp0, warmup, 1.0), record_springs=False)
    run = 0
    for extra in range(1, proc["max_extra_half_cycles"] + 1):
        rec = chain.half_cycle(-a0 if chain.theta > 0 else a0)
        run = run + 1 if abs(rec["jump"]) < REST_THRESHOLD else 0
        if run >= proc["quiescent_run"]:
            return chain.state, two_amp0, warmup + extra
    return None


def settle(params: ChainParams, state: ChainState) -> ChainState:
    """The ``"settled"`` start: ``state`` carried by the physics to theta = 0 (one quasi-static
    half-cycle to the target 0, the generation solver); the result is at rest with theta = 0."""
    chain = Chain(generation_params(params), state=state)
    chain.half_cycle(0.0)
    out = chain.state
    if out.theta != 0.0:  # pragma: no cover - the kernel ends a half-cycle at its target
        raise RuntimeError(f"settle ended at theta = {out.theta!r}, not 0")
    return out


def _start(params: ChainParams, state: ChainState, start: str) -> ChainState:
    return settle(params, state) if start == "settled" else state


def _check_count(name, n, minimum=1, maximum=1_000_000):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not (minimum <= n <= maximum):
        raise ValueError(f"{name} must be an integer with {minimum} <= {name} <= {maximum}, got {n!r}")
    return int(n)


def bank_workers(workers=None):
    """The pool size for generating banks: ``workers``, else ``$SLIDER_CHAIN_BANK_WORKERS``, else
    None (one per CPU); ``ValueError`` for anything but an integer >= 1."""
    if workers is None:
        env = os.environ.get(WORKERS_ENV)
        if not env:
            return None
        try:
            workers = int(env)
        except ValueError:
            raise ValueError(f"${WORKERS_ENV} must be an integer >= 1, got {env!r}") from None
        if workers < 1:
            raise ValueError(f"${WORKERS_ENV} must be an integer >= 1, got {env!r}")
        return workers
    return _check_count("workers", workers, 1, 4096)


# ---------------------------------------------------------------------------------- point scheme
def _attempt(args):
    """One attempt of the point scheme in a worker (top-level, picklable: ``slider_env.parallel``)."""
    phys, solver, dt, entropy, proc, start = args
    params = ChainParams(solver=solver, dt=dt, **phys)
    res = make_entry(params, entropy, proc)
    if res is None:
        return None
    st, a, nh = res
    st = _start(params, st, start)
    return st.u, st.theta, st.offset, a, nh + (start == "settled")


def make_bank(params: ChainParams, name: str, n: int, seed: int = DEFAULT_SEED, progress: bool | None = None,
              workers: int | None = 1, desc: str | None = None, start: str = "jammed") -> Bank:
    """``n`` entries of set ``name`` ("train" or "eval") of the one-point space of ``params``
    (the point scheme of the module docstring). ``workers`` > 1 (or None: one per CPU) runs the
    attempts on a local process pool in attempt order, which gives the same bank bit for bit.
    ``progress``: a bar over the entries (None: when stderr is a terminal)."""
    from ..parallel import ParallelMapError, parallel_imap, progress_bar

    if name not in BANK_IDS:
        raise ValueError(f"bank must be one of {BANK_NAMES}, got {name!r}")
    n = _check_count("n", n)
    seed = _check_count("seed", seed, 0, 2**63 - 1)
    start = check_start_kind(start)
    gp = generation_params(params)
    rows = []
    bar = progress_bar(n, progress, desc or f"bank {name}", "state")
    phys, proc = physical_dict(gp), procedure()
    attempts = ((phys, gp.solver, gp.dt, (seed, BANK_IDS[name], a), proc, start) for a in range(4 * n + 16))
    results = parallel_imap(_attempt, attempts, workers=workers, progress=False, window=None)
    attempt = 0
    try:
        for res in results:
            attempt += 1
            if res is None:
                continue
            rows.append(res + ((seed, BANK_IDS[name], attempt - 1),))
            bar.update(1)
            if len(rows) == n:
                break
    except ParallelMapError as e:
        err = e.errors[0]
        raise ValueError(f"could not make the {name!r} bank: attempt {err.item[3][-1]!r} failed: "
                         f"{err.type}: {err.message}") from None
    finally:
        results.close()
        bar.close()
    if len(rows) < n:
        raise ValueError(
            f"could not make the {name!r} bank: only {len(rows)} of {n} attempts out of {attempt} became "
            f"quiescent within {MAX_EXTRA_HALF_CYCLES} half-cycles at 2A0 in {two_amp0_range(gp)} (do these "
            "parameters jam? mu_s == mu_d has no jammed range above 2A*)")
    ctx = np.tile(np.array(ContextPoint.of(gp).context.as_tuple()), (n, 1))
    cols = list(zip(*rows))
    return _bank(name, ctx, np.array(cols[0]).reshape(n, gp.n_sliders), np.array(cols[1], dtype=np.float64),
                 np.array(cols[2], dtype=np.float64), np.array(cols[3], dtype=np.float64),
                 np.array(cols[5], dtype=np.int64).reshape(n, 3), np.array(cols[4], dtype=np.int64))


def make_banks(params: ChainParams | None = None, sizes: dict | None = None, seed: int = DEFAULT_SEED,
               progress: bool | None = None, workers: int | None = 1, desc: str | None = None,
               start: str = "jammed") -> dict:
    """Both sets of a point space (``make_bank`` for "train" and "eval")."""
    params = params or ChainParams()
    sizes = dict(DEFAULT_SIZES if sizes is None else sizes)
    return {name: make_bank(params, name, sizes[name], seed, progress, workers,
                            None if desc is None else f"{desc} {name}", start)
            for name in BANK_NAMES}


# ---------------------------------------------------------------------------------- box scheme
def draw_context(space: ContextSpace, name: str, seed: int, index: int) -> Context:
    """The context of entry ``index`` of set ``name`` (box scheme)."""
    rng = np.random.default_rng([int(seed), SET_IDS[name], int(index), CONTEXT_STREAM])
    return space.sample_extrap(rng) if name == "extrap" else space.sample(rng)


def jammed_state(space: ContextSpace, ctx: Context, prefix: tuple, proc: dict | None = None):
    """(state, 2A0, half-cycles, attempt): the first quiescent attempt of ``make_entry`` for
    ``ctx`` with entropy ``prefix + (attempt,)``; ``ValueError`` after ``MAX_ATTEMPTS``."""
    proc = proc or procedure()
    params = ctx.params(space.n_sliders)
    for attempt in range(MAX_ATTEMPTS):
        res = make_entry(params, tuple(prefix) + (attempt,), proc)
        if res is not None:
            return res + (attempt,)
    raise ValueError(f"no jammed state for the context {ctx} in {MAX_ATTEMPTS} attempts (entropy "
                     f"{tuple(prefix)} + attempt): no attempt became quiescent within "
                     f"{proc['max_extra_half_cycles']} half-cycles at 2A0 in "
                     f"{two_amp0_range(params, proc['two_amp0_range'])}")


def make_context_entry(space: ContextSpace, name: str, seed: int, index: int, proc: dict | None = None,
                       start: str = "jammed"):
    """Entry ``index`` of set ``name``: (context [4], u, theta, offset, 2A0, entropy [4], half-cycles)."""
    ctx = draw_context(space, name, seed, index)
    prefix = (int(seed), SET_IDS[name], int(index))
    st, a, nh, attempt = jammed_state(space, ctx, prefix, proc)
    st = _start(ctx.params(space.n_sliders), st, start)
    return (np.array(ctx.as_tuple()), st.u, st.theta, st.offset, a,
            np.array(prefix + (attempt,), dtype=np.int64), nh + (start == "settled"))


def _entry_task(args):
    """Worker body of ``make_context_banks`` (top-level, picklable: ``slider_env.parallel``)."""
    space, name, seed, index, proc, start = args
    t0 = time.perf_counter()
    res = make_context_entry(space, name, seed, index, proc, start)
    return res + (time.perf_counter() - t0,)


def regenerate_entry(space: ContextSpace, bank: Bank, i: int, start: str = "jammed"):
    """Entry i of a box-scheme ``bank`` made again from its entropy: (context, state, 2A0, half-cycles)."""
    seed, set_id, index, attempt = (int(x) for x in bank.entropy[i])
    name = {v: k for k, v in SET_IDS.items()}[set_id]
    ctx = draw_context(space, name, seed, index)
    params = bank.context_of(i).params(space.n_sliders)
    st, a, nh = make_entry(params, (seed, set_id, index, attempt))
    return ctx, _start(params, st, start), a, nh + (start == "settled")


def check_sizes(sizes: dict, space: ContextSpace) -> dict:
    unknown = set(sizes) - set(SET_NAMES)
    if unknown:
        raise ValueError(f"unknown set(s) {sorted(unknown)}; allowed: {SET_NAMES}")
    out = {}
    for name in SET_NAMES:
        n = sizes.get(name, 0)
        _check_count(f"n_{name}", n, 1 if name in ("train", "eval") else 0, 10_000_000)
        out[name] = int(n)
    if out["extrap"] and not space.has_extrapolation:
        raise ValueError("n_extrap must be 0: these ranges have no extrapolation contexts "
                         "(extrap_margin is 0 or every range is fixed)")
    return out


def make_context_banks(space: ContextSpace, sizes: dict | None = None, seed: int = DEFAULT_SEED,
                       engine: str = "local", workers: int | None = 1, address: str | None = None,
                       progress: bool | None = None, desc: str = "context banks",
                       timings: list | None = None, start: str = "jammed") -> dict:
    """The sets of ``sizes`` (default ``CONTEXT_DEFAULT_SIZES``) of a box space (box scheme), one
    ordered ``parallel_map`` over all entries (the result does not depend on the engine or the
    number of workers). ``timings``: a list that receives (set, seconds) per entry."""
    from ..parallel import ParallelMapError, parallel_map

    sizes = check_sizes(dict(CONTEXT_DEFAULT_SIZES if sizes is None else sizes), space)
    seed = _check_count("seed", seed, 0, 2**31 - 1)
    start = check_start_kind(start)
    proc = procedure()
    items = [(space, name, seed, i, proc, start) for name in SET_NAMES for i in range(sizes[name])]
    try:
        res = parallel_map(_entry_task, items, engine=engine, workers=workers, address=address,
                           progress=progress, desc=desc, unit="entry")
    except ParallelMapError as e:
        first = e.errors[0]
        raise ValueError(f"could not make {len(e.errors)} of {len(items)} context bank entries; first: "
                         f"{first.item[1]}[{first.item[3]}]: {first.type}: {first.message}") from None
    out, k = {}, 0
    for name in SET_NAMES:
        m = sizes[name]
        if m == 0:
            continue
        rows, k = res[k:k + m], k + m
        cols = list(zip(*rows))
        out[name] = _bank(name, np.array(cols[0]).reshape(m, 4), np.array(cols[1]).reshape(m, space.n_sliders),
                          np.array(cols[2], dtype=np.float64), np.array(cols[3], dtype=np.float64),
                          np.array(cols[4], dtype=np.float64), np.array(cols[5], dtype=np.int64).reshape(m, 4),
                          np.array(cols[6], dtype=np.int64))
        if timings is not None:
            timings.extend((name, r[7]) for r in rows)
    return out


def settle_banks(space, banks: dict) -> dict:
    """Jammed banks carried to the ``"settled"`` start (``settle`` of every entry): the same as
    generating them settled, without the jamming (seconds instead of minutes)."""
    out = {}
    for name, b in banks.items():
        sts = [settle(as_space(space).params_of(b.context_of(i)), b.state(i)) for i in range(len(b))]
        out[name] = _bank(name, b.context, np.stack([s.u for s in sts]), [s.theta for s in sts],
                          [s.offset for s in sts], b.two_amp0, b.entropy, b.half_cycles + 1)
    return out


# ---------------------------------------------------------------------------------- files
def atomic_savez(path, arrays: dict) -> None:
    """``numpy.savez_compressed`` to a temporary file in the same directory, then renamed over
    ``path`` (readers never see a partial file; the mode follows the umask)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp.npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez_compressed(tmp, **arrays)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def solver_version(params: ChainParams) -> int:
    """Version of the arithmetic a bank is generated with (``layout.EXACT_SOLVER_VERSION`` for the
    exact solver; the Verlet solvers have not changed: 1)."""
    return EXACT_SOLVER_VERSION if params.solver == "exact" else 1


def file_solver_version(meta: dict) -> int:
    """The solver version recorded in a bank file's meta (1 if none: made before versions)."""
    return int(meta.get("solver_version", 1))


def _meta(space, seed: int, sizes: dict, start: str) -> dict:
    kind = space_kind(space)
    if kind == "point":
        gp = generation_params(space.nominal())
        meta = {"version": BANK_VERSION, "seed": int(seed), "sizes": sizes, "warmup": WARMUP,
                "quiescent_run": QUIESCENT_RUN, "rest_threshold": REST_THRESHOLD,
                "max_extra_half_cycles": MAX_EXTRA_HALF_CYCLES, "two_amp0_range": list(two_amp0_range(gp)),
                "solver": gp.solver, "solver_version": solver_version(gp)}
    else:
        meta = {"version": CONTEXT_BANK_VERSION, "seed": int(seed), "sizes": sizes,
                "procedure": {k: (list(v) if isinstance(v, tuple) else v) for k, v in procedure().items()},
                "max_attempts": MAX_ATTEMPTS, "set_ids": SET_IDS, "context_stream": CONTEXT_STREAM,
                "bank_version": BANK_VERSION, "solver_version": EXACT_SOLVER_VERSION}
    meta["command"] = MAKE_COMMANDS.get((kind, start), MAKE_COMMANDS[(kind, "jammed")])
    if start != "jammed":
        meta["start"] = start
    return meta


def save_banks(path, banks: dict, space, seed: int, start: str = "jammed") -> None:
    """Write the sets atomically as a compressed .npz (the format of the space's kind)."""
    space = as_space(space)
    point = space_kind(space) == "point"
    arrays = {}
    for b in banks.values():
        arrays.update(b.arrays(with_context=not point))
    if point:
        arrays["params"] = np.array(json.dumps(physical_dict(space.nominal())))
    else:
        arrays["space"] = np.array(json.dumps(space.to_dict()))
    arrays["meta"] = np.array(json.dumps(_meta(space, seed, {k: len(b) for k, b in banks.items()}, start)))
    atomic_savez(path, arrays)


def load_banks(path) -> tuple[dict, object, dict]:
    """(sets by name, context space, meta) from a file written by ``save_banks`` (either kind);
    ``ValueError`` naming the file if it is not one or its arrays are inconsistent."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"bank file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z or ("space" not in z and "params" not in z):
                raise ValueError(f"{str(path)!r} is not a bank file (no 'params'/'space' and 'meta')")
            meta = json.loads(str(z["meta"]))
            if "space" in z:
                space, names = ContextSpace.from_dict(json.loads(str(z["space"]))), SET_NAMES
            else:
                space, names = ContextPoint(**json.loads(str(z["params"]))), BANK_NAMES
            banks = {}
            for name in names:
                if f"{name}_u" not in z:
                    if name in ("train", "eval"):
                        raise ValueError(f"bank file {str(path)!r} has no {name!r} set")
                    continue
                arr = {k: np.array(z[f"{name}_{k}"]) for k in _ARRAYS}
                m = arr["theta"].shape[0]
                ctx = (np.array(z[f"{name}_context"]) if "space" in z else
                       np.tile(np.array(space.context.as_tuple()), (m, 1)))
                banks[name] = _bank(name, ctx, *(arr[k] for k in _ARRAYS))
    except ValueError:
        raise
    except Exception as e:  # noqa: BLE001 - a damaged file: zip, zlib, CRC, JSON or key errors
        raise ValueError(f"bank file {str(path)!r} is unreadable ({type(e).__name__}: {e})") from None
    E = 3 if space_kind(space) == "point" else 4
    for name, b in banks.items():
        m = len(b)
        if m == 0:
            raise ValueError(f"bank file {str(path)!r}: set {name!r} is empty")
        shapes = {"context": (m, 4), "u": (m, space.n_sliders), "offset": (m,), "two_amp0": (m,),
                  "entropy": (m, E), "half_cycles": (m,)}
        for k, shape in shapes.items():
            if getattr(b, k).shape != shape:
                raise ValueError(f"bank file {str(path)!r}: {name}_{k} has shape {getattr(b, k).shape}, "
                                 f"expected {shape}")
    return banks, space, meta


def file_start(meta: dict) -> str:
    """The start kind recorded in a bank file's meta ("jammed" if none)."""
    return str(meta.get("start", "jammed"))


def check_physics(banks: dict, space, start: str, solver: str = "exact", origin: str = "bank") -> dict:
    """Every entry valid for the space: its context in the space, finite values, at rest
    (``chain.validate_state`` with its context's parameters) and theta as the start kind says
    (0 for "settled"); ``ValueError`` naming the entry otherwise."""
    space = as_space(space)
    for name, b in banks.items():
        for a in (b.u, b.theta, b.offset, b.context):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{origin}: set {name!r} holds non-finite values")
        for i in range(len(b)):
            ctx = b.context_of(i)
            if space.varies:
                space.validate_context(ctx, f"{origin}: {name}[{i}] context")
            elif ctx != space.context:
                raise ValueError(f"{origin}: {name}[{i}] has the context {ctx}, not {space.context}")
            params = space.params_of(ctx, "plain")
            validate_state(b.state(i), params, name=f"{origin}: {name}[{i}]")
            if start == "settled" and b.theta[i] != 0.0:
                raise ValueError(f"{origin}: {name}[{i}] has theta = {b.theta[i]!r}, not 0 (a settled start)")
    return banks


# ---------------------------------------------------------------------------------- caches
def cache_dir() -> Path:
    d = os.environ.get("SLIDER_CHAIN_CACHE")
    if d:
        return Path(d)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "slider-chain"


def cache_key(space, sizes: dict, seed: int, start: str = "jammed", solver: str = "exact", dt: float = 1e-3) -> str:
    """The hash of a generated bank: everything it depends on (``start`` only when not "jammed",
    so the keys of the jammed banks are those of earlier releases)."""
    space = as_space(space)
    if space_kind(space) == "point":
        gp = generation_params(space.nominal(solver, dt) if space.n_sliders > N_MAX_EXACT else space.nominal())
        key = {"physics": physical_dict(gp), "solver": gp.solver, "sizes": sizes, "seed": seed,
               "version": BANK_VERSION, "warmup": WARMUP, "quiescent_run": QUIESCENT_RUN}
        if gp.solver != "exact":
            key["dt"] = gp.dt
        else:
            key["solver_version"] = EXACT_SOLVER_VERSION
    else:
        key = {"space": space.to_dict(), "sizes": sizes, "seed": seed, "version": CONTEXT_BANK_VERSION,
               "bank_version": BANK_VERSION, "solver_version": EXACT_SOLVER_VERSION,
               "max_attempts": MAX_ATTEMPTS,
               "procedure": {k: (list(v) if isinstance(v, tuple) else v) for k, v in procedure().items()}}
    if start != "jammed":
        key["start"] = start
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def read_cache_file(path: Path, read):
    """``read(path)`` if the cache file exists and reads cleanly, else None: any error while
    reading (a truncated file, a bad CRC, a missing array, a wrong shape, ``read``'s own checks)
    marks it damaged, which is reported with a ``BankCacheWarning``; the caller regenerates it."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return read(path)
    except Exception as e:  # noqa: BLE001 - any read error means a damaged file
        warnings.warn(f"bank cache file {str(path)!r} is damaged or stale ({type(e).__name__}: {e}); "
                      "regenerating it", BankCacheWarning, stacklevel=3)
        return None


_MEMORY: dict = {}


def get_banks(space, path=None, start: str = "jammed", solver: str = "exact", dt: float = 1e-3) -> dict:
    """The sets of ``space`` (a context space, or ``ChainParams`` for its one-point space) for
    the start kind ``start``, memory-cached per file / space.

    ``path``: a bank file (its space and start kind must be these); None picks the shipped file
    when there is one for (space, start) (``SHIPPED``), else the on-disk cache (generated on
    first use). ``solver``/``dt`` matter only for N > 256 (no exact solver there: the bank is
    generated with the env's).
    """
    space, start = as_space(space), check_start_kind(start)
    kind = space_kind(space)
    if path is not None:
        key = ("file", str(Path(path).resolve()))
        if key not in _MEMORY:
            banks, sp, meta = load_banks(path)
            _MEMORY[key] = (banks, sp, file_start(meta))
        banks, sp, fstart = _MEMORY[key]
        if sp != space:
            raise ValueError(f"bank file {str(path)!r} was made for {sp.to_dict()}, not for {space.to_dict()}")
        if fstart != start:
            raise ValueError(f"bank file {str(path)!r} holds {fstart!r} starts, not {start!r}")
        return banks
    shipped = SHIPPED.get((kind, start))
    if space.is_default() and shipped is not None and shipped.is_file():
        key = ("shipped", kind, start)
        if key not in _MEMORY:
            rel = f"slider_env/data/{shipped.name}"
            restore = f"restore the shipped file (`git checkout {rel}`) or make it again with `{MAKE_COMMANDS[(kind, start)]}`"
            try:
                banks, sp, meta = load_banks(shipped)
                if sp != space or file_start(meta) != start:
                    raise ValueError(f"it was made for {sp.to_dict()} with {file_start(meta)!r} starts")
                check_physics(banks, space, start, origin=f"bank file {str(shipped)!r}")
            except ValueError as e:
                raise ValueError(f"the shipped bank file {str(shipped)!r} is damaged ({e}); {restore}") from None
            _MEMORY[key] = banks
        return _MEMORY[key]
    if kind == "point":
        sizes = dict(CACHED_SIZES)
    else:
        sizes = dict(CONTEXT_CACHED_SIZES)
        if not space.has_extrapolation:
            sizes["extrap"] = 0
    ck = cache_key(space, sizes, DEFAULT_SEED, start, solver, dt)
    key = ("cache", ck)
    if key in _MEMORY:
        return _MEMORY[key]
    fpath = cache_dir() / (f"banks-{ck}.npz" if kind == "point" else f"context-banks-{ck}.npz")

    def read(p):
        banks, sp, meta = load_banks(p)
        if sp != space:
            raise ValueError(f"it was made for {sp.to_dict()}")
        got = {k: len(b) for k, b in banks.items()}
        if got != {k: v for k, v in sizes.items() if v}:
            raise ValueError(f"its sets have {got} entries, not {sizes}")
        if file_start(meta) != start:
            raise ValueError(f"it holds {file_start(meta)!r} starts")
        return check_physics(banks, space, start, origin="the cached bank")

    banks = read_cache_file(fpath, read)
    if banks is None:
        if kind == "point":
            desc = f"generating bank (cached in {fpath.name}):"
            gp = space.nominal(solver, dt)
            banks = make_banks(gp, sizes, DEFAULT_SEED, progress=True, workers=bank_workers(), desc=desc, start=start)
        else:
            desc = f"generating context banks (cached in {fpath.name})"
            banks = make_context_banks(space, sizes, DEFAULT_SEED, workers=bank_workers(), progress=True,
                                       desc=desc, start=start)
        try:
            save_banks(fpath, banks, space, DEFAULT_SEED, start)
        except OSError:
            pass  # read-only cache: keep the banks in memory only
    _MEMORY[key] = banks
    return banks


def bank_index(banks: dict) -> dict:
    """{context tuple: (set, index)} over every set (the first entry of a context wins)."""
    idx = {}
    for name, b in banks.items():
        for i, row in enumerate(b.context.tolist()):
            idx.setdefault(tuple(row), (name, i))
    return idx


# ---------------------------------------------------------------------------------- pinned contexts
def _bits(x: float) -> int:
    return int(np.float64(x).view(np.uint64))


def pinned_entropy_prefix(ctx: Context, state_seed: int) -> tuple:
    return (int(state_seed), PIN_ID) + tuple(_bits(v) for v in ctx.as_tuple())


_PINNED: dict = {}
#: Pinned states kept in memory per process (least recently used dropped first).
PINNED_MEMORY = 4096


def pinned_state(space: ContextSpace, ctx: Context, state_seed: int = 0, start: str = "jammed") -> tuple:
    """(u, theta, offset, 2A0, half-cycles, attempt) of the start state of a pinned context
    (module docstring), from memory, the disk cache (checked as a bank cache is), or generated
    (and cached)."""
    start = check_start_kind(start)
    prefix = pinned_entropy_prefix(ctx, state_seed)
    proc = procedure()
    key = (space.n_sliders, prefix, json.dumps(proc, sort_keys=True, default=list), start)
    if key in _PINNED:
        val = _PINNED.pop(key)
        _PINNED[key] = val  # most recently used last
        return val
    spec = {"n": space.n_sliders, "prefix": prefix, "proc": key[2], "version": CONTEXT_BANK_VERSION,
            "bank_version": BANK_VERSION, "solver_version": EXACT_SOLVER_VERSION, "max_attempts": MAX_ATTEMPTS}
    if start != "jammed":
        spec["start"] = start
    h = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]
    fpath = cache_dir() / f"context-state-{h}.npz"
    params = ctx.params(space.n_sliders)

    def read(p):
        with np.load(p, allow_pickle=False) as z:
            u = np.array(z["u"])
            if u.shape != (space.n_sliders,) or tuple(int(x) for x in z["prefix"]) != prefix:
                raise ValueError("it holds another state")
            val = (u, float(z["theta"]), float(z["offset"]), float(z["two_amp0"]), int(z["half_cycles"]),
                   int(z["attempt"]))
        validate_state(ChainState(u, val[1], val[2]), params, name="the cached pinned state")
        if start == "settled" and val[1] != 0.0:
            raise ValueError(f"its theta is {val[1]!r}, not 0 (a settled start)")
        if not (math.isfinite(val[3]) and val[3] > 0):
            raise ValueError(f"its 2A0 is {val[3]!r}")
        return val

    val = read_cache_file(fpath, read)
    if val is None:
        st, a, nh, attempt = jammed_state(space, ctx, prefix, proc)
        st = _start(params, st, start)
        val = (st.u, st.theta, st.offset, a, nh + (start == "settled"), attempt)
        try:
            atomic_savez(fpath, {"u": st.u, "theta": np.array(st.theta), "offset": np.array(st.offset),
                                 "two_amp0": np.array(a), "half_cycles": np.array(val[4]),
                                 "attempt": np.array(attempt), "prefix": np.array(prefix, dtype=np.uint64)})
        except OSError:
            pass  # read-only cache: memory only
    val[0].setflags(write=False)
    _PINNED[key] = val
    while len(_PINNED) > PINNED_MEMORY:
        _PINNED.pop(next(iter(_PINNED)))
    return val


def validate_start_state(state, params: ChainParams, name: str = "options['state']") -> ChainState:
    """A start state given to reset: a ``ChainState`` or a dict (u, theta[, offset]) of real
    numbers, validated (``chain.validate_state``: shape, finite, |theta| < 1, at rest)."""
    if isinstance(state, dict):
        missing = {"u", "theta"} - set(state)
        unknown = set(state) - {"u", "theta", "offset"}
        if missing or unknown:
            raise ValueError(f"{name} dict must have the keys u, theta (and optionally offset); "
                             f"missing {sorted(missing)}, unknown {sorted(map(str, unknown))}")
        vals = [state["theta"], state.get("offset", 0.0)]
    elif isinstance(state, ChainState):
        vals = [state.theta, state.offset]
    else:
        raise ValueError(f"{name} must be a ChainState or a dict, got {type(state).__name__}")
    for k, v in zip(("theta", "offset"), vals):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name}.{k} must be a real number, got {v!r}")
    u = state["u"] if isinstance(state, dict) else state.u
    try:
        u = np.asarray(u)
    except (TypeError, ValueError):
        raise ValueError(f"{name}.u must be an array of real numbers") from None
    if u.dtype == object or not np.issubdtype(u.dtype, np.number) or np.iscomplexobj(u):
        raise ValueError(f"{name}.u must be an array of real numbers, got dtype {u.dtype}")
    return validate_state(ChainState(u, float(vals[0]), float(vals[1])), params, name=name)


__all__ = ["Bank", "BankCacheWarning", "START_KINDS", "get_banks", "load_banks", "save_banks", "make_entry",
           "make_bank", "make_banks", "make_context_banks", "settle", "settle_banks", "pinned_state",
           "validate_start_state", "bank_index", "check_physics", "CONTEXT_KEYS"]
