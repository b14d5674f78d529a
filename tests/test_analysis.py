"""Tests of slider_env.analysis against synthetic data with known answers (fast, fixed seeds)."""

import math

import numpy as np
import pytest
from scipy import special

from slider_env import ChainParams
from slider_env import analysis as A

# ============================================================== helpers (independent of the library)


def sample_tpl(b, tau, n, rng, t_max=20_000, even_factor=1.0, t_lo=1):
    """Draw n durations from P(t) ~ t^b exp(-t/tau) (x even_factor for even t) on t_lo..t_max by
    inverse CDF."""
    t = np.arange(t_lo, t_max + 1, dtype=float)
    w = t**b * (np.exp(-t / tau) if np.isfinite(tau) else 1.0)
    w[t % 2 == 0] *= even_factor
    cdf = np.cumsum(w)
    cdf /= cdf[-1]
    return t_lo + np.searchsorted(cdf, rng.random(n), side="right")


def tpl_fisher_sd(b, tau, n, t_max=20_000):
    """Asymptotic standard deviations of (b_hat, lam_hat), lam = 1/tau, from the expected
    information n Cov[(log t, -t)] (the law is an exponential family in (b, lam))."""
    t = np.arange(1, t_max + 1, dtype=float)
    w = t**b * np.exp(-t / tau)
    w /= w.sum()
    x = np.stack([np.log(t), -t])
    m = x @ w
    cov = (x * w) @ x.T - np.outer(m, m)
    return np.sqrt(np.diag(np.linalg.inv(n * cov)))


def positions_to_record(x):
    """(xg, springs) of positions x [n, N]."""
    return x.mean(axis=1), np.diff(x, axis=1)


# ============================================================== distributions


def test_jump_moments_known_values():
    s = np.array([0.0, 0.0, 0.0, 2.0, 2.0, 2.0])
    m = A.jump_moments(s)
    assert m.n == 6 and m.mean == 1.0
    assert m.raw_second == pytest.approx(2.0)  # <s^2>
    assert m.variance == pytest.approx(1.0)  # <(s - <s>)^2>, fig. 11
    assert m.std == pytest.approx(math.sqrt(6 / 5))
    assert A.central_second_moment(s) == pytest.approx(1.0)
    assert A.raw_second_moment(s) == pytest.approx(2.0)


def test_variance_peaks_for_bimodal_jumps_raw_moment_does_not():
    # bimodal (intermittent: half at 0, half at 3) vs continuous creep (all near 6)
    rng = np.random.default_rng(0)
    inter = np.concatenate([rng.normal(0, 0.1, 500), rng.normal(3, 0.1, 500)])
    creep = rng.normal(6, 0.1, 1000)
    assert A.central_second_moment(inter) > 10 * A.central_second_moment(creep)
    assert A.raw_second_moment(inter) < A.raw_second_moment(creep)


def test_jump_histogram_counts_and_density():
    s = np.array([0.1, 0.2, 0.6, 0.7, 0.9, 1.5])
    h = A.jump_histogram(s, bins=3, range=(0.0, 1.5))
    np.testing.assert_array_equal(h.counts, [2, 3, 1])  # 1.5 falls in the last (closed) bin
    np.testing.assert_allclose(h.centres, [0.25, 0.75, 1.25])
    assert np.sum(h.density * np.diff(h.edges)) == pytest.approx(1.0)
    h2 = A.jump_histogram(s, bins=np.array([0.0, 1.0, 2.0]))
    np.testing.assert_array_equal(h2.counts, [5, 1])


# ============================================================== periods

# threshold 0.7: C C | Q Q Q | C | Q | C C | Q Q   (|jump| = 0.7 exactly is creep; signs ignored)
HAND = np.array([1.0, -2.0, 0.0, 0.3, -0.69, 0.7, 0.1, 3.0, 3.0, 0.0, 0.2])


