"""Contexts and (context, jammed state) banks of the randomised environments: the ranges and
their validation, sampling, the envelope's bounds, the bank procedure, bit-for-bit
regeneration, engines, the CLI and the loading rules."""

import math

import numpy as np
import pytest

import slider_env.cli as cli
from slider_env.envs import banks as B
from slider_env.chain import Chain, validate_state
from slider_env.envs.context import Context, ContextSpace
from slider_env.envs.observations import tension_bounds
from slider_env.params import ChainParams

from conftest import SMALL_CONTEXT_SIZES
from conftest import TWO_AMP_MAX_RANDOM, RandomChainEnv, RandomChainVectorEnv  # noqa: F401


@pytest.fixture
def main(monkeypatch):
    def run(argv):
        return cli.main(argv)
    return run


@pytest.fixture(scope="module")
def small(context_bank_file):
    return B.load_banks(context_bank_file)


# ---------------------------------------------------------------------------- the space
def test_default_space_numbers():
    s = ContextSpace()
    lo, hi = s.two_amp_critical_range("train")
    assert lo == pytest.approx(30 / 1250 * (0.5 - 0.30) / math.sqrt(1 + 0.3**2), rel=1e-14)
    assert hi == pytest.approx(30 / 800 * (0.5 - 0.20) / math.sqrt(1 + 0.2**2), rel=1e-14)
    assert (round(lo, 6), round(hi, 6)) == (0.004598, 0.011032) and hi / lo == pytest.approx(2.40, abs=0.005)
    E = s.envelope
    assert E["tan_alpha"] == pytest.approx((0.175, 0.325)) and E["l0"] == (687.5, 1362.5)
    assert E["friction_gap"] == pytest.approx((0.0125, 0.2375)) and E["mu_d"] == (0.5, 0.5)
    elo, ehi = s.two_amp_critical_range("envelope")
    assert (round(elo, 6), round(ehi, 6)) == (0.003665, 0.01397)
    assert s.is_default() and s.has_extrapolation and not s.quasistatic


@pytest.mark.parametrize("kwargs, name", [
    ({"tan_alpha_range": (0.2, 0.45)}, "tan_alpha_range"),     # envelope reaches mu_d = 0.5
    ({"tan_alpha_range": (0.3, 0.2)}, "tan_alpha_range"),
    ({"tan_alpha_range": (-0.1, 0.2)}, "tan_alpha_range"),
    ({"tan_alpha_range": 0.2}, "tan_alpha_range"),
    ({"tan_alpha_range": (0.2, float("nan"))}, "tan_alpha_range"),
    ({"l0_range": (0.0, 100.0), "extrap_margin": 0.0}, "l0_range"),
    ({"friction_gap_range": (0.0, 0.1)}, "friction_gap_range"),
    ({"friction_gap_range": (0.0005, 0.001), "extrap_margin": 0.0}, "friction_gap_range"),
    ({"friction_gap_range": (0.002, 0.1)}, "friction_gap_range"),  # envelope below 1e-3
    ({"mu_d_range": (0.0, 0.5)}, "mu_d_range"),
    ({"mu_d_range": (9.95, 9.95)}, "mu_s"),
    ({"extrap_margin": -0.1}, "extrap_margin"), ({"extrap_margin": "x"}, "extrap_margin"),
    ({"n_sliders": 1}, "n_sliders"),
])
def test_invalid_ranges_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ContextSpace(**kwargs)
    with pytest.raises(ValueError, match=name):
        RandomChainEnv(**kwargs)  # refused before any bank is loaded or made


def test_quasistatic_and_fixed_ranges():
    q = ContextSpace(friction_gap_range=(0.0, 0.0))
    assert q.quasistatic and q.sample(np.random.default_rng(0)).friction_gap == 0.0
    f = ContextSpace(tan_alpha_range=(0.25, 0.25), l0_range=(1000.0, 1000.0), friction_gap_range=(0.1, 0.1))
    assert not f.has_extrapolation
    with pytest.raises(ValueError, match="extrapolation"):
        f.sample_extrap(np.random.default_rng(0))
    # a single context: the fixed bounds are v0's exact at-rest bounds
    assert np.array_equal(f.tension_bounds(), tension_bounds(ChainParams()))
    assert np.all(f.features(f.sample(np.random.default_rng(1))) == 0.0)


