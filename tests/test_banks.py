"""The shipped banks of jammed start states: content, regeneration bit for bit, the cache."""

import numpy as np
import pytest

from slider_env.chain import Chain, validate_state
import slider_env.cli as cli
from slider_env.envs import SliderChainEnv
from slider_env.envs import banks as B
from slider_env.params import ChainParams
from slider_env.envs.context import ContextPoint
from slider_env.physics import layout as L

@pytest.fixture
def main(monkeypatch):
    """slider_env.cli.main (in this process)."""
    def run(argv):
        return cli.main(argv)
    return run



@pytest.fixture(scope="module")
def shipped():
    banks, phys, meta = B.load_banks(B.SHIPPED_PATH)
    return banks, phys, meta


def test_shipped_banks_content(shipped):
    banks, space, meta = shipped
    assert space == ContextPoint()
    assert meta["version"] == B.BANK_VERSION and meta["seed"] == 0 and meta["warmup"] >= 400
    assert B.SHIPPED_PATH.stat().st_size < 200_000
    assert len(banks["train"]) == 256 and len(banks["eval"]) == 128
    p = ChainParams()
    for name, bank in banks.items():
        assert bank.u.shape == (len(bank), 30)
        assert np.all((bank.two_amp0 >= 0.0070) & (bank.two_amp0 <= 0.0074))
        assert np.array_equal(np.abs(bank.theta), bank.two_amp0 / 2)  # theta left at +-A0
        assert np.all(bank.entropy[:, 0] == 0) and np.all(bank.entropy[:, 1] == B.BANK_IDS[name])
        assert np.all(bank.half_cycles >= B.WARMUP + B.QUIESCENT_RUN)
        for i in range(0, len(bank), 16):
            validate_state(bank.state(i), p)  # at rest
    # disjoint seeds (different bank ids), distinct states
    tr = {tuple(e) for e in banks["train"].entropy}
    ev = {tuple(e) for e in banks["eval"].entropy}
    assert not tr & ev
    assert len({bank.u[i].tobytes() for bank in banks.values() for i in range(len(bank))}) == 384


def test_shipped_file_is_solver_version_1(shipped):
    """banks.npz predates solver versions (no "solver_version" in its meta): version 1."""
    _, _, meta = shipped
    assert B.file_solver_version(meta) == 1 < L.EXACT_SOLVER_VERSION


def test_entries_regenerate_with_the_same_draws_and_jam(shipped):
    """With the current solver an entry's entropy gives the same 2A0 (drawn before any dynamics)
    and again a jammed state: at rest, theta = +-A0, and quiescent at 2A0 (the procedure's own
    criterion); the state itself differs from version 1's (last bits amplified by the warm-up)."""
    banks, _, meta = shipped
    p = ChainParams()
    for name, i in (("train", 0), ("eval", 5)):
        b = banks[name]
        st, a, nh = B.make_entry(p, b.entropy[i])
        assert a == b.two_amp0[i]
        assert abs(st.theta) == a / 2 and nh >= B.WARMUP + B.QUIESCENT_RUN
        validate_state(st, p)
        if B.file_solver_version(meta) == L.EXACT_SOLVER_VERSION:
            assert np.array_equal(st.u, b.u[i]) and nh == b.half_cycles[i]


def test_a_bank_regenerates_bit_for_bit_with_its_solver_version(tmp_path):
    """A bank made now records the current version and each entry regenerates bit for bit."""
    p = ChainParams()
    banks = B.make_banks(p, {"train": 2, "eval": 1}, seed=7, progress=False)
    out = tmp_path / "b.npz"
    B.save_banks(out, banks, p, 7)
    loaded, _, meta = B.load_banks(out)
    assert B.file_solver_version(meta) == L.EXACT_SOLVER_VERSION
    for name in B.BANK_NAMES:
        b = loaded[name]
        for i in range(len(b)):
            st, a, nh = B.make_entry(p, b.entropy[i])
            assert np.array_equal(st.u, b.u[i]) and st.theta == b.theta[i] and nh == b.half_cycles[i]


def test_entries_are_jammed(shipped):
    """From an entry, continuing the protocol at 2A0 is quiescent at first (it had been for 10)."""
    banks, _, _ = shipped
    b = banks["eval"]
    chain = Chain(ChainParams(), state=b.state(3))
    a0 = b.two_amp0[3] / 2
    rec = chain.half_cycle(-a0 if chain.theta > 0 else a0)
    assert abs(rec["jump"]) < 5.0