def test_split_periods_hand_made_sequence():
    p = A.split_periods(HAND)
    np.testing.assert_array_equal(p.quiescent, [False, True, False, True, False, True])
    np.testing.assert_array_equal(p.start, [0, 2, 5, 6, 7, 9])
    np.testing.assert_array_equal(p.length, [2, 3, 1, 1, 2, 2])
    np.testing.assert_array_equal(p.left_censored, [True, False, False, False, False, False])
    np.testing.assert_array_equal(p.right_censored, [False, False, False, False, False, True])
    np.testing.assert_array_equal(p.age(), [1, 2, 1, 2, 3, 1, 1, 1, 2, 1, 2])
    np.testing.assert_array_equal(p.period_id(), [0, 0, 1, 1, 1, 2, 3, 4, 4, 5, 5])
    q = p.durations("quiescent")
    np.testing.assert_array_equal(q.complete, [3, 1])
    np.testing.assert_array_equal(q.censored, [2])
    c = p.durations("creep")  # the first (left-cut) creep period of length 2 is dropped
    np.testing.assert_array_equal(c.complete, [1, 2])
    assert c.censored.size == 0


def test_single_period_run_gives_no_duration_and_threshold_is_a_parameter():
    p = A.split_periods(np.zeros(7))
    assert len(p) == 1 and p.left_censored[0] and p.right_censored[0]
    d = p.durations("quiescent")
    assert d.complete.size == 0 and d.censored.size == 0
    # with a larger threshold, every half-cycle of HAND but the 3.0 ones is quiescent:
    # Q(7, left-cut, dropped) C(2) Q(2, right-censored)
    q = A.durations(HAND, "quiescent", threshold=2.5)
    assert q.complete.size == 0
    np.testing.assert_array_equal(q.censored, [2])
    np.testing.assert_array_equal(A.durations(HAND, "creep", threshold=2.5).complete, [2])


def test_pool_durations():
    a = A.durations(HAND, "quiescent")
    b = A.durations(HAND[::-1], "quiescent")
    pooled = A.pool_durations([a, b])
    assert pooled.complete.size == a.complete.size + b.complete.size
    assert pooled.censored.size == a.censored.size + b.censored.size
    with pytest.raises(ValueError, match="one kind"):
        A.pool_durations([a, A.durations(HAND, "creep")])


# ============================================================== fits: geometric


def test_geometric_mle_and_ci_contain_truth():
    rng = np.random.default_rng(1)
    p = 0.2
    n = rng.geometric(p, 2000)
    f = A.fit_geometric(n)
    assert f.p == pytest.approx(n.size / n.sum())  # closed-form MLE
    assert f.p_ci[0] < p < f.p_ci[1]
    assert f.mean_ci[0] < 1 / p < f.mean_ci[1]
    sd = math.sqrt(p * p * (1 - p) / n.size)  # asymptotic sd of p_hat
    assert abs(f.p - p) < 4 * sd
    assert (f.p_ci[1] - f.p_ci[0]) == pytest.approx(2 * 1.96 * sd, rel=0.1)


def test_geometric_right_censoring_removes_the_bias():
    rng = np.random.default_rng(2)
    p = 0.1
    t = rng.geometric(p, 4000)
    c = rng.integers(1, 15, t.size)  # independent end of observation: we see min(T, C) and,
    cens = t >= c                     # if T >= C, only that T >= C (as for the last period of a run)
    obs = np.where(cens, c, t)
    assert 0.3 < cens.mean() < 0.7
    good = A.fit_geometric(obs[~cens], obs[cens])
    assert good.p_ci[0] < p < good.p_ci[1]
    naive = A.fit_geometric(obs)  # censored lengths taken as complete: too short, p too large
    dropped = A.fit_geometric(obs[~cens])  # censored lengths dropped: also too large
    assert naive.p_ci[0] > p and dropped.p_ci[0] > p
    assert good.n_censored == cens.sum() and good.n_complete == (~cens).sum()


def test_geometric_ci_coverage():
    rng = np.random.default_rng(3)
    p, reps = 0.3, 400
    hits = 0
    for _ in range(reps):
        f = A.fit_geometric(rng.geometric(p, 40))
        hits += f.p_ci[0] <= p <= f.p_ci[1]
    # binomial sd of the coverage at 0.95 with 400 replicates: 0.011
    assert 0.91 <= hits / reps <= 0.99


def test_geometric_boundaries():
    f = A.fit_geometric([1, 1, 1, 1])  # every creep period lasted one half-cycle
    assert f.p == 1.0 and f.mean == 1.0
    assert f.p_ci == pytest.approx((math.exp(-0.5 * 3.841458820694124 / 4), 1.0))
    g = A.fit_geometric([], censored=[50])  # no period ended: mean survival time unbounded
    assert g.p == 0.0 and math.isinf(g.mean) and math.isinf(g.mean_ci[1]) and g.mean_ci[0] > 1
    with pytest.raises(ValueError, match="no information"):
        A.fit_geometric([], censored=[1])


