"""Argument checks of every ``slider-chain`` command (the lowest layer of the command line),
and the chain's flags shared by several commands (``add_chain_args``, ``params_from_args``).

Every command checks its numeric flags and its output paths before doing any work, so that a
bad value or an unwritable path is a one-line error (exit 2) naming the flag and the allowed
range, never a traceback after minutes of computation. An output path is probed by a real write
(a temporary file created and removed in its directory: permissions, read-only file systems,
``/proc``), not by ``os.access``.

Directories an output check creates are remembered (``created_dirs``); when the command fails,
``remove_created_dirs`` (called by ``slider_env.cli.main``) removes those that are still empty,
so that a failed command leaves no empty directory behind.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

from .params import ChainParams

#: Largest seed accepted on the command line (numpy's legacy seeding, used by SB3, takes 32 bits).
SEED_MAX = 2**32 - 1

_CREATED: list[Path] = []
_PAPER = ChainParams()


def add_chain_args(p, solver_default: str = "exact") -> None:
    """The chain's flags (defaults: ``ChainParams``'s, the paper's) on an argparse parser."""
    g = p.add_argument_group("chain (defaults: the paper's)")
    g.add_argument("--n-sliders", type=int, default=_PAPER.n_sliders, help="N, number of sliders")
    g.add_argument("--l0", type=float, default=_PAPER.l0, help="spring rest length at theta = 0")
    g.add_argument("--tan-alpha", type=float, default=_PAPER.tan_alpha, help="slope of the incline")
    g.add_argument("--mu-s", type=float, default=_PAPER.mu_s, help="static friction coefficient")
    g.add_argument("--mu-d", type=float, default=_PAPER.mu_d, help="dynamic friction coefficient")
    g.add_argument("--solver", default=solver_default, choices=["exact", "verlet", "plain"],
                   help="rearrangement solver (exact: no time step)")
    g.add_argument("--dt", type=float, default=_PAPER.dt, help="Verlet time step (verlet/plain only)")


def params_from_args(a) -> ChainParams:
    return ChainParams(n_sliders=a.n_sliders, l0=a.l0, tan_alpha=a.tan_alpha, mu_s=a.mu_s,
                       mu_d=a.mu_d, dt=a.dt, solver=a.solver)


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


def check_float(flag: str, value, low: float, high: float, low_open: bool = False) -> float:
    """A finite real number in [low, high] ((low, high] with ``low_open``), else ``ValueError``."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (value > low if low_open else value >= low) and value <= high
    if not ok:
        lo = f"{low:g} < {flag}" if low_open else f"{low:g} <= {flag}"
        raise ValueError(f"{flag} must be a number with {lo} <= {high:g}, got {value!r}")
    return float(value)


def probe_write(directory) -> None:
    """Raise ``OSError`` unless a file can be created in ``directory`` (a real write)."""
    fd, tmp = tempfile.mkstemp(prefix=".slider-chain-probe-", dir=str(directory))
    os.close(fd)
    os.unlink(tmp)


def _probe(flag: str, d: Path, what: str) -> None:
    try:
        probe_write(d)
    except OSError as e:
        raise ValueError(f"{flag}: cannot write {what} in {str(d)!r} ({e.strerror or e})") from None


def _mkdirs(flag: str, p: Path) -> None:
    """Create ``p`` and its missing parents, remembering every directory created."""
    missing = []
    q = p
    while not q.exists():
        missing.append(q)
        if q.parent == q:
            break
        q = q.parent
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"{flag}: cannot create the directory {str(p)!r} ({e.strerror or e})") from None
    _CREATED.extend(reversed(missing))


def check_output_file(flag: str, path, suffixes: tuple | None = None, add_suffix: str | None = None,
                      create_parent: bool = False) -> str:
    """The file an output flag will write, checked before any work: a name (not empty), a known
    suffix (a path without one gets ``add_suffix``), not a directory, and a parent directory
    that exists (or, with ``create_parent``, can be created) in which a file can be created.
    Returns the path that will be written."""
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
        _mkdirs(flag, parent)
    elif not parent.is_dir():
        raise ValueError(f"{flag}: the directory {str(parent)!r} does not exist")
    _probe(flag, parent, f"{str(p.name)!r}")
    return str(p)


def check_output_dir(flag: str, path) -> Path:
    """An output directory, created if missing (remembered, see the module docstring) and probed
    by a real write, before any work."""
    if path is None or not str(path).strip():
        raise ValueError(f"{flag}: give a directory")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{flag}: {str(p)!r} exists and is not a directory")
    _mkdirs(flag, p)
    _probe(flag, p, "files")
    return p


def created_dirs() -> list[Path]:
    """The directories the output checks of this process created, outermost first."""
    return list(_CREATED)


def forget_created_dirs() -> None:
    _CREATED.clear()


def remove_created_dirs() -> list[Path]:
    """Remove the directories the output checks created that are still empty (innermost first);
    returns those removed. A directory that holds anything is kept."""
    removed = []
    for d in reversed(_CREATED):
        try:
            d.rmdir()
            removed.append(d)
        except OSError:
            pass  # not empty (or gone): keep
    _CREATED.clear()
    return removed


def available_memory() -> int | None:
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
    avail = available_memory()
    if avail is not None and need > avail:
        raise ValueError(f"{flag} {value} needs {need / 2**30:.3g} GiB of memory for its records, "
                         f"more than the {avail / 2**30:.3g} GiB available{hint}")
