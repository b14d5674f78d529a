"""Imitation of the simulator planner: behaviour cloning, then DAgger, on an SB3 policy network.

    slider-chain imitate --task random_position_v1 --n-states 512 --dagger 2

The expert is ``baselines.SimulatorPlanner`` (it reads the simulator: a ceiling). Its labels are
actions in the action space's units, for observations of the task's default (full) view:

1. behaviour cloning: the expert's own episodes from the first ``n_states`` train entries (every
   observation it met with the action it took);
2. DAgger (``dagger`` rounds): the student's episodes from the same entries, every observation of
   their first ``label_steps`` half-cycles labelled by the expert planning from that very state
   (``get_state``), added to the data; after each round the student is fitted again on all of it.
   The cap (default ``LABEL_STEPS``) bounds a round's cost: a student that under-swings crawls
   sub-critically for up to the episode's 200 half-cycles, each label costs a plan, and the
   crawl's later states repeat its first lesson ("swing larger"); the rest of a capped episode is
   not played (it would add no label).

The student is an SB3 ``PPO`` ``MlpPolicy`` (the zoo's network shape, ``NET``) whose deterministic
action (the Gaussian's mean) is fitted to the labels by mean squared error (Adam, ``EPOCHS`` over
the data, minibatches of ``BATCH``; seeded), saved as ``model.zip`` with its ``run.json``
(algo "ppo", the task, the data's size, wall and CPU time): ``slider-chain evaluate --policy
PATH/model.zip`` evaluates it like any trained model. The labels are computed on the local pool
(``workers``) and not cached: a run costs its expert's plans (``SimulatorPlanner``'s dense
grids: ~1-3 s of simulation per plan).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

from slider_env.sb3 import SB3VecEnv

from . import make_env, task_spec
from . import baselines as B

NET = [128, 128]
#: Half-cycles of each student episode labelled in a DAgger round.
LABEL_STEPS = 20
EPOCHS = 200
BATCH = 256
LR = 1e-3


def _expert_chunk(item) -> list:
    """Worker: (observation, expert action) pairs of episodes from train entries; ``student``
    None: the expert's own episodes, else a model path whose episodes the expert labels."""
    task, entries, student, planner_kw, label_steps = item
    env = make_env(task)
    expert = B.SimulatorPlanner(**planner_kw).bind(env)
    pol = None if student is None else PPO.load(student, device="cpu")
    out = []
    try:
        for i in entries:
            obs, _ = env.reset(options={"bank": "train", "index": int(i)})
            start = True
            for _ in range(label_steps):
                # its own episodes: the expert plans at the start and follows its plan; the
                # student's: the expert plans from every state the student reaches
                a_exp, _ = expert.predict(obs, episode_start=np.array([start or student is not None]))
                out.append((obs.astype(np.float32).tolist(), float(np.asarray(a_exp).reshape(-1)[0])))
                a = a_exp if pol is None else pol.predict(obs, deterministic=True)[0]
                obs, _, term, trunc, _ = env.step(np.asarray(a, dtype=np.float32).reshape(1))
                start = False
                if term or trunc:
                    break
    finally:
        env.close()
    return out


def _labels(task, entries, student, workers, progress, desc,
            label_steps: int = LABEL_STEPS) -> tuple[np.ndarray, np.ndarray]:
    from slider_env.parallel import parallel_map

    w = B.agent_workers(workers)
    parts = [p for p in np.array_split(np.array(entries), max(1, min(len(entries), 8 * w))) if len(p)]
    # the expert's own episodes are short (1-2 plans); the cap applies to the student's
    steps = 10**9 if student is None else label_steps
    items = [(task, p.tolist(), student, B.grids_of(task).planner, steps) for p in parts]
    res = parallel_map(_expert_chunk, items, workers=w, progress=progress, desc=desc, unit="chunk")
    pairs = [pr for r in res for pr in r]
    return np.array([p[0] for p in pairs], dtype=np.float32), np.array([p[1] for p in pairs], dtype=np.float32)


def _fit(model: PPO, X: np.ndarray, y: np.ndarray, seed: int) -> float:
    """Fit the policy's deterministic action to y by MSE; returns the final loss."""
    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=LR)
    g = torch.Generator().manual_seed(seed)
    Xt, yt = torch.as_tensor(X), torch.as_tensor(y).reshape(-1, 1)
    loss = torch.tensor(0.0)
    for _ in range(EPOCHS):
        perm = torch.randperm(len(Xt), generator=g)
        for k in range(0, len(Xt), BATCH):
            b = perm[k:k + BATCH]
            mean = pol.get_distribution(Xt[b]).distribution.mean
            loss = torch.mean((torch.clamp(mean, -1.0, 1.0) - yt[b]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    return float(loss.detach())


def imitate(task: str, out: str, n_states: int = 512, dagger: int = 2, seed: int = 1, workers=None,
            progress: bool = False, log=print, label_steps: int = LABEL_STEPS) -> dict:
    """Behaviour cloning of the planner, then ``dagger`` DAgger rounds (module docstring)."""
    from slider_env.checks import check_int

    check_int("label_steps", label_steps, 1, 10**6)
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    spec = task_spec(task)
    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), time.process_time()
    entries = list(range(n_states))
    X, y = _labels(task, entries, None, workers, progress, f"imitate: the planner's episodes ({task})")
    venv = SB3VecEnv.from_id(spec.env_id, num_envs=1)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu",
                policy_kwargs={"net_arch": {"pi": NET, "vf": NET}, "log_std_init": -3.5})
    rounds = [{"round": 0, "n_samples": int(len(y)), "loss": _fit(model, X, y, seed)}]
    log(f"  behaviour cloning: {len(y)} labels, loss {rounds[-1]['loss']:.2e}")
    for r in range(1, dagger + 1):
        model.save(o / "model.zip")
        Xr, yr = _labels(task, entries, str(o / "model.zip"), workers, progress,
                         f"imitate: DAgger round {r}, the student's episodes labelled ({task})", label_steps)
        X, y = np.concatenate([X, Xr]), np.concatenate([y, yr])
        rounds.append({"round": r, "n_samples": int(len(y)), "loss": _fit(model, X, y, seed + r)})
        log(f"  DAgger round {r}: {len(yr)} new labels, {len(y)} in all, loss {rounds[-1]['loss']:.2e}")
    model.save(o / "model.zip")
    run = {"args": {"algo": "ppo", "task": task, "observation": "full", "seed": seed}, "env_id": spec.env_id,
           "env_kwargs": {}, "imitation": {"expert": "planner", "n_states": n_states, "dagger": dagger,
                                           "label_steps": label_steps,
                                           "rounds": rounds, "net": NET, "epochs": EPOCHS, "batch": BATCH, "lr": LR},
           "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "completed": True}
    (o / "run.json").write_text(json.dumps(run, indent=1))
    venv.close()
    return run