# ============================================================== fits: truncated power law


def test_tpl_normalisation_against_direct_sums_and_zeta():
    t = np.arange(1, 4_000_001, dtype=float)
    for b, tau in [(-1.5, 205.0), (-0.5, 50.0), (1.0, 30.0), (-1.2, 2e4)]:
        ref = np.log(np.sum(t**b * np.exp(-t / tau)))
        assert A.truncated_power_law_log_z(b, tau) == pytest.approx(ref, abs=1e-9)
    for b in (-1.05, -1.5, -3.0):  # pure power law: Hurwitz zeta
        assert A.truncated_power_law_log_z(b, math.inf, t_min=3) == pytest.approx(
            math.log(special.zeta(-b, 3)), abs=1e-12)
    # the survival function is the tail sum of the pmf
    grid = np.arange(1, 3000)
    pmf = np.exp(A.truncated_power_law_logpmf(grid, -1.3, 100.0))
    sf = A.truncated_power_law_sf([1, 10, 500], -1.3, 100.0)
    np.testing.assert_allclose(sf, [1.0, 1 - pmf[:9].sum(), pmf[499:].sum()], rtol=1e-9)
    # tails starting on both sides of the end of the explicitly summed range
    edge = A.fits.DIRECT_TERMS
    c = np.array([edge - 3, edge, edge + 1, edge + 2, 3 * edge])
    for b, tau in [(2.0, 5.0), (-1.3, 800.0)]:
        w = t[:20_000] ** b * np.exp(-t[:20_000] / tau)
        ref = np.array([w[k - 1:].sum() for k in c]) / w.sum()
        np.testing.assert_allclose(A.truncated_power_law_sf(c, b, tau), ref, rtol=1e-7)


def test_tpl_recovers_b_and_tau_cut():
    # tolerance: 4 asymptotic sds from the expected Fisher information of n = 3000 samples
    # (sd(b) ~ 0.019, sd(1/tau) ~ 7.7e-4 here); the profile CI must also have the Fisher width.
    b, tau, n = -1.5, 205.0, 3000
    rng = np.random.default_rng(4)
    f = A.fit_truncated_power_law(sample_tpl(b, tau, n, rng))
    sd_b, sd_lam = tpl_fisher_sd(b, tau, n)
    assert abs(f.b - b) < 4 * sd_b
    assert abs(1 / f.tau_cut - 1 / tau) < 4 * sd_lam
    assert f.b_ci[0] < b < f.b_ci[1] and f.tau_cut_ci[0] < tau < f.tau_cut_ci[1]
    assert (f.b_ci[1] - f.b_ci[0]) == pytest.approx(2 * 1.96 * sd_b, rel=0.25)
    assert not f.pure_power_law


def test_tpl_right_censoring_handled():
    b, tau, n = -1.5, 205.0, 3000
    rng = np.random.default_rng(5)
    t = sample_tpl(b, tau, n, rng)
    c = rng.integers(1, 150, n)
    cens = t >= c  # observed min(T, C); T >= C is all we know of a censored one
    obs = np.where(cens, c, t)
    assert cens.mean() > 0.05
    sd_b, sd_lam = tpl_fisher_sd(b, tau, n)
    good = A.fit_truncated_power_law(obs[~cens], obs[cens])
    assert abs(good.b - b) < 4 * sd_b and abs(1 / good.tau_cut - 1 / tau) < 4 * sd_lam
    assert good.n_censored == np.sum(cens & (obs > 1))  # T >= 1 carries no information
    dropped = A.fit_truncated_power_law(obs[~cens], ci=False)  # long periods lost: cut-off too short
    assert 1 / dropped.tau_cut - 1 / tau > 4 * sd_lam



def test_ks_distance_small_for_the_true_law_large_for_a_wrong_one():
    # n = 4000 draws: the KS distance of the true law is below the 1 % critical value
    # 1.63 / sqrt(n) = 0.026 (conservative for a discrete law); b off by 0.5 gives D > 0.1.
    rng = np.random.default_rng(11)
    t = sample_tpl(-1.5, 205.0, 4000, rng)
    true = A.fit_truncated_power_law(t, ci=False)
    assert A.ks_distance(t, true) < 1.63 / math.sqrt(t.size)

    class Law:  # the true parameters, independent of the fit
        def __init__(self, b):
            self.b = b

        def sf(self, x):
            return A.truncated_power_law_sf(x, self.b, 205.0)

    assert A.ks_distance(t, Law(-1.5)) < 1.63 / math.sqrt(t.size)
    assert A.ks_distance(t, Law(-1.0)) > 0.1
    with pytest.raises(ValueError, match="t_min"):
        A.ks_distance(t, true, t_min=10**6)


