"""The benchmark protocol (``slider_env.benchmark``): the policy contract and its adapters, the
one rollout loop (batch- and order-independent, the vector env equal to the single env), the
reference policies scored back to exactly 0 and 100 with the shipped per-state numbers bit for
bit, the statistics against their definitions, the reference data's versioning and integrity,
the result file and the ``score`` command from another directory."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slider_env.benchmark import (PolicyError, Result, as_policy, best_fixed_policy, fingerprint, oracle_policy,
                                  protocol, reference_row, reference_rows, score, stats)
from slider_env.benchmark.reference import REFERENCE_DIR, ReferenceError, load_outcomes, save_outcomes
from slider_env.benchmark.rollout import OneEnv, run_episodes

ROOT = Path(__file__).resolve().parent.parent
V1 = "SliderChainRandom-v1"
A_FIXED = np.float32(2 * 0.0125 / 0.03 - 1)  # 2A = 0.0125 at two_amp_max 0.03


def fixed(obs):
    return np.full((obs.shape[0], 1), A_FIXED, dtype=np.float32)


class ProbeThenFixed:
    """A stateful callable: 2A = 5e-4 on an episode's first half-cycle, then 0.0125."""

    def __init__(self):
        self.first = None

    def __call__(self, obs, episode_start):
        if self.first is None:
            self.first = np.ones(obs.shape[0], bool)
        self.first = np.where(episode_start, True, False)
        a = np.where(self.first, np.float32(2 * 5e-4 / 0.03 - 1), A_FIXED).astype(np.float32)
        return a[:, None]


# ---------------------------------------------------------------------------------- contract
def test_adapters_take_a_function_a_mask_function_and_predict():
    obs = np.zeros((3, 33), np.float32)
    starts = np.array([True, False, True])
    assert as_policy(fixed)(obs, starts).tolist() == [A_FIXED] * 3
    seen = []
    as_policy(lambda o, episode_start: seen.append(episode_start.copy()) or np.zeros((3, 1)))(obs, starts)
    assert seen[0].tolist() == starts.tolist()

    class Predictor:
        def predict(self, o, state=None, episode_start=None, deterministic=True):
            return np.full((o.shape[0], 1), 0.5, np.float32), (0 if state is None else state + 1)

    p = as_policy(Predictor())
    p(obs, starts)
    p(obs, starts)
    assert p.state == 1  # SB3's state carried from call to call
    p.reset()
    assert p.state is None


def test_a_torch_module_is_a_policy():
    torch = pytest.importorskip("torch")
    net = torch.nn.Sequential(torch.nn.Linear(33, 4), torch.nn.Tanh(), torch.nn.Linear(4, 1), torch.nn.Tanh())
    a = as_policy(net)(np.ones((5, 33), np.float32), np.ones(5, bool))
    assert a.shape == (5,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)


@pytest.mark.parametrize("bad, match", [
    (lambda o: np.zeros((o.shape[0], 2)), "shape"),
    (lambda o: np.full((o.shape[0], 1), np.nan), "finite"),
    (lambda o: np.full((o.shape[0], 1), 1.5), r"\[-1, 1\]"),
    (lambda o: np.array(["a"] * o.shape[0]), "real numbers"),
])
def test_bad_actions_are_refused_not_clipped(bad, match):
    with pytest.raises(PolicyError, match=match):
        score(bad, V1, n_states=2, n_extrap=0)


def test_not_a_policy_is_refused():
    with pytest.raises(TypeError, match="callable"):
        as_policy(42)


# ---------------------------------------------------------------------------------- the loop
def test_episodes_do_not_depend_on_the_batch_the_order_or_the_env_kind():
    """A stateful policy on 24 entries: one chain at a time, 5 at a time and all at once give the
    same records; the gym.make env as a batch of one gives them too (vector env == single env)."""
    from slider_env.envs.registration import register_envs
    import gymnasium as gym

    from slider_env.benchmark.score import _env

    ents = [("eval", i) for i in range(24)]
    recs = {K: run_episodes(ProbeThenFixed(), _env(V1, K, {}), ents, trace=True) for K in (1, 5, 24)}
    assert recs[1] == recs[5] == recs[24]
    register_envs()
    single = run_episodes(ProbeThenFixed(), OneEnv(gym.make(V1)), ents, trace=True)
    assert single == recs[5]
    assert all(r["two_amp"][0] == pytest.approx(5e-4, rel=1e-6) for r in single)


