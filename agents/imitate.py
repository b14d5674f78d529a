"""Imitation of an expert: behaviour cloning, then DAgger, on an SB3 policy network.

    slider-chain imitate --task random_position_v1 --n-states 512 --dagger 2
    slider-chain imitate --task random_position_v1 --expert probe --frame-stack 2 --norm-obs

Experts (``EXPERTS``): "planner", ``baselines.SimulatorPlanner`` (it reads the simulator: a
ceiling, and plans afresh from any state); "probe", the task's tuned probing rule
(``baselines.tune_rule``, cached), which reads nothing but the observation, so a student that
sees what it sees can match it: its swing follows the previous half-cycle's theta, which one
full observation does not hold and two stacked ones do (``frame_stack`` 2). A rule keeps its own
state (its estimate of 2A*, the previous theta) and follows the trajectory it labels, the
student's included. Labels are actions in the action space's units, for observations of the
task's default (full) view:

1. behaviour cloning: the expert's own episodes from the first ``n_states`` train entries (every
   observation it met with the action it took);
2. DAgger (``dagger`` rounds): the student's episodes from the same entries, every observation of
   their first ``label_steps`` half-cycles labelled by the expert (the planner planning from that
   very state with ``get_state``; a rule with the state it carried along the student's
   trajectory), added to the data; after each round the student is fitted again on all of it.
   The cap (default ``LABEL_STEPS``) bounds a round's cost: a student that under-swings crawls
   sub-critically for up to the episode's 200 half-cycles, each planner label costs a plan, and
   the crawl's later states repeat its first lesson ("swing larger"); the rest of a capped
   episode is not played (it would add no label).

The student is an SB3 ``PPO`` ``MlpPolicy`` (the zoo's network shape, ``NET``) whose deterministic
action (the Gaussian's mean) is fitted to the labels by mean squared error (Adam, ``epochs`` over
the data, minibatches of ``BATCH``; seeded). Its input: the last ``frame_stack`` observations,
oldest first, zeros before an episode's first (``VecFrameStack``'s layout); with ``norm_obs``
each observation standardised first by the mean and variance of the behaviour-cloning data
(fixed from then on; a ``vecnormalize.json`` beside the model: the jump entry of a sub-critical
half-cycle, ~1e-3, is what the probing rule reads, and needs it). Saved as ``model.zip`` with its
``run.json`` (algo "ppo", the task, "frame_stack", the data's size, wall and CPU time, the files'
digests: ``model_dir``; written after each round too, so that the round's student loads):
``slider-chain evaluate --policy PATH/model.zip`` evaluates it like any trained model. The output
directory is locked while the imitation writes there (``outputs.DirectoryLock``), and one that
holds another command's output (a training run, or an imitation of other arguments:
``IMITATION_KEYS``, the task and the seed) is refused unless ``force`` (then that run's files are
removed first); an imitation of the same arguments, finished or not, is replaced. The labels
are computed on the local pool (``workers``) and not cached: a planner run costs its plans
(``SimulatorPlanner``'s dense grids: ~1-3 s of simulation per plan); a rule's labels cost only
its episodes.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

from slider_env.sb3 import SB3VecEnv

from . import make_env, planner, registry, rollouts, searches, task_spec
from .config import RUN_FILES, clear_run_dir
from .model_dir import (
    MAX_JSON_BYTES,
    NORM_FILE,
    PICKLE_FILE,
    parse_json,
    read_bytes,
    save_vecnormalize,
    write_manifest,
)
from .model_dir.files import MANIFEST
from .outputs import DirectoryLock, refusal, save_model

NET = [128, 128]
#: Half-cycles of each student episode labelled in a DAgger round.
LABEL_STEPS = 20
EPOCHS = 200
BATCH = 256
LR = 1e-3
EXPERTS = ("planner", "probe")
#: The arguments that name an imitation (with the task and the seed) in its run.json's "imitation".
IMITATION_KEYS = ("expert", "n_states", "dagger", "label_steps", "frame_stack", "norm_obs", "epochs")


def foreign_output(out, task: str, seed: int, ident: dict) -> str | None:
    """What ``out`` holds that is not an imitation of these arguments (``ident``: the values of
    ``IMITATION_KEYS``), as a phrase; None if it holds no run's files or this imitation's."""
    out = Path(out)
    present = [f for f in RUN_FILES if (out / f).exists()]
    if not present:
        return None
    try:
        d = parse_json(read_bytes(out / MANIFEST, MAX_JSON_BYTES, "manifest"), str(out / MANIFEST))
    except ValueError:
        d = None
    if not (isinstance(d, dict) and isinstance(d.get("imitation"), dict) and isinstance(d.get("args"), dict)):
        return f"the output of another command, not an imitation ({', '.join(present)})"
    mine = {"task": task, "seed": seed, **{k: ident[k] for k in IMITATION_KEYS}}
    theirs = {"task": d["args"].get("task"), "seed": d["args"].get("seed"),
              **{k: d["imitation"].get(k) for k in IMITATION_KEYS}}
    diff = [k for k in mine if mine[k] != theirs[k]]
    return f"another imitation (it differs in {', '.join(diff)})" if diff else None


def expert_spec(task: str, expert: str, workers=None) -> dict | None:
    """The expert's policy spec: None for the planner (built per worker), else the task's tuned
    rule (``baselines.tune_rule``)."""
    if expert not in EXPERTS:
        raise ValueError(f"expert must be one of {EXPERTS}, got {expert!r}")
    return None if expert == "planner" else searches.tune_rule(task, expert, workers=workers).best


def _expert_chunk(item) -> list:
    """Worker: (the last ``k`` raw observations, oldest first, None before the episode's first;
    the expert's action) for episodes from train entries; ``student`` None: the expert's own
    episodes, else a model path whose episodes the expert labels."""
    task, entries, student, spec, planner_kw, label_steps, k = item
    from .sb3_policy import load_sb3_policy

    env = make_env(task)
    follows = spec is not None     # a rule carries its state along the trajectory; the planner replans
    expert = planner.SimulatorPlanner(**planner_kw).bind(env) if spec is None else registry.make_policy(spec, env, task)
    pol = None if student is None else load_sb3_policy(student, task, {}, frame_stack=k)
    out = []
    try:
        for i in entries:
            obs, _ = env.reset(options={"bank": "train", "index": int(i)})
            start, est, sst = True, None, None
            past = [None] * (k - 1)
            for _ in range(label_steps):
                # its own episodes: the planner plans at the start and follows its plan; the
                # student's: it plans from every state the student reaches
                first = np.array([start or (student is not None and not follows)])
                a_exp, est = expert.predict(obs, state=est if follows else None, episode_start=first)
                frames = [None if f is None else f.tolist() for f in past] + [obs.astype(np.float32).tolist()]
                out.append((frames, float(np.asarray(a_exp).reshape(-1)[0])))
                if pol is None:
                    a = a_exp
                else:
                    a, sst = pol.predict(obs, state=sst, episode_start=np.array([start]), deterministic=True)
                past = (past + [obs.astype(np.float32)])[1:] if k > 1 else past
                obs, _, term, trunc, _ = env.step(np.asarray(a, dtype=np.float32).reshape(1))
                start = False
                if term or trunc:
                    break
    finally:
        env.close()
    return out


def _labels(task, entries, student, workers, progress, desc, label_steps: int = LABEL_STEPS,
            spec: dict | None = None, frame_stack: int = 1) -> tuple[list, np.ndarray]:
    """(frames per label, labels [n]): ``_expert_chunk`` over the pool."""
    from slider_env.parallel import parallel_map

    w = rollouts.agent_workers(workers)
    parts = [p for p in np.array_split(np.array(entries), max(1, min(len(entries), 8 * w))) if len(p)]
    # the expert's own episodes end by themselves (the planner's in 1-2 plans, a rule's by the
    # env's time limit); the cap applies to the student's
    steps = 10**9 if student is None else label_steps
    items = [(task, p.tolist(), student, spec, searches.grids_of(task).planner, steps, frame_stack) for p in parts]
    res = parallel_map(_expert_chunk, items, workers=w, progress=progress, desc=desc, unit="chunk")
    pairs = [pr for r in res for pr in r]
    return [p[0] for p in pairs], np.array([p[1] for p in pairs], dtype=np.float32)


def obs_stats(frames: list) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of the newest observation of every label (the data's observations)."""
    X = np.array([f[-1] for f in frames], dtype=np.float64)
    return X.mean(axis=0), X.var(axis=0)


def inputs(frames: list, vn=None) -> np.ndarray:
    """The student's inputs [n, k x dim]: each frame standardised by ``vn.normalize_obs`` (a
    ``VecNormalize``, ``normalizer``: the evaluation's own arithmetic) or raw, zeros for a missing
    one (before the episode's first)."""
    k, dim = len(frames[0]), len(frames[0][-1])
    X = np.zeros((len(frames), k * dim), dtype=np.float32)
    for j in range(k):
        rows = [n for n, fr in enumerate(frames) if fr[j] is not None]
        if rows:
            F = np.array([frames[n][j] for n in rows], dtype=np.float32)
            X[rows, j * dim:(j + 1) * dim] = F if vn is None else vn.normalize_obs(F).astype(np.float32)
    return X


#: ``VecNormalize``'s clip of a standardised observation (wide: a burst's jump is many standard
#: deviations of the sub-critical jitter).
CLIP_OBS = 100.0


def normalizer(task: str, norm):
    """A ``VecNormalize`` of the task's env with the fixed statistics ``norm`` = (mean, var)."""
    from stable_baselines3.common.vec_env import VecNormalize

    vn = VecNormalize(SB3VecEnv.from_id(task_spec(task).env_id, num_envs=1), training=False, norm_obs=True,
                      norm_reward=False, clip_obs=CLIP_OBS)
    vn.obs_rms.mean, vn.obs_rms.var = np.asarray(norm[0], np.float64), np.asarray(norm[1], np.float64)
    return vn


def _fit(model: PPO, X: np.ndarray, y: np.ndarray, seed: int, epochs: int = EPOCHS) -> float:
    """Fit the policy's deterministic action to y by MSE; returns the final loss."""
    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=LR)
    g = torch.Generator().manual_seed(seed)
    Xt, yt = torch.as_tensor(X), torch.as_tensor(y).reshape(-1, 1)
    loss = torch.tensor(0.0)
    for _ in range(epochs):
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
            progress: bool = False, log=print, label_steps: int = LABEL_STEPS, expert: str = "planner",
            frame_stack: int = 1, norm_obs: bool = False, epochs: int = EPOCHS, force: bool = False) -> dict:
    """Behaviour cloning of ``expert``, then ``dagger`` DAgger rounds (module docstring); ``out``
    locked meanwhile, and refused if it holds another command's output, unless ``force``."""
    from slider_env.checks import check_int

    check_int("label_steps", label_steps, 1, 10**6)
    check_int("frame_stack", frame_stack, 1, 64)
    check_int("epochs", epochs, 1, 10**5)
    if not isinstance(norm_obs, bool):
        raise ValueError(f"norm_obs must be a bool, got {norm_obs!r}")
    if expert not in EXPERTS:
        raise ValueError(f"expert must be one of {EXPERTS}, got {expert!r}")
    ident = {"expert": expert, "n_states": n_states, "dagger": dagger, "label_steps": label_steps,
             "frame_stack": frame_stack, "norm_obs": norm_obs, "epochs": epochs}
    with DirectoryLock(out, "--out"):
        why = foreign_output(out, task, seed, ident)
        if why is not None:
            if not force:
                raise ValueError(refusal("--out", out, why))
            clear_run_dir(out)
        return _imitate(task, out, n_states, dagger, seed, workers, progress, log, label_steps, expert, frame_stack,
                        norm_obs, epochs, ident)