def test_select_t_min_finds_where_the_tail_law_starts():
    # A bulk of short durations (geometric, p = 0.6, kept below 10) under a truncated power law
    # b = -1.5, tau_cut = 205 that starts at t = 10: the KS choice of t_min must land near 10
    # (8 ... 14: a few durations on either side fit both laws) and the fit above it must
    # contain the truth in its 95 % CIs, while the fit from t_min = 1 fits the data worse (KS)
    # and its CI of b excludes the truth.
    rng = np.random.default_rng(12)
    bulk = rng.geometric(0.6, 20_000)
    bulk = bulk[bulk < 10][:14_000]
    tail = sample_tpl(-1.5, 205.0, 6000, rng, t_lo=10)
    t = rng.permutation(np.concatenate([bulk, tail]))
    sel = A.select_t_min(t, min_tail=200)
    assert 8 <= sel.t_min <= 14, sel.candidates
    assert sel.fit.b_ci[0] < -1.5 < sel.fit.b_ci[1]
    assert sel.fit.tau_cut_ci[0] < 205.0 < sel.fit.tau_cut_ci[1]
    assert sel.ks == min(sel.ks_values) and sel.t_min in sel.candidates
    naive = A.fit_truncated_power_law(t)
    assert not naive.b_ci[0] < -1.5 < naive.b_ci[1]
    assert A.ks_distance(t, naive) > 5 * sel.ks
    with pytest.raises(ValueError, match="min_tail"):
        A.select_t_min(t[:50], min_tail=100)

def test_tpl_pure_power_law_is_not_rejected():
    rng = np.random.default_rng(6)
    b, n = -1.8, 2000
    f = A.fit_truncated_power_law(sample_tpl(b, math.inf, n, rng, t_max=10**6))
    assert math.isinf(f.tau_cut_ci[1])  # tau_cut = inf inside the CI
    assert f.b_ci[0] < b < f.b_ci[1]
    assert f.b_ci[1] - f.b_ci[0] < 0.15


def test_tpl_ci_coverage_rough():
    b, tau, n, reps = -1.5, 205.0, 300, 20
    rng = np.random.default_rng(7)
    hb = ht = 0
    for _ in range(reps):
        f = A.fit_truncated_power_law(sample_tpl(b, tau, n, rng))
        hb += f.b_ci[0] <= b <= f.b_ci[1]
        ht += f.tau_cut_ci[0] <= tau <= f.tau_cut_ci[1]
    # nominal 0.95: P(hits <= 15 of 20) = 0.3%
    assert hb >= 16 and ht >= 16


def test_tpl_t_min_and_validation():
    rng = np.random.default_rng(8)
    x = sample_tpl(-1.5, 205.0, 3000, rng)
    f = A.fit_truncated_power_law(x, t_min=3, ci=False)
    assert f.n_complete == np.sum(x >= 3)
    assert abs(f.b + 1.5) < 0.15
    with pytest.raises(ValueError, match="at least 2"):
        A.fit_truncated_power_law([5])
    with pytest.raises(ValueError, match="all equal"):
        A.fit_truncated_power_law([4, 4, 4])
    with pytest.raises(ValueError, match="integers"):
        A.fit_truncated_power_law([1.5, 2, 3])
    with pytest.raises(ValueError, match="b < -1"):
        A.truncated_power_law_logpmf([1, 2], -0.5, math.inf)
    with pytest.raises(ValueError, match="tau_cut"):
        A.truncated_power_law_sf([1, 2], -1.5, -3.0)


# ============================================================== fits: even/odd, goodness of fit


def test_even_odd_ratio_raw_counts():
    r = A.even_odd_ratio([1, 2, 2, 3, 4, 4, 9])
    assert (r.n_even, r.n_odd) == (4, 3) and r.ratio == pytest.approx(4 / 3)
    assert r.ci[0] < 4 / 3 < r.ci[1]
    w = A.even_odd_ratio([1, 2, 2, 3, 4, 4, 9], t_lo=2, t_hi=4)
    assert (w.n_even, w.n_odd) == (4, 1)


