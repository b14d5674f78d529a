"""SB3 archives read without unpickling: the pickled fields rebuilt from the run, any other refused;
replay buffers as ``.npz``."""

from __future__ import annotations

import io
import math
import re
import zipfile

import numpy as np

from ..config import ACTIVATIONS, ALGOS, Activation, check_policy_kwargs
from .files import MAX_JSON_BYTES, parse_json
from .normalization import _is_num

# ---------------------------------------------------------------------------------- SB3 archives
#: Fields of SB3's ``data`` that ``load_model`` builds itself whatever the archive holds (pickled
#: or not): role -> how (``load_model``).
REBUILT = ("observation_space", "action_space", "policy_class", "policy_kwargs", "lr_schedule", "learning_rate",
           "clip_range", "clip_range_vf", "train_freq", "replay_buffer_class", "rollout_buffer_class", "_last_obs",
           "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer")
_NP = [(f"numpy.{core}.{mod}", name) for core in ("core", "_core")
       for mod, name in (("numeric", "_frombuffer"), ("multiarray", "_reconstruct"), ("multiarray", "scalar"))] + [
    ("numpy", "dtype"), ("numpy", "ndarray")]
_RNG = [("numpy.random._pcg64", "PCG64"), ("numpy.random._pickle", "__bit_generator_ctor"),
        ("numpy.random._pickle", "__generator_ctor"), ("numpy.random.bit_generator", "SeedSequence"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence")]
_SCHEDULE = [("stable_baselines3.common.utils", n) for n in ("ConstantSchedule", "FloatSchedule", "LinearSchedule")] + [
    ("cloudpickle.cloudpickle", n) for n in ("_builtin_type", "_function_setstate", "_make_cell", "_make_empty_cell",
                                             "_make_function")]
#: The globals SB3's pickle of each rebuilt field names (never unpickled: a pickle naming anything
#: else is a crafted file, refused).
PICKLE_GLOBALS = {
    **{k: {("gymnasium.spaces.box", "Box"), *_NP, *_RNG} for k in ("observation_space", "action_space")},
    **{k: set(_NP) for k in ("_last_obs", "_last_episode_starts", "_last_original_obs")},
    **{k: {("collections", "deque"), *_NP} for k in ("ep_info_buffer", "ep_success_buffer")},
    **{k: set(_SCHEDULE) for k in ("lr_schedule", "learning_rate", "clip_range", "clip_range_vf")},
    "policy_class": {("stable_baselines3.common.policies", "ActorCriticPolicy"),
                     ("stable_baselines3.sac.policies", "SACPolicy"),
                     ("sb3_contrib.common.recurrent.policies", "RecurrentActorCriticPolicy")},
    "policy_kwargs": {("torch.nn.modules.activation", n) for n in ACTIVATIONS},
    "train_freq": {("stable_baselines3.common.type_aliases", "TrainFreq"),
                   ("stable_baselines3.common.type_aliases", "TrainFrequencyUnit")},
    "replay_buffer_class": {("stable_baselines3.common.buffers", "ReplayBuffer")},
    "rollout_buffer_class": {("stable_baselines3.common.buffers", "RolloutBuffer")},
}
_STRING_OPS = ("SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE", "SHORT_BINSTRING", "BINSTRING", "STRING")
#: Plain (JSON) fields of SB3's ``data`` a model may hold, by algorithm.
_BASE = ("verbose", "num_timesteps", "_total_timesteps", "_num_timesteps_at_start", "seed", "action_noise",
         "start_time", "tensorboard_log", "_episode_num", "use_sde", "sde_sample_freq", "_current_progress_remaining",
         "_stats_window_size", "_n_updates", "n_envs", "n_steps", "gamma", "ent_coef", "batch_size")
_ON = _BASE + ("gae_lambda", "vf_coef", "max_grad_norm", "rollout_buffer_kwargs", "n_epochs", "normalize_advantage",
               "target_kl")
PLAIN_FIELDS = {
    "ppo": _ON, "ppo_lstm": _ON,
    "sac": _BASE + ("buffer_size", "learning_starts", "tau", "gradient_steps", "optimize_memory_usage",
                    "replay_buffer_kwargs", "use_sde_at_warmup", "target_entropy", "target_update_interval",
                    "batch_norm_stats", "batch_norm_stats_target"),
}
_ACTIVATION_REPR = re.compile(r"<class 'torch\.nn\.modules\.activation\.(\w+)'>")
_CONSTANT_REPR = re.compile(r"ConstantSchedule\(val=([-+0-9.eE]+)\)")


def _policy_class(algo: str):
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy

    return {"ppo": ActorCriticPolicy, "sac": SACPolicy, "ppo_lstm": RecurrentActorCriticPolicy}[algo]


def _algo_class(algo: str):
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC, "ppo_lstm": RecurrentPPO}[algo]


def _readable(item) -> dict:
    """What SB3 writes beside a pickled field (its readable copy), without the pickle."""
    return {k: v for k, v in item.items() if k != ":serialized:"} if isinstance(item, dict) else {}


def _constant(item):
    """A plain number as it is, the value of a pickled constant schedule (its readable
    ``ConstantSchedule(val=x)``), else None."""
    if _is_num(item):
        return item
    m = _CONSTANT_REPR.fullmatch(str(_readable(item).get("value_schedule", "")))
    if m:
        try:
            x = float(m.group(1))
        except ValueError:
            return None
        return x if math.isfinite(x) else None
    return None


def _rebuilt_policy_kwargs(item, algo: str, where: str) -> dict:
    """``policy_kwargs`` from the archive: plain, or the readable copy of a pickled dict (an
    activation by its class name), checked by ``config.check_policy_kwargs`` (SAC's saved
    ``use_sde`` besides)."""
    import torch.nn as nn

    if isinstance(item, dict) and ":serialized:" in item:
        if item.get(":type:") != "<class 'dict'>":
            raise ValueError(f"{where}: policy_kwargs: expected a pickled dict, got {item.get(':type:')!r:.80}")
        item = {k: v for k, v in item.items() if k not in (":serialized:", ":type:")}
        if "activation_fn" in item:
            m = _ACTIVATION_REPR.fullmatch(str(item["activation_fn"]))
            if not m:
                raise ValueError(f"{where}: policy_kwargs: activation_fn {item['activation_fn']!r:.80} is not an "
                                 "activation of torch.nn")
            item["activation_fn"] = Activation(m.group(1))
    if not isinstance(item, dict):
        raise ValueError(f"{where}: policy_kwargs: expected a mapping, got {item!r:.80}")
    item = dict(item)
    use_sde = item.pop("use_sde", None) if algo == "sac" else None
    if use_sde is not None and not isinstance(use_sde, bool):
        raise ValueError(f"{where}: policy_kwargs: use_sde: expected true or false, got {use_sde!r}")
    out = check_policy_kwargs(item, algo, f"{where}: policy_kwargs")
    if isinstance(out.get("activation_fn"), Activation):
        out["activation_fn"] = getattr(nn, out["activation_fn"].name)
    return out if use_sde is None else {**out, "use_sde": use_sde}


def _check_space(item, space, name: str, where: str) -> None:
    """The shape and dtype SB3 wrote beside a pickled space agree with ``space``'s."""
    r = _readable(item)
    shape, dtype = r.get("_shape"), r.get("dtype")
    if r.get(":type:") != "<class 'gymnasium.spaces.box.Box'>" or not isinstance(shape, list):
        raise ValueError(f"{where}: {name}: expected a Box, got {str(r.get(':type:', item))[:80]}")
    if tuple(shape) != tuple(space.shape) or dtype != str(space.dtype):
        raise ValueError(f"{where}: {name}: a {dtype} Box of shape {tuple(shape)}, the env's is a {space.dtype} Box "
                         f"of shape {tuple(space.shape)} (a model of another task, observation or probe?)")


def pickle_globals(data: bytes) -> list[tuple]:
    """The (module, name) of every global a pickle names, read from its opcodes without running
    it; ``ValueError`` for a pickle that is not readable so (extensions, persistent ids, a global
    whose name is not a string pushed before it)."""
    import pickletools

    out, recent, memo, unknown = [], [], {}, object()
    for op, arg, _ in pickletools.genops(data):
        name = op.name
        if name in ("GLOBAL", "INST"):
            out.append(tuple(arg.split(" ", 1)))
            recent.append(unknown)
        elif name == "STACK_GLOBAL":
            mod, nm = recent[-2:] if len(recent) >= 2 else (unknown, unknown)
            if not (isinstance(mod, str) and isinstance(nm, str)):
                raise ValueError("a global whose name is not a plain string")
            out.append((mod, nm))
            recent[-2:] = [unknown]
        elif name in ("EXT1", "EXT2", "EXT4", "PERSID", "BINPERSID"):
            raise ValueError(f"the opcode {name}")
        elif name == "MEMOIZE":
            memo[len(memo)] = recent[-1] if recent else unknown
        elif name in ("PUT", "BINPUT", "LONG_BINPUT"):
            memo[arg] = recent[-1] if recent else unknown
        elif name in ("GET", "BINGET", "LONG_BINGET"):
            recent.append(memo.get(arg, unknown))
        elif name in _STRING_OPS:
            recent.append(arg)
        elif op.stack_after:
            recent.append(unknown)
    return out


def check_pickled_field(key: str, item: dict, where: str) -> None:
    """A pickled field of SB3's ``data`` (never unpickled) names only the globals SB3 writes there
    (``PICKLE_GLOBALS``); ``ValueError`` otherwise (a crafted file)."""
    import base64
    import binascii

    blob = item[":serialized:"]
    if not isinstance(blob, str) or len(blob) > MAX_JSON_BYTES:
        raise ValueError(f"{where}: data field {key!r}: its pickle is not a base64 string")
    try:
        names = pickle_globals(base64.b64decode(blob.encode(), validate=True))
    except binascii.Error:
        raise ValueError(f"{where}: data field {key!r}: its pickle is not valid base64") from None
    except Exception as e:  # noqa: BLE001 - pickletools' errors of a malformed pickle
        raise ValueError(f"{where}: data field {key!r}: not a readable pickle ({type(e).__name__}: "
                         f"{' '.join(str(e).split())[:120]}), refused") from None
    bad = sorted({f"{m}.{n}" for m, n in names if (m, n) not in PICKLE_GLOBALS[key]})
    if bad:
        raise ValueError(f"{where}: data field {key!r} is a pickle that names {', '.join(bad)[:200]}, which SB3 does "
                         "not write there (a crafted file that would run code if unpickled), refused")


def archive_data(zip_bytes: bytes, where: str) -> dict:
    """The ``data`` JSON of an SB3 archive (nothing unpickled)."""
    try:
        with zipfile.ZipFile(io.BytesIO(zip_bytes)) as z:
            info = z.getinfo("data")
            if info.file_size > MAX_JSON_BYTES:
                raise ValueError(f"{where}: its data is {info.file_size} bytes, more than a model's can be")
            raw = z.read("data")
    except KeyError:
        raise ValueError(f"{where}: not an SB3 model archive (no data member; a truncated file?)") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, NotImplementedError) as e:
        raise ValueError(f"{where}: not a readable zip archive ({e}; a truncated file?)") from None
    d = parse_json(raw, f"{where}: data")
    if not isinstance(d, dict):
        raise ValueError(f"{where}: data: expected a JSON object, got {type(d).__name__}")
    return d