def test_sampling_training_and_extrapolation_contexts():
    s = ContextSpace()
    rng = np.random.default_rng(0)
    train = [s.sample(rng) for _ in range(3000)]
    extrap = [s.sample_extrap(rng) for _ in range(1000)]
    for c in train:
        assert s.in_training_box(c) and s.in_envelope(c)
        c.params(30)  # valid physics
    for c in extrap:
        assert s.in_envelope(c) and not s.in_training_box(c)
        c.params(30)
    t = np.array([c.as_tuple() for c in train])
    # uniform: means and quartiles of each coordinate near those of the range (3000 draws)
    for j, (lo, hi) in ((0, (0.2, 0.3)), (1, (800.0, 1250.0))):
        x = (t[:, j] - lo) / (hi - lo)
        assert abs(x.mean() - 0.5) < 0.02 and abs(np.mean(x < 0.25) - 0.25) < 0.03
    gap = (t[:, 2] - t[:, 3] - 0.05) / 0.15
    assert abs(gap.mean() - 0.5) < 0.02 and np.all(t[:, 3] == 0.5)
    # "just outside": every extrapolation context is outside in at least one coordinate, by at
    # most the margin; mostly in exactly one
    e = np.array([(c.tan_alpha, c.l0, c.friction_gap) for c in extrap])
    out = (e < [0.2, 800.0, 0.05]) | (e > [0.3, 1250.0, 0.2])
    assert np.all(out.any(axis=1)) and np.mean(out.sum(axis=1) == 1) > 0.6


def test_validate_context_names_the_key():
    s = ContextSpace()
    ok = s.validate_context({"tan_alpha": 0.175, "l0": 1362.5, "mu_s": 0.7375, "mu_d": 0.5})
    assert ok == Context(0.175, 1362.5, 0.7375, 0.5)
    info = dict(zip(("tan_alpha", "l0", "mu_s", "mu_d"), ok.as_tuple()),
                two_amp_critical=ok.params(30).two_amp_critical)
    assert s.validate_context(info) == ok
    for bad, key in (({"tan_alpha": 0.33}, "tan_alpha"), ({"l0": 600.0}, "l0"), ({"mu_d": 0.6}, "mu_d"),
                     ({"mu_s": 0.505}, "mu_s"), ({"mu_s": 0.8}, "mu_s"), ({"l0": float("nan")}, "l0"),
                     ({"l0": "1000"}, "l0"), ({"two_amp_critical": 0.01}, "two_amp_critical"),
                     ({"mu_x": 1.0}, "mu_x")):
        d = {"tan_alpha": 0.25, "l0": 1000.0, "mu_s": 0.6, "mu_d": 0.5}
        d.update(bad)
        with pytest.raises(ValueError, match=key):
            s.validate_context(d)
    with pytest.raises(ValueError, match="missing"):
        s.validate_context({"tan_alpha": 0.25})
    with pytest.raises(ValueError, match="dict"):
        s.validate_context([0.25, 1000.0, 0.6, 0.5])


def test_fixed_tension_bounds_hold_over_the_envelope():
    """B_i >= every context's own at-rest bound b_i (envelope corners and random contexts), and
    the maxima M-, M+ are where the docstring says (checked against a dense grid)."""
    s = ContextSpace()
    Bnd = s.tension_bounds()
    rng = np.random.default_rng(3)
    E = s.envelope
    ctxs = [s.sample_extrap(rng) for _ in range(300)] + [s.sample(rng) for _ in range(300)]
    ctxs += [Context(t, 1000.0, 0.5 + g, 0.5) for t in E["tan_alpha"] for g in E["friction_gap"]]
    for c in ctxs:
        assert np.all(tension_bounds(c.params(30)) <= Bnd * (1 + 1e-15))
    m_minus, m_plus = s.tension_extremes()
    a = np.arctan(np.linspace(*E["tan_alpha"], 2001))
    mu = E["mu_d"][1] + E["friction_gap"][1]
    assert np.max(mu * np.cos(a) - np.sin(a)) <= m_minus * (1 + 1e-15)
    assert np.max(mu * np.cos(a) + np.sin(a)) <= m_plus * (1 + 1e-15)
    assert np.max(mu * np.cos(a) + np.sin(a)) >= m_plus * (1 - 1e-9)


