"""Bad input and damaged caches, second round (the physics side): every case is a one-line error
or a warning with regeneration, never a traceback, a silent wrong value or an empty directory
left behind."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import numpy as np
import pytest

from slider_env.chain import ChainState
from slider_env.envs import banks as B
from slider_env.envs.actions import check_two_amp_max
from slider_env.envs.context import Context, ContextPoint, ContextSpace, two_amp_critical_tolerance
from slider_env.params import ChainParams

from inprocess_cli import run as cli
from test_integrity import one_line_error

SMALL = dict(n_sliders=6, l0=200.0, mu_s=0.65)


# ---------------------------------------------------------------------------- caches with bad physics
def _cached_point_bank(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_CACHE", str(tmp_path))
    monkeypatch.setattr(B, "CACHED_SIZES", {"train": 2, "eval": 1})
    monkeypatch.setattr(B, "_MEMORY", {})
    params = ChainParams(**SMALL)
    banks = B.get_banks(params)
    (f,) = tmp_path.glob("banks-*.npz")
    return params, banks, f


@pytest.mark.parametrize("damage, match", [
    (lambda b: b.u.__setitem__((0, 2), np.nan), "non-finite"),
    (lambda b: b.u.__setitem__((0, 2), b.u[0, 2] + 5.0), "not at rest"),
    (lambda b: b.theta.__setitem__(0, 1.5), "theta"),
])
def test_a_cached_bank_with_bad_physics_is_regenerated(tmp_path, monkeypatch, damage, match):
    """A valid npz whose states are not physical (NaN, not at rest, |theta| >= 1) is reported as
    damaged and made again, like a truncated file."""
    params, banks, f = _cached_point_bank(tmp_path, monkeypatch)
    arrs = {k: np.array(getattr(banks["train"], k)) for k in ("context", "u", "theta", "offset", "two_amp0",
                                                                "entropy", "half_cycles")}
    bad = B._bank("train", *arrs.values())
    for k in arrs:
        getattr(bad, k).setflags(write=True)
    damage(bad)
    B.save_banks(f, {"train": bad, "eval": banks["eval"]}, params, 0)
    monkeypatch.setattr(B, "_MEMORY", {})
    with pytest.warns(B.BankCacheWarning, match=match):
        again = B.get_banks(params)
    assert np.array_equal(again["train"].u, banks["train"].u)


def test_a_cached_pinned_state_not_at_rest_is_regenerated(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_CACHE", str(tmp_path))
    monkeypatch.setattr(B, "_PINNED", {})
    space = ContextSpace()
    ctx = Context(0.22, 900.0, 0.62, 0.5)
    u, theta, offset = B.pinned_state(space, ctx, 5)[:3]
    (f,) = tmp_path.glob("context-state-*.npz")
    with np.load(f) as z:
        d = {k: np.array(z[k]) for k in z.files}
    d["u"] = d["u"] + np.r_[np.zeros(29), 7.0]
    B.atomic_savez(f, d)
    monkeypatch.setattr(B, "_PINNED", {})
    with pytest.warns(B.BankCacheWarning, match="not at rest"):
        u2 = B.pinned_state(space, ctx, 5)[0]
    assert np.array_equal(u2, u)


# ---------------------------------------------------------------------------- derived context keys
def test_two_amp_critical_computed_another_way_is_accepted():
    """2A* = N / l0 (mu_d cos a - sin a) with a = atan(tan_alpha) differs from ChainParams' by an
    ulp or two; 200 contexts of the envelope are all accepted (they were refused for 96 of 200),
    and a value off by 1e-9 relative is still refused."""
    space = ContextSpace()
    rng = np.random.default_rng(0)
    for _ in range(200):
        c = space.sample_extrap(rng) if rng.random() < 0.5 else space.sample(rng)
        a = math.atan(c.tan_alpha)
        mine = 30 / c.l0 * (c.mu_d * math.cos(a) - math.sin(a))
        d = {"tan_alpha": c.tan_alpha, "l0": c.l0, "mu_s": c.mu_s, "mu_d": c.mu_d, "two_amp_critical": mine}
        assert space.validate_context(d) == c
        p = c.params(30)
        assert abs(mine - p.two_amp_critical) <= two_amp_critical_tolerance(p)
    d["two_amp_critical"] = mine * (1 + 1e-9)
    with pytest.raises(ValueError, match="disagrees"):
        space.validate_context(d)
    with pytest.raises(ValueError, match="two_amp_critical"):
        space.validate_context(dict(d, two_amp_critical="0.007"))


# ---------------------------------------------------------------------------- nonsense accepted before
@pytest.mark.parametrize("kwargs, name", [({"l0_range": "89"}, "l0_range"), ({"l0_range": b"89"}, "l0_range"),
                                          ({"l0_range": (800.0, True)}, "l0_range"),
                                          ({"extrap_margin": True}, "extrap_margin"),
                                          ({"extrap_margin": "0.25"}, "extrap_margin")])
def test_context_space_refuses_strings_and_booleans(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ContextSpace(**kwargs)


@pytest.mark.parametrize("value", [True, "0.02", None, np.bool_(True), [0.02]])
def test_two_amp_max_refuses_non_numbers(value):
    with pytest.raises(ValueError, match="two_amp_max"):
        check_two_amp_max(value)


def test_the_paper_point_refuses_bad_parameters():
    with pytest.raises(ValueError, match="mu_s"):
        ContextPoint(mu_s=0.4)
    assert ContextPoint().is_default() and not ContextPoint(l0=900.0).is_default()


def test_a_start_state_dict_must_be_real_numbers():
    from slider_env.envs.slider_chain import SliderChainEnv

    env = SliderChainEnv()
    st = env.banks["eval"].state(0)
    for bad, match in (({"u": st.u, "theta": "0.001"}, "theta"), ({"u": st.u, "theta": True}, "theta"),
                       ({"u": st.u.astype(complex), "theta": st.theta}, "real"),
                       ({"u": st.u, "theta": st.theta, "extra": 1}, "unknown"),
                       ({"u": st.u[:-1], "theta": st.theta}, "shape")):
        with pytest.raises(ValueError, match=match):
            env.reset(options={"state": bad})
    env.reset(options={"state": ChainState(st.u, st.theta, st.offset)})


# ---------------------------------------------------------------------------- the command line
def test_simulate_out_empty_is_an_error():
    one_line_error(*cli(["simulate", "--two-amp", "0.0074", "--half-cycles", "2", "--warmup", "0", "--out", ""]),
                   "--out", "file name")


def test_make_banks_probes_its_output_before_any_work(tmp_path):
    """--out in /proc (a directory where nothing can be created) fails at once, before minutes of
    generation (it used to check os.access and fail with a traceback after the work)."""
    for extra in ([], ["--context", "random"]):
        line = one_line_error(*cli(["make-banks", *extra, "--out", "/proc/c.npz", "--n-train", "1", "--n-eval", "1"]),
                              "--out")
        assert "/proc" in line


@pytest.mark.parametrize("argv", [["reproduce", "--quick", "--figs", "7", "--workers", "0"],
                                  ["make-banks", "--n-train", "0"]])
def test_failed_commands_leave_no_empty_directory(tmp_path, argv):
    out = tmp_path / "a" / "b"
    target = ["--out", str(out)] if argv[0] == "reproduce" else ["--out", str(out / "x.npz")]
    rc, o, e = cli(argv + target)
    assert rc == 2 and "Traceback" not in e, e
    assert not (tmp_path / "a").exists(), list(tmp_path.rglob("*"))


def test_a_command_that_fails_after_creating_its_directory_removes_it(tmp_path, monkeypatch):
    """The output check creates the directory; when the work then fails, the command removes it
    again (it is still empty)."""
    import slider_env.envs.banks as banks

    def boom(*a, **k):
        raise ValueError("the generation failed")

    monkeypatch.setattr(banks, "make_banks", boom)
    out = tmp_path / "new" / "x.npz"
    one_line_error(*cli(["make-banks", "--out", str(out), "--n-train", "1", "--n-eval", "1"]), "generation failed")
    assert not (tmp_path / "new").exists()


def test_a_closed_pipe_is_quiet():
    """`simulate --json | head -c 30`: no BrokenPipeError traceback."""
    cmd = (f"{sys.executable} -m slider_env.cli simulate --two-amp 0.0074 --half-cycles 3 --warmup 0 --json "
           "| head -c 30")
    for _ in range(3):
        r = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], capture_output=True, text=True, timeout=300)
        assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr, r.stderr
        assert len(r.stdout) == 30


def test_missing_extras_are_named(monkeypatch):
    from slider_env.cli import missing_extra

    e = ModuleNotFoundError("No module named 'zarr'", name="zarr")
    assert "slider-chain[store]" in missing_extra(e)
    assert missing_extra(ModuleNotFoundError("x", name="nothing_known")) is None


def test_warnings_stay_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ContextSpace().validate_context({"tan_alpha": 0.25, "l0": 1000.0, "mu_s": 0.6, "mu_d": 0.5})
