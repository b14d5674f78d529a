"""The tables of the benchmark: rows of statistics as markdown, in one format everywhere.

A row is a dict with ``label``, ``summary`` {set: ``stats.summarize``}, ``vs_ref`` {set:
``stats.paired_delta``} or None, ``gap`` {set: ``stats.gap_closed``} or None. One table per set;
the Δ column when there are several rows, the gap column when the first row has a gap.
"""

from __future__ import annotations

import numpy as np

from .protocol import SET_TITLES
from .rollout import ACTION_NOISE
from .stats import N_BOOT


def _h(x: float) -> str:
    return f"{1e3 * x:.3f}"


def _ci(x, ci, fmt, unit: str = "") -> str:
    return f"{fmt(x)}{unit} [{fmt(ci[0])}, {fmt(ci[1])}]"


def markdown_table(task: str, env_id: str, rows: list[dict], sets: dict, ref: dict, why: str,
                   n_boot: int = N_BOOT) -> str:
    """One table per set; the Δ column when there are several rows, the gap column when the
    best-fixed and oracle rows are both there."""
    has_delta, has_gap = len(rows) > 1, rows[0].get("gap") is not None
    pct = lambda v: f"{100 * v:.1f}"  # noqa: E731
    lines = []
    for b, n in sets.items():
        cols = ["success [95 % CI]", "mean heat ×10⁻³ [95 % CI]", "median heat ×10⁻³ [95 % CI]"]
        cols += [f"Δ mean heat vs {ref['label']} [95 % CI]"] * has_delta + ["half-cycles"]
        cols += ["gap closed [95 % CI]"] * has_gap + ["work", "dissipation"]
        if len(sets) > 1:
            lines += [f"**{SET_TITLES.get(b, b)}** ({n} entries of the {b!r} bank)", ""]
        lines += ["| policy | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 1)]
        for r in rows:
            s = r["summary"][b]
            seeds = f" (seeds: {', '.join(_h(v) for v in s['per_seed_mean_heat'])})" if s["n_seeds"] > 1 else ""
            cells = [_ci(s["success_rate"], s["success_rate_ci"], pct, " %"),
                     _ci(s["mean_heat"], s["mean_heat_ci"], _h) + seeds, _ci(s["median_heat"], s["median_heat_ci"], _h)]
            if has_delta:
                d = (r["vs_ref"] or {}).get(b)
                cells.append("—" if d is None else _ci(d["rel_mean_heat"], d["rel_mean_heat_ci"],
                                                        lambda v: f"{100 * v:+.1f}", " %"))
            cells.append(f"{s['half_cycles']:.2f}")
            if has_gap:
                g = r["gap"][b]
                cells.append(_ci(g["gap_closed"], g["gap_closed_ci"], lambda v: f"{100 * v:.0f}", " %")
                             if np.isfinite(g["gap_closed"]) else "—")
            cells += [f"{s['work']:.1f}", f"{s['dissipation']:.1f}"]
            lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
        lines.append("")
    desc = ", ".join(f"{SET_TITLES.get(b, b)} = {n} entries of the {b!r} bank" for b, n in sets.items())
    foot = (f"Task {task!r} ({env_id}): {desc}, in fixed order; heat = sum of swings |Δθ| per "
            "episode (×10⁻³), failures counted with the heat spent until their episode ended; CIs: bootstrap over "
            f"states ({n_boot} resamples); work and dissipation per episode.")
    if any(r["summary"][b]["n_seeds"] > 1 for r in rows for b in sets):
        foot += " Rows of several seeds average each state over their seeds first."
    R = max(r["summary"][next(iter(sets))].get("n_replicas", 1) for r in rows)
    if R > 1:
        foot += (f" Every (state, policy) at {R} replicas (one unperturbed, {R - 1} with action perturbations of "
                 f"{ACTION_NOISE:g} of the action range, far below any physical scale), each state averaged over "
                 "them before the statistics (the planner once).")
    if has_delta:
        foot += (f" Δ: relative difference of the mean heat to the reference row, {ref['label']} ({why}), "
                 "paired bootstrap.")
    if has_gap:
        foot += (" Gap closed: (H_best-fixed − H) / (H_best-fixed − H_oracle) of the mean heats (0 = best fixed, "
                 "1 = context oracle); — where the oracle spends no less than the best fixed amplitude (no gap).")
    return "\n".join(lines + [foot])


def leaderboard(env_id: str, folder=None) -> str:
    """The shipped reference rows of an id as a leaderboard (markdown): ranked by held-out
    success rate, then mean heat; what each reads, the extrapolation set beside, and the command
    that reproduces the row."""
    from .reference import read_index

    idx = read_index(env_id, folder)
    sets = idx["sets"]
    rows = sorted(idx["rows"], key=lambda r: (-r["summary"]["eval"]["success_rate"], r["summary"]["eval"]["mean_heat"]))
    pct = lambda v: f"{100 * v:.1f} %"  # noqa: E731
    cols = ["#", "policy", "reads"]
    for b in sets:
        t = SET_TITLES.get(b, b)
        cols += [f"{t}: success", f"{t}: mean heat ×10⁻³ [95 % CI]", f"{t}: gap closed [95 % CI]"]
    cols += ["seeds × replicas", "reproduce"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for k, r in enumerate(rows, 1):
        cells = [str(k), r["label"], r.get("reads", "")]
        for b in sets:
            s, g = r["summary"][b], (r.get("gap") or {}).get(b)
            cells += [pct(s["success_rate"]), _ci(s["mean_heat"], s["mean_heat_ci"], _h),
                      "—" if not g or not np.isfinite(g["gap_closed"]) else
                      _ci(g["gap_closed"], g["gap_closed_ci"], lambda v: f"{100 * v:.0f}", " %")]
        cells += [f"{r['n_seeds']} × {r['n_replicas']}", f"`{r['command']}`"]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    desc = ", ".join(f"{SET_TITLES.get(b, b)}: the first {n} entries of the {b!r} bank" for b, n in sets.items())
    return "\n".join(lines + ["", f"{env_id}: {desc}; protocol version {idx['protocol_version']}, data fingerprint "
                                  f"`{idx['fingerprint']}`. Gap closed: 0 = best fixed amplitude, 100 % = context "
                                  "oracle; — where the id has no oracle row or the oracle spends no less."])