def test_feature_bounds_contain_every_envelope_context():
    s = ContextSpace()
    lo, hi = s.feature_bounds()
    rng = np.random.default_rng(4)
    E = s.envelope
    corners = [Context(t, l, 0.5 + g, 0.5) for t in E["tan_alpha"] for l in E["l0"] for g in E["friction_gap"]]
    for c in corners + [s.sample_extrap(rng) for _ in range(500)]:
        f = s.features(c).astype(np.float32)
        assert np.all(lo <= f) and np.all(f <= hi)
    for c in [s.sample(rng) for _ in range(500)]:
        f = s.features(c)
        assert np.all(np.abs(f[:4]) <= 1.0) and -1.0 <= f[4] <= 1.0
    assert np.allclose([lo[0], hi[0]], [-1.5, 1.5], atol=1e-6)


# ---------------------------------------------------------------------------- banks
def test_small_bank_content(small):
    banks, space, meta = small
    assert space == ContextSpace() and meta["version"] == B.CONTEXT_BANK_VERSION and meta["seed"] == 0
    assert {k: len(b) for k, b in banks.items()} == SMALL_CONTEXT_SIZES
    ref = ChainParams().two_amp_critical
    seen = set()
    for name, b in banks.items():
        assert np.array_equal(b.entropy[:, :3], np.c_[np.zeros(len(b)), np.full(len(b), B.SET_IDS[name]),
                                                      np.arange(len(b))])
        for i in range(len(b)):
            ctx = b.context_of(i)
            p = ctx.params(30)
            assert (space.in_training_box(ctx) if name != "extrap"
                    else space.in_envelope(ctx) and not space.in_training_box(ctx))
            validate_state(b.state(i), p)  # at rest under its own context's physics
            ratio = b.two_amp0[i] / p.two_amp_critical
            assert 0.0070 / ref * (1 - 1e-12) <= ratio <= 0.0074 / ref * (1 + 1e-12)
            assert abs(b.theta[i]) == b.two_amp0[i] / 2 and b.half_cycles[i] >= 410
            seen.add(ctx.as_tuple())
    assert len(seen) == sum(SMALL_CONTEXT_SIZES.values())  # distinct contexts across the sets


def test_entries_regenerate_bit_for_bit(small):
    banks, space, _ = small
    for name, i in (("train", 5), ("eval", 1), ("extrap", 2)):
        b = banks[name]
        ctx, st, a, nh = B.regenerate_entry(space, b, i)
        assert ctx == b.context_of(i)
        assert np.array_equal(st.u, b.u[i]) and st.theta == b.theta[i] and st.offset == b.offset[i]
        assert a == b.two_amp0[i] and nh == b.half_cycles[i]


def test_entries_are_jammed_for_their_context(small):
    banks, _, _ = small
    b = banks["eval"]
    chain = Chain(b.context_of(0).params(30), state=b.state(0))
    a0 = b.two_amp0[0] / 2
    rec = chain.half_cycle(-a0 if chain.theta > 0 else a0)
    assert abs(rec["jump"]) < 5.0


def test_pool_gives_the_same_entries(small):
    """Entries depend on (seed, set, index) only: a smaller bank made on a 2-worker pool is the
    prefix of the fixture's, bit for bit."""
    banks, space, _ = small
    timings = []
    pool = B.make_context_banks(space, {"train": 2, "eval": 1, "extrap": 1}, seed=0, workers=2,
                                 progress=False, timings=timings)
    for name, b in pool.items():
        for k, a in b.arrays().items():
            assert np.array_equal(a, banks[name].arrays()[k][:len(b)]), k
    assert len(timings) == 4 and all(t > 0 for _, t in timings)


