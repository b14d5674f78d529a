"""Banks of jammed start states for the environments.

A *bank entry* is the state of a chain that was cycled at a fixed amplitude 2A0 in the
jammed/intermittent range and then stayed quiescent (|jump| < 0.7, ``records.REST_THRESHOLD``)
for ``QUIESCENT_RUN`` = 10 consecutive half-cycles; theta is left where that cycling left it
(+-A0). Each entry is generated from its own seed, the triple ``entropy = (seed, bank_id, attempt)``
(bank_id 0 = "train", 1 = "eval", so the two banks never share a seed):

1. ``rng = numpy.random.default_rng([seed, bank_id, attempt])``;
2. ``two_amp0 = rng.uniform(lo, hi)`` with (lo, hi) = (0.0070, 0.0074) for the paper's chain
   (2A* = 7.276e-3), scaled by 2A*(params) / 2A*(defaults) for other physical parameters;
3. ``state = chain.initial_state(params, seed=rng)`` (theta = 0, seeded spring perturbations);
4. ``WARMUP`` = 400 half-cycles of the fixed protocol +A0, -A0, ... (exact solver) in one call;
5. then half-cycles one by one (the next target is -A0 after a dilation, +A0 after a
   contraction) until ``QUIESCENT_RUN`` consecutive ones are quiescent; the entry is the state at
   the end of the last of them. An attempt that has not got there within
   ``MAX_EXTRA_HALF_CYCLES`` = 20000 half-cycles is rejected, and the next attempt number is tried;
   accepted entries keep their entropy, so any entry can be regenerated on its own
   (``make_entry(params, entropy)``).

The shipped file ``slider_env/data/banks.npz`` (256 train + 128 eval entries, the paper's
physical parameters, ~0.1 MB) was made, and is regenerated array for array and bit for bit on the
same platform (numba/LLVM and libm) by the exact solver of version 1 (commit a05a565), by::

    slider-chain make-banks --out slider_env/data/banks.npz --seed 0 --n-train 256 --n-eval 128

Bit-for-bit regeneration holds within one solver version (``layout.EXACT_SOLVER_VERSION``,
recorded in a file's meta as "solver_version"; files without it were made by version 1). With
another version the same command draws the same 2A0 and initial states (they come from the
entropy alone) but the 400 warm-up half-cycles amplify the last-bit differences of the event
times into different jammed states, of the same statistics (``tests/test_banks.py``). The v0
environments keep the shipped file; the cache key includes the version, so cached banks for other
physics are made again with the current solver.

Other physical parameters (N, l0, tan_alpha, mu_s, mu_d) get a bank generated with the same
procedure on first use (``CACHED_SIZES`` = 64 train + 32 eval entries, seed 0) and cached on disk
as ``banks-<hash>.npz`` under ``$SLIDER_CHAIN_CACHE``, else ``$XDG_CACHE_HOME/slider-chain``, else
``~/.cache/slider-chain`` (the hash covers the physical parameters, the sizes, the seed and
``BANK_VERSION``; the file is written atomically, so concurrent first uses only waste time). If
the cache is not writable the bank is kept in memory only. The solver does not enter: a state at
rest is solver-independent, banks are always generated with the exact solver (the env's own
solver for N > 256, where the exact one is unavailable; the solver then enters the hash).

The generation on first use runs on the local process pool (``sweep.parallel``: one worker per
CPU; ``$SLIDER_CHAIN_BANK_WORKERS`` sets the number, 1 runs in the calling process; the bank is
the same bit for bit whatever the number) and always shows a progress bar on stderr with its
rate and time left (refreshed every 30 s when stderr is not a terminal). Its cost grows like
1 / (mu_s - mu_d) (the rearrangements per half-cycle) and steeply with N. Measured on this
project's 2-core machine, one core per entry (2026-12-16, 3 entries each, N = 30, l0 = 1000,
tan_alpha = 0.25): mu_s = 0.6 0.22 s per entry (~11 s for the 96 entries on 2 workers);
mu_s = 0.5125 2.0 s (~1.6 minutes on 2 workers); mu_s = 0.501 (gap 0.001, the smallest
accepted) 21-26 s per entry, i.e. ~38 minutes for the 96 entries on one core and ~19 minutes on
two (issue 13 measured 32 minutes with no output, before the pool and the bar).

A damaged cache file (truncated, a bad CRC, unreadable, arrays of the wrong shape, or made for
other parameters) is detected when it is read (any error), reported with a ``BankCacheWarning``
and regenerated in place.

File format (``numpy.savez_compressed``): for each bank name B in ("train", "eval") the arrays
``B_u`` [M, N] float64, ``B_theta``, ``B_offset``, ``B_two_amp0`` [M] float64, ``B_entropy``
[M, 3] int64, ``B_half_cycles`` [M] int64 (half-cycles run to make the entry), and ``params``,
``meta`` (JSON strings: the physical parameters; seed, procedure constants, version).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..chain import Chain, ChainState, fixed_amplitude_targets, validate_state
from ..params import N_MAX_EXACT, ChainParams
from ..physics.layout import EXACT_SOLVER_VERSION
from ..records import REST_THRESHOLD

#: Version of the generation procedure (enters the cache hash).
BANK_VERSION = 1
#: 2A0 range for the paper's chain; scaled by 2A*(params) / 2A*(defaults) otherwise.
TWO_AMP0_RANGE = (0.0070, 0.0074)
#: Fixed-amplitude half-cycles run first (one compiled call).
WARMUP = 400
#: Consecutive quiescent half-cycles required at the end.
QUIESCENT_RUN = 10
#: Half-cycles after the warm-up before an attempt is rejected.
MAX_EXTRA_HALF_CYCLES = 20_000
#: Default master seed and sizes of the shipped file.
DEFAULT_SEED = 0
DEFAULT_SIZES = {"train": 256, "eval": 128}
#: Sizes of the banks generated on first use for non-default physical parameters.
CACHED_SIZES = {"train": 64, "eval": 32}
BANK_IDS = {"train": 0, "eval": 1}
BANK_NAMES = tuple(BANK_IDS)
#: The physical parameters a bank depends on.
PHYSICAL = ("n_sliders", "l0", "tan_alpha", "mu_s", "mu_d")
#: Environment variable: processes of the pool that generates a bank on first use.
WORKERS_ENV = "SLIDER_CHAIN_BANK_WORKERS"
SHIPPED_PATH = Path(__file__).resolve().parent.parent / "data" / "banks.npz"


class BankCacheWarning(UserWarning):
    """A cached bank file was damaged (or stale) and is being regenerated."""
MAKE_COMMAND = ("slider-chain make-banks --out slider_env/data/banks.npz --seed 0 "
                "--n-train 256 --n-eval 128")


@dataclass(frozen=True)
class StartBank:
    """Start states of one bank (read-only arrays); ``state(i)`` returns entry i."""

    name: str
    u: np.ndarray
    theta: np.ndarray
    offset: np.ndarray
    two_amp0: np.ndarray
    entropy: np.ndarray
    half_cycles: np.ndarray

    def __len__(self) -> int:
        return int(self.theta.shape[0])

    def state(self, i: int) -> ChainState:
        return ChainState(self.u[i].copy(), float(self.theta[i]), float(self.offset[i]))

    def arrays(self) -> dict:
        return {f"{self.name}_{k}": getattr(self, k) for k in
                ("u", "theta", "offset", "two_amp0", "entropy", "half_cycles")}


def physical_dict(params: ChainParams) -> dict:
    return {k: getattr(params, k) for k in PHYSICAL}


def is_default_physics(params: ChainParams) -> bool:
    return physical_dict(params) == physical_dict(ChainParams())


def generation_params(params: ChainParams) -> ChainParams:
    """The parameters a bank for ``params`` is generated with (exact solver when possible)."""
    solver = "exact" if params.n_sliders <= N_MAX_EXACT else params.solver
    return ChainParams(solver=solver, dt=params.dt if solver != "exact" else ChainParams().dt,
                       **physical_dict(params))


def two_amp0_range(params: ChainParams, base=None) -> tuple[float, float]:
    """``base`` (default ``TWO_AMP0_RANGE``) scaled by 2A*(params) / 2A*(paper's parameters)."""
    lo, hi = TWO_AMP0_RANGE if base is None else base
    ratio = params.two_amp_critical / ChainParams().two_amp_critical
    return lo * ratio, hi * ratio


def procedure() -> dict:
    """The generation procedure's constants as they are now (they travel with each item to the
    pool's workers, so a worker runs exactly the caller's procedure)."""
    return {"two_amp0_range": tuple(TWO_AMP0_RANGE), "warmup": WARMUP, "quiescent_run": QUIESCENT_RUN,
            "max_extra_half_cycles": MAX_EXTRA_HALF_CYCLES}


def make_entry(params: ChainParams, entropy, proc: dict | None = None) -> tuple[ChainState, float, int] | None:
    """One bank entry from its entropy (seed, bank_id, attempt): (state, 2A0, half-cycles run),
    or None if the chain did not become quiescent within MAX_EXTRA_HALF_CYCLES.

    ``proc``: the procedure's constants (``procedure()``, the default)."""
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


def _check_count(name, n, minimum=1, maximum=1_000_000):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not (minimum <= n <= maximum):
        raise ValueError(f"{name} must be an integer with {minimum} <= {name} <= {maximum}, got {n!r}")
    return int(n)


def _attempt(args):
    """One generation attempt in a worker: (physical params dict, solver, dt, entropy) ->
    (u, theta, offset, 2A0, half-cycles) or None (top-level, picklable: ``sweep.parallel``)."""
    phys, solver, dt, entropy, proc = args
    res = make_entry(ChainParams(solver=solver, dt=dt, **phys), entropy, proc)
    if res is None:
        return None
    st, a, nh = res
    return st.u, st.theta, st.offset, a, nh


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


def make_bank(params: ChainParams, name: str, n: int, seed: int = DEFAULT_SEED,
              progress: bool | None = None, workers: int | None = 1, desc: str | None = None) -> StartBank:
    """Generate ``n`` entries of bank ``name`` ("train" or "eval") with master seed ``seed``.

    The attempts (seed, bank_id, 0), (seed, bank_id, 1), ... are run in order and the first
    ``n`` that become quiescent are the entries. ``workers`` > 1 (or None: one per CPU) runs the
    attempts on a local process pool (``sweep.parallel.parallel_imap``, in attempt order), which
    gives the same bank bit for bit; ``workers=1`` (default) runs them in this process.
    ``progress``: a bar over the entries (None: when stderr is a terminal).
    """
    from ..sweep.parallel import ParallelMapError, parallel_imap, progress_bar

    if name not in BANK_IDS:
        raise ValueError(f"bank must be one of {BANK_NAMES}, got {name!r}")
    n = _check_count("n", n)
    seed = _check_count("seed", seed, 0, 2**63 - 1)
    gp = generation_params(params)
    N = gp.n_sliders
    u = np.zeros((n, N))
    theta = np.zeros(n)
    offset = np.zeros(n)
    amp = np.zeros(n)
    ent = np.zeros((n, 3), dtype=np.int64)
    hc = np.zeros(n, dtype=np.int64)
    bar = progress_bar(n, progress, desc or f"bank {name}", "state")
    k = 0
    max_attempts = 4 * n + 16
    phys = physical_dict(gp)
    proc = procedure()
    attempts = ((phys, gp.solver, gp.dt, (seed, BANK_IDS[name], a), proc) for a in range(max_attempts))
    results = parallel_imap(_attempt, attempts, workers=workers, progress=False, window=None)
    attempt = 0
    try:
        for res in results:
            attempt += 1
            if res is None:
                continue
            u[k], theta[k], offset[k], amp[k], hc[k] = res
            ent[k] = (seed, BANK_IDS[name], attempt - 1)
            k += 1
            bar.update(1)
            if k == n:
                break
    except ParallelMapError as e:
        err = e.errors[0]
        raise ValueError(f"could not make the {name!r} bank: attempt {err.item[-1]!r} failed: "
                         f"{err.type}: {err.message}") from None
    finally:
        results.close()
        bar.close()
    if k < n:
        raise ValueError(
            f"could not make the {name!r} bank: only {k} of {n} attempts out of {attempt} became "
            f"quiescent within {MAX_EXTRA_HALF_CYCLES} half-cycles at 2A0 in "
            f"{two_amp0_range(gp)} (do these parameters jam? mu_s == mu_d has no jammed "
            "range above 2A*)")
    return _freeze(StartBank(name, u, theta, offset, amp, ent, hc))


def _freeze(bank: StartBank) -> StartBank:
    for k in ("u", "theta", "offset", "two_amp0", "entropy", "half_cycles"):
        getattr(bank, k).setflags(write=False)
    return bank


def make_banks(params: ChainParams | None = None, sizes: dict | None = None, seed: int = DEFAULT_SEED,
               progress: bool | None = None, workers: int | None = 1, desc: str | None = None) -> dict:
    """Both banks (``make_bank`` for "train" and "eval"; ``workers`` as there)."""
    params = params or ChainParams()
    sizes = dict(DEFAULT_SIZES if sizes is None else sizes)
    return {name: make_bank(params, name, sizes[name], seed, progress, workers,
                            None if desc is None else f"{desc} {name}")
            for name in BANK_NAMES}


def solver_version(params: ChainParams) -> int:
    """Version of the arithmetic a bank is generated with (``layout.EXACT_SOLVER_VERSION`` for
    the exact solver; the Verlet solvers have not changed: 1). A bank regenerates bit for bit
    only with the version that made it (recorded as meta["solver_version"]; files without it,
    like the shipped v0 banks, were made by version 1)."""
    return EXACT_SOLVER_VERSION if params.solver == "exact" else 1


def file_solver_version(meta: dict) -> int:
    """The solver version recorded in a bank file's meta (1 if none: made before versions)."""
    return int(meta.get("solver_version", 1))


def _meta(params: ChainParams, seed: int, sizes: dict) -> dict:
    gp = generation_params(params)
    return {"version": BANK_VERSION, "seed": int(seed), "sizes": {k: int(v) for k, v in sizes.items()},
            "warmup": WARMUP, "quiescent_run": QUIESCENT_RUN, "rest_threshold": REST_THRESHOLD,
            "max_extra_half_cycles": MAX_EXTRA_HALF_CYCLES, "two_amp0_range": list(two_amp0_range(gp)),
            "solver": gp.solver, "solver_version": solver_version(gp), "command": MAKE_COMMAND}


def save_banks(path, banks: dict, params: ChainParams, seed: int) -> None:
    """Write the banks atomically (temporary file + rename) as a compressed .npz."""
    path = Path(path)
    sizes = {name: len(b) for name, b in banks.items()}
    arrays = {}
    for b in banks.values():
        arrays.update(b.arrays())
    arrays["params"] = np.array(json.dumps(physical_dict(params)))
    arrays["meta"] = np.array(json.dumps(_meta(params, seed, sizes)))
    atomic_savez(path, arrays)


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


def load_banks(path) -> tuple[dict, dict, dict]:
    """(banks by name, physical parameters, meta) from a file written by ``save_banks``."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"bank file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            phys = json.loads(str(z["params"]))
            meta = json.loads(str(z["meta"]))
            banks = {}
            for name in BANK_NAMES:
                if f"{name}_u" not in z:
                    raise ValueError(f"bank file {str(path)!r} has no {name!r} bank")
                banks[name] = _freeze(StartBank(name, *(np.array(z[f"{name}_{k}"]) for k in
                                      ("u", "theta", "offset", "two_amp0", "entropy", "half_cycles"))))
    except ValueError:
        raise
    except Exception as e:  # noqa: BLE001 - a damaged file: zip, zlib, CRC, JSON or key errors
        raise ValueError(f"bank file {str(path)!r} is unreadable ({type(e).__name__}: {e})") from None
    return banks, phys, meta


def cache_dir() -> Path:
    d = os.environ.get("SLIDER_CHAIN_CACHE")
    if d:
        return Path(d)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "slider-chain"


def cache_key(params: ChainParams, sizes: dict, seed: int) -> str:
    gp = generation_params(params)
    key = {"physics": physical_dict(gp), "solver": gp.solver, "sizes": sizes, "seed": seed,
           "version": BANK_VERSION, "warmup": WARMUP, "quiescent_run": QUIESCENT_RUN}
    if gp.solver != "exact":
        key["dt"] = gp.dt
    else:
        key["solver_version"] = EXACT_SOLVER_VERSION
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


_MEMORY: dict = {}


def _check_banks(banks: dict, params: ChainParams, origin: str) -> dict:
    for name, b in banks.items():
        if b.u.ndim != 2 or b.u.shape[1] != params.n_sliders:
            raise ValueError(f"{origin}: bank {name!r} has states of {b.u.shape[1:]} sliders, the "
                             f"env has n_sliders={params.n_sliders}")
        if len(b) == 0:
            raise ValueError(f"{origin}: bank {name!r} is empty")
    return banks


def get_banks(params: ChainParams, path=None) -> dict:
    """The train and eval banks for ``params`` (memory-cached per file / parameter set).

    ``path``: a bank file (its physical parameters must equal those of ``params``); None picks
    the shipped file for the paper's physical parameters, else the on-disk cache (generating it
    on first use).
    """
    if path is not None:
        key = ("file", str(Path(path).resolve()))
        if key not in _MEMORY:
            banks, phys, _ = load_banks(path)
            _MEMORY[key] = (banks, phys)
        banks, phys = _MEMORY[key]
        if phys != physical_dict(params):
            raise ValueError(f"bank file {str(path)!r} was made for {phys}, not for "
                             f"{physical_dict(params)}")
        return _check_banks(banks, params, str(path))
    if is_default_physics(params):
        key = ("shipped",)
        if key not in _MEMORY:
            if not SHIPPED_PATH.is_file():
                raise ValueError(f"the shipped bank file {str(SHIPPED_PATH)!r} is missing; "
                                 f"regenerate it with `{MAKE_COMMAND}`")
            try:
                banks, phys, _ = load_banks(SHIPPED_PATH)
            except ValueError as e:
                raise ValueError(f"{e}; restore the shipped file (`git checkout "
                                 f"slider_env/data/banks.npz`; it is data of solver version 1) or "
                                 f"make a new one with `{MAKE_COMMAND}`") from None
            if phys != physical_dict(params):
                raise ValueError(f"the shipped bank file was made for {phys}; regenerate it with "
                                 f"`{MAKE_COMMAND}`")
            _MEMORY[key] = _check_banks(banks, params, str(SHIPPED_PATH))
        return _MEMORY[key]
    sizes = dict(CACHED_SIZES)
    ck = cache_key(params, sizes, DEFAULT_SEED)
    key = ("cache", ck)
    if key in _MEMORY:
        return _MEMORY[key]
    fpath = cache_dir() / f"banks-{ck}.npz"

    def read(path):
        banks, phys, _ = load_banks(path)
        if phys != physical_dict(params):
            raise ValueError(f"it was made for {phys}, not {physical_dict(params)}")
        for name in BANK_NAMES:
            if len(banks[name]) != sizes[name]:
                raise ValueError(f"bank {name!r} has {len(banks[name])} entries, not {sizes[name]}")
        return _check_banks(banks, params, str(path))

    banks = read_cache_file(fpath, read)
    if banks is None:
        banks = make_banks(params, sizes, DEFAULT_SEED, progress=True, workers=bank_workers(),
                           desc=f"generating bank (cached in {fpath.name}):")
        try:
            save_banks(fpath, banks, params, DEFAULT_SEED)
        except OSError:
            pass  # read-only cache: keep the bank in memory only
    _MEMORY[key] = _check_banks(banks, params, str(fpath))
    return banks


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


def validate_start_state(state, params: ChainParams) -> ChainState:
    """A start state given to reset: a ChainState or a dict (u, theta[, offset]), validated."""
    if isinstance(state, dict):
        missing = {"u", "theta"} - set(state)
        if missing:
            raise ValueError(f"options['state'] dict lacks {sorted(missing)}")
        try:
            state = ChainState.from_dict(state)
        except (TypeError, ValueError) as e:
            raise ValueError(f"options['state'] is not a valid state: {e}") from None
    if not isinstance(state, ChainState):
        raise ValueError(f"options['state'] must be a ChainState or a dict, got {type(state).__name__}")
    u = np.asarray(state.u)
    if u.dtype == object or not np.issubdtype(u.dtype, np.number):
        raise ValueError("options['state'].u must be numeric")
    if not (math.isfinite(float(state.theta)) and math.isfinite(float(state.offset))):
        raise ValueError("options['state'] must hold finite values only")
    return validate_state(state, params, name="options['state']")