def test_make_banks_cli_and_load(tmp_path, capsys, main):
    out = tmp_path / "b.npz"
    rc = main(["make-banks", "--out", str(out), "--seed", "3", "--n-train", "2", "--n-eval", "1",
               "--n-sliders", "6", "--l0", "200"])
    assert rc == 0, capsys.readouterr().err
    banks, space, meta = B.load_banks(out)
    assert len(banks["train"]) == 2 and len(banks["eval"]) == 1 and space.n_sliders == 6
    assert meta["seed"] == 3 and np.all(banks["train"].entropy[:, 0] == 3)
    env = SliderChainEnv(n_sliders=6, l0=200.0, bank_file=str(out))
    env.reset(seed=0, options={"bank": "eval", "index": 0})
    with pytest.raises(ValueError, match="made for"):
        SliderChainEnv(bank_file=str(out))
    assert main(["make-banks", "--out", str(out), "--n-train", "0"]) == 2
    assert main(["make-banks", "--out", str(out), "--mu-d", "0.9"]) == 2


def test_other_parameters_generate_and_cache_a_bank(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_CACHE", str(tmp_path))
    monkeypatch.setattr(B, "CACHED_SIZES", {"train": 3, "eval": 2})
    kw = dict(n_sliders=8, l0=250.0, mu_s=0.65)
    env = SliderChainEnv(**kw)
    files = list(tmp_path.glob("banks-*.npz"))
    assert len(files) == 1
    assert len(env.banks["train"]) == 3 and len(env.banks["eval"]) == 2
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    # a new process (empty memory cache) loads the file instead of regenerating
    monkeypatch.setattr(B, "_MEMORY", {})
    monkeypatch.setattr(B, "make_banks", lambda *a, **k: pytest.fail("regenerated"))
    env2 = SliderChainEnv(**kw)
    assert np.array_equal(env2.banks["eval"].u, env.banks["eval"].u)
    # the solver does not enter the key
    SliderChainEnv(solver="verlet", **kw)


def test_non_jamming_parameters_raise(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_CACHE", str(tmp_path))
    monkeypatch.setattr(B, "CACHED_SIZES", {"train": 1, "eval": 1})
    monkeypatch.setattr(B, "MAX_EXTRA_HALF_CYCLES", 50)
    monkeypatch.setattr(B, "TWO_AMP0_RANGE", (0.012, 0.013))  # far above 2A*: it creeps for ever
    with pytest.raises(ValueError, match="could not make"):
        SliderChainEnv(n_sliders=6, l0=200.0)


@pytest.mark.slow
def test_regenerated_v0_banks_have_the_shipped_statistics(shipped):
    """`slider-chain make-banks --seed 0 --n-train 256 --n-eval 128` with the current solver
    (~2 minutes on 2 cores): the same entropies and 2A0 draws bit for bit, and jammed states of
    the same statistics as the shipped (version 1) ones. Two-sample KS tests (384 states each) on
    the half-cycles the procedure needed and on the states' largest |tension| / mean tension,
    at the 1e-3 level (a different procedure, e.g. a wrong friction threshold, shifts the
    tension distribution far beyond it); and the mean tension profile within 5 standard errors
    on every spring."""
    from scipy.stats import ks_2samp

    banks, _, _ = shipped
    fresh = B.make_banks(ChainParams(), B.DEFAULT_SIZES, B.DEFAULT_SEED, progress=False, workers=None)
    old_t, new_t, old_h, new_h = [], [], [], []
    for name in B.BANK_NAMES:
        b, f = banks[name], fresh[name]
        assert np.array_equal(b.entropy, f.entropy) and np.array_equal(b.two_amp0, f.two_amp0)
        assert np.array_equal(np.abs(f.theta), f.two_amp0 / 2)
        old_t.append(np.diff(b.u, axis=1) - 1000.0 * b.theta[:, None])
        new_t.append(np.diff(f.u, axis=1) - 1000.0 * f.theta[:, None])
        old_h.append(b.half_cycles)
        new_h.append(f.half_cycles)
    ot, nt = np.concatenate(old_t), np.concatenate(new_t)
    assert ks_2samp(np.concatenate(old_h), np.concatenate(new_h)).pvalue > 1e-3
    assert ks_2samp(np.abs(ot).max(axis=1), np.abs(nt).max(axis=1)).pvalue > 1e-3
    assert ks_2samp(ot.mean(axis=1), nt.mean(axis=1)).pvalue > 1e-3
    se = np.sqrt(ot.var(axis=0, ddof=1) / len(ot) + nt.var(axis=0, ddof=1) / len(nt))
    assert np.all(np.abs(ot.mean(axis=0) - nt.mean(axis=0)) < 5.0 * se)
