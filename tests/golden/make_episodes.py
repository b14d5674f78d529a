"""Golden episodes of every registered id: single env, native vector env and the SB3 adapter.

    python tests/golden/make_episodes.py          # rewrite tests/golden/episodes.json

Each scenario resets and steps an env with fixed seeds, options and actions and records every
observation, reward, flag and info (and the start entry, ``get_state``/``set_state`` round trips
and an ``ansi`` frame); ``tests/test_golden_episodes.py`` replays them and compares bit for bit.
Floats are stored as ``float.hex`` and arrays as their raw bytes, so the file pins the last bit.
Regenerate only after a deliberate change of an id's behaviour (and say so in the docs): the ids
promise the same numbers across refactors.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

PATH = Path(__file__).with_name("episodes.json")

#: 2A sequences (absolute), chosen so that episodes end after 1-4 steps and autoresets happen;
#: they include the action bounds (2A = 0 and 2A = two_amp_max).
V0_AMPS = (0.004, 0.0107, 0.006, 0.0121, 0.0, 0.02, 0.0092, 0.0115, 0.0074, 0.0133)
RANDOM_AMPS = (0.005, 0.0142, 0.008, 0.0163, 0.0, 0.03, 0.0110, 0.0151, 0.0093, 0.0178)
#: v1 (settled starts): a dilation of A ~ 0.6-0.8 x 2A* from theta = 0 creeps past D = 10.
V1_AMPS = (0.004, 0.0105, 0.006, 0.0121, 0.0, 0.03, 0.0080, 0.0098, 0.0070, 0.0135)


def enc(x):
    """A JSON-able, bit-exact encoding of observations, rewards, flags and infos."""
    if isinstance(x, dict):
        return {str(k): enc(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [enc(v) for v in x]
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        if a.dtype == object:
            return {"objarray": [enc(v) for v in a.tolist()]}
        return {"dtype": a.dtype.str, "shape": list(a.shape), "hex": a.tobytes().hex()}
    if isinstance(x, (bool, np.bool_)):
        return {"bool": bool(x), "type": type(x).__name__}
    if isinstance(x, (int, np.integer)):
        return {"int": int(x), "type": type(x).__name__}
    if isinstance(x, (float, np.floating)):
        return {"float": float(x).hex(), "type": type(x).__name__}
    if x is None or isinstance(x, str):
        return x
    raise TypeError(f"cannot encode {type(x)}")


def _action(env_or_max, two_amp):
    tam = env_or_max if isinstance(env_or_max, float) else env_or_max.unwrapped.two_amp_max
    return np.array([min(1.0, max(-1.0, 2.0 * two_amp / tam - 1.0))], dtype=np.float32)


def single(env_id, kwargs, reset_options, amps, seed, snapshot=False, render=False):
    import gymnasium as gym

    env = gym.make(env_id, **kwargs)
    rec = []
    obs, info = env.reset(seed=seed, options=reset_options)
    u = env.unwrapped
    rec.append({"reset": [obs, info, u.start_bank, u.start_index]})
    snap = None
    for t, a2 in enumerate(amps):
        if snapshot and t == 1:
            snap = u.get_state()
        obs, r, term, trunc, info = env.step(_action(env, a2))
        step = {"step": [obs, r, term, trunc, info]}
        if render:
            step["ansi"] = u.render() if u.render_mode == "ansi" else None
        rec.append(step)
        if term or trunc:
            obs, info = env.reset()
            rec.append({"reset": [obs, info, u.start_bank, u.start_index]})
    if snap is not None:
        u.set_state(snap)
        for a2 in amps[1:4]:
            obs, r, term, trunc, info = u.step(_action(env, a2))
            rec.append({"replay": [obs, r, term, trunc, info]})
            if term:
                break
    env.close()
    return rec


def vector(env_id, kwargs, amps, seed, num_envs=3, options=None):
    import gymnasium as gym

    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    tam = env.unwrapped.two_amp_max if hasattr(env, "unwrapped") else env.two_amp_max
    rec = []
    obs, info = env.reset(seed=seed, options=options)
    rec.append({"reset": [obs, info, list(env.start_bank), list(env.start_index)]})
    for t in range(len(amps)):
        acts = np.stack([_action(tam, amps[(t + i) % len(amps)]) for i in range(num_envs)])
        obs, r, term, trunc, info = env.step(acts)
        rec.append({"step": [obs, r, term, trunc, info, list(env.start_bank), list(env.start_index)]})
    env.close()
    return rec


def sb3(env_id, kwargs, amps, seed, num_envs=3):
    from slider_env.sb3 import SB3VecEnv

    venv = SB3VecEnv.from_id(env_id, num_envs=num_envs, **kwargs)
    tam = float(venv.get_attr("two_amp_max")[0])
    venv.seed(seed)
    rec = [{"reset": [venv.reset(), venv.reset_infos]}]
    for t in range(len(amps)):
        acts = np.stack([_action(tam, amps[(t + 2 * i) % len(amps)]) for i in range(num_envs)])
        obs, r, done, infos = venv.step(acts)
        rec.append({"step": [obs, r, done, infos, venv.reset_infos]})
    venv.close()
    return rec


def scenarios():
    """(name, thunk) of every recorded scenario."""
    S = []
    for env_id in ("SliderChain-v0", "SliderChainPosition-v0"):
        S += [
            (f"{env_id}/single/default", lambda e=env_id: single(e, {}, None, V0_AMPS, seed=3, render=False)),
            (f"{env_id}/single/eval5", lambda e=env_id: single(e, {}, {"bank": "eval", "index": 5}, V0_AMPS, 0)),
            (f"{env_id}/single/partial", lambda e=env_id: single(e, {"observation": "partial", "history": 4},
                                                                 None, V0_AMPS[::-1], seed=11)),
            (f"{env_id}/single/ansi", lambda e=env_id: single(e, {"render_mode": "ansi"}, {"bank": "eval", "index": 2},
                                                              V0_AMPS[:4], 1, render=True)),
            (f"{env_id}/single/limit3", lambda e=env_id: single(e, {"max_episode_steps": 3}, None,
                                                                (0.004, 0.005, 0.006, 0.0, 0.0107), seed=5)),
            (f"{env_id}/vector/default", lambda e=env_id: vector(e, {}, V0_AMPS, seed=7)),
            (f"{env_id}/vector/partial", lambda e=env_id: vector(e, {"observation": "partial"}, V0_AMPS, seed=8,
                                                                 options={"bank": "eval"})),
            (f"{env_id}/vector/limit3", lambda e=env_id: vector(e, {"max_episode_steps": 3},
                                                                (0.004, 0.005, 0.0, 0.006, 0.0107, 0.002), seed=2)),
            (f"{env_id}/sb3/default", lambda e=env_id: sb3(e, {}, V0_AMPS, seed=9)),
        ]
    S.append(("SliderChain-v0/single/state", lambda: _v0_state()))
    for env_id in ("SliderChainRandom-v0", "SliderChainRandomPosition-v0"):
        S += [
            (f"{env_id}/single/default", lambda e=env_id: single(e, {}, None, RANDOM_AMPS, seed=3, snapshot=True)),
            (f"{env_id}/single/eval5", lambda e=env_id: single(e, {}, {"bank": "eval", "index": 5}, RANDOM_AMPS, 0)),
            (f"{env_id}/single/extrap7", lambda e=env_id: single(e, {"context_obs": True},
                                                                 {"bank": "extrap", "index": 7}, RANDOM_AMPS, 0)),
            (f"{env_id}/single/partial", lambda e=env_id: single(e, {"observation": "partial"}, None,
                                                                 RANDOM_AMPS[::-1], seed=11, snapshot=True)),
            (f"{env_id}/single/pinned", lambda e=env_id: single(
                e, {"context_obs": True},
                {"context": {"tan_alpha": 0.22, "l0": 900.0, "mu_s": 0.62, "mu_d": 0.5}, "state_seed": 1},
                RANDOM_AMPS, 0)),
            (f"{env_id}/single/bankcontext", lambda e=env_id: _random_bank_context(e)),
            (f"{env_id}/single/ansi", lambda e=env_id: single(e, {"render_mode": "ansi"}, {"bank": "eval", "index": 2},
                                                              RANDOM_AMPS[:4], 1, render=True)),
            (f"{env_id}/vector/default", lambda e=env_id: vector(e, {}, RANDOM_AMPS, seed=7)),
            (f"{env_id}/vector/context_obs", lambda e=env_id: vector(e, {"context_obs": True}, RANDOM_AMPS, seed=8,
                                                                     options={"bank": "extrap"})),
            (f"{env_id}/vector/partial_limit3", lambda e=env_id: vector(
                e, {"observation": "partial", "max_episode_steps": 3},
                (0.005, 0.006, 0.0, 0.007, 0.0142, 0.003), seed=2)),
            (f"{env_id}/sb3/default", lambda e=env_id: sb3(e, {}, RANDOM_AMPS, seed=9)),
            (f"{env_id}/sb3/partial", lambda e=env_id: sb3(e, {"observation": "partial"}, RANDOM_AMPS, seed=4)),
        ]
    for env_id in ("SliderChainRandom-v1", "SliderChainRandomPosition-v1"):
        S += [
            (f"{env_id}/single/default", lambda e=env_id: single(e, {}, None, V1_AMPS, seed=3, snapshot=True)),
            (f"{env_id}/single/extrap7", lambda e=env_id: single(e, {"context_obs": True},
                                                                 {"bank": "extrap", "index": 7}, V1_AMPS, 0)),
            (f"{env_id}/single/pinned", lambda e=env_id: single(
                e, {"observation": "partial"},
                {"context": {"tan_alpha": 0.22, "l0": 900.0, "mu_s": 0.62, "mu_d": 0.5}, "state_seed": 1},
                V1_AMPS, 0)),
            (f"{env_id}/vector/partial_limit3", lambda e=env_id: vector(
                e, {"observation": "partial", "max_episode_steps": 3}, V1_AMPS, seed=2)),
            (f"{env_id}/sb3/default", lambda e=env_id: sb3(e, {}, V1_AMPS, seed=9)),
        ]
    return S


def _v0_state():
    """v0 reset from a given state (the eval bank's entry 3 as a dict)."""
    import gymnasium as gym

    env = gym.make("SliderChain-v0")
    st = env.unwrapped.banks["eval"].state(3)
    return single("SliderChain-v0", {}, {"state": {"u": st.u, "theta": st.theta, "offset": st.offset}},
                  V0_AMPS, 0)


def _random_bank_context(env_id):
    """A pinned context equal to an eval entry's (the env then starts from that entry)."""
    import gymnasium as gym

    env = gym.make(env_id)
    ctx = env.unwrapped.banks["eval"].context_of(9)
    env.close()
    return single(env_id, {}, {"context": {"tan_alpha": ctx.tan_alpha, "l0": ctx.l0, "mu_s": ctx.mu_s,
                                           "mu_d": ctx.mu_d}}, RANDOM_AMPS, 0)


def record() -> dict:
    import slider_env  # noqa: F401  (registers the ids)

    return {name: enc(thunk()) for name, thunk in scenarios()}


def fingerprint() -> str:
    """The platform the bits were recorded on (exact comparison only there)."""
    import platform

    import numba

    return f"{platform.machine()}|{platform.system()}|numpy {np.__version__}|numba {numba.__version__}"


def main():
    PATH.write_text(json.dumps(record(), indent=None, sort_keys=True) + "\n")
    PATH.with_suffix(".fingerprint").write_text(fingerprint() + "\n")
    print(f"wrote {PATH} ({PATH.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
