"""Evaluate policies on the held-out "eval" bank: every policy on the same states in the same order.

    slider-chain evaluate --task unjam --policy best-fixed --policy eq11 --policy tension \\
        --policy per-state --policy "PPO=agents/models/ppo_unjam_s*/model.zip" --out agents/results

Policy specs (``--policy``, repeatable; ``LABEL=SPEC`` sets the row's label):

* ``fixed:<2A>``: ``FixedAmplitude(2A)``;
* ``best-fixed``: the fixed amplitude selected on the *train* bank (``best_fixed_amplitude``):
  the highest success rate, then the lowest mean heat;
* ``best-fixed:<tol>``: the same search with a success tolerance: the lowest mean heat among
  the amplitudes whose train success rate is within ``tol`` of the best (for "position" the
  highest success rate is reached only by many small sub-critical swings at ~50x the heat of one
  well-aimed swing, so the table shows both ends of that trade-off);
* ``eq11`` or ``eq11:<safety>``: ``Eq11Feedback`` (safety tuned on the train bank if not given);
* ``tension`` or ``tension:<gain>:<safety>``: ``TensionHeuristic`` (tuned on the train bank);
* ``per-state``: ``PerStateBest`` on the eval bank (a bound, not a policy);
* ``PATH.zip``: an SB3 model (PPO or SAC) with its ``VecNormalize`` statistics
  (``vecnormalize.pkl`` next to it, or the checkpoint's ``*_vecnormalize_<n>_steps.pkl``);
  a glob (``runs/ppo_unjam_s*/model.zip``) pools several models (seeds) into one row.

Per policy: success rate, mean and median heat (sum of swings |dtheta| per episode; failures
count with the heat they spent until their episode ended) with bootstrap 95 % confidence
intervals over the states, the relative difference of the mean heat to a reference row
(default: ``best-fixed``) with a paired bootstrap CI, half-cycles used, mechanical work and
friction dissipation per episode. A pooled row (several seeds) averages each state's episodes
over the seeds before resampling the states, and also lists each seed's mean heat.

Outputs in ``--out``: ``<task>_eval.json`` (everything, including each episode), ``<task>_table.md``,
``<task>_heat.png`` (heat per policy) and ``<task>_traces.png`` (one episode's amplitude sequence
and displacement for each policy).
"""

from __future__ import annotations

import glob
import json
import math
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from . import baselines as B

N_BOOT = 10_000


# ---------------------------------------------------------------------------------- SB3 models
class SB3Policy:
    """An SB3 model with its observation normalisation: ``predict`` normalises the raw
    observation with the saved ``VecNormalize`` statistics (training off) and calls the
    model's deterministic ``predict``."""

    def __init__(self, model, vecnormalize=None, path: str = ""):
        self.model = model
        self.vecnormalize = vecnormalize
        self.path = path
        self.name = type(model).__name__.lower()

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        o = np.asarray(obs, dtype=np.float32)
        if self.vecnormalize is not None:
            o = self.vecnormalize.normalize_obs(o).astype(np.float32)
        return self.model.predict(o, state=state, episode_start=episode_start, deterministic=deterministic)

    def describe(self):
        return {"name": self.name, "path": self.path,
                "vecnormalize": self.vecnormalize is not None}


def find_vecnormalize(model_path: str) -> str | None:
    p = Path(model_path)
    cands = [p.with_name("vecnormalize.pkl"), p.with_name(p.stem + "_vecnormalize.pkl")]
    if p.stem.endswith("_steps"):  # CheckpointCallback: <prefix>_<n>_steps.zip -> <prefix>_vecnormalize_<n>_steps.pkl
        head, n, _ = p.stem.rsplit("_", 2)
        cands.append(p.with_name(f"{head}_vecnormalize_{n}_steps.pkl"))
    for c in cands:
        if c.is_file():
            return str(c)
    return None


def _algo_of(path: str) -> str | None:
    """The algorithm of a saved model: its run.json's ``algo``, else "ppo_lstm" if the zip's
    policy class is sb3-contrib's recurrent one, else None (try PPO, then SAC)."""
    run = Path(path).with_name("run.json")
    if run.is_file():
        try:
            return json.loads(run.read_text())["args"]["algo"]
        except (ValueError, KeyError):
            pass
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
        if "recurrent" in str(data.get("policy_class", {}).get("__module__", "")):
            return "ppo_lstm"
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        pass
    return None


