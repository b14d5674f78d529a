"""The files of a model directory: names, limits, digests, bounded reads, JSON without NaN, atomic writes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from slider_env.benchmark.reference import atomic_write

MANIFEST = "run.json"
NORM_FILE = "vecnormalize.json"
PICKLE_FILE = "vecnormalize.pkl"
NORM_FORMAT = "slider-chain vecnormalize"
NORM_VERSION = 1
#: The roles of the files a manifest names.
ROLES = ("model", "vecnormalize")
#: Largest files read (bytes): a manifest or statistics file, a model archive, its data JSON.
MAX_JSON_BYTES = 64 * 2**20
MAX_MODEL_BYTES = 1024 * 2**20
TRUST = ("a pickle runs any code it names when it is read; read it only if you made it yourself: "
         "trust_pickle=True, or convert the directory once with "
         "`python -m slider_chain_agents.model_dir --trust-pickle DIR`")


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_bytes(path, limit: int, what: str) -> bytes:
    """The bytes of a file of at most ``limit`` bytes; ``ValueError`` naming it otherwise."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > limit:
            raise ValueError(f"{p}: {size} bytes, more than a {what} can be ({limit})")
        return p.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"{p}: no such {what}") from None
    except IsADirectoryError:
        raise ValueError(f"{p}: a directory, not a {what}") from None
    except OSError as e:
        raise ValueError(f"{p}: cannot read the {what} ({e.strerror or e})") from None


def _no_constant(name):
    raise ValueError(f"{name} is not a number JSON holds")


def parse_json(data: bytes, where: str):
    """JSON text (UTF-8, without NaN or Infinity) -> its value; one-line ``ValueError`` naming
    ``where`` for anything else (a truncated file included)."""
    try:
        return json.loads(data.decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError:
        raise ValueError(f"{where}: not UTF-8 text (expected JSON)") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{where}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno}; "
                         "a truncated file?)") from None
    except (ValueError, RecursionError) as e:
        raise ValueError(f"{where}: not valid JSON ({e})") from None


def write_atomic(path, text: str) -> None:
    """``text`` into ``path`` through a temporary file renamed over it (never a truncated file)."""
    atomic_write(path, text.encode())
