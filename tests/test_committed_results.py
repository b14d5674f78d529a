"""The committed tables of ``agents/results`` reproduce: a few states of every kind of committed
row, re-run by ``evaluate`` (specs rebuilt with the row's tuned numbers) and compared with the
committed per-state outcomes (``<task>_eval.json`` names each row's file in the package's
reference folder, ``slider_env/benchmark/reference/<env id>/``).

Baselines, bounds and the planner must agree bit for bit (heat, half-cycles, success, the final
displacement, work and dissipation): their episodes are the simulator's arithmetic. A learned
row's network runs in torch's float32 kernels, whose last bit differs between CPUs (the code
that made the tables, run on another CPU, gives the current code's numbers there, not the
committed ones): its episodes must have the committed half-cycles and outcome, with heat and
displacement to 1e-6 relative.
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
    return load_result(RESULTS / f"{task}_eval.json")


def committed_row(task: str, spec: str) -> dict:
    return next(r for r in committed(task)["rows"] if r["spec"] == spec)


def tuned(task: str, spec: str) -> dict:
    """What a committed row recorded of its policy (its first seed's factory or description)."""
    r = committed_row(task, spec)
    p = (r.get("factories") or r["policies"])[0]
    return {**r["info"], **p, **p.get("spec", {})}


def unperturbed(row: dict, bank: str, seed: int = 0) -> dict:
    """{field: [states]} of a row's unperturbed episodes (replica 0) of one seed."""
    return {k: a[seed, 0] for k, a in row["outcomes"][bank].items()}


def check(task: str, pairs: list, n_states: int, n_extrap: int | None = None) -> None:
    """``pairs``: (new spec, committed row spec, committed seed, exact)."""
    res = evaluate(task, [p[0] for p in pairs], out=None, n_states=n_states, n_extrap=n_extrap, plots=False,
                   n_boot=100, use_cache=False)
    for (spec, old, seed, exact), row in zip(pairs, res["rows"]):
        for bank in row["outcomes"]:
            got, want = unperturbed(row, bank), unperturbed(committed_row(task, old), bank, seed)
            for i in range(len(got["heat"])):
                where = f"{task} {old} seed {seed}, {bank} entry {i}"
                assert got["steps"][i] == want["steps"][i] and got["success"][i] == want["success"][i], where
                if exact:
                    assert all(got[k][i] == want[k][i] for k in ("heat", "displacement", "work", "dissipation",
                                                                 "truncated")), where
                else:
                    assert got["heat"][i] == pytest.approx(want["heat"][i], rel=1e-6), where
                    assert got["displacement"][i] == pytest.approx(want["displacement"][i], rel=1e-6, abs=1e-9), where


def assert_replays(task: str, row: dict, spec: dict, n: int) -> None:
    """The policy of ``spec`` (a committed model's) replays the first ``n`` unperturbed episodes of
    every set of the committed ``row`` bit for bit: heat, half-cycles, success, displacement."""
    from slider_chain_agents import make_env

    env = make_env(task)
    pol = B.make_policy(spec, env, task)
    for bank, out in row["outcomes"].items():
        for i in range(n):
            got = B.rollout(pol, env, bank, i)
            assert (got.heat, got.steps, got.success, got.displacement) == (
                out["heat"][0, 0, i], out["steps"][0, 0, i], out["success"][0, 0, i], out["displacement"][0, 0, i]), \
                (bank, i)
    env.close()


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
    ref = unperturbed(committed_row(t, "per-state"), "eval")
    assert [(e["heat"], e["steps"]) for e in got] == list(zip(ref["heat"][:6], ref["steps"][:6]))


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
    regressors fitted into the agents' cache; the probe-and-read row: ``test_reader.py``)."""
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
              (model("random_unjam_v1_sac_free_probe_s3"), "agents/models/random_unjam_v1_sac_free_probe_s*/model.zip",
               2, False),
              (model("random_unjam_v1_sac_released_s1"), "agents/models/random_unjam_v1_sac_released_s*/model.zip",
               0, False),
              ("identify", "identify", 0, False), ("identify-rest", "identify-rest", 0, False)],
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
              (model("random_position_v1_sac_free_probe_s1"),
               "agents/models/random_position_v1_sac_free_probe_s*/model.zip", 0, False),
              (model("random_position_v1_sac_released_s2"),
               "agents/models/random_position_v1_sac_released_s*/model.zip", 1, False),
              # the identifying planner's fit runs in LAPACK (scipy), whose last bits are the CPU's
              ("identify", "identify", 0, False), ("identify-rest", "identify-rest", 0, False)],
          n_states=2, n_extrap=1)
    check(t, [("per-state", "per-state", 0, True), ("planner", "planner", 0, True)], n_states=1, n_extrap=1)


TABLES = ["unjam", "position", "random_unjam", "random_position", "random_unjam_v1", "random_position_v1"]