def load_sb3_policy(path: str, task: str | None = None, env_kwargs: dict | None = None) -> SB3Policy:
    """Load a PPO/SAC/RecurrentPPO ``.zip`` and the ``VecNormalize`` statistics saved with it."""
    if not os.path.isfile(path):
        raise ValueError(f"no such model file {path!r}")
    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import VecNormalize

    algo = _algo_of(path)
    if algo == "ppo_lstm":
        from sb3_contrib import RecurrentPPO

        candidates = [("RecurrentPPO", RecurrentPPO)]
    elif algo in ("ppo", "sac"):
        candidates = [(algo.upper(), getattr(sb3, algo.upper()))]
    else:
        candidates = [("PPO", sb3.PPO), ("SAC", sb3.SAC)]
    model, errors = None, []
    for name, cls in candidates:
        try:
            model = cls.load(path, device="cpu")
            break
        except Exception as e:  # noqa: BLE001 - try the next algorithm
            errors.append(f"{name}: {type(e).__name__}: {e}")
    if model is None:
        raise ValueError(f"{path!r} is not a loadable PPO/SAC/RecurrentPPO model ({'; '.join(errors)})")
    vn_path = find_vecnormalize(path)
    vn = None
    if vn_path is not None:
        from slider_env.sb3 import SB3VecEnv

        from .train import _sb3_kwargs

        B.register()
        run = Path(path).with_name("run.json")
        kw = dict(run_env_kwargs(path) if env_kwargs is None else env_kwargs)  # default: what it was trained on
        if task is None and run.is_file():
            task = json.loads(run.read_text())["args"]["task"]
        dummy = SB3VecEnv(num_envs=1, **_sb3_kwargs(task or "unjam", kw))
        vn = VecNormalize.load(vn_path, dummy)
        vn.training = False
        vn.norm_reward = False
    return SB3Policy(model, vn, path)


def run_env_kwargs(path: str) -> dict:
    """The env kwargs a model was trained with (its ``run.json``), if recorded."""
    run = Path(path).with_name("run.json")
    if run.is_file():
        return dict(json.loads(run.read_text()).get("env_kwargs", {}))
    return {}


# ---------------------------------------------------------------------------------- policy specs
_SPEC_HELP = ("use fixed:<2A>, best-fixed[:<tol>], eq11[:<safety>], tension[:<gain>:<safety>], "
              "per-state or PATH.zip (a glob pools seeds)")


def _spec_number(full: str, text: str, what: str, low: float, low_open: bool, high: float | None = None,
                 flag: str = "policy") -> float:
    """A number of a policy spec in [low, high] ((low, high] with ``low_open``), else ValueError."""
    try:
        x = float(text)
    except ValueError:
        raise ValueError(f"{flag} {full!r}: {what} must be a number, got {text!r}") from None
    ok = math.isfinite(x) and (x > low if low_open else x >= low) and (high is None or x <= high)
    if not ok:
        rng = f"{'>' if low_open else '>='} {low:g}" + ("" if high is None else f" and <= {high:g}")
        raise ValueError(f"{flag} {full!r}: {what} must be a finite number {rng}, got {text!r}")
    return x


def _split_label(spec: str) -> tuple[str | None, str]:
    if "=" in spec and not spec.startswith(("fixed:", "eq11:", "tension:", "best-fixed:")):
        label, spec = spec.split("=", 1)
        return label, spec
    return None, spec