def test_episode_start_marks_each_entrys_first_observation():
    from slider_env.benchmark.score import _env

    calls = []

    def rec(obs, episode_start):
        calls.append(episode_start.copy())
        return np.full((obs.shape[0], 1), A_FIXED, np.float32)

    out = run_episodes(rec, _env(V1, 3, {}), [("eval", i) for i in range(7)])
    assert sum(int(c.sum()) for c in calls) == 7  # one start per episode
    assert calls[0].tolist() == [True, True, True]
    assert sum(r["steps"] for r in out) >= 7


def test_replicas_perturb_the_actions_far_below_the_physics():
    r = score(fixed, V1, n_states=8, n_extrap=0, replicas=2)
    h = r.outcomes["eval"]["heat"]
    assert h.shape == (1, 2, 8)
    assert np.allclose(h[0, 0], h[0, 1], rtol=1e-5) and not np.array_equal(h[0, 0], h[0, 1])


# ---------------------------------------------------------------------------------- the references
def test_the_reference_policies_score_0_and_100_with_the_shipped_numbers_bit_for_bit():
    """Best fixed and context oracle through ``score`` (3 replicas, every set) reproduce their
    shipped per-state outcomes exactly, so their normalised scores are exactly 0 and 100."""
    bf = score(best_fixed_policy(V1), V1, replicas=3)
    orc = score(oracle_policy(V1), V1, replicas=3, env_kwargs={"context_obs": True})
    for res, spec, want in ((bf, "best-fixed", 0.0), (orc, "oracle", 100.0)):
        ref = reference_row(V1, spec)
        for b in protocol.SETS[V1]:
            for k in stats.FIELDS:
                assert np.array_equal(res.outcomes[b][k], ref.outcomes[b][k]), (spec, b, k)
            assert res.normalized(b, n_boot=200)["normalized"] == want
    assert bf.compare("best-fixed", n_boot=200)["rel_mean_heat"] == 0.0


def test_every_committed_table_row_is_shipped_with_its_statistics():
    for task_file in sorted((ROOT / "agents" / "results").glob("*_eval.json")):
        res = json.loads(task_file.read_text())
        rows = reference_rows(res["env_id"])
        assert [r.label for r in rows] == [r["label"] for r in res["rows"]], task_file.name
        for r, c in zip(rows, res["rows"]):
            assert r.summary == c["summary"] and r.spec == c["spec"]
            assert r.command.startswith(f"slider-chain evaluate --task {res['task']} ")


@pytest.mark.parametrize("env_id", sorted(protocol.SETS))
def test_the_shipped_data_was_made_on_this_installs_physics_and_banks(env_id):
    idx = json.loads((REFERENCE_DIR / env_id / "index.json").read_text())
    assert idx["fingerprint"] == fingerprint(env_id)
    assert idx["sets"] == protocol.SETS[env_id] and idx["protocol_version"] == protocol.PROTOCOL_VERSION


def test_a_change_of_physics_is_a_new_version_of_the_reference_data(monkeypatch):
    from slider_env.envs import registration

    monkeypatch.setitem(registration.ENV_IDS, V1, {**registration.ENV_IDS[V1], "two_amp_max": 0.029})
    protocol.fingerprint.cache_clear()
    try:
        with pytest.raises(ReferenceError, match="needs a new version"):
            reference_rows(V1)
    finally:
        monkeypatch.undo()
        protocol.fingerprint.cache_clear()


def test_damaged_or_crafted_reference_files_are_refused(tmp_path):
    folder = tmp_path / V1
    shutil.copytree(REFERENCE_DIR / V1, folder)
    idx = json.loads((folder / "index.json").read_text())
    f = folder / idx["rows"][0]["file"]
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(ReferenceError, match="SHA-256"):
        reference_rows(V1, folder)
    # a crafted file: an object array (a pickle) that would run code is never unpickled
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    np.savez(tmp_path / "evil.npz", **{"eval/heat": np.array([Evil()], dtype=object)})
    with pytest.raises(ReferenceError):
        load_outcomes(tmp_path / "evil.npz")
    assert not marker.exists()
    (folder / "index.json").write_text("[1, 2]")
    with pytest.raises(ReferenceError, match="not a reference index"):
        reference_rows(V1, folder)


