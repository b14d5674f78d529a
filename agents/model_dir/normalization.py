"""``VecNormalize`` statistics as JSON (``vecnormalize.json``): written, checked and read without pickle."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .files import (
    MAX_JSON_BYTES,
    NORM_FORMAT,
    NORM_VERSION,
    TRUST,
    parse_json,
    read_bytes,
    sha256_bytes,
    write_atomic,
)


# ---------------------------------------------------------------------------------- VecNormalize statistics
def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _rms_state(rms) -> dict | None:
    if rms is None:
        return None
    mean = np.asarray(rms.mean, dtype=np.float64)
    var = np.asarray(rms.var, dtype=np.float64)
    return {"shape": list(mean.shape), "mean": mean.ravel().tolist(), "var": var.ravel().tolist(),
            "count": float(rms.count)}


def vecnormalize_state(vn) -> dict:
    """The statistics and settings of a ``VecNormalize`` of one Box observation, as JSON data:
    obs_rms and ret_rms (shape, mean, var, count), norm_obs, norm_reward, clip_obs, clip_reward,
    gamma, epsilon (obs_rms None when observations are not normalised)."""
    obs_rms = getattr(vn, "obs_rms", None) if vn.norm_obs else None
    if isinstance(obs_rms, dict):
        raise ValueError("VecNormalize of a Dict observation: only one Box observation is supported")
    return {"format": NORM_FORMAT, "version": NORM_VERSION, "norm_obs": bool(vn.norm_obs),
            "norm_reward": bool(vn.norm_reward), "clip_obs": float(vn.clip_obs), "clip_reward": float(vn.clip_reward),
            "gamma": float(vn.gamma), "epsilon": float(vn.epsilon), "obs_rms": _rms_state(obs_rms),
            "ret_rms": _rms_state(vn.ret_rms)}


def save_vecnormalize(vn, path) -> str:
    """Write ``vecnormalize_state(vn)`` to ``path`` (JSON, atomically); returns its sha256.
    ``ValueError`` if a statistic is not finite."""
    try:
        text = json.dumps(vecnormalize_state(vn), indent=1, allow_nan=False)
    except ValueError:
        raise ValueError(f"{path}: the VecNormalize statistics are not finite (NaN or infinity)") from None
    write_atomic(path, text)
    return sha256_bytes(text.encode())


def _check_rms(r, where: str, scalar: bool) -> dict:
    keys = {"shape", "mean", "var", "count"}
    if not isinstance(r, dict) or set(r) != keys:
        raise ValueError(f"{where}: expected a mapping with the keys {sorted(keys)}, got {r!r:.120}")
    shape = r["shape"]
    if not (isinstance(shape, list) and len(shape) <= 4 and all(isinstance(n, int) and not isinstance(n, bool)
                                                              and 1 <= n <= 1_000_000 for n in shape)):
        raise ValueError(f"{where}: shape: expected a list of at most 4 sizes >= 1, got {shape!r:.80}")
    if scalar and shape != []:
        raise ValueError(f"{where}: shape: expected [] (a scalar), got {shape!r}")
    n = math.prod(shape)
    if n > 1_000_000:
        raise ValueError(f"{where}: shape: at most 1000000 entries, got {shape!r}")
    for k in ("mean", "var"):
        v = r[k]
        if not (isinstance(v, list) and len(v) == n and all(_is_num(x) and math.isfinite(x) for x in v)):
            raise ValueError(f"{where}: {k}: expected {n} finite numbers, got {str(v)[:80]}")
    if any(x < 0 for x in r["var"]):
        raise ValueError(f"{where}: var: expected numbers >= 0")
    if not (_is_num(r["count"]) and math.isfinite(r["count"]) and r["count"] > 0):
        raise ValueError(f"{where}: count: expected a finite number > 0, got {r['count']!r}")
    return r


def check_vecnormalize_state(st, where: str) -> dict:
    """A statistics file's content checked (keys, types, ranges: ``vecnormalize_state``'s layout)."""
    keys = {"format", "version", "norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon",
            "obs_rms", "ret_rms"}
    if not isinstance(st, dict):
        raise ValueError(f"{where}: expected a mapping of VecNormalize statistics, got {type(st).__name__}")
    if set(st) != keys:
        raise ValueError(f"{where}: expected the keys {sorted(keys)}; missing {sorted(keys - set(st))}, "
                         f"unknown {sorted(set(st) - keys)}")
    if st["format"] != NORM_FORMAT or st["version"] != NORM_VERSION:
        raise ValueError(f"{where}: not a statistics file of this version (format {st['format']!r}, version "
                         f"{st['version']!r}; expected {NORM_FORMAT!r}, {NORM_VERSION})")
    for k in ("norm_obs", "norm_reward"):
        if not isinstance(st[k], bool):
            raise ValueError(f"{where}: {k}: expected true or false, got {st[k]!r}")
    for k, hi in (("clip_obs", None), ("clip_reward", None), ("gamma", 1.0), ("epsilon", None)):
        v = st[k]
        if not (_is_num(v) and math.isfinite(v) and v > 0 and (hi is None or v <= hi)):
            raise ValueError(f"{where}: {k}: expected a finite number > 0{'' if hi is None else ' and <= 1'}, "
                             f"got {v!r}")
    if st["norm_obs"] != (st["obs_rms"] is not None):
        raise ValueError(f"{where}: obs_rms: expected statistics exactly when norm_obs is true")
    if st["obs_rms"] is not None:
        _check_rms(st["obs_rms"], f"{where}: obs_rms", False)
    _check_rms(st["ret_rms"], f"{where}: ret_rms", True)
    return st


def _array(values: list, shape: list):
    a = np.array(values, dtype=np.float64).reshape(shape)
    return a[()] if a.ndim == 0 else a


def load_vecnormalize(path, venv, training: bool = False, trust_pickle: bool = False, data: bytes | None = None):
    """A ``VecNormalize`` around ``venv`` with the statistics of ``path`` (``vecnormalize.json``;
    ``data``: its bytes, already read and checked). The statistics' observation shape must be
    the env's. A pickle (``.pkl``) is read only with ``trust_pickle`` (module docstring)."""
    from stable_baselines3.common.vec_env import VecNormalize

    p = Path(path)
    if p.suffix == ".pkl":
        if not trust_pickle:
            raise ValueError(f"{p}: a pickle file, refused: {TRUST}")
        if data is None:
            vn = VecNormalize.load(str(p), venv)
        else:
            import pickle

            vn = pickle.loads(data)  # noqa: S301 - the caller trusts this file (trust_pickle)
            vn.set_venv(venv)
        vn.training = training
        return vn
    where = str(p)
    st = check_vecnormalize_state(parse_json(read_bytes(p, MAX_JSON_BYTES, "statistics file") if data is None
                                             else data, where), where)
    shape = list(venv.observation_space.shape)
    if st["obs_rms"] is not None and st["obs_rms"]["shape"] != shape:
        raise ValueError(f"{where}: statistics of observations of shape {st['obs_rms']['shape']}, the env's are "
                         f"{shape} (the file of another model?)")
    vn = VecNormalize(venv, training=training, norm_obs=st["norm_obs"], norm_reward=st["norm_reward"],
                      clip_obs=st["clip_obs"], clip_reward=st["clip_reward"], gamma=st["gamma"],
                      epsilon=st["epsilon"])
    for name in ("obs_rms", "ret_rms"):
        r = st[name]
        if r is not None:
            rms = getattr(vn, name)
            rms.mean, rms.var = _array(r["mean"], r["shape"]), _array(r["var"], r["shape"])
            rms.count = float(r["count"])
    return vn


