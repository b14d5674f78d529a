"""Validation of the exact (time-step-free) solver: against closed forms, against the Verlet
solver as dt -> 0, and against the Verlet solver's statistics over long runs (slow)."""

import math

import numpy as np
import pytest

from slider_env import Chain, ChainParams, ChainState, RearrangementError
from slider_env.chain import initial_state
from slider_env.physics import layout as L
from slider_env.physics.driving import critical_step
from slider_env.physics.modes import DD, FD, FF, build_tables, mode_shapes, stiffness
from slider_env.simulate import simulate

P = ChainParams()


# ---------------------------------------------------------------------------- modes
@pytest.mark.parametrize("kind", [DD, FD, FF])
@pytest.mark.parametrize("m", [1, 2, 3, 7, 30])
def test_closed_form_modes_diagonalise_the_cluster_stiffness(kind, m):
    if kind == FF and m == 1:
        pytest.skip("a whole chain has N >= 2 sliders")
    om, q = mode_shapes(kind, m)
    k = stiffness(kind, m)
    np.testing.assert_allclose(q.T @ q, np.eye(m), atol=1e-12)
    np.testing.assert_allclose(q.T @ k @ q, np.diag(om**2), atol=1e-12)
    np.testing.assert_allclose(np.sort(om**2), np.linalg.eigvalsh(k), atol=1e-12)
    assert np.all(np.diff(om) >= 0)


def test_tables_index_every_cluster_shape():
    n = 6
    qtab, omtab, qoff, woff = build_tables(n)
    for kind, sizes in ((DD, range(1, n - 1)), (FD, range(1, n)), (FF, [n])):
        for m in sizes:
            om, q = mode_shapes(kind, m)
            np.testing.assert_array_equal(qtab[qoff[kind, m]:qoff[kind, m] + m * m], q.ravel())
            np.testing.assert_array_equal(omtab[woff[kind, m]:woff[kind, m] + m], om)


# ---------------------------------------------------------------------------- closed forms
def _rest_chain(p, tension=0.0):
    """A chain at theta = 0 with every spring at tension T: interior forces sin a, ends s +- T."""
    u = np.arange(p.n_sliders) * tension
    return ChainState(u, 0.0, 0.0)


@pytest.mark.parametrize("solver", ["exact", "verlet"])
def test_single_slider_between_two_resting_ones(solver):
    """Slider k slides down with v0 between resting neighbours: x'' = -2 (x - x_c) with
    x_c = x0 + (F - mu_d c)/2, so it stops at x_c + R, R = |(x0 - x_c, v0/sqrt 2)|, and the
    friction dissipates mu_d c (x_stop - x0). v0 = 0.3 keeps the neighbours at rest."""
    p = P.replace(solver=solver, dt=1e-4)
    c = Chain(p, state=_rest_chain(p))
    k, v0 = 12, 0.3
    x0 = c.state.u[k]
    f = p.sin_alpha                       # net force on an interior slider of an unstressed chain
    acc0 = f - p.dynamic_friction
    xc = x0 + acc0 / 2.0
    r = math.hypot(x0 - xc, v0 / math.sqrt(2.0))
    sliding = np.zeros(p.n_sliders, dtype=np.int64)
    vel = np.zeros(p.n_sliders)
    sliding[k], vel[k] = 1, v0
    rec = c.rearrange(sliding, vel)
    u = c.state.u
    tol = 1e-12 if solver == "exact" else 1e-7
    assert u[k] - x0 == pytest.approx(xc + r - x0, abs=tol)
    others = np.delete(np.arange(p.n_sliders), k)
    np.testing.assert_array_equal(u[others], _rest_chain(p).u[others])
    assert rec["dissipation"] == pytest.approx(p.dynamic_friction * (u[k] - x0), abs=tol)
    assert (rec["stops"], rec["starts"]) == (1.0, 0.0)
    # time to the stop: (pi - phi) / omega with the phase of (x0 - x_c, v0/omega)
    omega = math.sqrt(2.0)
    phi = math.atan2(v0 / omega, -(x0 - xc))
    assert rec["slide_time"] == pytest.approx((math.pi - phi) / omega, abs=1e-9 if solver == "exact" else 2e-4)


@pytest.mark.parametrize("solver", ["exact", "verlet"])
def test_whole_chain_sliding_rigidly(solver):
    """Every spring at rest length and every slider sliding down at v0: the chain moves as a
    rigid body decelerating at mu_d cos a - sin a, so each slider stops after
    v0^2 / (2 (mu_d c - s)), all at the same time v0 / (mu_d c - s) (simultaneous events)."""
    p = P.replace(solver=solver, dt=1e-4)
    c = Chain(p, state=_rest_chain(p))
    v0 = 0.8
    decel = p.dynamic_friction - p.sin_alpha
    rec = c.rearrange(np.ones(p.n_sliders, dtype=np.int64), np.full(p.n_sliders, v0))
    tol = 1e-10 if solver == "exact" else 1e-6
    np.testing.assert_allclose(c.state.u, v0**2 / (2 * decel), atol=tol)
    assert rec["slide_time"] == pytest.approx(v0 / decel, abs=1e-9 if solver == "exact" else 2e-4)
    assert rec["stops"] == p.n_sliders
    assert rec["dissipation"] == pytest.approx(p.dynamic_friction * p.n_sliders * v0**2 / (2 * decel), rel=1e-9 if solver == "exact" else 1e-5)


