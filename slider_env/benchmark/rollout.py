"""The one rollout loop: episodes from given bank entries, a batch of chains stepped together.

``run_episodes(policy, env, entries)`` plays one episode from each ``(bank, index)`` of
``entries`` and returns their records in the order of ``entries``. ``env`` is a native vector
env (``SliderChainVectorEnv``, autoreset disabled) of K rows, or ``OneEnv(gym_env)``: a
``gym.make`` env as a batch of one (for a policy that plans on a copy of that env). The first K
entries start in rows 0..K-1; when a row's episode ends, the next entry starts in that row
(``episode_start`` True there); a row with no entry left is reset to its last entry and stepped
at 2A = 0, its actions ignored. Episodes are deterministic: a record depends on the policy, the
entry and the replica only, not on K or on the other rows, for a policy whose action in a row
depends on that row alone (a network evaluated on a batch can differ from the same network on
one row in the last float32 bit: the batch size is part of the run, see ``score``).

``replica`` r > 0 adds to every action a perturbation ``noise`` x u, u ~ U(-1, 1) drawn from
``default_rng([r, index, crc32(bank)])`` (float64, then clipped to the action space): far below
any physical scale (``ACTION_NOISE`` = 1e-6 of the action range) but above the last bits, so
replicas sample the neighbourhood in which another machine's arithmetic would put the episode.
Replica 0 is the unperturbed episode.

A record: ``index``, ``success`` (``info["is_success"]``: position, landed in the window;
unjam, x >= D), ``heat`` (sum of the swings |dtheta| of the episode), ``steps``,
``work`` and ``dissipation`` (sums over the half-cycles), ``displacement`` (x at the end),
``truncated`` (the step limit ended it before success or failure), and with ``trace`` the
per-half-cycle ``two_amp``, ``x`` and ``heat_steps`` lists (empty without).
"""

from __future__ import annotations

import zlib

import numpy as np

from ..parallel import progress_bar
from .policy import as_policy

#: Amplitude of the action perturbation of an evaluation replica, in action units.
ACTION_NOISE = 1e-6
#: The per-half-cycle fields of a record (its traces); the rest are its scalars.
TRACES = ("two_amp", "x", "heat_steps")


class OneEnv:
    """A ``gym.make`` env of this package as a batch of one row (the loop's interface)."""

    num_envs = 1

    def __init__(self, env):
        self.env = env
        self.task = env.unwrapped.task

    def reset_rows(self, rows, seeds=None, options=None):
        opt = options[0] if isinstance(options, list) else options
        obs, _ = self.env.reset(options=opt)
        return np.asarray(obs)[None], {}

    def step(self, actions):
        a = np.asarray(actions)[0]
        obs, reward, term, trunc, info = self.env.step(a)
        keys = ("work", "dissipation", "two_amp", "displacement", "heat", "heat_total")
        out = {k: np.array([info[k]]) for k in keys}
        if "is_success" in info:
            out["is_success"] = np.array([info["is_success"]])
        return np.asarray(obs)[None], np.array([reward]), np.array([term]), np.array([trunc]), out


def run_episodes(policy, env, entries, *, replica: int = 0, noise: float = ACTION_NOISE, trace: bool = False,
                 progress=False, desc: str = "episodes") -> list[dict]:
    """The records of one episode per ``(bank, index)`` of ``entries`` (module docstring)."""
    pol = as_policy(policy)
    pol.reset()
    entries = [(str(b), int(i)) for b, i in entries]
    K, n = env.num_envs, len(entries)
    if n == 0:
        return []
    if isinstance(replica, bool) or not isinstance(replica, (int, np.integer)) or replica < 0:
        raise ValueError(f"replica must be an integer >= 0, got {replica!r}")
    out: list = [None] * n
    row_entry = np.full(K, -1, dtype=np.int64)  # the entry each row plays (-1: idle)
    queue = iter(range(n))
    acc: list = [None] * K
    starts = np.zeros(K, dtype=bool)

    def start(rows):
        ks, opts = [], []
        for r in rows:
            k = next(queue, None)
            if k is None:  # nothing left: idle, reset to where it was (a valid state to step at 2A = 0)
                last = row_entry[r]
                row_entry[r] = -1
                b, i = entries[last if last >= 0 else 0]
            else:
                row_entry[r] = k
                b, i = entries[k]
                bank_crc = zlib.crc32(b.encode())
                acc[r] = {"work": 0.0, "diss": 0.0, "steps": 0, "tas": [], "xs": [], "hs": [],
                          "rng": np.random.default_rng([int(replica), i, bank_crc]) if replica else None}
            starts[r] = k is not None
            ks.append(r)
            opts.append({"bank": b, "index": i})
        return env.reset_rows(np.array(ks), None, opts)[0]

    obs = start(range(K))
    bar = progress_bar(n, progress, desc, "episode")
    try:
        while (row_entry >= 0).any():
            a32 = pol(np.asarray(obs, dtype=np.float32), starts.copy())
            starts[:] = False
            actions = a32.astype(np.float64)
            for r in np.flatnonzero(row_entry >= 0):
                rng = acc[r]["rng"]
                if rng is not None:
                    actions[r] = np.clip(actions[r] + noise * rng.uniform(-1.0, 1.0), -1.0, 1.0)
            actions[row_entry < 0] = -1.0
            obs, _, term, trunc, info = env.step(actions.reshape(K, 1))
            done = []
            for r in range(K):
                if row_entry[r] < 0:
                    if term[r] or trunc[r]:
                        done.append(r)
                    continue
                c = acc[r]
                c["steps"] += 1
                c["work"] += float(info["work"][r])
                c["diss"] += float(info["dissipation"][r])
                if trace:
                    c["tas"].append(float(info["two_amp"][r]))
                    c["xs"].append(float(info["displacement"][r]))
                    c["hs"].append(float(info["heat"][r]))
                if term[r] or trunc[r]:
                    k = int(row_entry[r])
                    ok = bool(info["is_success"][r])
                    out[k] = {"index": entries[k][1], "success": ok, "heat": float(info["heat_total"][r]),
                              "steps": c["steps"], "work": float(c["work"]), "dissipation": float(c["diss"]),
                              "displacement": float(info["displacement"][r]),
                              "truncated": bool(trunc[r] and not term[r]),
                              "two_amp": c["tas"], "x": c["xs"], "heat_steps": c["hs"]}
                    done.append(r)
                    bar.update(1)
            if done:
                obs = start(done)
    finally:
        bar.close()
    return out
