"""Statistics of the benchmark: per-state outcomes -> success, heat, gap closed, with CIs.

A row's outcomes on one evaluation set are arrays ``[seeds, replicas, states]`` per field
(``FIELDS``): replica 0 is the unperturbed episode, replicas 1.. the perturbed ones. Every
statistic first averages each (seed, state) over its replicas,

    M[s, i] = (X[s, 0, i] + sum_{r >= 1} X[s, r, i]) / R,

(bootstrap and paired statistics then average each state over its seeds), and resamples the
states: ``N_BOOT`` bootstrap draws of the state indices, ``default_rng(seed)``, percentile 95 %
intervals. The seeds of the draws are fixed (0: a row's own intervals, 1: the paired difference
with the reference row, 2: the gap closed), so the same outcomes give the same intervals.

Aggregates over seeds (runs) as rliable defines them: the interquartile mean (25 % trimmed
mean, ``scipy.stats.trim_mean``) and the probability of improvement P(X > Y) (Mann-Whitney U
/ (n_x n_y), 0.5 for equal samples). rliable itself is not a dependency: it pins
``arch < 8`` and brings seaborn and pandas into an install that is numpy, numba, scipy and
gymnasium; its two formulas are short and tested here against their definitions.
"""

from __future__ import annotations

import numpy as np

#: Per-state scalars of an episode, with their dtypes in the stored arrays.
FIELDS = {"success": np.bool_, "heat": np.float64, "steps": np.int32, "work": np.float64,
          "dissipation": np.float64, "displacement": np.float64, "truncated": np.bool_}
#: Bootstrap resamples of the states.
N_BOOT = 10_000


def state_matrix(X: np.ndarray) -> np.ndarray:
    """[seeds, states] of a field's array [seeds, replicas, states]: each state averaged over its
    replicas (the same operations as the tables always used: unperturbed + sum of the others)."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 3:
        raise ValueError(f"outcomes must have shape [seeds, replicas, states], got {X.shape}")
    first = np.ascontiguousarray(X[:, 0])  # contiguous: numpy's reductions then sum in the same order
    return (first + np.ascontiguousarray(X[:, 1:]).sum(axis=1)) / X.shape[1] if X.shape[1] > 1 else first


def boot_idx(n_states: int, n_boot: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, n_states, size=(n_boot, n_states))


def interval(vals) -> list:
    return [float(np.percentile(vals, 2.5)), float(np.percentile(vals, 97.5))]


def summarize(out: dict, n_boot: int = N_BOOT, seed: int = 0, per_replica: bool | None = None) -> dict:
    """A row's statistics on one set from its outcomes ``{field: [seeds, replicas, states]}``.
    ``per_replica`` (default: when there are replicas) adds each replica's mean heat."""
    H, S, steps = (state_matrix(out[k]) for k in ("heat", "success", "steps"))
    n_rep = int(np.shape(out["heat"])[1])
    idx = boot_idx(H.shape[1], n_boot, seed)
    ci = lambda f, M: interval(np.array([f(M[:, i]) for i in idx]))  # noqa: E731
    med = lambda M: float(np.median(M))  # noqa: E731
    res = {"n_states": int(H.shape[1]), "n_seeds": int(H.shape[0]), "n_replicas": n_rep,
           "success_rate": float(S.mean()), "success_rate_ci": ci(np.mean, S),
           "mean_heat": float(H.mean()), "mean_heat_ci": ci(np.mean, H),
           "median_heat": med(H), "median_heat_ci": ci(med, H),
           "mean_heat_success": float(H[S > 0].mean()) if (S > 0).any() else float("nan"),
           "half_cycles": float(steps.mean()), "half_cycles_max": int(np.asarray(out["steps"])[:, 0].max()),
           "work": float(state_matrix(out["work"]).mean()),
           "dissipation": float(state_matrix(out["dissipation"]).mean()),
           "per_seed_mean_heat": H.mean(axis=1).tolist(), "per_seed_success_rate": S.mean(axis=1).tolist()}
    if per_replica if per_replica is not None else n_rep > 1:
        h = np.asarray(out["heat"], dtype=float)
        res["per_replica_mean_heat"] = [float(np.ascontiguousarray(h[:, r]).mean()) for r in range(n_rep)]
    return res