def test_local_even_odd_ratio_recovers_imposed_excess():
    rng = np.random.default_rng(9)
    x = sample_tpl(-1.5, 205.0, 4000, rng, even_factor=1.5)
    loc = A.local_even_odd_ratio(x)
    assert loc.ci[0] < 1.5 < loc.ci[1] and loc.ci[0] > 1.2
    assert loc.ci[0] < loc.ratio < loc.ci[1] and abs(loc.ratio - 1.5) < 0.15
    raw = A.even_odd_ratio(x)  # t = 1 (odd) dominates: the raw ratio hides the excess
    assert raw.ratio < 1.0
    assert loc.ratio == pytest.approx(raw.ratio / loc.expected_ratio)
    null = A.local_even_odd_ratio(sample_tpl(-1.5, 205.0, 4000, rng))
    assert null.ci[0] < 1.0 < null.ci[1]
    # with the exact smooth law given, E_even / E_odd is that law's
    law = A.fit_truncated_power_law(x, ci=False)
    assert A.local_even_odd_ratio(x, law=law).ratio == pytest.approx(loc.ratio)


def test_binned_goodness_of_fit_accepts_truth_rejects_wrong_law():
    rng = np.random.default_rng(20)
    x = sample_tpl(-1.5, 205.0, 3000, rng)
    good = A.binned_goodness_of_fit(x, A.fit_truncated_power_law(x, ci=False), n_params=2)
    assert good.p_value > 0.001 and np.all(good.expected >= 5.0)
    assert good.observed.sum() == x.size
    assert good.expected.sum() == pytest.approx(x.size)
    bad = A.binned_goodness_of_fit(x, A.fit_geometric(x), n_params=1)
    assert bad.p_value < 1e-6


# ============================================================== profiles


def test_positions_and_displacements_round_trip():
    rng = np.random.default_rng(11)
    x = np.cumsum(rng.normal(1000, 1, (5, 30)), axis=1) + rng.normal(0, 50, (5, 1))
    xg, springs = positions_to_record(x)
    np.testing.assert_allclose(A.slider_positions(xg, springs), x, rtol=0, atol=1e-9)
    dx = A.slider_displacements(xg, springs)
    np.testing.assert_allclose(dx, np.diff(x, axis=0), atol=1e-9)
    np.testing.assert_allclose(dx.mean(axis=1), np.diff(xg), atol=1e-9)


def _moving_chain(n_half, key_dil, key_con, n=30, seed=12, flip=0.05, quiet_every=5):
    """Positions of a chain whose sliders move up above / down below the key slider after a
    dilation, down above / up below it after a contraction; some quiescent half-cycles in which
    only the end sliders move the 'wrong' way; a fraction ``flip`` of random sign errors."""
    rng = np.random.default_rng(seed)
    theta = np.where(np.arange(n_half) % 2 == 0, 0.0037, -0.0037)
    x = np.zeros((n_half, n))
    x[0] = np.arange(n) * 1000.0
    idx = np.arange(1, n + 1)
    for i in range(1, n_half):
        if theta[i] > 0:
            sign = np.where(idx < key_dil, -1.0, np.where(idx > key_dil, 1.0, 0.0))
        else:
            sign = np.where(idx < key_con, 1.0, np.where(idx > key_con, -1.0, 0.0))
        d = sign * rng.uniform(1.0, 5.0, n)
        d = np.where(rng.random(n) < flip, -d, d)
        if i % quiet_every == 0:  # quiescent: the ends move, the centre does not
            d = np.zeros(n)
            d[:3] = 0.1 * rng.uniform(size=3)
            d[-3:] = -0.1 * rng.uniform(size=3)
        x[i] = x[i - 1] + d
    return x, theta


@pytest.mark.parametrize("keys", [(8, 23), (5, 17)])
def test_key_sliders_from_displacements(keys):
    x, theta = _moving_chain(400, *keys)
    xg, springs = positions_to_record(x)
    k = A.key_sliders(xg, springs, theta)
    assert (k.dilation, k.contraction) == keys
    assert k.misfit["dilation"] < 0.3 and k.n_half_cycles["dilation"] > 100
    # using the quiescent half-cycles too still finds them (median/mean scores are robust)
    k0 = A.key_sliders(xg, springs, theta, min_jump=0.0)
    assert (k0.dilation, k0.contraction) == keys