def load_model(zip_bytes: bytes, algo: str, observation_space, action_space, where: str, env=None,
               device: str = "cpu", schedules: dict | None = None, **kwargs):
    """The SB3 model of an archive's bytes, unpickling nothing (module docstring): the fields of
    ``REBUILT`` from the arguments (the spaces, which must have the archive's shapes and dtypes;
    the algorithm's policy class; ``policy_kwargs`` from its readable copy; ``schedules``:
    learning_rate, clip_range, clip_range_vf, train_freq of a run to continue, else the archive's
    constants, else SB3's defaults, which do not act in ``predict``; buffers and the last
    observation left to SB3 to make); a pickled field not in ``REBUILT`` or a field not of
    ``PLAIN_FIELDS[algo]`` is refused. ``env``: the env to continue training in; ``kwargs``: SB3
    ``load``'s attributes to set (tensorboard_log, verbose)."""
    if algo not in ALGOS:
        raise ValueError(f"{where}: algo must be one of {ALGOS}, got {algo!r}")
    data = archive_data(zip_bytes, where)
    known = set(PLAIN_FIELDS[algo]) | set(REBUILT)
    for k, v in data.items():
        if k not in known:
            raise ValueError(f"{where}: data field {k!r} is not one of a {algo} model's")
        if isinstance(v, dict) and ":serialized:" in v:
            if k not in REBUILT:
                raise ValueError(f"{where}: data field {k!r} is a pickled object (it could run code when read), "
                                 "not one slider-chain builds itself: refused")
            check_pickled_field(k, v, where)
    for k in ("observation_space", "action_space", "policy_class"):
        if k not in data:
            raise ValueError(f"{where}: data has no {k}")
    _check_space(data["observation_space"], observation_space, "observation_space", where)
    _check_space(data["action_space"], action_space, "action_space", where)
    cls = _policy_class(algo)
    pc = _readable(data["policy_class"])
    own = f"<function {cls.__name__}."
    if pc.get("__module__") != cls.__module__ or not any(isinstance(v, str) and v.startswith(own) for v in pc.values()):
        raise ValueError(f"{where}: policy_class: not {cls.__name__} ({pc.get('__module__')!r}), the policy of {algo}")
    schedules = dict(schedules or {})
    custom = {k: None for k in REBUILT if k in data}
    custom.update(observation_space=observation_space, action_space=action_space, policy_class=cls,
                  policy_kwargs=_rebuilt_policy_kwargs(data.get("policy_kwargs", {}), algo, where))
    for k, default in (("learning_rate", 3e-4), ("clip_range", 0.2), ("clip_range_vf", None)):
        if k in data:
            v = schedules.get(k, _constant(data[k]))
            custom[k] = default if v is None and k != "clip_range_vf" else v
    if "train_freq" in data:
        custom["train_freq"] = schedules.get("train_freq", 1)
    assert all(k in custom for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v)
    Algo = _algo_class(algo)
    try:
        model = Algo.load(io.BytesIO(zip_bytes), env=env, device=device, custom_objects=custom, **kwargs)
    except Exception as e:  # noqa: BLE001 - whatever a malformed archive makes SB3 or torch raise
        raise ValueError(f"{where}: not a loadable {Algo.__name__} model ({type(e).__name__}: "
                         f"{' '.join(str(e).split())[:300]})") from None
    if type(model.policy) is not cls:
        raise ValueError(f"{where}: its policy is a {type(model.policy).__name__}, not the {cls.__name__} of {algo}")
    return model