def _imitate(task, out, n_states, dagger, seed, workers, progress, log, label_steps, expert, frame_stack, norm_obs,
             epochs, ident) -> dict:
    from stable_baselines3.common.vec_env import VecFrameStack

    spec_e = expert_spec(task, expert, workers)
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    spec = task_spec(task)
    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), time.process_time()
    entries = list(range(n_states))
    F, y = _labels(task, entries, None, workers, progress, f"imitate: the {expert}'s episodes ({task})",
                   spec=spec_e, frame_stack=frame_stack)
    vn = normalizer(task, obs_stats(F)) if norm_obs else None
    X = inputs(F, vn)
    venv = SB3VecEnv.from_id(spec.env_id, num_envs=1)
    model = PPO("MlpPolicy", VecFrameStack(venv, frame_stack) if frame_stack > 1 else venv, seed=seed,
                device="cpu", policy_kwargs={"net_arch": {"pi": NET, "vf": NET}, "log_std_init": -3.5})
    rounds = [{"round": 0, "n_samples": int(len(y)), "loss": _fit(model, X, y, seed, epochs)}]
    log(f"  behaviour cloning: {len(y)} labels, loss {rounds[-1]['loss']:.2e}")

    identity = {"args": {"algo": "ppo", "task": task, "observation": "full", "seed": seed}, "env_id": spec.env_id,
                "env_kwargs": {}, "frame_stack": frame_stack}

    def save(content: dict) -> dict:
        """The student, its statistics and its manifest (``model_dir``), each written atomically."""
        save_model(model, o / "model.zip")
        files = {"model": o / "model.zip"}
        try:
            if vn is not None:
                save_vecnormalize(vn, o / NORM_FILE)
                files["vecnormalize"] = o / NORM_FILE
            else:  # a directory's earlier run must not lend its statistics to this student
                (o / NORM_FILE).unlink(missing_ok=True)
            (o / PICKLE_FILE).unlink(missing_ok=True)
            return write_manifest(o / MANIFEST, content, files, indent=1)
        except OSError as e:
            raise ValueError(f"cannot write {str(e.filename or o)!r} ({e.strerror or e})") from None

    for r in range(1, dagger + 1):
        save({**identity, "imitation": dict(ident), "completed": False})
        Fr, yr = _labels(task, entries, str(o / "model.zip"), workers, progress,
                         f"imitate: DAgger round {r}, the student's episodes labelled ({task})", label_steps,
                         spec_e, frame_stack)
        X, y = np.concatenate([X, inputs(Fr, vn)]), np.concatenate([y, yr])
        rounds.append({"round": r, "n_samples": int(len(y)), "loss": _fit(model, X, y, seed + r, epochs)})
        log(f"  DAgger round {r}: {len(yr)} new labels, {len(y)} in all, loss {rounds[-1]['loss']:.2e}")
    run = save({**identity,
                "imitation": {"expert": expert, "expert_spec": spec_e, "n_states": n_states, "dagger": dagger,
                              "label_steps": label_steps, "frame_stack": frame_stack, "norm_obs": norm_obs,
                              "rounds": rounds, "net": NET, "epochs": epochs, "batch": BATCH, "lr": LR},
                "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "completed": True})
    venv.close()
    if vn is not None:
        vn.close()
    return run