def test_key_sliders_none_without_a_split():
    rng = np.random.default_rng(13)
    x = np.arange(30) * 1000.0 + np.cumsum(rng.uniform(1, 2, (50, 30)), axis=0)  # all slide down
    xg, springs = positions_to_record(x)
    theta = np.where(np.arange(50) % 2 == 0, 0.0037, -0.0037)
    k = A.key_sliders(xg, springs, theta)
    assert k.dilation is None and k.contraction is None


def _kinked_profile(n, key, first_group_up, s_down, s_up, s_key, base):
    """Spring lengths l_1..l_{n-1} whose slope at slider m (l_m - l_{m-1}) is one branch slope
    above the key slider, s_key at it, the other below."""
    slope = np.empty(n - 2)  # sliders 2..n-1
    for m in range(2, n):
        if m < key:
            slope[m - 2] = s_up if first_group_up else s_down
        elif m == key:
            slope[m - 2] = s_key
        else:
            slope[m - 2] = s_down if first_group_up else s_up
    return base + np.concatenate([[0.0], np.cumsum(slope)])


@pytest.mark.parametrize("keys", [(8, 23), (6, 20)])
def test_branch_slopes_and_key_sliders_from_a_kinked_linear_profile(keys):
    mu_d, tan_alpha, n = 0.5, 0.25, 30
    down, up = A.predicted_slopes(mu_d, tan_alpha)
    assert down == pytest.approx(0.5 / math.sqrt(1.0625) - 0.25 / math.sqrt(1.0625))
    assert up == pytest.approx(-0.75 / math.sqrt(1.0625))
    # the key sliders' slopes have the sign of the group below them (a sign-only rule would tie)
    dil = _kinked_profile(n, keys[0], True, down, up, 0.1, 1003.7)
    con = _kinked_profile(n, keys[1], False, down, up, -0.3, 996.3)
    springs = np.array([dil, con] * 20)
    theta = np.array([0.0037, -0.0037] * 20)
    xg = np.cumsum(np.full(40, 5.0))  # every half-cycle creeps
    k = A.key_sliders(xg, springs, theta, method="slope", mu_d=mu_d, tan_alpha=tan_alpha)
    assert (k.dilation, k.contraction) == keys
    bs = A.branch_slopes(springs, theta, mu_d, tan_alpha)
    for name, key in zip(("dilation", "contraction"), keys):
        b = bs[name]
        assert b.down_slope == pytest.approx(down) and b.up_slope == pytest.approx(up)
        others = b.sliders != key
        np.testing.assert_allclose(b.deviation[others], 0.0, atol=1e-9)
        assert abs(b.deviation[b.sliders == key][0]) > 0.1
    np.testing.assert_array_equal(bs["dilation"].direction[:keys[0] - 2], -1)  # slid up
    assert np.all(bs["dilation"].direction[keys[0] - 1:] == 1)


def test_delta_lm_of_linear_profiles_uses_the_central_springs():
    n = 30
    i = np.arange(1, n)  # spring index 1..29
    l = 1000.0 + 0.37 * i
    springs = np.array([l, l + 5.0])
    np.testing.assert_allclose(A.delta_lm(springs), [0.37, 0.37], atol=1e-12)
    # linear only on springs 9..21 (those joining sliders 9..22): the rest must not matter
    bent = np.where((i >= 9) & (i <= 21), 1000.0 - 0.2 * i, 5000.0 * np.sin(i))
    assert A.delta_lm(bent[None, :])[0] == pytest.approx(-0.2, abs=1e-12)
    assert A.delta_lm(bent[None, :], 8, 22)[0] != pytest.approx(-0.2, abs=1e-3)
    with pytest.raises(ValueError, match="last_slider"):
        A.delta_lm(springs, 9, 10)


def _ageing_series(rng, rate_q=0.01, n_periods=60):
    """jump and Delta l_m: quiescent periods in which Delta l_m grows by rate_q per half-cycle
    from a random level; creep periods in which it is flat noise. The first (left-cut) period
    is quiescent with a huge opposite trend, which must be ignored; the last (right-cut) one is
    quiescent too and is kept."""
    jump, dl = [np.zeros(30)], [5.0 - 1.0 * np.arange(30)]
    for _ in range(n_periods):
        lc = rng.integers(2, 8)
        jump.append(rng.uniform(1, 5, lc))
        dl.append(0.23 + rng.normal(0, 0.003, lc))
        lq = rng.integers(2, 40)
        jump.append(rng.uniform(0, 0.3, lq))
        dl.append(rng.normal(0.24, 0.01) + rate_q * np.arange(lq) + rng.normal(0, 0.002, lq))
    return np.concatenate(jump), np.concatenate(dl)


