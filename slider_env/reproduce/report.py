"""REPRODUCTION.md: the paper's numbers (MODEL.md) beside ours, figure by figure."""

from __future__ import annotations

import datetime
import platform
from dataclasses import dataclass
from pathlib import Path

from ..version import __version__


@dataclass(frozen=True)
class StoreBefore:
    """What the store held of the planned runs when the invocation started: runs complete,
    runs begun (some half-cycles committed, continued from their last commit), runs absent."""

    complete: int
    partial: int
    new: int


def describe_invocation(simulated: bool, before: StoreBefore | None) -> str:
    """What this invocation did, for the report's header: "resumed" only when the store held
    part of the runs; ``before`` None when the store could not be read before the simulation."""
    if not simulated:
        return "only drew the figures from the store (--draw-only: drawing only, nothing simulated)"
    if before is None:
        return "simulated the runs the store did not hold complete and drew the figures"
    n = before.complete + before.partial + before.new
    if before.complete == n:
        return f"simulated nothing (all {n} runs were complete in the store) and drew the figures from the store"
    if before.complete == 0 and before.partial == 0:
        return f"simulated all {n} runs (the store held none of them) and drew the figures"
    return (f"resumed the simulation from the store ({before.complete} of {n} runs complete before, "
            f"{before.partial} continued from their last commit, {before.new} simulated from the start) "
            "and drew the figures")


def write_report(out_dir, results, mode: str, wall_s: float, command: str, n_runs: int,
                 n_half_cycles: int, pending=(), simulated: bool = True,
                 before: StoreBefore | None = None) -> Path:
    """Write REPRODUCTION.md: a header, one table row per compared quantity, the figures.

    ``pending`` lists figures (``run.Pending``) not drawn because their runs are incomplete;
    ``simulated`` says whether this invocation ran the simulations (else it only drew);
    ``before``: what the store held when it started (``describe_invocation``).
    """
    out = Path(out_dir) / "REPRODUCTION.md"
    what = describe_invocation(simulated, before)
    lines = [
        "# Reproduction of Eur. Phys. J. E 37:112 (2014), figures 2-11",
        "",
        f"- command: `{command}`",
        f"- mode: **{mode}** ({'the paper' + chr(39) + 's run lengths' if mode == 'full' else 'reduced run lengths'}), "
        f"{n_runs} runs, {n_half_cycles:,} half-cycles planned in total",
        f"- this invocation {what}: {wall_s / 60:.1f} min of wall time on {platform.machine()} ({_cpus()} cores), "
        f"slider-chain {__version__}, {datetime.date.today().isoformat()}",
        "- solver: exact (event-driven, no time step) unless a row names the Verlet time step",
        "- parameters unless stated: N = 30, l0 = 1000, tan(alpha) = 0.25, mu_d = 0.5, mu_s = 0.6;"
        " 2A* = 7.276e-3",
        "- run lengths are in half-cycles (hc) after the warm-up; seeds are per group of figures"
        " (see `slider_env/reproduce/plan.py`); confidence intervals are 95 %",
        "",
    ]
    if pending:
        lines += ["## Figures not drawn yet", "",
                  "Some of their runs are not complete in the store; the same command without "
                  "`--draw-only` continues them where they stopped.", "",
                  "| fig. | runs complete | half-cycles done |", "|---|---|---|"]
        lines += [f"| {p.number} | {p.runs_complete} of {p.runs} | {p.half_cycles_done:,} of "
                  f"{p.half_cycles:,} ({100 * p.half_cycles_done / max(p.half_cycles, 1):.0f} %) |"
                  for p in pending]
        lines += ["", "## Results", ""]
    lines += ["| fig. | quantity | paper | ours | run | verdict |", "|---|---|---|---|---|---|"]
    for res in results:
        for r in res.rows:
            lines.append(f"| {res.number} | {_md(r.quantity)} | {_md(r.paper)} | {_md(r.ours)} | "
                         f"{_md(r.run)} | {_md(r.verdict)} |")
    lines += ["", "## Figures", ""]
    for res in results:
        lines += [f"### Fig. {res.number}: {res.title}", "", f"![fig. {res.number}]({res.png})", ""]
    out.write_text("\n".join(lines) + "\n")
    return out


def _md(s) -> str:
    return str(s).replace("|", "/").replace("\n", " ")


def _cpus() -> int:
    import os

    return os.cpu_count() or 1