def check_policy_spec(spec: str, flag: str = "policy") -> None:
    """The syntax and numbers of a policy spec, checked without tuning, simulating or loading
    anything (so that every ``--policy`` is checked before the first one runs)."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"{flag}: empty policy spec; {_SPEC_HELP}")
    label, body = _split_label(spec)
    if label is not None and not label.strip():
        raise ValueError(f"{flag} {spec!r}: empty LABEL before '='")
    if body.startswith("fixed:"):
        _spec_number(spec, body.split(":", 1)[1], "2A", 0.0, False, flag=flag)
    elif body == "best-fixed" or body.startswith("best-fixed:"):
        if ":" in body:
            tol = _spec_number(spec, body.split(":", 1)[1], "the success tolerance", 0.0, False, 1.0, flag)
            if tol >= 1.0:
                raise ValueError(f"{flag} {spec!r}: the success tolerance must be in [0, 1), got {tol:g}")
    elif body == "eq11" or body.startswith("eq11:"):
        if ":" in body:
            _spec_number(spec, body.split(":", 1)[1], "the safety factor", 0.0, True, flag=flag)
    elif body == "tension" or body.startswith("tension:"):
        if ":" in body:
            parts = body.split(":")
            if len(parts) != 3:
                raise ValueError(f"{flag} {spec!r}: expected tension:<gain>:<safety>")
            _spec_number(spec, parts[1], "the gain", 0.0, False, flag=flag)
            _spec_number(spec, parts[2], "the safety factor", 0.0, True, flag=flag)
    elif body == "per-state":
        pass
    elif body.endswith(".zip"):
        paths = glob.glob(body) if any(c in body for c in "*?[") else [body]
        if not paths:
            raise ValueError(f"{flag} {spec!r}: no model matches {body!r}")
        for p in paths:
            if not Path(p).is_file():
                raise ValueError(f"{flag} {spec!r}: no such file {p!r}")
    else:
        raise ValueError(f"unknown policy {spec!r}: {_SPEC_HELP}")


def parse_policy(spec: str, task: str, use_cache: bool = True, progress: bool = False) -> dict:
    """A policy spec -> {"label", "policies" (one per seed), "env_kwargs", "kind", "info"}."""
    check_policy_spec(spec)
    label, spec = _split_label(spec)
    dec = B.ObservationDecoder.for_task(task)
    info: dict = {}
    if spec.startswith("fixed:"):
        try:
            ta = float(spec.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"policy fixed:<2A> needs a number, got {spec!r}") from None
        pols, kind = [B.FixedAmplitude(ta, dec.two_amp_max)], "baseline"
        label = label or f"fixed 2A = {ta:g}"
    elif spec == "best-fixed" or spec.startswith("best-fixed:"):
        tol = 0.0
        if ":" in spec:
            try:
                tol = float(spec.split(":", 1)[1])
            except ValueError:
                raise ValueError(f"policy best-fixed:<success_tol> needs a number, got {spec!r}") from None
            if not 0.0 <= tol < 1.0:
                raise ValueError(f"best-fixed success_tol must be in [0, 1), got {tol}")
        res = B.best_fixed_amplitude(task, progress=progress, use_cache=use_cache, success_tol=tol)
        pols, kind = [B.FixedAmplitude(res.best, dec.two_amp_max)], "baseline"
        info = {"two_amp": res.best, "train_success_rate": res.best_success_rate,
                "train_mean_heat": res.best_mean_heat, "success_tol": tol, "search": res.to_dict()}
        label = label or (f"best fixed (2A = {res.best:.5f})" if tol == 0 else
                          f"cheapest fixed within {100 * tol:g} pts of max success (2A = {res.best:.5f})")
    elif spec == "eq11" or spec.startswith("eq11:"):
        if ":" in spec:
            sf = float(spec.split(":", 1)[1])
        else:
            res = B.tune_eq11(task, progress=progress, use_cache=use_cache)
            sf = res.best
            info = {"search": res.to_dict()}
        pols, kind = [B.Eq11Feedback(dec, sf)], "baseline"
        info["safety"] = sf
        label = label or f"eq. 11 feedback (safety {sf:g})"
    elif spec == "tension" or spec.startswith("tension:"):
        if ":" in spec:
            parts = spec.split(":")
            if len(parts) != 3:
                raise ValueError(f"policy tension:<gain>:<safety>, got {spec!r}")
            gain, sf = float(parts[1]), float(parts[2])
        else:
            res = B.tune_tension(task, progress=progress, use_cache=use_cache)
            gain, sf = res.extra["gain"], res.extra["safety"]
            info = {"search": res.to_dict()}
        pols, kind = [B.TensionHeuristic(dec, sf, gain)], "baseline"
        info.update(gain=gain, safety=sf)
        label = label or f"tension heuristic (gain {gain:g}, safety {sf:g})"
    elif spec == "per-state":
        pol = B.per_state_best(task, "eval", progress=progress, use_cache=use_cache)
        pols, kind = [pol], "bound"
        info = {"choice": pol.choice}
        label = label or "per-state best fixed (bound)"
    elif spec.endswith(".zip"):
        paths = sorted(glob.glob(spec)) if any(c in spec for c in "*?[") else [spec]
        if not paths:
            raise ValueError(f"no model matches {spec!r}")
        kws = [run_env_kwargs(p) for p in paths]
        if any(k != kws[0] for k in kws):
            raise ValueError(f"the models of {spec!r} were trained with different env kwargs")
        pols = [load_sb3_policy(p, task, kws[0]) for p in paths]
        kind = "learned"
        info = {"paths": paths, "env_kwargs": kws[0]}
        algo = pols[0].name.upper()
        label = label or (f"{algo} ({len(paths)} seeds)" if len(paths) > 1 else f"{algo} {paths[0]}")
        return {"label": label, "policies": pols, "env_kwargs": kws[0], "kind": kind, "info": info, "spec": spec}
    else:  # pragma: no cover - check_policy_spec refused it
        raise ValueError(f"unknown policy {spec!r}: {_SPEC_HELP}")
    return {"label": label, "policies": pols, "env_kwargs": {}, "kind": kind, "info": info, "spec": spec}


# ---------------------------------------------------------------------------------- statistics
def _boot_idx(n_states: int, n_boot: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, n_states, size=(n_boot, n_states))


def _interval(vals) -> list:
    """The percentile 95 % interval of bootstrap replicates."""
    return [float(np.percentile(vals, 2.5)), float(np.percentile(vals, 97.5))]


def _ci(stat_fn, M: np.ndarray, idx: np.ndarray) -> list:
    """Percentile 95 % CI of stat_fn(M[:, resampled states]) (M is [seeds, states])."""
    return _interval(np.array([stat_fn(M[:, i]) for i in idx]))


def _matrix(episodes: list[list[B.Episode]], name: str) -> np.ndarray:
    """[seeds, states] float array of one ``Episode`` field."""
    return np.array([[getattr(e, name) for e in eps] for eps in episodes], dtype=float)


def summarize(episodes: list[list[B.Episode]], n_boot: int = N_BOOT, seed: int = 0) -> dict:
    """Statistics of one row: ``episodes[seed][state]`` (the same states for every seed)."""
    H, S, steps = _matrix(episodes, "heat"), _matrix(episodes, "success"), _matrix(episodes, "steps")
    W, Dd = _matrix(episodes, "work"), _matrix(episodes, "dissipation")
    idx = _boot_idx(H.shape[1], n_boot, seed)
    med = lambda M: float(np.median(M))  # noqa: E731
    out = {
        "n_states": int(H.shape[1]), "n_seeds": int(H.shape[0]),
        "success_rate": float(S.mean()), "success_rate_ci": _ci(np.mean, S, idx),
        "mean_heat": float(H.mean()), "mean_heat_ci": _ci(np.mean, H, idx),
        "median_heat": med(H), "median_heat_ci": _ci(med, H, idx),
        "mean_heat_success": float(H[S > 0].mean()) if (S > 0).any() else float("nan"),
        "half_cycles": float(steps.mean()), "half_cycles_max": int(steps.max()),
        "work": float(W.mean()), "dissipation": float(Dd.mean()),
        "per_seed_mean_heat": H.mean(axis=1).tolist(), "per_seed_success_rate": S.mean(axis=1).tolist(),
    }
    return out


def paired_delta(eps: list[list[B.Episode]], ref: list[list[B.Episode]], n_boot: int = N_BOOT,
                 seed: int = 1) -> dict:
    """Relative difference of mean heat (row / ref - 1) and of success rate, with paired
    bootstrap CIs (states resampled jointly)."""
    H, R = _matrix(eps, "heat").mean(axis=0), _matrix(ref, "heat").mean(axis=0)
    S, Sr = _matrix(eps, "success").mean(axis=0), _matrix(ref, "success").mean(axis=0)
    idx = _boot_idx(H.size, n_boot, seed)
    rel = H[idx].mean(axis=1) / R[idx].mean(axis=1) - 1.0
    ds = S[idx].mean(axis=1) - Sr[idx].mean(axis=1)
    return {"rel_mean_heat": float(H.mean() / R.mean() - 1.0),
            "rel_mean_heat_ci": _interval(rel),
            "success_diff": float(S.mean() - Sr.mean()),
            "success_diff_ci": _interval(ds)}


# ---------------------------------------------------------------------------------- tables, plots
def _h(x: float) -> str:
    return f"{1e3 * x:.3f}"


def markdown_table(task: str, rows: list[dict], ref_label: str | None, n_boot: int = N_BOOT) -> str:
    head = ("| policy | success [95 % CI] | mean heat ×10⁻³ [95 % CI] | median heat ×10⁻³ [95 % CI] | "
            f"Δ mean heat vs {ref_label or 'ref'} [95 % CI] | half-cycles | work | dissipation |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        s = r["summary"]
        d = r.get("vs_ref")
        dtxt = (f"{100 * d['rel_mean_heat']:+.1f} % [{100 * d['rel_mean_heat_ci'][0]:+.1f}, "
                f"{100 * d['rel_mean_heat_ci'][1]:+.1f}]") if d else "—"
        seeds = ""
        if s["n_seeds"] > 1:
            seeds = " (seeds: " + ", ".join(_h(v) for v in s["per_seed_mean_heat"]) + ")"
        lines.append(
            f"| {r['label']} | {100 * s['success_rate']:.1f} % [{100 * s['success_rate_ci'][0]:.1f}, "
            f"{100 * s['success_rate_ci'][1]:.1f}] | {_h(s['mean_heat'])} [{_h(s['mean_heat_ci'][0])}, "
            f"{_h(s['mean_heat_ci'][1])}]{seeds} | {_h(s['median_heat'])} [{_h(s['median_heat_ci'][0])}, "
            f"{_h(s['median_heat_ci'][1])}] | {dtxt} | {s['half_cycles']:.2f} | {s['work']:.1f} | "
            f"{s['dissipation']:.1f} |")
    n = rows[0]["summary"]["n_states"] if rows else 0
    lines.append("")
    lines.append(f"Task {task!r}: {n} states of the eval bank in fixed order; heat = sum of swings |Δθ| "
                 "per episode (×10⁻³), failures counted with the heat spent until their episode ended; "
                 f"CIs: bootstrap over states ({n_boot} resamples); pooled rows average each state over seeds.")
    return "\n".join(lines)


def plot_heat(task: str, rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(rows)), 4.2))
    rng = np.random.default_rng(0)
    for i, r in enumerate(rows):
        H = np.array([[e.heat for e in eps] for eps in r["episodes"]]).ravel() * 1e3
        S = np.array([[e.success for e in eps] for eps in r["episodes"]]).ravel()
        x = i + rng.uniform(-0.25, 0.25, H.size)
        ax.scatter(x[S], H[S], s=6, alpha=0.5, color="C0", label="success" if i == 0 else None)
        ax.scatter(x[~S], H[~S], s=8, alpha=0.7, color="C3", marker="x", label="failure" if i == 0 else None)
        s = r["summary"]
        ax.errorbar(i, 1e3 * s["mean_heat"], yerr=[[1e3 * (s["mean_heat"] - s["mean_heat_ci"][0])],
                                                   [1e3 * (s["mean_heat_ci"][1] - s["mean_heat"])]],
                    fmt="D", color="k", ms=6, capsize=4, label="mean [95 % CI]" if i == 0 else None)
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([r["label"] for r in rows], rotation=20, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("heat per episode (×10⁻³, sum of swings)")
    ax.set_title(f"{task}: heat per episode on the eval bank")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_traces(task: str, rows: list[dict], index: int, path: str, target: float, delta: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i, r in enumerate(rows):
        e = r["episodes"][0][index]
        t = np.arange(1, len(e.two_amp) + 1)
        a1.step(t, np.array(e.two_amp) * 1e3, where="mid", marker="o", ms=3, color=f"C{i}", label=r["label"])
        a2.plot(np.r_[0, t], np.r_[0.0, e.x], marker="o", ms=3, color=f"C{i}", label=r["label"])
    if task == "position":
        a2.axhspan(target - delta, target + delta, color="0.85", label="window")
    else:
        a2.axhline(target, color="0.5", ls="--", label="D")
    a1.set_ylabel("2A of the half-cycle (×10⁻³)")
    a2.set_ylabel("centre-of-mass displacement x")
    a2.set_xlabel("half-cycle")
    a1.set_title(f"{task}: eval state {index}, one episode per policy")
    a1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------------- evaluate
def evaluate(task: str, specs: list[str], out: str | None = "agents/results", n_states: int | None = None,
             trace_index: int = 0, reference: str | None = "best-fixed", use_cache: bool = True,
             progress: bool = False, plots: bool = True, n_boot: int = N_BOOT) -> dict:
    """Run every policy of ``specs`` on the eval bank (first ``n_states`` entries, in order)."""
    B.check_task(task)
    if not specs:
        raise ValueError("give at least one policy")
    for spec in specs:  # every spec checked before the first one is tuned or run
        check_policy_spec(spec)
    t0 = time.perf_counter()
    rows = []
    for spec in specs:
        row = parse_policy(spec, task, use_cache, progress)
        env = B.make_env(task, **row["env_kwargs"])
        n = len(env.unwrapped.banks["eval"])
        m = n if n_states is None else int(n_states)
        if not (1 <= m <= n):
            raise ValueError(f"n_states must be in 1..{n}, got {n_states}")
        if not (0 <= trace_index < m):
            raise ValueError(f"trace_index must be in 0..{m - 1}, got {trace_index}")
        t1 = time.perf_counter()
        row["episodes"] = [B.run_bank(p, task, "eval", range(m), env=env) for p in row["policies"]]
        row["wall_s"] = time.perf_counter() - t1
        env.close()
        row["summary"] = summarize(row["episodes"], n_boot)
        rows.append(row)
    ref = next((r for r in rows if r["spec"] == reference), None) if reference else None
    for r in rows:
        if ref is not None and r is not ref:
            r["vs_ref"] = paired_delta(r["episodes"], ref["episodes"], n_boot)
    dec = B.ObservationDecoder.for_task(task)
    table = markdown_table(task, rows, ref["label"] if ref else None, n_boot)
    result = {
        "task": task, "bank": "eval", "n_states": rows[0]["summary"]["n_states"], "reference": reference,
        "wall_s": time.perf_counter() - t0, "table_markdown": table,
        "rows": [{"label": r["label"], "spec": r["spec"], "kind": r["kind"], "info": r["info"],
                  "env_kwargs": r["env_kwargs"], "summary": r["summary"], "vs_ref": r.get("vs_ref"),
                  "policies": [p.describe() for p in r["policies"]], "wall_s": r["wall_s"],
                  "episodes": [[asdict(e) for e in eps] for eps in r["episodes"]]} for r in rows],
    }
    if out:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        (o / f"{task}_eval.json").write_text(json.dumps(result, default=_json_default))
        (o / f"{task}_table.md").write_text(table + "\n")
        if plots:
            plot_heat(task, rows, str(o / f"{task}_heat.png"))
            plot_traces(task, rows, trace_index, str(o / f"{task}_traces.png"), dec.target_distance, dec.delta)
    return result


def _json_default(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


# ---------------------------------------------------------------------------------- predictability
def threshold_predictability(task: str = "unjam", bank: str = "train", folds: int = 8, seed: int = 0) -> dict:
    """How well the start observation predicts the per-state optimum (a diagnostic of the headroom
    a state-aware policy can reach without seeing the future).

    Target: each state's per-state best amplitude of the cached fixed-amplitude table of ``bank``
    (``per_state_choice``; for unjam, the smallest 2A that reaches D in one swing). Features: the
    reset observation (tensions, theta, ...). Cross-validated (``folds``) R^2 of ridge regression
    (a few penalties) and of k-nearest neighbours on standardised features; R^2 <= 0 means no
    better than predicting the mean (the best fixed choice)."""
    tab = B.fixed_amplitude_table(task, bank)
    y = np.array(B.per_state_choice(tab)["two_amp"])
    X = B.bank_start_observations(task, bank).astype(np.float64)[tab["indices"]]
    X = X[:, X.std(axis=0) > 0]
    n = len(y)
    parts = np.array_split(np.random.default_rng(seed).permutation(n), folds)

    def cv(fit_predict):
        pred = np.zeros(n)
        for f in parts:
            tr = np.setdiff1d(np.arange(n), f)
            m, s = X[tr].mean(0), X[tr].std(0) + 1e-12
            pred[f] = fit_predict((X[tr] - m) / s, y[tr], (X[f] - m) / s)
        return float(1.0 - np.mean((y - pred) ** 2) / np.var(y))

    def ridge(lam):
        def fp(Xt, yt, Xv):
            w = np.linalg.solve(Xt.T @ Xt + lam * np.eye(Xt.shape[1]), Xt.T @ (yt - yt.mean()))
            return Xv @ w + yt.mean()
        return fp

    def knn(k):
        def fp(Xt, yt, Xv):
            d = ((Xv[:, None, :] - Xt[None, :, :]) ** 2).sum(-1)
            return yt[np.argsort(d, axis=1)[:, :k]].mean(axis=1)
        return fp

    out = {"task": task, "bank": bank, "n_states": n, "target_mean": float(y.mean()), "target_std": float(y.std()),
           "ridge_r2": {str(lam): cv(ridge(lam)) for lam in (0.1, 1.0, 10.0, 100.0, 1000.0)},
           "knn_r2": {str(k): cv(knn(k)) for k in (1, 5, 20, 50)}}
    return out


# ---------------------------------------------------------------------------------- learning curves
def learning_curves(run_dirs: list[str]) -> list[dict]:
    """The EvalCallback history of training runs (``<run>/eval/heat.npz`` and ``run.json``)."""
    out = []
    for d in sorted(run_dirs):
        f = Path(d) / "eval" / "heat.npz"
        if not f.is_file():
            continue
        z = np.load(f)
        run = json.loads((Path(d) / "run.json").read_text()) if (Path(d) / "run.json").is_file() else {}
        args, kw = run.get("args", {}), run.get("env_kwargs", {})
        out.append({"run": str(d), "algo": args.get("algo", "?"), "task": args.get("task", "?"),
                    "seed": args.get("seed"), "observation": kw.get("observation", "full"),
                    # a run on another bank file (the pairs experiment's subsets): its file name
                    "bank": Path(kw["bank_file"]).stem if kw.get("bank_file") else "",
                    "wall_s": run.get("wall_s"), "timesteps": z["timesteps"].tolist(),
                    "mean_heat": z["heat"].mean(axis=1).tolist(), "success_rate": z["success"].mean(axis=1).tolist()})
    return out


def plot_learning_curves(curves: list[dict], path: str, title: str = "") -> None:
    """Eval-bank success rate and mean heat against training steps, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    groups = sorted({(c["algo"], c["task"], c.get("observation", "full"), c.get("bank", "")) for c in curves})
    for c in curves:
        obs, bank = c.get("observation", "full"), c.get("bank", "")
        col = f"C{groups.index((c['algo'], c['task'], obs, bank)) % 10}"
        lab = (f"{c['algo'].upper()} {c['task']}{' partial' if obs != 'full' else ''}{' ' + bank if bank else ''}"
               f" s{c['seed']}")
        a1.plot(c["timesteps"], 100 * np.array(c["success_rate"]), color=col, alpha=0.8, label=lab)
        a2.plot(c["timesteps"], 1e3 * np.array(c["mean_heat"]), color=col, alpha=0.8, label=lab)
    a1.set_xlabel("training steps (half-cycles)")
    a2.set_xlabel("training steps (half-cycles)")
    a1.set_ylabel("eval-bank success rate (%)")
    a2.set_ylabel("eval-bank mean heat (×10⁻³)")
    a2.set_yscale("log")
    a1.legend(fontsize=7)
    fig.suptitle(title or "EvalCallback on the eval bank (128 states, deterministic)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
