"""What an agent chose to probe: whether, when and how much, read from its episodes.

    python -m slider_chain_agents.probe_sizes --task random_unjam_v1 \\
        --policy "SAC, the probe as an action=agents/models/random_unjam_v1_sac_free_probe_s*/model.zip" \\
        --out agents/results --force

A half-cycle is a **probe** when it slides nothing: below every slider's threshold the chain's
position x does not change (a swing that slides any slider moves x), so the half-cycle costs its
heat 2A and only tells the agent the response of the springs (their tensions shift by -l0 dtheta).
For every episode of a policy (held-out entries 0..n-1 of the eval bank, replica 0, one episode
per entry and seed) the report counts the probes before the chain first moves (0: no probe, the
first swing slides), their 2A, and the 2A of the first swing that slides (also in units of the
context's critical amplitude 2A_c, the scale of the thresholds); an agent whose probe is forced shows
exactly one probe of its forced size, an agent that learned to probe shows what it learned.
Written as ``probe_sizes_<task>.json`` and ``.md`` (``--force`` to replace them).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

#: Quantiles of the reported distributions.
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def episode_probes(two_amp, x, x0: float) -> dict:
    """{"probes": the half-cycles before the chain first moves, "probe_two_amps": their 2A,
    "first_move": the 2A of the first half-cycle that moves it (None: none did)} of one
    episode's traces (``two_amp``, ``x`` per half-cycle; ``x0`` the position at reset)."""
    prev, probes = float(x0), []
    for a, xi in zip(two_amp, x):
        if float(xi) != prev:
            return {"probes": len(probes), "probe_two_amps": probes, "first_move": float(a)}
        probes.append(float(a))
        prev = float(xi)
    return {"probes": len(probes), "probe_two_amps": probes, "first_move": None}


def _quantiles(v) -> list | None:
    return [float(q) for q in np.quantile(np.asarray(v, dtype=np.float64), QUANTILES)] if len(v) else None


def summarize(episodes: list[dict]) -> dict:
    """The report of one policy's ``episode_probes`` records (module docstring)."""
    n = len(episodes)
    k = np.array([e["probes"] for e in episodes])
    sizes = [a for e in episodes for a in e["probe_two_amps"]]
    first = [e["first_probe"] for e in episodes if e["probes"]]
    moves = [e["first_move"] for e in episodes if e["first_move"] is not None]
    ratio = [e["first_move"] / e["scale"] for e in episodes if e["first_move"] is not None and e.get("scale")]
    firsts = [e["first"] for e in episodes if e.get("first") is not None]
    first_ratio = [e["first"] / e["scale"] for e in episodes if e.get("first") is not None and e.get("scale")]
    return {"episodes": n, "first_two_amp_quantiles": _quantiles(firsts),
            "first_over_critical_quantiles": _quantiles(first_ratio), "share_probing": float((k > 0).mean()) if n else 0.0,
            "probes_per_episode": float(k.mean()) if n else 0.0,
            "probes_histogram": {str(j): int((k == j).sum()) for j in range(int(k.max()) + 1)} if n else {},
            "probe_two_amp_quantiles": _quantiles(sizes), "first_probe_two_amp_quantiles": _quantiles(first),
            "first_move_two_amp_quantiles": _quantiles(moves),
            "first_move_over_critical_quantiles": _quantiles(ratio), "quantiles": list(QUANTILES)}


def probe_report(task: str, specs: list[str], n_states: int = 384, bank: str = "eval") -> dict:
    """{label: ``summarize`` of every seed's episodes} of the policies of ``specs`` (``evaluate``'s
    grammar) on entries 0..n_states-1 of ``bank``."""
    from . import make_env
    from .evaluate import parse_policy
    from .registry import make_policy
    from .rollouts import run_bank

    out = {}
    for spec in specs:
        p = parse_policy(spec, task)
        eps = []
        for pol_spec in p["policies"]:
            env = make_env(task, **p["env_kwargs"])
            try:
                pol = make_policy(pol_spec, env, task)
                infos = [env.reset(options={"bank": bank, "index": i})[1] for i in range(n_states)]
                for ep in run_bank(pol, task, bank, range(n_states), env_kwargs=p["env_kwargs"], env=env):
                    info = infos[ep.index]
                    r = episode_probes(ep.two_amp, ep.x, float(info["displacement"]))
                    r["first_probe"] = r["probe_two_amps"][0] if r["probes"] else None
                    r["first"] = float(ep.two_amp[0]) if ep.two_amp else None
                    r["scale"] = float(info["context"]["two_amp_critical"])
                    eps.append(r)
            finally:
                env.close()
        out[p["label"]] = summarize(eps) | {"seeds": len(p["policies"])}
    return out


def markdown(task: str, report: dict) -> str:
    def q(v):
        return "-" if v is None else f"{v[2] * 1e3:.3g} [{v[0] * 1e3:.3g}, {v[4] * 1e3:.3g}]"

    def r_(v):
        return "-" if v is None else f"{v[2]:.3g} [{v[0]:.3g}, {v[4]:.3g}]"

    head = ("| agent | episodes | first half-cycle 2A, 1e-3 | first / 2A_c | probing (slides nothing) | "
            "probes / episode | probe 2A, 1e-3 | first moving swing 2A, 1e-3 | first moving swing / 2A_c |")
    lines = [f"# What each agent probed: {task}", "", head, "|---|---|---|---|---|---|---|---|---|"]
    for label, r in report.items():
        lines.append(f"| {label} | {r['episodes']} | {q(r['first_two_amp_quantiles'])} "
                     f"| {r_(r['first_over_critical_quantiles'])} | {100 * r['share_probing']:.1f} % | {r['probes_per_episode']:.2f} "
                     f"| {q(r['probe_two_amp_quantiles'])} | {q(r['first_move_two_amp_quantiles'])} "
                     f"| {r_(r['first_move_over_critical_quantiles'])} |")
    lines += ["", ("Median [5 %, 95 %] over the episodes of every seed on the held-out entries, replica 0. A probe: "
                   "a half-cycle before the chain first moves (it slides nothing); 2A_c: the context's critical "
                   "amplitude (the scale of the thresholds).")]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m slider_chain_agents.probe_sizes", description=__doc__.split("\n")[0])
    ap.add_argument("--task", required=True)
    ap.add_argument("--policy", action="append", required=True, help="a policy spec (evaluate's grammar), repeatable")
    ap.add_argument("--n-states", type=int, default=384, help="held-out entries 0..n-1 of the eval bank")
    ap.add_argument("--out", required=True, help="directory of probe_sizes_<task>.json and .md")
    ap.add_argument("--force", action="store_true", help="replace existing report files")
    a = ap.parse_args(argv)
    from .outputs import write_file

    o = Path(a.out)
    files = [o / f"probe_sizes_{a.task}.json", o / f"probe_sizes_{a.task}.md"]
    old = [str(f) for f in files if f.exists()]
    if old and not a.force:
        print(f"refused: {', '.join(old)} exist (--force to replace them)", file=sys.stderr)
        return 2
    if not 1 <= a.n_states <= 384:
        print(f"--n-states must be in 1..384 (the held-out entries), got {a.n_states}", file=sys.stderr)
        return 2
    try:
        rep = probe_report(a.task, a.policy, a.n_states)
    except ValueError as e:
        print(f"probe_sizes: {e}", file=sys.stderr)
        return 2
    o.mkdir(parents=True, exist_ok=True)
    write_file(files[0], json.dumps({"task": a.task, "n_states": a.n_states, "report": rep}, indent=1))
    write_file(files[1], markdown(a.task, rep))
    print(markdown(a.task, rep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