def test_ageing_trend_quiescent_grows_creep_flat():
    rng = np.random.default_rng(14)
    jump, dl = _ageing_series(rng)
    q = A.ageing_trend(dl, jump, "quiescent")
    assert q.ci[0] < 0.01 < q.ci[1] and q.ci[0] > 0.008
    assert q.mean_period_slope == pytest.approx(0.01, abs=3 * q.mean_period_slope_se)
    assert q.n_periods == 60  # the first period is not counted, the last (right-cut) one is
    c = A.ageing_trend(dl, jump, "creep")
    assert c.ci[0] < 0.0 < c.ci[1]
    short = A.ageing_trend(dl, jump, "quiescent", max_age=5)
    assert short.n_points < q.n_points and abs(short.slope - 0.01) < 0.002
    prof = A.age_profile(dl, jump, "quiescent", max_age=10)
    assert np.all(np.diff(prof.mean) > 0) and prof.count[0] == 60


def test_correlation_of_bivariate_normal():
    rng = np.random.default_rng(15)
    rho, n = 0.6, 400
    xy = rng.multivariate_normal([0, 0], [[1, rho], [rho, 1]], n)
    c = A.correlation(xy[:, 0], xy[:, 1])
    assert c.pearson_ci[0] < c.pearson_r < c.pearson_ci[1]
    assert c.pearson_ci[0] < rho < c.pearson_ci[1]
    # Fisher z: the CI half-width is about 1.96 (1 - rho^2) / sqrt(n)
    half_width = (c.pearson_ci[1] - c.pearson_ci[0]) / 2
    assert half_width == pytest.approx(1.96 * (1 - rho**2) / math.sqrt(n), rel=0.15)
    assert c.pearson_p < 1e-20 and c.spearman_p < 1e-20 and c.spearman_rho > 0.45
    null = A.correlation(rng.normal(size=n), rng.normal(size=n))
    assert null.pearson_p > 0.01 and null.pearson_ci[0] < 0 < null.pearson_ci[1]


def test_first_jump_pairs_hand_made():
    # HAND periods: C(0-1) Q(2-4) C(5) Q(6) C(7-8) Q(9-10)
    values = np.arange(11) * 10.0
    x, y = A.first_jump_pairs(HAND, values)
    np.testing.assert_array_equal(x, [40.0, 60.0])  # values at the last quiescent half-cycles 4, 6
    np.testing.assert_array_equal(y, [0.7, 3.0])  # jumps at the first creep half-cycles 5, 7
    # a run starting quiescent: its first (left-cut) quiescent period still gives a pair
    x2, y2 = A.first_jump_pairs(HAND[2:], values[2:])
    np.testing.assert_array_equal(x2, [40.0, 60.0])
    with pytest.raises(ValueError, match="at least 4"):
        A.first_jump_correlation(HAND, values)


def test_first_jump_correlation_detects_a_planted_dependence():
    rng = np.random.default_rng(16)
    jump, dl = [], []
    for _ in range(200):
        lq = rng.integers(2, 10)
        end_level = rng.normal(0.25, 0.01)
        jump.append(rng.uniform(0, 0.3, lq))
        dl.append(np.full(lq, end_level))
        jump.append(np.concatenate([[1.0 + 200.0 * (end_level - 0.25) + rng.uniform(0.0, 3.0)],
                                    rng.uniform(1, 3, 2)]))
        dl.append(rng.normal(0.23, 0.01, 3))
    c = A.first_jump_correlation(np.concatenate(jump), np.concatenate(dl))
    assert c.n == 200 and c.pearson_r > 0.4 and c.pearson_p < 1e-8 and c.slope > 0


# ============================================================== scan


