"""The policy registry: a new agent is one class and one registry entry, and is then evaluated
by spec, listed in the CLI's help and in the docs' policy table, with no other file touched;
the registry's grammar and checks are the evaluation's."""

from __future__ import annotations

import numpy as np
import pytest

from slider_env.benchmark.policies import BaselinePolicy
from slider_chain_agents import registry as R
from slider_chain_agents.evaluate import check_policy_spec, evaluate


# ---- the two touches: one class, one entry --------------------------------------------------
class HalfMax(BaselinePolicy):
    """2A = share x two_amp_max every half-cycle."""

    def __init__(self, two_amp_max: float, share: float = 0.5):
        super().__init__(two_amp_max)
        self.share = float(share)

    def two_amps(self, obs, state, episode_start):
        return np.full(obs.shape[0], self.share * self.two_amp_max), state


@pytest.fixture
def half_max():
    kind = R.Kind("half-max", "share x two_amp_max every half-cycle",
                  make=lambda spec, env, task: HalfMax(env.unwrapped.two_amp_max, spec["share"]),
                  resolve=lambda task, nums, kw: R.Resolved([{"policy": "half-max", "share": nums[0] if nums else 0.5}],
                                                            f"half of the max (share {nums[0] if nums else 0.5:g})"),
                  args=(R.Arg("share", "the share", 0.0, True, 1.0 + 1e-12),), reads="nothing")
    R.register(kind)
    yield kind
    del R.REGISTRY["half-max"]


def test_a_new_agent_is_one_class_and_one_entry(half_max, capsys, monkeypatch):
    from slider_chain_agents.cli import main

    monkeypatch.setenv("COLUMNS", "1000")  # argparse wraps its help at hyphens: one line per option

    res = evaluate("random_unjam_v1", ["half-max:0.46", "fixed:0.0138"], n_states=3, n_extrap=0, plots=False,
                   n_boot=100, use_cache=False)
    row = res["rows"][0]
    assert row["label"] == "half of the max (share 0.46)" and row["kind"] == "baseline"
    two_amp = 0.46 * 0.03
    assert row["outcomes"]["eval"]["heat"].shape == (1, 1, 3)
    # the same half-cycles as the fixed amplitude of that 2A, up to the float rounding of 2A
    assert np.allclose(row["outcomes"]["eval"]["heat"], res["rows"][1]["outcomes"]["eval"]["heat"], rtol=1e-3)
    assert two_amp == pytest.approx(0.0138)
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    assert "half-max[:<share>]" in capsys.readouterr().out
    assert "| `half-max[:<share>]` | share x two_amp_max every half-cycle | nothing | baseline |" in R.markdown_table()
    with pytest.raises(ValueError, match="the share must be in"):
        check_policy_spec("half-max:2", "random_unjam_v1")


def test_every_kind_of_the_grammar_has_its_help_and_hooks():
    kinds = R.spec_kinds()
    assert [k.name for k in kinds][:3] == ["fixed", "best-fixed", "oracle"]
    for k in kinds:
        assert k.grammar() in R.grammar_help() and f"`{k.grammar()}`" in R.markdown_table()
        assert callable(R.ref(k.make)) and callable(R.ref(k.resolve))
    with pytest.raises(ValueError, match="registered already"):
        R.register(R.Kind("fixed", "again", make=lambda *a: None))


@pytest.mark.parametrize("spec, task, match", [
    ("fixed", None, "takes 1 number"), ("oracle:-1", None, "c must be a finite number > 0"),
    ("probe:1:2:3:4", None, r"takes 3 number\(s\) after ':' \(or the first 2\) or none"),
    ("best-fixed:1.5", None, r"in \[0, 1\)"), ("nope", None, "unknown policy"),
    ("identify", "random_unjam", "starts jammed"), ("tension:1:1", "random_unjam_v1", "known physical parameters"),
    ("probe-read", "unjam", "not a randomised task of the full view"), ("fixed:0.5", "random_unjam_v1", "two_amp_max"),
])
def test_spec_checks_come_from_the_registry(spec, task, match):
    with pytest.raises(ValueError, match=match):
        check_policy_spec(spec, task)


def test_the_rules_import_without_torch_or_sb3():
    """The hand-made policies, the registry and the benchmark import with torch and SB3 blocked."""
    import subprocess
    import sys

    code = ("import sys\n"
            "for m in ('torch', 'stable_baselines3', 'sb3_contrib'):\n"
            "    sys.modules[m] = None\n"
            "import slider_chain_agents.rules, slider_chain_agents.registry, slider_env.benchmark\n"
            "from slider_chain_agents.registry import lookup\n"
            "assert lookup('probe') is not None\n"
            "print('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
