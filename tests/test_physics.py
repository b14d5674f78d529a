"""Physics of the driven chain against analytic results (MODEL.md) and conservation laws."""

import numpy as np
import pytest

from slider_env import Chain, ChainParams, fixed_amplitude_targets
from slider_env.physics.forces import forces_numpy, net_force
from slider_env.simulate import simulate

P = ChainParams()


def test_net_force_matches_independent_numpy_formula():
    rng = np.random.default_rng(0)
    for n in (2, 3, 30):
        u = rng.normal(size=n)
        ref = forces_numpy(u, 0.2, 0.7)
        got = np.array([net_force(u, i, 0.2, 0.7) for i in range(n)])
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)
        # the sum of all forces is N sin(alpha): springs are internal
        assert got.sum() == pytest.approx(n * 0.2, abs=1e-12)


@pytest.mark.parametrize("two_amp", [0.013, 0.02])
def test_eq11_far_above_threshold(two_amp):
    """Mean creep per half-cycle -> eq. 11, l0 (N/2)(tan a/mu_d)(2A - 2A*), far above 2A*.

    Eq. 11 is exact in the quasi-static limit (see the mu_s = mu_d tests); with mu_s > mu_d the
    inertial overshoot adds a small systematic excess (measured ~0.4 % at 2A = 0.013 and 0.02).
    Tolerance: 1 % of eq. 11 plus 4 standard errors of the mean of 600 jumps (std ~1.2, so
    4 SE ~ 0.2; far above threshold successive jumps are nearly uncorrelated).
    """
    r = simulate(P, two_amp, 600, warmup=100, seed=1).records
    pred = P.eq11_creep(two_amp)
    se = r.jump.std(ddof=1) / np.sqrt(len(r))
    assert abs(r.jump.mean() - pred) < 0.01 * pred + 4 * se
    assert r.jump.min() > 0.7      # continuous creep: no quiescent half-cycle


def test_no_creep_below_threshold():
    """2A = 0.0068 < 2A* - 0.0004 (the paper: only the peak at zero below 2A = 0.0071).

    After 400 half-cycles of transient the chain is jammed: in 3000 half-cycles at most 3
    centre-of-mass jumps exceed the paper's threshold 0.7 (a rare rearrangement; measured: 0
    for seeds 1-3 with solver version 2, one of 0.73 in an intermediate version; at 2A = 0.0074,
    281), and the net displacement stays below 2 (measured 0.29-0.76; 567 at 2A = 0.0074: a
    tenth of the intermittent rate would already give ~60)."""
    r = simulate(P, 0.0068, 3000, warmup=400, seed=1).records
    assert np.count_nonzero(np.abs(r.jump) > 0.7) <= 3
    assert abs(r.jump.sum()) < 2.0


QS = ChainParams(mu_s=0.5, mu_d=0.5)


@pytest.mark.parametrize("factor", [0.95, 0.999, 1.001, 1.01, 1.5])
def test_sharp_transition_at_mu_s_equal_mu_d(factor):
    """mu_s = mu_d: the creep per half-cycle is exactly max(0, eq. 11) in the steady state
    (no intermittent regime). The quasi-static solution is piecewise linear in theta, so the
    agreement is to rounding (1e-8 relative), and below 2A* the chain does not move at all."""
    two_amp = factor * QS.two_amp_critical
    r = simulate(QS, two_amp, 100, warmup=100, seed=1).records
    pred = max(0.0, QS.eq11_creep(two_amp))
    np.testing.assert_allclose(r.jump, pred, rtol=1e-8, atol=1e-10)


def test_intermittent_only_when_mu_s_exceeds_mu_d():
    """Just above 2A* the dynamic chain (mu_s = 0.6) alternates creep and rest, the quasi-static
    one (mu_s = mu_d) creeps every half-cycle by eq. 11: rest fractions 0 < f < 1 vs f = 0."""
    two_amp = 0.0076   # 2A* = 0.007276: eq. 11 gives 2.43 per half-cycle
    dyn = simulate(P, two_amp, 1500, warmup=400, seed=1).records.summary()
    qs = simulate(QS, two_amp, 200, warmup=100, seed=1).records.summary()
    assert 0.05 < dyn["rest_fraction"] < 0.95
    assert qs["rest_fraction"] == 0.0


@pytest.mark.parametrize("solver", ["exact", "verlet"])
def test_energy_balance_exact_and_verlet(solver):
    """W = Delta E_el + Delta E_grav + D (MODEL.md). The exact solver closes it to rounding;
    the Verlet residual is a discretisation error (tested for its order in test_exact.py)."""
    p = P.replace(solver=solver, dt=2e-3)
    r = simulate(p, 0.009, 40 if solver == "verlet" else 400, warmup=10, seed=3).records
    s = r.summary()
    assert s["energy_balance_relative"] < (1e-12 if solver == "exact" else 1e-9)
    # the driving does net positive work, dissipated by friction and released as creep
    assert s["work_total"] > 0 and s["dissipation_total"] > 0