# ---------------------------------------------------------------------------------- replay buffers
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def save_replay_buffer(rb, path) -> None:
    """An SB3 ``ReplayBuffer``'s arrays, position and fill state as ``.npz`` (no pickle)."""
    arrays = {k: getattr(rb, k) for k in _BUFFER_ARRAYS if getattr(rb, k, None) is not None}
    np.savez(path, pos=np.int64(rb.pos), full=np.bool_(rb.full), **arrays)


def load_replay_buffer(rb, path) -> None:
    """Fill ``rb`` (the model's fresh ``ReplayBuffer``) from ``save_replay_buffer``'s file: every
    array of the buffer's shape and dtype (``allow_pickle=False``)."""
    where = str(path)
    want = {k for k in _BUFFER_ARRAYS if getattr(rb, k, None) is not None} | {"pos", "full"}
    try:
        with np.load(path, allow_pickle=False) as z:
            if set(z.files) != want:
                raise ValueError(f"{where}: expected the arrays {sorted(want)}, got {sorted(z.files)}")
            got = {k: z[k] for k in z.files}
    except (OSError, EOFError, ValueError, zipfile.BadZipFile) as e:
        if str(e).startswith(where):
            raise
        raise ValueError(f"{where}: not a readable replay buffer ({' '.join(str(e).split())[:200]})") from None
    arrays = [k for k in _BUFFER_ARRAYS if k in want]
    for k in arrays:
        a, b = got[k], getattr(rb, k)
        if a.shape != b.shape or a.dtype != b.dtype:
            raise ValueError(f"{where}: {k}: a {a.dtype} array of shape {a.shape}, the buffer's is {b.dtype} {b.shape}")
    pos, full = got["pos"], got["full"]
    if pos.shape != () or pos.dtype.kind != "i" or not 0 <= int(pos) < rb.buffer_size or full.dtype != np.bool_ \
            or full.shape != ():
        raise ValueError(f"{where}: pos/full: expected 0 <= pos < {rb.buffer_size} and a boolean, got {pos!r}, "
                         f"{full!r}")
    for k in arrays:
        setattr(rb, k, got[k].copy())
    rb.pos, rb.full = int(pos), bool(full)