def test_saving_the_same_outcomes_gives_the_same_bytes(tmp_path):
    """Content-addressed, fixed-timestamp files: a re-saved row that did not change adds nothing."""
    out = reference_row(V1, "best-fixed").outcomes
    n1, s1 = save_outcomes(tmp_path / "a", out)
    n2, s2 = save_outcomes(tmp_path / "b", out)
    assert (n1, s1) == (n2, s2)
    assert (tmp_path / "a" / n1).read_bytes() == (tmp_path / "b" / n2).read_bytes()
    back = load_outcomes(tmp_path / "a" / n1, s1, protocol.SETS[V1])
    assert all(np.array_equal(back[b][k], out[b][k]) for b in out for k in out[b])


# ---------------------------------------------------------------------------------- statistics
def test_iqm_and_probability_of_improvement_follow_their_definitions():
    rng = np.random.default_rng(0)
    x = rng.normal(size=8)
    s = np.sort(x)
    assert stats.iqm(x) == pytest.approx(s[2:6].mean(), rel=1e-12)  # the middle 50 % of 8 runs
    y = rng.normal(size=5)
    pairs = np.mean([(a > b) + 0.5 * (a == b) for a in x for b in y])
    assert stats.probability_of_improvement(x, y) == pytest.approx(pairs, rel=1e-12)
    assert stats.probability_of_improvement(x, x) == 0.5


def test_seeds_pool_as_the_tables_and_aggregate_over_seeds():
    r = score([fixed, ProbeThenFixed()], V1, n_states=32, n_extrap=0, label="two seeds")
    assert r.n_seeds == 2
    s0, s1 = r.per_seed()
    pooled = r.summary(n_boot=200)["mean_heat"]
    assert pooled == pytest.approx((s0.summary(n_boot=200)["mean_heat"] + s1.summary(n_boot=200)["mean_heat"]) / 2)
    ag = r.aggregate()
    assert ag["iqm"] == pytest.approx(np.mean(ag["per_seed_normalized"]))  # 2 runs: nothing trimmed
    p = r.probability_of_improvement("best-fixed")
    assert 0.0 <= p <= 1.0
    assert "**two seeds**" in r.table(n_boot=200)


def test_result_files_round_trip_and_are_not_overwritten(tmp_path):
    r = score(fixed, V1, n_states=4, n_extrap=2, label="f")
    path = r.save(tmp_path / "r.json")
    back = Result.load(path)
    assert back.sets == r.sets and all(np.array_equal(back.outcomes[b][k], r.outcomes[b][k])
                                       for b in r.sets for k in stats.FIELDS)
    with pytest.raises(FileExistsError, match="--force"):
        r.save(path)
    r.save(path, force=True)
    path.write_text(json.dumps({"format": 1, "env_id": "nope"}))
    with pytest.raises(ValueError, match="env_id"):
        Result.load(path)


# ---------------------------------------------------------------------------------- the command
def test_score_command_scores_a_module_callable_from_any_directory(tmp_path):
    (tmp_path / "mypolicy.py").write_text("import numpy as np\n"
                                          "def act(obs):\n"
                                          f"    return np.full((obs.shape[0], 1), {float(A_FIXED)!r}, np.float32)\n")
    exe = Path(sys.executable).with_name("slider-chain")
    cmd = [str(exe), "score", "--env", V1, "--policy", "mypolicy:act", "--n-states", "16", "--n-extrap", "0",
           "--n-boot", "200", "--out", "res.json", "--quiet"]
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "| **mypolicy:act** |" in p.stdout and "| best fixed (2A = 0.01377) |" in p.stdout
    assert "normalised score" in p.stdout and (tmp_path / "res.json").is_file()
    again = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "--force" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    bad = subprocess.run([str(exe), "score", "--env", V1, "--policy", "nosuchmodule:act"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "cannot import" in bad.stderr
