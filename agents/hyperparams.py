"""Hyperparameters parsed, never evaluated, and checked before anything is built.

``parse_literal`` reads an expression string of a hyperparameter file or ``--set``
(``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``): numbers, strings, booleans, None, lists,
tuples, ``{...}`` and ``dict(k=v, ...)`` of them, and ``nn.<name>`` for the activations of
``ACTIVATIONS``. ``check_hyperparams`` checks every key of a section for its type and range
(``HYPERPARAMS``: a closed list per algorithm; an unknown key, VecNormalize argument, policy
keyword or env kwarg is refused): a one-line ``ValueError`` naming the file or flag, the key and
what was expected.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass

from slider_env.envs.slider_chain import ENV_KWARGS
from slider_env.envs.vector import MAX_NUM_ENVS

#: "ppo_lstm" is sb3-contrib's RecurrentPPO (the rl-baselines3-zoo name).
ALGOS = ("ppo", "sac", "ppo_lstm")
#: Keys of a hyperparameter section that are run settings, not algorithm arguments.
RUN_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "env_kwargs")
#: Activation functions a hyperparameter may name (``nn.<name>`` or ``"<name>"``): torch.nn classes.
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU")
#: The policy of each algorithm (SB3's name).
POLICIES = {"ppo": "MlpPolicy", "sac": "MlpPolicy", "ppo_lstm": "MlpLstmPolicy"}
#: Env kwargs a hyperparameter file, ``--env-kwargs`` or a run.json may set: the env's keywords
#: but those that name another env (task, context), an object (action) or the bank of the starts.
FILE_ENV_KWARGS = tuple(k for k in ENV_KWARGS if k not in ("task", "context", "action", "bank")) + (
    "max_episode_steps",)
#: VecNormalize arguments of ``normalize`` (gamma is the algorithm's).
NORMALIZE_KEYS = {"norm_obs": "bool", "norm_reward": "bool", "clip_obs": "pos", "clip_reward": "pos",
                  "epsilon": "pos"}
#: Text longer than this is not a hyperparameter expression.
MAX_EXPRESSION = 10_000


@dataclass(frozen=True)
class Activation:
    """An activation function named in a hyperparameter (one of ``ACTIVATIONS``)."""

    name: str


def parse_literal(text: str, where: str = "value"):
    """``text`` read as a literal, never evaluated: numbers, strings, True/False/None, lists,
    tuples, ``{...}`` with string keys and ``dict(k=v, ...)`` of them, and ``nn.<name>`` (an
    ``Activation`` of ``ACTIVATIONS``). ``ValueError`` naming ``where`` for anything else."""
    if not isinstance(text, str) or len(text) > MAX_EXPRESSION:
        raise ValueError(f"{where}: expected an expression of at most {MAX_EXPRESSION} characters, got {text!r:.80}")
    try:
        node = ast.parse(text.strip(), mode="eval").body
        return _literal(node, where)
    except SyntaxError as e:
        raise ValueError(f"{where}: not a literal expression ({e.msg}): {text!r}") from None
    except RecursionError:
        raise ValueError(f"{where}: the expression is nested too deeply") from None


def _literal(node, where: str):
    if isinstance(node, ast.Constant) and (node.value is None or type(node.value) in (bool, int, float, str)):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)) and \
            isinstance(node.operand, ast.Constant) and type(node.operand.value) in (int, float):
        return -node.operand.value if isinstance(node.op, ast.USub) else node.operand.value
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_literal(e, where) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict) and all(isinstance(k, ast.Constant) and isinstance(k.value, str) for k in node.keys):
        pairs = [(k.value, _literal(v, where)) for k, v in zip(node.keys, node.values)]
        if len({k for k, _ in pairs}) < len(pairs):
            raise ValueError(f"{where}: a key repeated in {ast.unparse(node)!r}")
        return dict(pairs)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args \
            and all(kw.arg is not None for kw in node.keywords):
        return {kw.arg: _literal(kw.value, where) for kw in node.keywords}
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "nn" and \
            node.attr in ACTIVATIONS:
        return Activation(node.attr)
    raise ValueError(f"{where}: {ast.unparse(node)!r} is not a literal (numbers, strings, True/False/None, lists, "
                     f"dict(...) and nn.<{'|'.join(ACTIVATIONS)}>)")


# ---- checks of single values: each returns the value (kept as given) or raises "expected ..., got ..."
def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(v, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    what = "an integer" if integer else "a number"
    rng = ""
    if lo is not None:
        rng += f" {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        rng += f"{' and' if rng else ''} {'<' if hi_open else '<='} {hi:g}"
    ok = _is_num(v) and math.isfinite(v) and (not integer or v == int(v))
    ok = ok and (lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or (v < hi if hi_open else v <= hi))
    if not ok:
        raise ValueError(f"expected {what}{rng}, got {v!r}")
    return v


def _bool(v):
    if not isinstance(v, bool):
        raise ValueError(f"expected true or false, got {v!r}")
    return v


def _int(lo, hi=None):
    return lambda v: _number(v, lo, hi, integer=True)


def _pos(v):
    return _number(v, 0, lo_open=True)


def _nonneg(v):
    return _number(v, 0)


def _unit(v):
    """In (0, 1]."""
    return _number(v, 0, 1, lo_open=True)


def _schedule(v):
    """A positive number or ``"lin_<x>"`` (a linear schedule from x > 0 to 0)."""
    if isinstance(v, str) and v.startswith("lin_"):
        try:
            x = float(v[4:])
        except ValueError:
            x = None
        if x is None or not (math.isfinite(x) and x > 0):
            raise ValueError(f"expected lin_<x> with a number x > 0, got {v!r}")
        return v
    if isinstance(v, str):
        raise ValueError(f"expected a number > 0 or lin_<x>, got {v!r}")
    return _pos(v)


def _optional(check):
    return lambda v: None if v is None else check(v)


def _sac_ent_coef(v):
    if isinstance(v, str):
        if v == "auto":
            return v
        if v.startswith("auto_"):
            try:
                x = float(v[5:])
            except ValueError:
                x = None
            if x is not None and math.isfinite(x) and x > 0:
                return v
        raise ValueError(f"expected a number > 0, 'auto' or 'auto_<x>' (x > 0), got {v!r}")
    return _pos(v)


def _target_entropy(v):
    if isinstance(v, str):
        if v == "auto":
            return v
        raise ValueError(f"expected a number or 'auto', got {v!r}")
    return _number(v)


def _train_freq(v):
    if isinstance(v, (list, tuple)) and len(v) == 2 and v[1] in ("step", "episode"):
        _number(v[0], 1, integer=True)
        return v
    if isinstance(v, (list, tuple)):
        raise ValueError(f"expected an integer >= 1 or [n, 'step' | 'episode'], got {v!r}")
    return _number(v, 1, integer=True)


def _gradient_steps(v):
    if v == -1 and not isinstance(v, bool):
        return v
    return _number(v, 1, integer=True)


def _layers(v):
    if not isinstance(v, (list, tuple)) or not all(_is_num(x) and x == int(x) and x >= 1 for x in v):
        raise ValueError(f"expected a list of integers >= 1 (the layer widths), got {v!r}")
    return v


def _net_arch(heads):
    def check(v):
        if isinstance(v, dict):
            bad = sorted(set(v) - set(heads))
            if bad:
                raise ValueError(f"expected the heads {'/'.join(heads)}, got {sorted(v)!r}")
            for k, layers in v.items():
                try:
                    _layers(layers)
                except ValueError as e:
                    raise ValueError(f"{k}: {e}") from None
            return v
        return _layers(v)
    return check


def _activation(v):
    name = v.name if isinstance(v, Activation) else v[3:] if isinstance(v, str) and v.startswith("nn.") else v
    if name not in ACTIVATIONS:
        raise ValueError(f"expected one of {', '.join(ACTIVATIONS)} (nn.<name>), got {v!r}")
    return Activation(name)


_PPO_POLICY_KWARGS = {"net_arch": _net_arch(("pi", "vf")), "activation_fn": _activation, "log_std_init": _number,
                      "ortho_init": _bool, "full_std": _bool, "use_expln": _bool,
                      "share_features_extractor": _bool}
#: The policy keywords each algorithm's files may set.
POLICY_KWARGS = {
    "ppo": _PPO_POLICY_KWARGS,
    "ppo_lstm": {**_PPO_POLICY_KWARGS, "lstm_hidden_size": _int(1, 65536), "n_lstm_layers": _int(1, 64),
                 "shared_lstm": _bool, "enable_critic_lstm": _bool},
    "sac": {"net_arch": _net_arch(("pi", "qf")), "activation_fn": _activation, "log_std_init": _number,
            "use_expln": _bool, "n_critics": _int(1, 64), "share_features_extractor": _bool},
}
_COMMON = {"learning_rate": _schedule, "gamma": _unit, "stats_window_size": _int(1), "use_sde": _bool,
           "sde_sample_freq": _int(-1)}
_ON_POLICY = {**_COMMON, "n_steps": _int(1), "batch_size": _int(1), "n_epochs": _int(1), "gae_lambda": _unit,
              "clip_range": _schedule, "clip_range_vf": _optional(_pos), "normalize_advantage": _bool,
              "ent_coef": _nonneg, "vf_coef": _nonneg, "max_grad_norm": _pos, "target_kl": _optional(_pos)}
#: The algorithm keyword arguments each algorithm's files may set, with their checks.
HYPERPARAMS = {
    "ppo": _ON_POLICY,
    "ppo_lstm": _ON_POLICY,
    "sac": {**_COMMON, "buffer_size": _int(1), "learning_starts": _int(0), "batch_size": _int(1), "tau": _unit,
            "train_freq": _train_freq, "gradient_steps": _gradient_steps, "ent_coef": _sac_ent_coef,
            "target_update_interval": _int(1), "target_entropy": _target_entropy, "use_sde_at_warmup": _bool,
            "optimize_memory_usage": _bool},
}
#: Run settings of a section (not algorithm arguments) with their checks (``policy``,
#: ``normalize``, ``env_kwargs``: ``check_hyperparams``).
RUN_CHECKS = {"n_envs": _int(1, MAX_NUM_ENVS), "n_timesteps": _int(1)}


def _expression(v, where: str):
    return parse_literal(v, where) if isinstance(v, str) else v


def check_policy_kwargs(v, algo: str, where: str) -> dict:
    """``policy_kwargs`` (a mapping, or an expression string of one) checked against
    ``POLICY_KWARGS[algo]``; activations as ``Activation``."""
    v = _expression(v, where)
    if not isinstance(v, dict):
        raise ValueError(f"{where}: expected a mapping of policy keywords, got {v!r}")
    known = POLICY_KWARGS[algo]
    out = {}
    for k, x in v.items():
        if k not in known:
            raise ValueError(f"{where}: unknown policy keyword {k!r} (known: {', '.join(sorted(known))})")
        try:
            out[k] = known[k](x)
        except ValueError as e:
            raise ValueError(f"{where}: {k}: {e}") from None
    return out


def check_normalize(v, where: str) -> dict:
    """``normalize`` (true/false, a mapping or an expression string of one) -> VecNormalize kwargs
    (true/false: norm_obs and norm_reward both)."""
    v = _expression(v, where)
    if isinstance(v, bool):
        return {"norm_obs": v, "norm_reward": v}
    if not isinstance(v, dict):
        raise ValueError(f"{where}: expected true, false or a mapping of VecNormalize arguments, got {v!r}")
    for k, x in v.items():
        if k not in NORMALIZE_KEYS:
            raise ValueError(f"{where}: unknown VecNormalize argument {k!r} (known: {', '.join(NORMALIZE_KEYS)})")
        try:
            (_bool if NORMALIZE_KEYS[k] == "bool" else _pos)(x)
        except ValueError as e:
            raise ValueError(f"{where}: {k}: {e}") from None
    return dict(v)


def check_env_kwargs(v, where: str) -> dict:
    """Env kwargs: a mapping of ``FILE_ENV_KWARGS`` keys to numbers, strings, booleans, None or lists
    of them (their values are checked by the env)."""
    if not isinstance(v, dict):
        raise ValueError(f"{where}: expected a mapping of env kwargs, got {v!r}")
    for k, x in v.items():
        if k not in FILE_ENV_KWARGS:
            raise ValueError(f"{where}: unknown env kwarg {k!r} (known: {', '.join(sorted(FILE_ENV_KWARGS))})")
        scalar = lambda y: y is None or isinstance(y, (bool, int, float, str))  # noqa: E731
        if not (scalar(x) or (isinstance(x, (list, tuple)) and all(scalar(y) for y in x))):
            raise ValueError(f"{where}: {k}: expected a number, string, boolean or a list of them, got {x!r}")
        if isinstance(x, float) and not math.isfinite(x):
            raise ValueError(f"{where}: {k}: expected a finite number, got {x!r}")
    return dict(v)


def check_hyperparams(hp: dict, algo: str, where: str) -> tuple[dict, dict]:
    """A section (or ``--set`` overrides, ``where`` "--set") checked key by key -> (run settings,
    algorithm kwargs), nothing built: run settings ``RUN_CHECKS``, ``policy`` (``POLICIES``),
    ``normalize`` (VecNormalize kwargs), ``env_kwargs``; algorithm kwargs ``HYPERPARAMS[algo]``,
    ``policy_kwargs`` (``check_policy_kwargs``). Values are returned as given (expressions parsed,
    activations as ``Activation``); ``ValueError`` naming ``where``, the key and what was expected."""
    if algo not in HYPERPARAMS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    if not isinstance(hp, dict):
        raise ValueError(f"{where}: expected a mapping of hyperparameters, got {hp!r}")
    known = HYPERPARAMS[algo]
    run, kw = {}, {}
    for k, v in hp.items():
        at = f"{where} {k}" if where == "--set" else f"{where}: {k}"
        if k == "policy":
            if v != POLICIES[algo]:
                raise ValueError(f"{at}: expected {POLICIES[algo]!r} for {algo}, got {v!r}")
            run[k] = v
        elif k == "normalize":
            run[k] = check_normalize(v, at)
        elif k == "env_kwargs":
            run[k] = check_env_kwargs(v, at)
        elif k == "policy_kwargs":
            kw[k] = check_policy_kwargs(v, algo, at)
        elif k in RUN_CHECKS or k in known:
            try:
                (run if k in RUN_CHECKS else kw)[k] = (RUN_CHECKS.get(k) or known[k])(v)
            except ValueError as e:
                raise ValueError(f"{at}: {e}") from None
        else:
            raise ValueError(f"{at}: unknown hyperparameter of {algo.upper()} (known: "
                             f"{', '.join(sorted(set(known) | set(RUN_KEYS) | {'policy_kwargs'}))})")
    return run, kw
