"""What the agents' commands write: never into a directory another process holds, never over
another command's output unless ``--force`` says so, and never a truncated file.

* ``DirectoryLock(directory, flag)``: held by a command for as long as it writes into its output
  directory (``train``, ``imitate``, ``tune``, ``leak --out``, ``train-grid``; ``fit-model`` on
  its cache entry, ``FileLock``): an exclusive ``fcntl.flock`` on ``<directory>/.slider-chain.lock``,
  a file that holds the holder's pid. A second command on the same directory is refused (one-line
  ``ValueError`` naming the directory and that pid) instead of writing beside the first. The
  kernel releases a flock when its process ends, however it ends (SIGKILL included), so a lock
  file that a killed process left behind holds nothing and the next command takes it over.
  Re-entrant within a process; on release the lock file is removed, and so are the directories
  the lock created if they are still empty.
* ``write_file(path, data)``: ``data`` written atomically (``slider_env.benchmark.reference.atomic_write``:
  a temporary file in the same folder renamed over the target), so that a full disk leaves the
  old file (or none) and no truncated one; an ``OSError`` becomes a one-line ``ValueError``
  naming the file. ``save_model``: an SB3 model's zip written the same way.
* ``refusal(flag, path, what)``: the one-line message of a directory that holds another
  command's output ("use another FLAG, or --force to replace it").
* ``commit_module(out, fit, run, force)`` and ``commit_main``: a fitted module of arrays copied
  into a model directory (``module.npz`` and ``run.json``), refused over existing files unless
  ``force`` (the adaptive agent's and the lander's ``--commit``).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: no advisory locks (the commands still refuse others' outputs)
    fcntl = None

from slider_env.benchmark.reference import atomic_write

#: The lock file a command holds in its output directory.
LOCK_NAME = ".slider-chain.lock"

#: Locks this process holds: absolute lock path -> [fd, depth, directories the lock created].
_HELD: dict = {}


def _mkdirs(d: Path) -> list:
    """Create ``d`` and its missing parents; the directories created, outermost first."""
    missing, q = [], d
    while not q.exists():
        missing.append(q)
        if q.parent == q:
            break
        q = q.parent
    d.mkdir(parents=True, exist_ok=True)
    return list(reversed(missing))


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        text = ""
    return text if text.isdigit() else "unknown"


class FileLock:
    """An exclusive ``flock`` on ``path`` held by this process (module docstring); ``what`` names
    what it guards in the refusal, e.g. "--out '/runs/a'"."""

    def __init__(self, path, what: str):
        self.path = Path(path)
        self.what = what

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def _key(self) -> str:
        return os.path.abspath(self.path)

    def acquire(self) -> None:
        key = self._key()
        if key in _HELD:
            _HELD[key][1] += 1
            return
        try:
            made = _mkdirs(self.path.parent)
        except OSError as e:
            raise ValueError(f"{self.what}: cannot create the directory {str(self.path.parent)!r} "
                             f"({e.strerror or e})") from None
        fd = None
        try:
            while True:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
                if fcntl is None:
                    break
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    pid = _holder(fd)
                    raise ValueError(f"{self.what} is held by another process (pid {pid}) that is writing there; "
                                     "wait for it to end, or choose another") from None
                try:  # the previous holder may have removed the file between our open and our lock
                    if os.path.samestat(os.fstat(fd), os.stat(self.path)):
                        break
                except FileNotFoundError:
                    pass
                os.close(fd)
                fd = None
            try:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
            except OSError:
                pass  # e.g. a full disk: the lock holds all the same (others then see "pid unknown")
        except BaseException as e:
            if fd is not None:
                os.close(fd)
            _rmdirs(made)
            if isinstance(e, OSError):
                raise ValueError(f"{self.what}: cannot create the lock file {str(self.path)!r} "
                                 f"({e.strerror or e})") from None
            raise
        _HELD[key] = [fd, 1, made]

    def release(self) -> None:
        key = self._key()
        entry = _HELD.get(key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] > 0:
            return
        del _HELD[key]
        fd, _, made = entry
        try:
            self.path.unlink(missing_ok=True)  # while still held: a waiting process then retries on a new file
        except OSError:
            pass
        os.close(fd)
        _rmdirs(made)


def _rmdirs(made: list) -> None:
    for d in reversed(made):
        try:
            d.rmdir()
        except OSError:
            break  # not empty: keep it and its parents


class DirectoryLock(FileLock):
    """The lock of an output directory, ``<directory>/.slider-chain.lock`` (module docstring)."""

    def __init__(self, directory, flag: str = "--out"):
        super().__init__(Path(directory) / LOCK_NAME, f"{flag} {str(directory)!r}")
        self.directory = Path(directory)


def refusal(flag: str, path, what: str) -> str:
    """The one-line refusal of an output ``path`` that holds ``what``."""
    return f"{flag} {str(path)!r} holds {what}; use another {flag}, or --force to replace it"


def write_file(path, data) -> None:
    """``data`` (bytes or str) into ``path`` atomically (module docstring); an ``OSError`` (a
    full disk, a read-only folder) is a one-line ``ValueError`` naming the file, which is then
    left as it was."""
    raw = data.encode() if isinstance(data, str) else bytes(data)
    try:
        atomic_write(path, raw)
    except OSError as e:
        raise ValueError(f"cannot write {str(path)!r} ({e.strerror or e}); the file is left as it was") from None


def write_measurement(path, force: bool, measure) -> int:
    """Write the JSON of ``measure()`` into ``path`` (``write_file``) and print it; when ``path``
    exists and not ``force``, a one-line ``SystemExit`` before anything is measured. Returns 0."""
    import json

    path = Path(path)
    if path.exists() and not force:
        raise SystemExit(f"{path} exists (--force replaces it)")
    text = json.dumps(measure(), indent=1) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_file(path, text)
    print(text, end="")
    return 0


def save_model(model, path) -> None:
    """An SB3 model's ``save`` zip into ``path`` through ``write_file``."""
    buf = io.BytesIO()
    model.save(buf)
    write_file(path, buf.getvalue())