def test_sizes_and_seed_validation():
    s = ContextSpace()
    for sizes, match in (({"train": 0, "eval": 1}, "n_train"), ({"train": 1, "eval": 1, "test": 1}, "test"),
                         ({"train": 1, "eval": 1, "extrap": -1}, "n_extrap")):
        with pytest.raises(ValueError, match=match):
            B.make_context_banks(s, sizes, workers=1)
    fixed = ContextSpace(tan_alpha_range=(0.25, 0.25), l0_range=(1000.0, 1000.0), friction_gap_range=(0.1, 0.1))
    with pytest.raises(ValueError, match="n_extrap must be 0"):
        B.check_sizes({"train": 1, "eval": 1, "extrap": 1}, fixed)
    with pytest.raises(ValueError, match="seed"):
        B.make_context_banks(s, {"train": 1, "eval": 1}, seed=-1, workers=1)


def test_a_context_that_never_jams_is_an_error(monkeypatch):
    from slider_env.envs import banks as B

    monkeypatch.setattr(B, "MAX_ATTEMPTS", 2)
    proc = dict(B.procedure(), max_extra_half_cycles=5, two_amp0_range=(0.012, 0.013))
    with pytest.raises(ValueError, match="no jammed state for the context"):
        B.jammed_state(ContextSpace(), Context(0.25, 1000.0, 0.6, 0.5), (0, 99, 0), proc)


def test_cli_make_context_banks(tmp_path, capsys, main):
    out = tmp_path / "c.npz"
    rc = main(["make-banks", "--context", "random", "--out", str(out), "--seed", "2", "--n-train", "2", "--n-eval", "1",
               "--n-extrap", "1", "--n-sliders", "8", "--l0-range", "150:250", "--workers", "1",
               "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "s per entry" in text and "wrote" in text
    banks, space, meta = B.load_banks(out)
    assert space == ContextSpace(n_sliders=8, l0_range=(150.0, 250.0)) and meta["seed"] == 2
    assert {k: len(b) for k, b in banks.items()} == {"train": 2, "eval": 1, "extrap": 1}
    env = RandomChainEnv(n_sliders=8, l0_range=(150.0, 250.0), bank_file=str(out))
    env.reset(seed=0, options={"bank": "extrap", "index": 0})
    with pytest.raises(ValueError, match="made for"):
        RandomChainEnv(bank_file=str(out))
    for argv in (["--tan-alpha-range", "0.2:0.6"], ["--n-train", "0"], ["--l0-range", "abc"],
                 ["--out", str(tmp_path / "nodir" / "c.npz")], ["--out", str(tmp_path / "c.txt")],
                 ["--friction-gap-range", "0:0.1"], ["--workers", "0"]):
        args = ["make-banks", "--context", "random", "--out", str(out), "--n-train", "1", "--n-eval", "1", "--n-extrap", "0"]
        args[2] = argv[1] if argv[0] == "--out" else args[2]
        extra = [] if argv[0] == "--out" else argv
        try:
            rc = main(args + extra)
        except SystemExit as e:  # argparse's own type errors exit 2 as well
            rc = e.code
        assert rc == 2, argv


def test_shipped_file_is_used_once_it_exists(tmp_path, monkeypatch, small, context_bank_file):
    """Without the shipped file the default ranges fall back to the cache; with it (here: the
    small fixture bank put in its place) the env uses it."""
    monkeypatch.setenv("SLIDER_CHAIN_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(B, "_MEMORY", {})
    monkeypatch.setitem(B.SHIPPED, ("box", "jammed"), tmp_path / "context_banks.npz")
    monkeypatch.setattr(B, "make_context_banks", lambda *a, **k: pytest.fail("generated"))
    with pytest.raises(pytest.fail.Exception, match="generated"):
        B.get_banks(ContextSpace())  # no shipped file, empty cache: it would generate
    (tmp_path / "context_banks.npz").write_bytes(open(context_bank_file, "rb").read())
    banks = B.get_banks(ContextSpace())
    assert np.array_equal(banks["train"].u, small[0]["train"].u)