def _two_slider_reference(state, p, targets):
    """Independent closed-form N = 2 model. T = x1 - x0 - l0 (1 + theta); F_0 = s + T, F_1 = s - T.
    Rising theta lowers T; at T = s - fs slider 1 slides down by 2 (fs - fd) (a half-oscillation
    about T = s - fd) and sticks at T = s + fs - 2 fd. Falling theta raises T; at T = fs - s
    slider 0 slides down by 2 (fs - fd) and sticks at T = 2 fd - fs - s. Returns the jumps."""
    s, fs, fd, l0 = p.sin_alpha, p.static_threshold, p.dynamic_friction, p.l0
    x = state.u.copy()
    th = state.theta
    jumps = []
    for tg in targets:
        x_start = x.mean()
        while th != tg:
            t_now = x[1] - x[0] - l0 * th
            if tg > th:
                need = (t_now - (s - fs)) / l0            # dtheta until slider 1 starts
                if th + need >= tg:
                    th = tg
                    break
                th += need
                x[1] += 2 * (fs - fd)
            else:
                need = ((fs - s) - t_now) / l0            # |dtheta| until slider 0 starts
                if th - need <= tg:
                    th = tg
                    break
                th -= need
                x[0] += 2 * (fs - fd)
        jumps.append(x.mean() - x_start)
    return np.array(jumps)


@pytest.mark.parametrize("solver", ["exact", "verlet"])
def test_two_sliders_against_closed_form(solver):
    p = ChainParams(n_sliders=2, l0=100.0, solver=solver, dt=1e-3)
    st = initial_state(p, seed=3)
    targets = np.array([0.005, -0.005] * 6)
    got = Chain(p, state=st).run(targets)[0][:, L.R_JUMP]
    ref = _two_slider_reference(st, p, targets)
    np.testing.assert_allclose(got, ref, atol=1e-10 if solver == "exact" else 1e-6)
    assert np.all(ref[2:] > 0)