def paired_delta(out: dict, ref: dict, n_boot: int = N_BOOT, seed: int = 1) -> dict:
    """Relative difference of mean heat (row / ref - 1) and difference of success rate, with
    paired bootstrap CIs (the states resampled jointly)."""
    H, R = state_matrix(out["heat"]).mean(axis=0), state_matrix(ref["heat"]).mean(axis=0)
    S, Sr = state_matrix(out["success"]).mean(axis=0), state_matrix(ref["success"]).mean(axis=0)
    _same_states(H, R)
    idx = boot_idx(H.size, n_boot, seed)
    return {"rel_mean_heat": float(H.mean() / R.mean() - 1.0),
            "rel_mean_heat_ci": interval(H[idx].mean(axis=1) / R[idx].mean(axis=1) - 1.0),
            "success_diff": float(S.mean() - Sr.mean()),
            "success_diff_ci": interval(S[idx].mean(axis=1) - Sr[idx].mean(axis=1))}


def gap_closed(out: dict, best: dict, oracle: dict, n_boot: int = N_BOOT, seed: int = 2) -> dict:
    """The normalised score (H_bf - H) / (H_bf - H_oracle) of mean heats (0 = the best fixed
    amplitude, 1 = the context oracle) with a paired bootstrap CI; NaN when H_bf <= H_oracle."""
    H, Hb, Ho = (state_matrix(x["heat"]).mean(axis=0) for x in (out, best, oracle))
    _same_states(H, Hb)
    _same_states(H, Ho)
    gap = Hb.mean() - Ho.mean()
    if not gap > 0:
        return {"gap_closed": float("nan"), "gap_closed_ci": [float("nan")] * 2, "gap": float(gap)}
    idx = boot_idx(H.size, n_boot, seed)
    with np.errstate(divide="ignore", invalid="ignore"):
        reps = (Hb[idx].mean(axis=1) - H[idx].mean(axis=1)) / (Hb[idx].mean(axis=1) - Ho[idx].mean(axis=1))
    reps = reps[np.isfinite(reps)]
    return {"gap_closed": float((Hb.mean() - H.mean()) / gap),
            "gap_closed_ci": interval(reps) if reps.size else [float("nan")] * 2, "gap": float(gap)}


def _same_states(a: np.ndarray, b: np.ndarray) -> None:
    if a.shape != b.shape:
        raise ValueError(f"paired statistics need the same states: {a.size} against {b.size}")


# ---------------------------------------------------------------------------------- over seeds
def iqm(scores) -> float:
    """Interquartile mean of per-run scores (rliable's ``aggregate_iqm``: 25 % trimmed mean)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(scores, dtype=float), proportiontocut=0.25, axis=None))


def probability_of_improvement(x, y) -> float:
    """P(X > Y) of two samples of per-run scores (rliable's ``probability_of_improvement`` for
    one task): the Mann-Whitney U statistic / (n_x n_y), ties counted half; 0.5 if equal."""
    from scipy.stats import mannwhitneyu

    x, y = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    if x.size == 0 or y.size == 0:
        raise ValueError("probability_of_improvement needs at least one run on each side")
    if np.array_equal(x, y):
        return 0.5
    return float(mannwhitneyu(x, y, alternative="greater").statistic / (x.size * y.size))


def iqm_ci(scores, n_boot: int = 2000, seed: int = 3) -> list:
    """95 % bootstrap interval of the IQM over runs (runs resampled; a single run: its value)."""
    s = np.asarray(scores, dtype=float).ravel()
    if s.size < 2:
        return [float(s[0])] * 2 if s.size else [float("nan")] * 2
    idx = np.random.default_rng(seed).integers(0, s.size, size=(n_boot, s.size))
    return interval([iqm(s[i]) for i in idx])