def same_statistics(a, b) -> bool:
    """Whether two VecNormalize hold the same statistics and settings, every float bit for bit."""
    def bits(x):
        return np.asarray(x, dtype=np.float64).view(np.uint64)

    def same_rms(r, s):
        if (r is None) != (s is None):
            return False
        return r is None or (np.shape(r.mean) == np.shape(s.mean) and np.array_equal(bits(r.mean), bits(s.mean))
                             and np.array_equal(bits(r.var), bits(s.var))
                             and np.asarray(r.mean).dtype == np.asarray(s.mean).dtype == np.float64
                             and float(r.count).hex() == float(s.count).hex())

    if any(bool(getattr(a, k)) != bool(getattr(b, k)) for k in ("norm_obs", "norm_reward")):
        return False
    if any(float(getattr(a, k)).hex() != float(getattr(b, k)).hex() for k in ("clip_obs", "clip_reward", "gamma",
                                                                              "epsilon")):
        return False
    return (getattr(a, "norm_obs_keys", None) is None and getattr(b, "norm_obs_keys", None) is None
            and same_rms(getattr(a, "obs_rms", None) if a.norm_obs else None,
                         getattr(b, "obs_rms", None) if b.norm_obs else None)
            and same_rms(a.ret_rms, b.ret_rms))