def _batch_means(x, nb=20):
    """(mean, standard error from nb batch means): the jumps are correlated in time."""
    b = x[: len(x) // nb * nb].reshape(nb, -1).mean(axis=1)
    return float(x.mean()), float(b.std(ddof=1) / np.sqrt(nb))


def test_quasi_static_limit_is_the_limit_of_mu_s_to_mu_d():
    """The mu_s = mu_d solver is the limit of the dynamics as mu_s -> mu_d: at 2A = 0.009 the
    mean creep of the dynamic chain exceeds eq. 11 (exact at mu_s = mu_d) by an amount that
    shrinks with mu_s - mu_d, roughly in proportion. Measured (seed 1, batch-means errors):
    0.114 +- 0.029 over 800 half-cycles at mu_s = 0.55 and 0.0225 +- 0.0097 over 200 at 0.51
    (seeds 2, 3: 0.119 / 0.024 and 0.087 / 0.022). The bands below are about 3 errors wide."""
    qs = simulate(ChainParams(mu_s=0.5), 0.009, 50, warmup=50, seed=1).records.jump.mean()
    assert qs == pytest.approx(P.eq11_creep(0.009), rel=1e-8)
    d0, s0 = _batch_means(simulate(ChainParams(mu_s=0.55), 0.009, 800, warmup=50, seed=1).records.jump)
    d1, s1 = _batch_means(simulate(ChainParams(mu_s=0.51), 0.009, 200, warmup=50, seed=1).records.jump)
    d0 -= qs
    d1 -= qs
    assert 0.03 < d0 < 0.3 and -0.01 < d1 < 0.06
    assert d1 < 0.5 * d0 and d0 - d1 > 2.0 * np.hypot(s0, s1)


def test_state_exactly_at_threshold():
    """An end slider exactly at |F_0| = mu_s cos a is at rest (the test is |F| <= mu_s c);
    driving theta towards it starts a rearrangement at once (critical step 0), driving away
    starts none."""
    p = P
    fs = p.static_threshold
    forces = np.full(p.n_sliders, 0.5 * fs)
    forces[0] = -fs                                       # exactly at the threshold
    forces[-1] = p.n_sliders * p.sin_alpha - forces[:-1].sum()
    assert abs(forces[-1]) < fs
    tension = np.cumsum(forces[:-1] - p.sin_alpha)       # T_i = sum_{n <= i} (F_n - sin a)
    u = np.concatenate(([0.0], np.cumsum(tension)))
    st = ChainState(u, 0.0, 0.0)
    f0 = p.sin_alpha + (u[1] - u[0])
    assert abs(f0 + fs) < 1e-15
    x, which = critical_step(u, 0.0, 1.0, p.sin_alpha, fs, p.l0)
    assert x <= 1e-15 and which == 1
    c = Chain(p, state=st)
    rec = c.half_cycle(1e-6)                              # dilation: slider 0 slides up
    assert rec["rearrangements"] >= 1 and c.state.u[0] < u[0]
    c2 = Chain(p, state=st)
    rec2 = c2.half_cycle(-1e-6)                           # contraction: F_0 rises, no start
    assert rec2["rearrangements"] == 0 and np.array_equal(c2.state.u, u)


def test_rearrangement_time_bound_raises_with_state():
    p = P.replace(max_rearrangement_time=1.0)
    c = Chain(p, seed=1)
    with pytest.raises(RearrangementError) as e:
        c.run(np.array([0.0037, -0.0037]))
    err = e.value
    assert err.status == L.ERR_TIME and "max_rearrangement_time" in str(err)
    assert err.state.u.shape == (30,) and np.all(np.isfinite(err.state.u))
    assert np.count_nonzero(err.sliding) > 0


def test_energy_balance_closes_to_1e9_over_a_long_run():
    """MODEL.md: W = Delta E_el - sin a sum Delta x + D. 3000 half-cycles near threshold."""
    s = simulate(P, 0.0076, 3000, warmup=100, seed=2).records.summary()
    assert s["energy_balance_relative"] < 1e-9


# ---------------------------------------------------------------------------- Verlet -> exact
def _busy_rearrangement(min_events=40):
    """A state (seeded, deterministic) whose next rearrangement has >= min_events events."""
    st = simulate(P, 0.0076, 0, warmup=50, seed=4).final_state
    c = Chain(P, state=st)
    sigma = -1.0 if st.theta > 0 else 1.0
    for _ in range(2000):
        s0 = c.state
        x, _w = critical_step(s0.u, s0.theta, sigma, P.sin_alpha, P.static_threshold, P.l0)
        target = s0.theta + sigma * (x + 1e-9)
        if abs(target) > 0.0038:
            sigma = -sigma
            continue
        rec = c.half_cycle(target)
        if rec["rearrangements"] == 1 and rec["events"] >= min_events:
            return s0, target, rec
    raise AssertionError("no busy rearrangement found")


def test_verlet_converges_to_exact_at_second_order():
    """One rearrangement with >= 40 events (several sliders, stops, reversals and starts):
    max |x_verlet - x_exact| falls like dt^2 (velocity Verlet with interpolated events).
    Measured orders 1.8-2.2; accepted 1.6-2.6 on each halving of dt."""
    s0, target, rec = _busy_rearrangement()
    ce = Chain(P, state=s0)
    ce.half_cycle(target)
    errs = []
    for dt in (2e-3, 1e-3, 5e-4):
        cv = Chain(P.replace(solver="verlet", dt=dt), state=s0)
        rv = cv.half_cycle(target)
        assert rv["events"] == rec["events"]
        errs.append(np.abs(cv.state.u - ce.state.u).max())
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 1.6) & (orders < 2.6)), (errs, orders)
    assert errs[-1] < 1e-6


# ---------------------------------------------------------------------------- statistics (slow)
def _stats(params, two_amp, seeds, n, warmup):
    out = []
    for seed in seeds:
        st = simulate(P, two_amp, 0, warmup=warmup, seed=seed).final_state   # same start for both
        r = simulate(params, two_amp, n, state=st).records
        j = r.jump
        out.append([j.mean(), j.std(), np.mean(np.abs(j) < 0.7), r.rearrangements.mean()])
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize("two_amp, n", [(0.0074, 600), (0.0076, 400), (0.009, 150), (0.013, 60)])
def test_exact_statistics_match_verlet(two_amp, n):
    """Jump mean and std, rest fraction and rearrangements per half-cycle agree between the
    exact solver and Verlet at dt = 1e-3. Each solver runs 8 seeds from the same warmed-up
    states; trajectories decorrelate within ~10 half-cycles (chaos), so the seeds' run means
    are independent samples: the difference of the two 8-seed means must lie within 4 standard
    errors of the difference (plus 1e-3 absolute for quantities with zero spread)."""
    seeds = range(11, 19)
    a = _stats(P, two_amp, seeds, n, 200)
    b = _stats(P.replace(solver="verlet", dt=1e-3), two_amp, seeds, n, 200)
    diff = a.mean(0) - b.mean(0)
    se = np.sqrt(a.var(0, ddof=1) / len(a) + b.var(0, ddof=1) / len(b))
    assert np.all(np.abs(diff) <= 4 * se + 1e-3), (diff, se)