def test_batch_means_se_iid_and_correlated():
    rng = np.random.default_rng(17)
    n = 40_000
    iid = rng.normal(0, 1, n)
    assert A.batch_means_se(iid) == pytest.approx(1 / math.sqrt(n), rel=0.4)
    # AR(1), unit innovations: var = 1 / (1 - phi^2), SE of the mean = sqrt(var (1 + phi) / (1 - phi) / n)
    phi = 0.9
    e = rng.normal(0, 1, n)
    ar = np.empty(n)
    ar[0] = e[0]
    for i in range(1, n):
        ar[i] = phi * ar[i - 1] + e[i]
    true_se = math.sqrt(1 / (1 - phi**2) * (1 + phi) / (1 - phi) / n)
    assert A.batch_means_se(ar) == pytest.approx(true_se, rel=0.4)
    assert ar.std() / math.sqrt(n) < 0.4 * true_se  # the naive SE would be far too small
    with pytest.raises(ValueError, match="at least 40"):
        A.batch_means_se(np.ones(30))


def test_scan_table_against_eq11():
    rng = np.random.default_rng(18)
    p = ChainParams()
    runs = [
        {"two_amp": 0.009, "jump": rng.normal(12.0, 1.0, 2000), "params": p},
        {"two_amp": 0.0074, "jump": np.concatenate([np.zeros(1500), rng.normal(3, 1, 500)]),
         "N": 30, "l0": 1000.0, "tan_alpha": 0.25, "mu_d": 0.5, "mu_s": 0.6},
        {"two_amp": 0.008, "jump": rng.normal(5.0, 1.0, 2000), "params": p.replace(mu_s=0.7)},
    ]
    t = A.scan_table(runs)
    assert len(t) == 3
    np.testing.assert_allclose(t.two_amp, [0.0074, 0.009, 0.008])  # sorted by (..., mu_s, 2A)
    np.testing.assert_allclose(t.mu_s, [0.6, 0.6, 0.7])
    assert t.two_amp_critical[0] == pytest.approx(7.276e-3, abs=1e-6)
    assert t.eq11[1] == pytest.approx(7500 * (0.009 - p.two_amp_critical))
    assert t.rest_fraction[0] == pytest.approx(0.75, abs=0.01)
    assert t.v_g[1] == pytest.approx(12.0, abs=4 * t.v_g_se[1]) and t.v_g_se[1] > 0
    assert t.variance[0] > t.variance[1]  # the bimodal (intermittent) run has the larger variance
    sub = t.select(mu_s=0.6)
    assert len(sub) == 2 and sub.rows()[0]["two_amp"] == 0.0074
    with pytest.raises(ValueError, match="missing"):
        A.scan_table([{"two_amp": 0.008, "jump": np.ones(100), "N": 30}])


# ============================================================== validation


@pytest.mark.parametrize("call, match", [
    (lambda: A.jump_moments([1.0, np.nan]), "finite"),
    (lambda: A.jump_moments(np.ones((3, 2))), "1-D"),
    (lambda: A.jump_moments([]), "at least 1"),
    (lambda: A.split_periods([1.0, 2.0], threshold=0.0), "threshold"),
    (lambda: A.split_periods([1.0, 2.0], threshold=np.inf), "threshold"),
    (lambda: A.durations([1.0, 2.0], "rest"), "kind"),
    (lambda: A.fit_geometric([0, 2]), ">= 1"),
    (lambda: A.fit_geometric([2, 3], level=1.0), "level"),
    (lambda: A.dilation_mask([0.0037, 0.0]), "nonzero"),
    (lambda: A.slider_positions([1.0, 2.0], np.ones((3, 4))), "one entry per half-cycle"),
    (lambda: A.key_sliders([0.0, 1.0], np.ones((2, 4)), [1.0, -1.0], method="slope"), "mu_d"),
    (lambda: A.key_sliders([0.0, 1.0], np.ones((2, 4)), [1.0, -1.0], method="x"), "method"),
    (lambda: A.predicted_slopes(0.0, 0.25), "mu_d"),
    (lambda: A.ageing_trend(np.ones(5), np.zeros(5)), "at least 2"),
    (lambda: A.ageing_trend(np.ones(4), np.zeros(5)), "one entry per half-cycle"),
    (lambda: A.correlation([1, 2, 3, 4], [1, 2, 3]), "same length"),
    (lambda: A.correlation([1, 1, 1, 1], [1, 2, 3, 4]), "constant"),
    (lambda: A.jump_histogram([1.0, 2.0], bins=0), "bins"),
    (lambda: A.even_odd_ratio([3, 5], t_lo=6, t_hi=9), "no value"),
    (lambda: A.run_statistics(np.ones(100), 0.008, {"N": 30}), "ChainParams"),
])
def test_validation_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()