__all__ = ["LOCK_NAME", "DirectoryLock", "FileLock", "refusal", "save_model", "write_file"]


def commit_module(out, fit, run: dict, force: bool = False) -> Path:
    """Copy the module file of ``fit()`` (a ``searches.Search`` whose ``best`` names its "path") to
    ``out/module.npz`` and write ``out/run.json`` (``run`` with its "spec" set to the fit's, pointing
    at the copy, in the place ``run`` gives it, then the fit's record and the versions); refuses to replace either unless ``force`` (checked before the
    fit runs)."""
    import json
    import platform
    import shutil

    import numpy as np
    import sklearn

    out = Path(out)
    for f in ("module.npz", "run.json"):
        if (out / f).exists() and not force:
            raise ValueError(f"{out / f} exists (--force replaces it)")
    r = fit()
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f"module.npz.{os.getpid()}.tmp"
    shutil.copyfile(r.best["path"], tmp)
    os.replace(tmp, out / "module.npz")
    run = {**run, "spec": {**r.best, "path": str(out / "module.npz")}, "search": r.to_dict(),
           "versions": {"sklearn": sklearn.__version__, "numpy": np.__version__, "python": platform.python_version()}}
    write_file(out / "run.json", json.dumps(run, indent=1) + "\n")
    return out


def commit_main(argv, prog: str, what: str, task: str, commit, extra=()) -> int:
    """``python -m <prog> [--task T] --commit DIR [--force] [extra options]``: ``commit(task, dir,
    force, *extra values)``; ``extra``: (flag, argparse kwargs) pairs, passed in that order."""
    import argparse

    p = argparse.ArgumentParser(prog=prog, description=f"copy the fitted {what} of a task into a model directory")
    p.add_argument("--task", default=task)
    p.add_argument("--commit", required=True, metavar="DIR", help="the model directory")
    p.add_argument("--force", action="store_true", help="replace the files DIR holds")
    for flag, kw in extra:
        p.add_argument(flag, **kw)
    a = p.parse_args(argv)
    try:
        more = [getattr(a, flag.lstrip("-").replace("-", "_")) for flag, _ in extra]
        print(f"wrote {commit(a.task, a.commit, a.force, *more)}/module.npz, run.json")
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    return 0
