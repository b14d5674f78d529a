"""The callbacks of a training run: evaluations on the monitoring entries with each episode's
heat and success (``HeatEvalCallback``, ``<out>/eval/heat.npz``), the best model kept for
inspection, checkpoints that load as model directories, the learning curve by step count,
progress records, and the resumable learning state (``ResumeCallback``: ``train``'s step 5)."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CheckpointCallback,
    EvalCallback,
)
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import (
    sync_envs_normalization,
)

from . import task_spec
from .model_dir import (
    NORM_FILE,
    manifest_candidates,
    save_replay_buffer,
    save_vecnormalize,
    write_manifest,
)


def _episode_end(task: str, info: dict) -> tuple[float, bool]:
    """(heat, success) of a finished evaluation episode (unjam: not truncated; position: landed)."""
    ok = info["is_success"] if task_spec(task).env_task == "position" else not info.get("TimeLimit.truncated", False)
    return float(info["heat_total"]), bool(ok)


class HeatEvalCallback(EvalCallback):
    """``EvalCallback`` that also records each episode's heat and success, logged as
    eval/mean_heat and eval/success_rate and written to ``<log_path>/heat.npz``."""

    def __init__(self, *args, task: str = "unjam", **kwargs):
        super().__init__(*args, **kwargs)
        self.task = task
        self._heat, self._succ = [], []
        self.heat_history, self.success_history = [], []

    def _log_success_callback(self, locals_, globals_):
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            h, ok = _episode_end(self.task, locals_["info"])
            self._heat.append(h)
            self._succ.append(ok)

    def _on_step(self) -> bool:
        evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if evaluating:
            self._heat, self._succ = [], []
        cont = super()._on_step()
        if evaluating and self._heat:
            self.heat_history.append(self._heat)
            self.success_history.append(self._succ)
            self.logger.record("eval/mean_heat", float(np.mean(self._heat)))
            self.logger.record("eval/success_rate", float(np.mean(self._succ)))
            self.logger.dump(self.num_timesteps)
            if self.log_path is not None:
                np.savez(os.path.join(os.path.dirname(self.log_path), "heat.npz"),
                         timesteps=np.array(self.evaluations_timesteps), heat=np.array(self.heat_history),
                         success=np.array(self.success_history))
        return cont


class SaveBestCallback(BaseCallback):
    """Writes the VecNormalize statistics (``model_dir.save_vecnormalize``) and a manifest
    (``<model>.run.json``) next to the best model ``EvalCallback`` has just saved
    (``callback_on_new_best``)."""

    def __init__(self, model_path: Path, manifest: dict):
        super().__init__()
        self.model_path, self.manifest = Path(model_path), manifest

    def _on_step(self) -> bool:
        norm = self.model_path.with_name(self.model_path.stem + "_vecnormalize.json")
        _save_checkpoint(self.model, self.model_path, norm,
                         {**self.manifest, "num_timesteps": int(self.model.num_timesteps)})
        return True


def _save_checkpoint(model, model_path: Path, norm_path: Path, manifest: dict, save_model: bool = False) -> None:
    """A model (saved here when ``save_model``), its statistics (if it normalises) and its
    manifest ``<model stem>.run.json``."""
    if save_model:
        model.save(model_path)
    files = {"model": model_path}
    vn = model.get_vec_normalize_env()
    if vn is not None:
        save_vecnormalize(vn, norm_path)
        files["vecnormalize"] = norm_path
    write_manifest(manifest_candidates(model_path)[0], manifest, files)


class ModelCheckpointCallback(CheckpointCallback):
    """SB3's ``CheckpointCallback`` (``<prefix>_<n>_steps.zip``) with the statistics as JSON
    (``<prefix>_vecnormalize_<n>_steps.json``) and a manifest per checkpoint
    (``<prefix>_<n>_steps.run.json``), so that a checkpoint loads as a model directory does."""

    def __init__(self, save_freq: int, save_path: str, name_prefix: str, manifest: dict):
        super().__init__(save_freq, save_path, name_prefix=name_prefix)
        self.manifest = manifest

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            _save_checkpoint(self.model, Path(self._checkpoint_path(extension="zip")),
                             Path(self._checkpoint_path("vecnormalize_", extension="json")),
                             {**self.manifest, "num_timesteps": int(self.model.num_timesteps)}, save_model=True)
        return True


class CurveCallback(BaseCallback):
    """Deterministic evaluation every ``eval_freq`` steps (by step count) on a fixed set of bank
    entries; ``history`` (timesteps, returns, lengths, heat, success; preloaded on resume) is
    written to ``<log_dir>/evaluations.npz`` (SB3's layout) and ``heat.npz`` after each one."""

    def __init__(self, eval_env, task: str, n_eval_episodes: int, eval_freq: int, log_dir: str,
                 history: dict | None = None):
        super().__init__()
        self.eval_env, self.task = eval_env, task
        self.n_eval_episodes, self.eval_freq, self.log_dir = n_eval_episodes, eval_freq, log_dir
        self.history = {k: list(v) for k, v in (history or {}).items()} or {
            "timesteps": [], "results": [], "ep_lengths": [], "heat": [], "success": []}
        ts = self.history["timesteps"]
        self._next = (ts[-1] // eval_freq + 1) * eval_freq if ts else eval_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
            self.evaluate()
        return True

    def evaluate(self) -> None:
        sync_envs_normalization(self.training_env, self.eval_env)
        ends = []

        def grab(locals_, globals_):
            if locals_["done"]:
                ends.append(_episode_end(self.task, locals_["info"]))

        rets, lens = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.n_eval_episodes,
                                     deterministic=True, return_episode_rewards=True, callback=grab)
        h = self.history
        h["timesteps"].append(int(self.num_timesteps))
        h["results"].append([float(r) for r in rets])
        h["ep_lengths"].append([int(n) for n in lens])
        h["heat"].append([e[0] for e in ends])
        h["success"].append([e[1] for e in ends])
        self.logger.record("eval/mean_reward", float(np.mean(rets)))
        self.logger.record("eval/mean_heat", float(np.mean(h["heat"][-1])))
        self.logger.record("eval/success_rate", float(np.mean(h["success"][-1])))
        self.logger.dump(self.num_timesteps)
        self.save()

    def save(self) -> None:
        os.makedirs(self.log_dir, exist_ok=True)
        h = self.history
        np.savez(os.path.join(self.log_dir, "evaluations.npz"), timesteps=np.array(h["timesteps"]),
                 results=np.array(h["results"]), ep_lengths=np.array(h["ep_lengths"]))
        np.savez(os.path.join(self.log_dir, "heat.npz"), timesteps=np.array(h["timesteps"]),
                 heat=np.array(h["heat"]), success=np.array(h["success"]))


class ProgressLogCallback(BaseCallback):
    """One-line progress records of the training for a log file, where SB3's own progress bar
    (tqdm + rich, drawn for a terminal) writes nothing useful: ``label: 12000/20000 steps (60 %),
    85 steps/s, ETA 1.6 min, elapsed 2.4 min`` every ``interval`` seconds (``LOG_INTERVAL``:
    30) and a last record at the end (``slider_env.parallel.LogProgress``)."""

    def __init__(self, label: str, total: int, done: int = 0, interval: float | None = None):
        super().__init__()
        self.label, self.total, self.done, self.interval = label, int(total), int(done), interval
        self.bar = None

    def _on_training_start(self) -> None:
        from slider_env.parallel import LogProgress

        self.bar = LogProgress(self.total, self.label, "steps", interval=self.interval, initial=self.done,
                               final=True)

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class ResumeCallback(BaseCallback):
    """Saves the whole learning state in ``<out>/resume`` every ``freq`` steps, at rollout starts:
    model.zip (with optimiser), vecnormalize.json, replay_buffer.npz (off-policy), state.json
    (steps, wall and CPU time, sessions, curve); written to ``resume.tmp`` and swapped in by
    renames, so a kill at any moment leaves a complete ``resume`` (or ``resume.old``)."""

    def __init__(self, out: Path, freq: int, curve=None, wall_before: float = 0.0, sessions=None,
                 stop_after: int | None = None, cpu_before: float = 0.0):
        super().__init__()
        self.out, self.freq, self.curve, self.stop_after = Path(out), int(freq), curve, stop_after
        self.stopping = False
        self.wall_before, self.cpu_before = wall_before, cpu_before
        self.sessions = list(sessions or [])
        self.t0, self.c0 = time.perf_counter(), time.process_time()
        self._last = self.start_steps = None

    def _on_training_start(self) -> None:
        self._last = self.start_steps = self.num_timesteps

    def _on_step(self) -> bool:
        return not self.stopping

    def _on_rollout_start(self) -> None:
        stop = self.stop_after is not None and self.num_timesteps >= self.stop_after
        if stop or self.num_timesteps - self._last >= self.freq:
            self.save()
        if stop:  # end this invocation at the next step (the checkpoint is this one)
            self.stopping, self.stopped_at = True, self.num_timesteps

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self.t0

    def cpu(self) -> float:
        """CPU time of this process over all invocations (one core: numba and torch on one thread)."""
        return self.cpu_before + time.process_time() - self.c0

    def session(self) -> dict:
        start = self.num_timesteps if self.start_steps is None else self.start_steps
        return {"start_steps": int(start), "end_steps": int(self.num_timesteps),
                "wall_s": time.perf_counter() - self.t0, "cpu_s": time.process_time() - self.c0}

    def save(self) -> None:
        tmp, cur, old = self.out / "resume.tmp", self.out / "resume", self.out / "resume.old"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        self.model.save(tmp / "model.zip")
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            save_vecnormalize(vn, tmp / NORM_FILE)
        if getattr(self.model, "replay_buffer", None) is not None:
            save_replay_buffer(self.model.replay_buffer, tmp / "replay_buffer.npz")
        state = {"num_timesteps": int(self.num_timesteps), "wall_s": self.wall(), "cpu_s": self.cpu(),
                 "sessions": self.sessions + [self.session()],
                 "curve": self.curve.history if self.curve is not None else None}
        (tmp / "state.json").write_text(json.dumps(state))
        if cur.exists():
            if old.exists():
                shutil.rmtree(old)
            cur.rename(old)
        tmp.rename(cur)
        if old.exists():
            shutil.rmtree(old)
        self._last = self.num_timesteps