def test_verlet_energy_residual_shrinks_with_dt():
    """The Verlet energy-balance residual falls with dt at order >= 2 (measured order ~3:
    the stops are located where v = 0, where Verlet's modified energy equals the true one to
    higher order). Same 30 half-cycles at 2A = 0.009 from the same state, dt = 1e-2 and 5e-3."""
    st = simulate(P, 0.009, 0, warmup=100, seed=1).final_state
    res = []
    for dt in (1e-2, 5e-3):
        r = simulate(P.replace(solver="verlet", dt=dt), 0.009, 30, state=st).records
        res.append(abs(np.sum(r.work - r.d_elastic - r.d_gravity - r.dissipation)))
    assert res[0] / res[1] > 4.0


def test_key_sliders_and_branch_slopes():
    """Fig. 7 at 2A = 0.009: after dilations sliders 1-7 moved up and 9-30 down, after
    contractions 1-22 down and 24-30 up (1-based); a slider stopped after moving down has
    k Dl = mu_d m g cos a - m g sin a, after moving up -mu_d m g cos a - m g sin a.

    Dl_i = l_{i+1} - l_i equals F_{i+1} - sin a (the net force on the slider between the two
    springs, minus gravity). Medians over 200 half-cycles per branch: sampling error ~0.01,
    the paper notes a slight systematic deviation (a neighbour still moving after a slider
    stops); tolerance 0.05 on slopes of 0.243 and -0.728. The key slider is the one whose
    median lies on neither slope (off both by > 0.1)."""
    r = simulate(P, 0.009, 400, warmup=100, seed=1).records
    dl = np.diff(r.springs, axis=1)            # column i: slider i+2 (1-based)
    down = P.mu_d * P.cos_alpha - P.sin_alpha
    up = -P.mu_d * P.cos_alpha - P.sin_alpha
    sliders = np.arange(2, P.n_sliders)         # 1-based sliders that have two springs
    for branch, key in ((r.theta > 0, 8), (r.theta < 0, 23)):
        med = np.median(dl[branch], axis=0)
        on_up = np.abs(med - up) < 0.05
        on_down = np.abs(med - down) < 0.05
        off = (np.abs(med - up) > 0.1) & (np.abs(med - down) > 0.1)
        assert list(sliders[off]) == [key]
        moved_up = sliders < key if key == 8 else sliders > key
        moved_down = sliders > key if key == 8 else sliders < key
        assert np.all(on_up[moved_up]) and np.all(on_down[moved_down])


@pytest.mark.parametrize("solver", ["exact", "verlet", "plain"])
def test_same_seed_same_trajectory_bit_for_bit(solver):
    p = P.replace(solver=solver, dt=5e-3)
    n = 20 if solver == "exact" else 4
    a = simulate(p, 0.0074, n, warmup=0, seed=7).records
    b = simulate(p, 0.0074, n, warmup=0, seed=7).records
    assert np.array_equal(a.data, b.data) and np.array_equal(a.springs, b.springs)
    c = simulate(p, 0.0074, n, warmup=0, seed=8).records
    assert not np.array_equal(a.xg, c.xg)


def test_restricted_verlet_equals_plain_verlet_bit_for_bit():
    """The restricted solver does the same arithmetic on every moving slider as the plain one."""
    st = simulate(P, 0.0076, 0, warmup=50, seed=2).final_state
    runs = []
    for solver in ("verlet", "plain"):
        c = Chain(P.replace(solver=solver, dt=5e-3), state=st)
        runs.append(c.run(fixed_amplitude_targets(0.0076, 3, -1.0 if st.theta > 0 else 1.0)))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_records_are_consistent():
    r = simulate(P, 0.0074, 50, warmup=20, seed=1).records
    # heat is the temperature swing: 2A per half-cycle after the first
    np.testing.assert_allclose(r.heat, 0.0074, rtol=1e-12)
    np.testing.assert_allclose(np.abs(r.theta), 0.0037)
    assert np.all(np.sign(r.theta[1:]) == -np.sign(r.theta[:-1]))
    np.testing.assert_allclose(np.diff(r.xg), r.jump[1:], atol=1e-9)
    np.testing.assert_allclose(r.d_gravity, -P.sin_alpha * P.n_sliders * r.jump, rtol=1e-9, atol=1e-12)
    assert np.all(r.events == r.starts + r.stops + r.reversals)
    assert np.all(r.starts >= r.rearrangements)