def _check_statistics(task: str, rows) -> None:
    """The statistics of the committed rows ``rows`` (indices) of ``task`` recomputed from their
    committed per-state outcomes are the committed ones (the v0 files were made before the
    replicas: their summaries lack the replica keys), and the committed markdown table is the one
    all the rows give."""
    from slider_env.benchmark.report import markdown_table
    from slider_env.benchmark.stats import N_BOOT, summarize

    res = committed(task)
    for i in rows:
        r = res["rows"][i]
        for b in res["sets"]:
            got = summarize(r["outcomes"][b], N_BOOT, per_replica="replicas" in res and "n_replicas" in r["summary"][b])
            want = r["summary"][b]
            # as JSON text: exact floats, and a NaN (no success) equals a NaN
            assert json.dumps({k: got[k] for k in want}, sort_keys=True) == json.dumps(want, sort_keys=True), \
                (r["label"], b)
    if "reference_label" in res:  # the tables written since the Δ column names its reference
        ref = next(r for r in res["rows"] if r["spec"] == res["reference"])
        why = ("the best fixed amplitude, by default" if res["reference"] == "best-fixed" else "--reference")
        table = markdown_table(task, res["env_id"], res["rows"], res["sets"], ref, why, N_BOOT)
        assert table == res["table_markdown"] == (RESULTS / f"{task}_table.md").read_text().rstrip("\n")


@pytest.mark.parametrize("task", TABLES)
def test_committed_statistics_follow_from_the_committed_outcomes(task):
    """The table and every fourth of its rows (from the first) and the last,
    recomputed from the committed outcomes (``_check_statistics``); every row: the slow test below
    (each row's 10^4-resample bootstraps take ~1 s: the six whole tables ~100 s)."""
    n = len(committed(task)["rows"])
    _check_statistics(task, sorted({*range(0, n, 4), n - 1}))


@pytest.mark.slow
@pytest.mark.parametrize("task", TABLES)
def test_every_committed_row_statistics_follow_from_its_outcomes(task):
    """Every row of every committed table recomputed from its outcomes (``_check_statistics``)."""
    _check_statistics(task, range(len(committed(task)["rows"])))


#: The committed modules of the fitted array agents (adaptive, lander), by spec.
ADAPTIVE_MODELS = {"adapt": "random_unjam_v1_adapt", "adapt-linear": "random_unjam_v1_adapt_linear",
                   "land": "random_position_v1_land"}


@pytest.mark.slow
@pytest.mark.parametrize("task", ["random_unjam_v1", "random_position_v1"])
def test_whole_v1_rows_replay_through_score(task):
    """Every committed episode (every set, seed and replica) of the v1 rows whose policy is a
    rule of the observation, a committed SB3 model or a committed module of arrays, replayed through the benchmark's
    ``score`` (one chain at a time, as the tables): the rules bit for bit, the networks with the
    committed half-cycles and outcomes and heat to 1e-6 (their float32 kernels' last bits are
    the CPU's)."""
    import numpy as np

    from slider_env.benchmark import score

    from slider_chain_agents import make_env, task_spec

    res = committed(task)
    env_id, R = task_spec(task).env_id, res["replicas"]
    for r in res["rows"]:
        if r["spec"] in ("per-state", "planner", "identify", "identify-rest", "supervised", "model", "probe-read"):
            continue  # bound to the env, to LAPACK or to the agents' cache of fitted regressors: the tests above
        pols = []
        for p in r["policies"]:
            spec = {k: v for k, v in p.items() if k not in ("replica", "noise")}
            if r["spec"] in ADAPTIVE_MODELS:  # the committed module, not the fit's cache that the row names
                path = MODELS / ADAPTIVE_MODELS[r["spec"]] / "module.npz"
                assert B.file_digest(path) == spec["digest"], r["label"]
                spec["path"] = str(path)
            env = make_env(task, **(r["env_kwargs"] or {}))
            pols.append(B.make_policy(spec, env, task))
        exact = r["kind"] != "learned"
        for s, pol in enumerate(pols):
            got = score(pol, env_id, replicas=R, batch=1, env_kwargs=r["env_kwargs"] or {}, progress=False)
            for b in res["sets"]:
                want = {k: a[s:s + 1] for k, a in r["outcomes"][b].items()}
                for k in ("steps", "success", "truncated"):
                    assert np.array_equal(got.outcomes[b][k], want[k]), (r["label"], s, b, k)
                for k in ("heat", "displacement", "work", "dissipation"):
                    if exact:
                        assert np.array_equal(got.outcomes[b][k], want[k]), (r["label"], s, b, k)
                    else:
                        np.testing.assert_allclose(got.outcomes[b][k], want[k], rtol=1e-6, atol=1e-9,
                                                   err_msg=f"{r['label']} seed {s} {b} {k}")
