"""The committed tables of ``agents/results`` reproduce: a few states of every kind of committed
row, re-run by ``evaluate`` (specs rebuilt with the row's tuned numbers) and compared with the
committed episodes (``<task>_eval.json.gz`` holds every episode of every row).

Baselines, bounds and the planner must agree bit for bit (heat, half-cycles, success and the 2A
trace): their episodes are the simulator's arithmetic. A learned row's network runs in torch's
float32 kernels, whose last bit differs between CPUs (the code that made the tables, run on
another CPU, gives the current code's numbers there, not the committed ones): its episodes must
have the committed half-cycles and outcome, with heat to 1e-6 relative and the 2A trace to 1e-6
relative or 1e-8 (a few float32 steps of the action).
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

from slider_chain_agents import baselines as B  # noqa: E402
from slider_chain_agents.evaluate import evaluate, load_result  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "agents" / "results"
MODELS = ROOT / "agents" / "models"


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_AGENTS_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("SLIDER_CHAIN_AGENT_WORKERS", raising=False)


@lru_cache(maxsize=None)
def committed(task: str) -> dict:
    return load_result(RESULTS / f"{task}_eval.json.gz")


def committed_row(task: str, spec: str) -> dict:
    return next(r for r in committed(task)["rows"] if r["spec"] == spec)


def tuned(task: str, spec: str) -> dict:
    """What a committed row recorded of its policy (its first seed's factory or description)."""
    r = committed_row(task, spec)
    p = (r.get("factories") or r["policies"])[0]
    return {**r["info"], **p, **p.get("spec", {})}


def episodes(row: dict, bank: str, seed: int = 0) -> list:
    eps = row["episodes"]
    return (eps[bank] if isinstance(eps, dict) else eps)[seed]


def check(task: str, pairs: list, n_states: int, n_extrap: int | None = None) -> None:
    """``pairs``: (new spec, committed row spec, committed seed, exact)."""
    res = evaluate(task, [p[0] for p in pairs], out=None, n_states=n_states, n_extrap=n_extrap, plots=False,
                   n_boot=100, use_cache=False)
    for (spec, old, seed, exact), row in zip(pairs, res["rows"]):
        for bank, per_seed in row["episodes"].items():
            want = episodes(committed_row(task, old), bank, seed)
            for got, ref in zip(per_seed[0], want):
                where = f"{task} {old} seed {seed}, {bank} entry {ref['index']}"
                assert got["index"] == ref["index"] and got["steps"] == ref["steps"], where
                assert got["success"] == ref["success"], where
                if exact:
                    assert got["heat"] == ref["heat"] and got["two_amp"] == ref["two_amp"], where
                else:
                    assert got["heat"] == pytest.approx(ref["heat"], rel=1e-6), where
                    assert got["two_amp"] == pytest.approx(ref["two_amp"], rel=1e-6, abs=1e-8), where


def model(name: str) -> str:
    return f"{name}={MODELS / name / 'model.zip'}"


def test_v0_unjam_rows():
    t = "unjam"
    check(t, [(f"fixed:{tuned(t, 'best-fixed')['two_amp']}", "best-fixed", 0, True),
              (f"eq11:{tuned(t, 'eq11')['safety']}", "eq11", 0, True),
              (f"tension:{tuned(t, 'tension')['gain']}:{tuned(t, 'tension')['safety']}", "tension", 0, True),
              (model("ppo_unjam_s1"), "agents/models/ppo_unjam_s*/model.zip", 0, False),
              (model("sac_unjam_s2"), "agents/models/sac_unjam_s*/model.zip", 1, False)], n_states=6)
    # the tension heuristic's reference dead swing is recomputed from the train bank: the committed one
    assert B.reference_dead_swing(B.ObservationDecoder.for_task(t)) == tuned(t, "tension")["dead_ref"]
    # the per-state bound: each state's committed amplitude replays its committed episode
    choice = committed_row(t, "per-state")["info"]["choice"]["two_amp"][:6]
    got = B.state_results("episode", t, [("eval", i, {"policy": "fixed", "two_amp": a}, {}) for i, a in enumerate(choice)])
    ref = episodes(committed_row(t, "per-state"), "eval")[:6]
    assert [(e["heat"], e["steps"], e["two_amp"]) for e in got] == [(e["heat"], e["steps"], e["two_amp"]) for e in ref]


def test_v0_position_rows():
    t = "position"
    check(t, [(f"fixed:{tuned(t, 'best-fixed')['two_amp']}", "best-fixed", 0, True),
              (f"fixed:{tuned(t, 'best-fixed:0.15')['two_amp']}", "best-fixed:0.15", 0, True),
              (f"eq11:{tuned(t, 'eq11')['safety']}", "eq11", 0, True),
              (f"tension:{tuned(t, 'tension')['gain']}:{tuned(t, 'tension')['safety']}", "tension", 0, True),
              (model("sac_position_s1"), "agents/models/sac_position_s*/model.zip", 0, False)], n_states=4)


def _random_rows(t: str) -> list:
    probe, theta = tuned(t, "probe"), tuned(t, "start-theta")
    assert B.train_C(t) == probe["C"] == theta["C"]  # the rules' C, recomputed from the train bank
    return [(f"fixed:{tuned(t, 'best-fixed')['two_amp']}", "best-fixed", 0, True),
            (f"oracle:{tuned(t, 'oracle')['c']}", "oracle", 0, True),
            (f"eq11-true:{tuned(t, 'eq11-true')['safety']}", "eq11-true", 0, True),
            (f"probe:{probe['first_swing']}:{probe['safety']}", "probe", 0, True),
            (f"start-theta:{theta['k']}:{theta['safety']}", "start-theta", 0, True)]


def test_random_unjam_rows():
    t = "random_unjam"
    check(t, _random_rows(t) + [(model("random_unjam_ppo_lstm_partial_s1"),
                                 "agents/models/random_unjam_ppo_lstm_partial_s*/model.zip", 0, False)],
          n_states=4, n_extrap=4)
    check(t, [("per-state", "per-state", 0, True), ("planner", "planner", 0, True)], n_states=2, n_extrap=1)


def test_random_position_rows():
    t = "random_position"
    check(t, _random_rows(t) + [(f"fixed:{tuned(t, 'best-fixed:0.15')['two_amp']}", "best-fixed:0.15", 0, True)],
          n_states=4, n_extrap=3)
    check(t, [("per-state", "per-state", 0, True), ("planner", "planner", 0, True)], n_states=1, n_extrap=2)


def test_random_unjam_v1_rows():
    """The v1 table's unperturbed episodes (replica 0): the rules, a learned seed of each SB3 row,
    the identifying planner, the bound and the ceiling (the supervised and model-based rows read
    pickled regressors of the agents' cache; the probe-and-read row: ``test_reader.py``)."""
    t = "random_unjam_v1"
    ld = tuned(t, "ladder")
    check(t, [(f"fixed:{tuned(t, 'best-fixed')['two_amp']}", "best-fixed", 0, True),
              (f"oracle:{tuned(t, 'oracle')['c']}", "oracle", 0, True),
              (f"eq11:{tuned(t, 'eq11')['safety']}", "eq11", 0, True),
              (f"ladder:{ld['first']}:{ld['growth']}", "ladder", 0, True),
              (model("random_unjam_v1_sac_full_s1"), "agents/models/random_unjam_v1_sac_full_s*/model.zip", 0, False),
              (model("random_unjam_v1_sac_partial_s2"), "agents/models/random_unjam_v1_sac_partial_s*/model.zip", 1,
               False),
              (model("random_unjam_v1_ppo_partial_s3"), "agents/models/random_unjam_v1_ppo_partial_s*/model.zip", 2,
               False),
              (model("random_unjam_v1_sac_probe_s2"), "agents/models/random_unjam_v1_sac_probe_s*/model.zip", 1, False),
              ("identify", "identify", 0, False)],
          n_states=3, n_extrap=2)
    check(t, [("per-state", "per-state", 0, True), ("planner", "planner", 0, True)], n_states=1, n_extrap=1)


def test_random_position_v1_rows():
    """The v1 position table's unperturbed episodes (replica 0): the rules, a learned seed of each
    learned row, the identifying planner, the bound and the ceiling."""
    t = "random_position_v1"
    pr = tuned(t, "probe")
    assert B.train_C(t) == pr["C"]
    check(t, [(f"fixed:{tuned(t, 'best-fixed')['two_amp']}", "best-fixed", 0, True),
              (f"oracle:{tuned(t, 'oracle')['c']}", "oracle", 0, True),
              (f"eq11:{tuned(t, 'eq11')['safety']}", "eq11", 0, True),
              (f"probe:{pr['first_swing']}:{pr['safety']}:{pr['growth']}", "probe", 0, True),
              (model("random_position_v1_sac_full_s1"), "agents/models/random_position_v1_sac_full_s*/model.zip", 0, False),
              (model("random_position_v1_imitate_probe_s2"),
               "agents/models/random_position_v1_imitate_probe_s*/model.zip", 1, False),
              (model("random_position_v1_sac_probe_s3"), "agents/models/random_position_v1_sac_probe_s*/model.zip", 2,
               False),
              # the identifying planner's fit runs in LAPACK (scipy), whose last bits are the CPU's
              ("identify", "identify", 0, False)],
          n_states=2, n_extrap=1)
    check(t, [("per-state", "per-state", 0, True), ("planner", "planner", 0, True)], n_states=1, n_extrap=1)


@pytest.mark.parametrize("task", ["random_unjam_v1", "random_position_v1"])
def test_committed_statistics_follow_from_the_committed_episodes(task):
    """Every row's statistics recomputed from its committed episodes and replicas (saved with their
    scalars only) are the committed ones."""
    from slider_chain_agents.evaluate import N_BOOT, summarize

    res = committed(task)
    for r in res["rows"]:
        for b in res["sets"]:
            got = summarize(r["episodes"][b], N_BOOT, replicas=r["replicas"][b])
            # as JSON text: exact floats, and a NaN (no success) equals a NaN
            assert json.dumps(got, sort_keys=True) == json.dumps(r["summary"][b], sort_keys=True), (r["label"], b)
