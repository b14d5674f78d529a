"""Maximum-likelihood fits of period durations, with confidence intervals and right-censoring.

* Creep durations (fig. 5): geometric law (the discrete exponential),
  P(n) = p (1 - p)^(n - 1), n = 1, 2, ...; mean survival time 1/p.
* Quiescent durations (fig. 6): discrete power law with exponential cut-off,
  P(t) = t^b exp(-t / tau_cut) / Z(b, tau_cut), t = t_min, t_min + 1, ...
* The even/odd oscillation of the quiescent durations (fig. 6), raw and relative to a smooth law.
* A binned goodness-of-fit test (observed against expected counts in logarithmic bins).

A right-censored length c (the last period of a run, see ``periods``) enters every likelihood
through the survival function S(c) = P(T >= c). Confidence intervals are profile-likelihood
(likelihood-ratio) intervals: {theta : 2 [l(theta_hat) - l_profile(theta)] <= chi2_1(level)}.
Least-squares fits of log histograms are deliberately not offered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from .distributions import as_durations, check_int, check_level, check_real

# ======================================================================== geometric law


@dataclass(frozen=True)
class GeometricFit:
    """MLE of the geometric law P(n) = p (1 - p)^(n - 1), n >= 1.

    Attributes:
        p: per-half-cycle stopping probability, p_hat = k / (k + D) with k complete durations
            and D = sum(n_i - 1) + sum(c_j - 1) over complete n_i and censored c_j.
        p_ci: likelihood-ratio confidence interval of p.
        mean: mean survival time 1/p (half-cycles); inf if no period ended (k = 0).
        mean_ci: (1/p_hi, 1/p_lo).
        n_complete, n_censored: numbers of complete and right-censored durations.
        loglik: maximised log-likelihood.
        level: confidence level.
    """

    p: float
    p_ci: tuple
    mean: float
    mean_ci: tuple
    n_complete: int
    n_censored: int
    loglik: float
    level: float

    def pmf(self, n) -> np.ndarray:
        """P(T = n) = p (1 - p)^(n - 1) (0 below n = 1)."""
        n = np.asarray(n, dtype=float)
        return np.where(n >= 1, self.p * (1.0 - self.p) ** np.maximum(n - 1.0, 0.0), 0.0)

    def sf(self, n) -> np.ndarray:
        """P(T >= n) = (1 - p)^(n - 1) for n >= 1 (1 below)."""
        n = np.asarray(n, dtype=float)
        return np.where(n >= 1, (1.0 - self.p) ** np.maximum(n - 1.0, 0.0), 1.0)


def _geom_loglik(p: float, k: int, d: float) -> float:
    """l(p) = k log p + D log(1 - p), with 0 log 0 = 0."""
    out = 0.0
    if k:
        out += k * math.log(p) if p > 0 else -math.inf
    if d:
        out += d * math.log1p(-p) if p < 1 else -math.inf
    return out


def fit_geometric(complete, censored=(), level: float = 0.95) -> GeometricFit:
    """MLE and likelihood-ratio CI of the geometric law of creep durations (fig. 5).

    l(p) = sum_i log[p (1-p)^(n_i - 1)] + sum_j log[(1-p)^(c_j - 1)] = k log p + D log(1 - p),
    so p_hat = k / (k + D); the CI solves 2 [l(p_hat) - l(p)] = chi2_1(level) on each side of
    p_hat (closed-form bounds at p_hat = 0 or 1). Needs at least one duration > 1 or one
    complete duration.
    """
    n = as_durations(complete, "complete")
    c = as_durations(censored, "censored")
    level = check_level(level)
    k = int(n.size)
    d = float(np.sum(n - 1) + np.sum(c - 1))
    if k == 0 and d == 0:
        raise ValueError("complete and censored carry no information: need at least one complete "
                         "duration or one censored length > 1")
    p_hat = k / (k + d)
    l_hat = _geom_loglik(p_hat, k, d)
    drop = 0.5 * stats.chi2.ppf(level, 1)

    def g(p):
        return _geom_loglik(p, k, d) - (l_hat - drop)

    if k == 0:
        lo, hi = 0.0, -math.expm1(-drop / d)
    elif d == 0:
        lo, hi = math.exp(-drop / k), 1.0
    else:
        lo = optimize.brentq(g, 1e-300, p_hat, xtol=1e-14 * p_hat, rtol=1e-12)
        hi = optimize.brentq(g, p_hat, 1.0 - 1e-16, xtol=1e-14, rtol=1e-12)
    mean = 1.0 / p_hat if p_hat > 0 else math.inf
    mean_ci = (1.0 / hi, 1.0 / lo if lo > 0 else math.inf)
    return GeometricFit(p_hat, (lo, hi), mean, mean_ci, k, int(c.size), l_hat, level)


# ======================================================================== truncated power law
#: Terms of Z summed explicitly (t = t_min ... t_min + DIRECT_TERMS - 1); beyond, Euler-Maclaurin.
DIRECT_TERMS = 512
#: Search range of the exponent b.
B_BOUNDS = (-10.0, 10.0)
#: Largest cut-off rate 1/tau_cut searched (tau_cut >= 0.1 half-cycle).
LAM_MAX = 10.0


_GL_X, _GL_W = np.polynomial.legendre.leggauss(96)


def _log_j(b: float, x: float) -> float:
    """log J, J = int_0^inf exp((b+1) y - x (e^y - 1)) dy, so that int_a^inf t^b e^{-lam t} dt
    = a^{b+1} e^{-lam a} J with x = lam a. The integrand is log-concave: 96-point Gauss-Legendre
    on each side of its peak, up to where it has fallen by e^{-60} (relative error ~1e-11)."""
    s = b + 1.0
    if x == 0.0:
        return -math.log(-s) if s < 0 else math.inf
    y_peak = math.log(s / x) if s > x else 0.0

    def g(y):
        return s * y - x * np.expm1(y)

    g_peak = float(g(y_peak))
    y_hi = y_peak + 1.0
    while g(y_hi) > g_peak - 60.0:
        y_hi = y_peak + 2.0 * (y_hi - y_peak)
    total = 0.0
    for lo, hi in ((0.0, y_peak), (y_peak, y_hi)):
        if hi > lo:
            y = 0.5 * (hi - lo) * _GL_X + 0.5 * (hi + lo)
            total += 0.5 * (hi - lo) * float(np.dot(_GL_W, np.exp(g(y) - g_peak)))
    return g_peak + math.log(total)


def _log_far_tail(a: int, b: float, lam: float, log_floor: float = -math.inf) -> float:
    """log sum_{t >= a} t^b e^{-lam t} for a >= DIRECT_TERMS (Euler-Maclaurin up to the third
    derivative, or an explicit sum when lam > 0.5, where the terms fall by e^{-lam} per step).
    Returns -inf, without computing it, if an upper bound of the sum is below exp(log_floor)."""
    log_fa = b * math.log(a) - lam * a
    if log_floor > -math.inf:
        bounds = []
        if b < -1.0:  # sum_{t>=a} t^b e^{-lam t} <= a^b (1 + a / (-b - 1))
            bounds.append(b * math.log(a) + math.log1p(a / (-b - 1.0)))
        if lam > 0 and b / a < 0.5 * lam:  # the terms fall at least by e^{-lam/2} per step
            bounds.append(log_fa - math.log(-math.expm1(-0.5 * lam)))
        if bounds and min(bounds) < log_floor:
            return -math.inf
    if lam > 0.5:
        k = np.arange(int(80.0 / lam) + 2, dtype=float)
        r = np.exp(b * np.log1p(k / a) - lam * k).sum()
        return log_fa + math.log(r)
    log_j = _log_j(b, lam * a)
    if not math.isfinite(log_j):
        return math.inf
    d = b / a - lam  # f1/f; f3/f = d^3 - 3 d b/a^2 + 2 b/a^3 (fk: k-th derivative)
    d3 = d**3 - 3.0 * d * b / a**2 + 2.0 * b / a**3
    r = a * math.exp(log_j) + 0.5 - d / 12.0 + d3 / 720.0
    return log_fa + math.log(r)


class _TPL:
    """Log-likelihood of the discrete truncated power law for fixed data (sufficient statistics)."""

    def __init__(self, complete: np.ndarray, censored: np.ndarray, t_min: int):
        self.t_min = t_min
        self.n_c = complete.size
        self.s_log = float(np.sum(np.log(complete)))
        self.s_t = float(np.sum(complete, dtype=float))
        self.cens = censored.astype(np.int64)
        self.grid = np.arange(t_min, t_min + DIRECT_TERMS, dtype=float)
        self.log_grid = np.log(self.grid)
        self.m = t_min + DIRECT_TERMS
        longest = max([t_min, *complete.tolist(), *censored.tolist()])
        #: smallest positive cut-off rate searched: tau_cut up to 1e3 x the longest duration
        self.lam_lo = 1e-3 / longest

    def log_tails(self, b: float, lam: float, points: np.ndarray) -> np.ndarray:
        """log S_unnorm(c) = log sum_{t >= c} t^b e^{-lam t} at each c in ``points`` (>= t_min)."""
        if lam == 0.0 and b >= -1.0:
            return np.full(points.size, math.inf)
        logf = b * self.log_grid - lam * self.grid
        mx = float(logf.max())
        rc = np.cumsum(np.exp(logf - mx)[::-1])[::-1]  # rc[j] e^mx = sum over grid[j:]
        out = np.empty(points.size)
        near = points < self.m
        with np.errstate(divide="ignore"):
            out[near] = np.log(rc[points[near] - self.t_min]) + mx
        for i in np.flatnonzero(near & (out < mx - 690.0)):  # underflowed: rescale locally
            seg = logf[points[i] - self.t_min:]
            m_c = float(seg.max())
            out[i] = m_c + math.log(float(np.exp(seg - m_c).sum()))
        if near.any():
            # the tail beyond the grid, skipped if below 1e-17 of every direct sum it joins
            far = _log_far_tail(self.m, b, lam, log_floor=float(out[near].min()) - 40.0)
            out[near] = np.logaddexp(out[near], far)
        for i in np.flatnonzero(~near):
            out[i] = _log_far_tail(int(points[i]), b, lam)
        return out

    def loglik(self, b: float, lam: float) -> float:
        """l = b sum log t_i - lam sum t_i - n log Z + sum_j [log S(c_j) - log Z]."""
        pts = np.concatenate([[self.t_min], self.cens]).astype(np.int64)
        lt = self.log_tails(b, lam, pts)
        log_z = lt[0]
        if not math.isfinite(log_z):
            return -math.inf
        return (b * self.s_log - lam * self.s_t - self.n_c * log_z
                + float(np.sum(lt[1:] - log_z)))

    # ------------------------------------------------------------ profiles
    def profile_b(self, b: float):
        """(max_lam l(b, lam), lam_hat(b)), lam over {0 if b < -1} U [lam_lo, LAM_MAX]."""
        u_lo, u_hi = math.log(self.lam_lo), math.log(LAM_MAX)
        res = optimize.minimize_scalar(lambda u: -self.loglik(b, math.exp(u)), bounds=(u_lo, u_hi),
                                       method="bounded", options={"xatol": 1e-7})
        best_l, best_lam = -res.fun, math.exp(res.x)
        for u in (u_lo, u_hi):
            val = self.loglik(b, math.exp(u))
            if val > best_l:
                best_l, best_lam = val, math.exp(u)
        if b < -1.0:
            val = self.loglik(b, 0.0)
            if val >= best_l:
                best_l, best_lam = val, 0.0
        return best_l, best_lam

    def profile_lam(self, lam: float):
        """(max_b l(b, lam), b_hat(lam)); for lam = 0 the exponent is restricted to b < -1."""
        lo, hi = B_BOUNDS
        if lam == 0.0:
            hi = -1.0 - 1e-9
        res = optimize.minimize_scalar(lambda b: -self.loglik(b, lam), bounds=(lo, hi),
                                       method="bounded", options={"xatol": 1e-7})
        return -res.fun, res.x


@dataclass(frozen=True)
class TruncatedPowerLawFit:
    """MLE of P(t) = t^b exp(-t/tau_cut) / Z(b, tau_cut), t >= t_min.

    Attributes:
        b: exponent.
        tau_cut: cut-off time (half-cycles); inf for a pure power law (then b < -1).
        b_ci, tau_cut_ci: profile-likelihood confidence intervals (a bound equal to an end of
            ``B_BOUNDS`` or ``tau_cut = inf`` means the interval is open on that side).
        loglik: maximised log-likelihood.
        n_complete, n_censored: durations used (>= t_min).
        t_min: smallest duration of the support.
        level: confidence level.
    """

    b: float
    tau_cut: float
    b_ci: tuple
    tau_cut_ci: tuple
    loglik: float
    n_complete: int
    n_censored: int
    t_min: int
    level: float

    @property
    def pure_power_law(self) -> bool:
        return math.isinf(self.tau_cut)

    def logpmf(self, t) -> np.ndarray:
        return truncated_power_law_logpmf(t, self.b, self.tau_cut, self.t_min)

    def pmf(self, t) -> np.ndarray:
        return np.exp(self.logpmf(t))

    def sf(self, t) -> np.ndarray:
        return truncated_power_law_sf(t, self.b, self.tau_cut, self.t_min)


def _rate(b: float, tau_cut: float) -> float:
    b = check_real(b, "b", *B_BOUNDS)
    tau = check_real(tau_cut, "tau_cut", 0.0, math.inf, lo_open=True)
    lam = 0.0 if math.isinf(tau) else 1.0 / tau
    if lam == 0.0 and b >= -1.0:
        raise ValueError(f"b must satisfy b < -1 for a pure power law (tau_cut = inf), got b={b!r}")
    return lam


def truncated_power_law_log_z(b: float, tau_cut: float, t_min: int = 1) -> float:
    """log Z(b, tau_cut) = log sum_{t >= t_min} t^b exp(-t/tau_cut) (tau_cut = inf allowed if b < -1).

    The first ``DIRECT_TERMS`` terms are summed; the rest by Euler-Maclaurin on
    int t^b e^{-t/tau} dt (relative error < 1e-10).
    """
    lam = _rate(b, tau_cut)
    t_min = check_int(t_min, "t_min", 1)
    m = _TPL(np.zeros(0), np.zeros(0, np.int64), t_min)
    return float(m.log_tails(b, lam, np.array([t_min]))[0])


def truncated_power_law_logpmf(t, b: float, tau_cut: float, t_min: int = 1) -> np.ndarray:
    """log P(t) = b log t - t/tau_cut - log Z for integer t >= t_min (-inf below t_min)."""
    lam = _rate(b, tau_cut)
    t_min = check_int(t_min, "t_min", 1)
    t = np.asarray(t, dtype=float)
    log_z = truncated_power_law_log_z(b, tau_cut, t_min)
    with np.errstate(divide="ignore"):
        out = b * np.log(np.maximum(t, 1.0)) - lam * t - log_z
    return np.where(t >= t_min, out, -np.inf)


def truncated_power_law_sf(t, b: float, tau_cut: float, t_min: int = 1) -> np.ndarray:
    """Survival function S(t) = P(T >= t) = sum_{u >= t} P(u) (1 for t <= t_min)."""
    lam = _rate(b, tau_cut)
    t_min = check_int(t_min, "t_min", 1)
    t = np.asarray(t, dtype=float)
    pts = np.maximum(np.ceil(t.ravel()), t_min).astype(np.int64)
    m = _TPL(np.zeros(0), np.zeros(0, np.int64), t_min)
    lt = m.log_tails(b, lam, np.concatenate([[t_min], pts]))
    return np.exp(lt[1:] - lt[0]).reshape(t.shape)


def _lr_bounds(f, x_hat: float, f_hat: float, drop: float, lo: float, hi: float, step: float):
    """Points on each side of x_hat where f falls to f_hat - drop (None if f stays above until
    the search limit lo/hi). f is a profile log-likelihood."""
    target = f_hat - drop
    out = []
    for direction, limit in ((-1.0, lo), (1.0, hi)):
        inner, h, root = x_hat, step, None
        while True:
            outer = x_hat + direction * h
            if (outer - limit) * direction >= 0:
                outer = limit
            if f(outer) < target:
                a, c = sorted((inner, outer))
                root = optimize.brentq(lambda x: f(x) - target, a, c, xtol=1e-6, rtol=1e-9)
                break
            if outer == limit:
                break
            inner, h = outer, 2.0 * h
        out.append(root)
    return out


def fit_truncated_power_law(complete, censored=(), t_min: int = 1, level: float = 0.95,
                            ci: bool = True) -> TruncatedPowerLawFit:
    """MLE of the discrete power law with exponential cut-off for quiescent durations (fig. 6).

    l(b, lam) = b sum_i log t_i - lam sum_i t_i - n log Z(b, lam) + sum_j log[S_u(c_j) / Z],
    lam = 1/tau_cut, Z = sum_{t >= t_min} t^b e^{-lam t}, S_u(c) = sum_{t >= c} t^b e^{-lam t}
    for the right-censored lengths c_j. Maximised as a nested profile (Brent in log lam for
    each b, Brent in b); lam = 0 (tau_cut = inf, a pure power law, needs b < -1) is a regular
    candidate. Durations (and censored lengths) below t_min are left out. The CIs are
    profile-likelihood intervals: for b, max over lam; for tau_cut, max over b, found in lam
    and inverted (tau_cut_ci[1] = inf when lam = 0 is not rejected). ``ci=False`` skips them.
    """
    t_min = check_int(t_min, "t_min", 1)
    n = as_durations(complete, "complete")
    c = as_durations(censored, "censored")
    level = check_level(level)
    n = n[n >= t_min]
    c = c[c > t_min]  # c <= t_min: S(c) = 1, no information
    if n.size < 2:
        raise ValueError(f"complete must hold at least 2 durations >= t_min={t_min}, got {n.size}")
    if np.all(n == n[0]) and c.size == 0:
        raise ValueError("complete durations are all equal: the exponent b is not identifiable")
    m = _TPL(n, c, t_min)

    res = optimize.minimize_scalar(lambda b: -m.profile_b(b)[0], bounds=B_BOUNDS,
                                   method="bounded", options={"xatol": 1e-6})
    b_hat = float(res.x)
    l_hat, lam_hat = m.profile_b(b_hat)
    if lam_hat > 0:  # polish b at fixed lam
        l2, b2 = m.profile_lam(lam_hat)
        if l2 > l_hat:
            l_hat, b_hat = l2, float(b2)
    tau_hat = math.inf if lam_hat == 0 else 1.0 / lam_hat

    b_ci = tau_ci = (math.nan, math.nan)
    if ci:
        drop = 0.5 * stats.chi2.ppf(level, 1)
        b_lo, b_hi = _lr_bounds(lambda b: m.profile_b(b)[0], b_hat, l_hat, drop, *B_BOUNDS, 0.05)
        b_ci = (B_BOUNDS[0] if b_lo is None else b_lo, B_BOUNDS[1] if b_hi is None else b_hi)

        def prof_u(u):
            return m.profile_lam(math.exp(u))[0]

        u_max = math.log(LAM_MAX)
        if lam_hat == 0:
            lam_lo = 0.0
            start = math.log(m.lam_lo)
            root = _lr_bounds(prof_u, start, l_hat, drop, start, u_max, 1.0)[1]
            lam_hi = LAM_MAX if root is None else math.exp(root)
        else:
            u_hat = math.log(lam_hat)
            u_lo_root, u_hi_root = _lr_bounds(prof_u, u_hat, l_hat, drop, math.log(m.lam_lo), u_max, 0.1)
            lam_lo = 0.0 if u_lo_root is None else math.exp(u_lo_root)
            lam_hi = LAM_MAX if u_hi_root is None else math.exp(u_hi_root)
        tau_ci = (1.0 / lam_hi, math.inf if lam_lo == 0 else 1.0 / lam_lo)
    return TruncatedPowerLawFit(b_hat, tau_hat, b_ci, tau_ci, l_hat, int(n.size), int(c.size),
                                t_min, level)



def ks_distance(durations, law, t_min: int = 1) -> float:
    """Kolmogorov-Smirnov distance D = max_t |F_n(t) - F(t)| of the complete durations >= t_min.

    F_n is the empirical CDF of those durations, F(t) = 1 - law.sf(t + 1) / law.sf(t_min) the
    law's (conditioned on T >= t_min); both are step functions on the integers, so the maximum
    is attained at a data value u or just below it (u - 1), where both are evaluated.
    """
    t = as_durations(durations, "durations", 1)
    t_min = check_int(t_min, "t_min", 1)
    t = np.sort(t[t >= t_min])
    if t.size == 0:
        raise ValueError(f"durations hold no value >= t_min={t_min}")
    u = np.unique(t)
    pts = np.unique(np.concatenate([u, np.maximum(u - 1, t_min)]))
    f_emp = np.searchsorted(t, pts, side="right") / t.size
    s = np.asarray(law.sf(np.concatenate([[float(t_min)], pts + 1.0])), dtype=float)
    f_law = 1.0 - s[1:] / s[0]
    return float(np.max(np.abs(f_emp - f_law)))


@dataclass(frozen=True)
class TailSelection:
    """The t_min chosen by ``select_t_min`` and the fit above it.

    Attributes:
        t_min: the chosen smallest duration of the fitted tail.
        fit: ``TruncatedPowerLawFit`` of the durations >= t_min (with CIs).
        ks: its KS distance (the smallest over the candidates).
        candidates, ks_values: every t_min tried and its KS distance.
    """

    t_min: int
    fit: TruncatedPowerLawFit
    ks: float
    candidates: tuple
    ks_values: tuple


def select_t_min(complete, censored=(), min_tail: int = 100, max_candidates: int = 40,
                 level: float = 0.95) -> TailSelection:
    """Clauset-Shalizi-Newman choice of t_min for the truncated power law (as the ``powerlaw`` package).

    For each candidate t_min (at most ``max_candidates`` distinct durations, log-spaced, each
    leaving at least ``min_tail`` complete durations >= t_min) the law is fitted by MLE to the
    durations >= t_min and its KS distance computed; the t_min of the smallest distance is
    kept and refitted with confidence intervals. Below t_min the durations follow another law
    (here: the short rests between creep jumps) and are not data for the tail's (b, tau_cut).
    Censored lengths enter each fit (``fit_truncated_power_law``) but not the KS distance.
    """
    n = as_durations(complete, "complete")
    c = as_durations(censored, "censored")
    min_tail = check_int(min_tail, "min_tail", 2)
    max_candidates = check_int(max_candidates, "max_candidates", 1)
    u = np.unique(n)
    tail = n.size - np.searchsorted(np.sort(n), u, side="left")  # durations >= each u
    u = u[tail >= min_tail]
    if u.size == 0:
        raise ValueError(f"complete must hold at least min_tail={min_tail} durations, got {n.size}")
    if u.size > max_candidates:
        idx = np.unique(np.round(np.geomspace(1, u.size, max_candidates)).astype(int) - 1)
        u = u[idx]
    cands, ks = [], []
    for t0 in u.tolist():
        try:
            f = fit_truncated_power_law(n, c, t_min=int(t0), ci=False)
        except ValueError:  # e.g. every duration >= t0 equal
            continue
        cands.append(int(t0))
        ks.append(ks_distance(n, f, int(t0)))
    if not cands:
        raise ValueError("no candidate t_min gave a fit")
    best = int(np.argmin(ks))
    fit = fit_truncated_power_law(n, c, t_min=cands[best], level=level)
    return TailSelection(cands[best], fit, float(ks[best]), tuple(cands), tuple(ks))

# ======================================================================== even / odd durations


@dataclass(frozen=True)
class EvenOddRatio:
    """Ratio of even to odd durations in a window [t_lo, t_hi].

    Attributes:
        ratio: estimate (raw: N_even / N_odd; local: (N_even / N_odd) / (E_even / E_odd)).
        ci: exact (Clopper-Pearson) CI, from the binomial law of N_even given N_even + N_odd.
        n_even, n_odd: observed counts in the window.
        expected_ratio: E_even / E_odd under the smooth law (1 for the raw ratio: no correction).
        window: (t_lo, t_hi).
        level: confidence level.
    """

    ratio: float
    ci: tuple
    n_even: int
    n_odd: int
    expected_ratio: float
    window: tuple
    level: float


def _window(t: np.ndarray, t_lo, t_hi):
    t_lo = check_int(t_lo, "t_lo", 1)
    t_hi = int(t.max()) if t_hi is None else check_int(t_hi, "t_hi", t_lo + 1)
    w = t[(t >= t_lo) & (t <= t_hi)]
    return w, t_lo, t_hi


def _odds_ci(n_even: int, n_odd: int, odds0: float, level: float):
    """Odds N_e/N_o divided by odds0, with the Clopper-Pearson CI of q = N_e / (N_e + N_o)."""
    if n_even + n_odd == 0:
        raise ValueError("durations hold no value inside the window [t_lo, t_hi]")
    ci = stats.binomtest(n_even, n_even + n_odd).proportion_ci(level, method="exact")

    def odds(q):
        return math.inf if q >= 1 else q / (1 - q)

    ratio = math.inf if n_odd == 0 else n_even / n_odd
    return ratio / odds0, (odds(ci.low) / odds0, odds(ci.high) / odds0)


def even_odd_ratio(durations, t_lo: int = 1, t_hi: int | None = None,
                   level: float = 0.95) -> EvenOddRatio:
    """Raw ratio N_even / N_odd of the durations in [t_lo, t_hi] (default: all), exact CI.

    This ratio also reflects the smooth decay of the law (t = 1 is odd, so a fast decay gives a
    ratio < 1 even with no oscillation); use ``local_even_odd_ratio`` for fig. 6's oscillation.
    """
    t = as_durations(durations, "durations", 1)
    level = check_level(level)
    w, t_lo, t_hi = _window(t, t_lo, t_hi)
    ne = int(np.sum(w % 2 == 0))
    no = int(w.size - ne)
    r, ci = _odds_ci(ne, no, 1.0, level)
    return EvenOddRatio(r, ci, ne, no, 1.0, (t_lo, t_hi), level)


def local_even_odd_ratio(durations, law=None, censored=(), t_lo: int = 1, t_hi: int | None = None,
                         level: float = 0.95) -> EvenOddRatio:
    """Even/odd ratio with the smooth decay removed: R = (N_even / N_odd) / (E_even / E_odd).

    E_even (E_odd) = sum of the smooth law's P(t) over the even (odd) t in [t_lo, t_hi]; R = 1
    when the durations follow the smooth law, R > 1 for fig. 6's even excess. ``law`` is any
    object with ``pmf(t)`` (a ``TruncatedPowerLawFit``, a ``GeometricFit``); by default the
    truncated power law is fitted (MLE, with ``censored``) to the durations >= t_lo. The CI is
    the exact binomial CI of N_even given N_even + N_odd, with q0 = E_even / (E_even + E_odd)
    held fixed (the smooth law's own uncertainty, spread over all durations, is neglected).
    """
    t = as_durations(durations, "durations", 1)
    level = check_level(level)
    w, t_lo, t_hi = _window(t, t_lo, t_hi)
    if law is None:
        law = fit_truncated_power_law(t, censored, t_min=t_lo, ci=False)
    elif not callable(getattr(law, "pmf", None)):
        raise ValueError("law must have a pmf(t) method (e.g. a TruncatedPowerLawFit)")
    grid = np.arange(t_lo, t_hi + 1)
    p = np.asarray(law.pmf(grid), dtype=float)
    e_even, e_odd = float(p[grid % 2 == 0].sum()), float(p[grid % 2 == 1].sum())
    if not (e_even > 0 and e_odd > 0):
        raise ValueError("law gives zero probability to the even or odd durations of the window")
    ne = int(np.sum(w % 2 == 0))
    no = int(w.size - ne)
    odds0 = e_even / e_odd
    r, ci = _odds_ci(ne, no, odds0, level)
    return EvenOddRatio(r, ci, ne, no, odds0, (t_lo, t_hi), level)


# ======================================================================== goodness of fit


@dataclass(frozen=True)
class GoodnessOfFit:
    """Pearson chi-square of observed against expected counts in (merged) logarithmic bins.

    Bin k holds t_k <= t < t_{k+1}; the last bin is open (t >= edges[-2], edges[-1] = inf).
    """

    edges: np.ndarray
    observed: np.ndarray
    expected: np.ndarray
    chi2: float
    dof: int
    p_value: float


def binned_goodness_of_fit(durations, law, n_params: int, t_min: int = 1, n_bins: int = 20,
                           min_expected: float = 5.0) -> GoodnessOfFit:
    """chi2 = sum_k (O_k - E_k)^2 / E_k over logarithmic bins of the complete durations >= t_min.

    E_k = n [S(t_k) - S(t_{k+1})] / S(t_min), S = ``law.sf`` (P(T >= t)), the last bin open to
    infinity; adjacent bins are merged until every E_k >= min_expected; dof = bins - 1 -
    n_params. Censored lengths are not included (at most one per run). With the parameters
    fitted by MLE on the ungrouped durations the statistic lies between chi2(dof) and
    chi2(dof + n_params) (Chernoff-Lehmann), so the p-value is slightly too small.
    """
    t = as_durations(durations, "durations", 1)
    n_params = check_int(n_params, "n_params", 0)
    t_min = check_int(t_min, "t_min", 1)
    n_bins = check_int(n_bins, "n_bins", 2)
    min_expected = check_real(min_expected, "min_expected", 0.0, np.inf, lo_open=True, hi_open=True)
    if not callable(getattr(law, "sf", None)):
        raise ValueError("law must have an sf(t) method, P(T >= t)")
    t = t[t >= t_min]
    if t.size == 0:
        raise ValueError(f"durations hold no value >= t_min={t_min}")
    edges = np.unique(np.floor(np.geomspace(t_min, t.max() + 1, n_bins + 1)).astype(np.int64))
    obs = np.histogram(t, bins=np.append(edges[:-1], np.iinfo(np.int64).max))[0].astype(float)
    s = np.asarray(law.sf(edges[:-1].astype(float)), dtype=float)
    s0 = float(np.asarray(law.sf(float(t_min))))
    exp = t.size * np.append(s[:-1] - s[1:], s[-1]) / s0
    lo = list(edges[:-1])
    o, e = list(obs), list(exp)
    i = len(e) - 1
    while i > 0:  # merge from the tail
        if e[i] < min_expected:
            e[i - 1] += e.pop(i)
            o[i - 1] += o.pop(i)
            lo.pop(i)
        i -= 1
    while len(e) > 1 and e[0] < min_expected:  # merge the head into the next bin
        e[0] += e.pop(1)
        o[0] += o.pop(1)
        lo.pop(1)
    o, e = np.array(o), np.array(e)
    chi2 = float(np.sum((o - e) ** 2 / e))
    dof = len(e) - 1 - n_params
    p = float(stats.chi2.sf(chi2, dof)) if dof > 0 else math.nan
    return GoodnessOfFit(np.append(np.array(lo, dtype=float), np.inf), o, e, chi2, dof, p)
