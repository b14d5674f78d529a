"""One rearrangement solved exactly, event to event, with no time step.

While the set of sliding sliders and their directions d_n is fixed, each maximal contiguous
cluster [a..b] of sliding sliders obeys the linear system

    x'' = -K x + b,     b = gravity - mu_d cos(alpha) d + (rest lengths, resting neighbours),

with K = Q diag(w_k^2) Q^T from ``modes`` (resting neighbours are walls, chain ends free).
Writing the motion relative to the cluster's state (x0, v0, acceleration acc0) at its reference
time t0, the modal coordinates y = Q^T (x - x0) are, with tau = t - t0,

    y_k(tau) = P_k (1 - cos w_k tau) + V_k sin w_k tau,   P_k = (Q^T acc0)_k / w_k^2,
                                                          V_k = (Q^T v0)_k / w_k,
    y_0(tau) = V_0 tau + P_0 tau^2 / 2                   (rigid mode of the whole chain, w = 0,
                                                          P_0 = (Q^T acc0)_0, V_0 = (Q^T v0)_0).

Events (the earliest one over the chain ends the current linear piece):

* stop: d_n v_n(tau) of a sliding slider reaches 0;
* start: a resting slider j next to a cluster reaches |F_j(t)| = mu_s cos(alpha); F_j is
  F_j(t0) plus the displacements of its sliding neighbours (each enters with coefficient +1).

Root finding never misses a root.

* Stops. Every f = d_n v_n is a finite sum of sinusoids (plus a line for the rigid mode), with
  the global bounds |f''| <= M2 = sum_k |Q_nk| w_k^3 R_k and |f''''| <= M4 = sum_k |Q_nk| w_k^5
  R_k (R_k = |(P_k, V_k)|). On [0, H], f''(s) >= kappa(H) = max(-M2, f''(0) - |f'''(0)| H -
  M4 H^2 / 2), so f(s) >= f + f' s + kappa s^2 / 2 and no root lies before min(H, first root of
  that quadratic): the *safe step* (``_local_safe_step``; H is grown from the global step,
  kappa = -M2). The search steps every slider of the cluster together by the smallest safe
  step; near a simple root kappa -> f'' and the step is the second-order Taylor root (cubic
  convergence; at a tangency linear, and still safe). A slider whose last safe step certified
  it beyond tau + 3 h (h the last step) is not evaluated again until tau gets there (the step is
  capped by its certified horizon instead), which matters for large clusters. A stop is
  declared when f <= tol and f' <= 0 (tol = 1e-12 of the velocity scale): a slider that has just
  started (f = 0, f' > 0) is not mistaken for a stop. A cluster of one slider is a single
  sinusoid, d v = R sin(w tau + phi), whose first zero tau = (pi - phi) / w is exact.
* Starts. Until its cluster's next stop no slider of the cluster reverses, so every position
  is monotone on [t, t_stop]: a resting slider with one sliding neighbour has a monotone F_j,
  reaches a threshold before t_stop iff F_j(t_stop) is beyond it, and the crossing is unique; it
  is found by bracketed Halley iterations (first trial point: the root of the quadratic Taylor
  model at t, since the neighbours' velocities often vanish at both ends of the bracket). A
  resting slider between two clusters moving in opposite senses is searched by safe steps as
  above (|F''| <= M2x_left + M2x_right, computed when needed).

Events are taken in time order; exact ties go to the lowest slider index, so the result is
deterministic. The earliest event is looked for only over [first sliding - 1, last sliding + 1]
(no candidate lies outside). At an event the affected clusters are advanced in closed form, the
transition applied (stick if |F_n| <= mu_s cos(alpha), else slide on in the direction of F_n; a
start takes the direction of F_j), the clusters rebuilt (an O(m^2) projection onto the cached
modes) and the next events of what changed are searched again; clusters the event did not
touch keep their modes and their next stop.

Profiling: with a record wider than ``R_SIZE`` (``profiling.profile_record_width``) the time
spent in each part is accumulated in the extra columns (``profiling``); otherwise those sites
cost one comparison each, and the trajectory is the same bit for bit either way.

Workspace: ``wf`` rows WF_* (floats) and ``wi`` rows WI_* (integers) of ``layout``; cluster data
of the cluster [a..b] live at columns a..b (modal data of mode k at column a+k), ``wq[n, k]``
holds Q of slider n's cluster.
"""

import math

import numpy as np
from numba import njit

from .forces import net_force
from .layout import (ERR_NONFINITE, ERR_ROOT, ERR_TIME, OK, PH_MUD, PH_MUS, PH_SIN, PH_TMAX,
                     R_DISS, R_NBUILD, R_NBUILDW, R_NREV, R_NROOT, R_NSTART, R_NSTOP, R_TSLIDE,
                     WF_CNT, WF_HZ, WF_JT, WF_M2V, WF_M4V, WF_OM, WF_P, WF_T0, WF_TOLV,
                     WF_V, WF_VM, WF_Y3, WF_YD, WF_YDD, WI_CB, WI_CID, WI_CNK, WI_CNS, WI_MON,
                     WI_ST, EV_START, EV_STOP)
from .modes import DD, FD, FF
from .profiling import (P_M, P_N_SELECT, P_N_START, P_T_ADVANCE, P_T_BUILD, P_T_REARR,
                        P_T_SELECT, P_T_START, P_T_STOP, R_SIZE, add_ticks, m_bin, ticks)

#: Relative tolerance of an event function at its root.
EVENT_RTOL = 1e-12
#: Most iterations spent on one root before ERR_ROOT.
MAX_ROOT_ITER = 100_000
#: A slider certified (no stop) beyond tau + SKIP_FACTOR * (last step) is not re-evaluated.
SKIP_FACTOR = 3.0
#: Growth factor of the trial interval H of ``_local_safe_step``, and its number of trials.
SAFE_GROW = 3.0
SAFE_TRIALS = 4
_INF = np.inf


@njit(cache=True, inline="always")
def _safe_step(f, fp, m2):
    """Largest h with f > 0 on [t, t+h) given f(t) = f > 0, f'(t) = fp and |f''| <= m2."""
    if f < 0.0:
        f = 0.0
    disc = math.sqrt(fp * fp + 2.0 * m2 * f)
    if fp < 0.0:
        return 2.0 * f / (disc - fp)
    if m2 > 0.0:
        return (fp + disc) / m2
    return _INF


@njit(cache=True, inline="always")
def _first_root(f, fp, kappa):
    """First h > 0 with f + fp h + kappa h^2 / 2 = 0 (inf if none), for f >= 0."""
    disc = fp * fp - 2.0 * kappa * f
    if disc < 0.0:
        return _INF
    if fp < 0.0:
        return 2.0 * f / (math.sqrt(disc) - fp)
    if kappa < 0.0:
        return (fp + math.sqrt(disc)) / (-kappa)
    return _INF


@njit(cache=True, inline="always")
def _local_safe_step(f, fp, fpp, f3, m2, m4):
    """A step h with f > 0 on [t, t+h), from f, f', f'', f''' at t, |f''| <= m2, |f''''| <= m4.

    On [0, H]: f''(s) >= kappa(H) := max(-m2, f''(0) - |f'''(0)| H - m4 H^2 / 2), so
    f(s) >= f + f' s + kappa(H) s^2 / 2 there and no root lies before min(H, first root of that
    quadratic). The global step (kappa = -m2) is one such h; H is then grown by SAFE_GROW while
    the bound allows the whole of it.
    """
    if f < 0.0:
        f = 0.0
    h = _first_root(f, fp, -m2)
    if h == _INF:
        return h
    a3 = abs(f3)
    for rep in range(SAFE_TRIALS):
        big = SAFE_GROW * h
        kappa = fpp - big * (a3 + 0.5 * m4 * big)
        if kappa <= -m2:
            break
        hb = _first_root(f, fp, kappa)
        if hb >= big:
            h = big
        else:
            if hb > h:
                h = hb
            break
    return h


@njit(cache=True)
def _build(a, b, tnow, u, wf, wi, wq, s, fd, l0th, qtab, omtab, qoff, woff):
    """Project the state of cluster [a..b] at time tnow onto its modes (O(m^2)).

    P_k = (Q^T acc0)_k / w_k^2, V_k = (Q^T v0)_k / w_k (rigid mode: the plain projections),
    and per slider the velocity scale sum_k |Q_nk| w_k R_k and the bounds M2, M4 of its
    stop search.
    """
    N = u.size
    m = b - a + 1
    rev = False
    if a == 0 and b == N - 1:
        kind = FF
    elif a == 0:
        kind = FD
    elif b == N - 1:
        kind = FD
        rev = True
    else:
        kind = DD
    qo = qoff[kind, m]
    wo = woff[kind, m]
    if m == 1:
        # one slider: Q = [[q]] (|q| = 1), its stop is in closed form (no bounds needed)
        q = qtab[qo]
        w = omtab[wo]
        wq[a, 0] = q
        acc = net_force(u, a, s, l0th) - fd * wi[WI_ST, a]
        vel = wf[WF_V, a]
        p = q * acc / (w * w)
        vm = q * vel / w
        wf[WF_OM, a] = w
        wf[WF_P, a] = p
        wf[WF_VM, a] = vm
        wf[WF_TOLV, a] = EVENT_RTOL * (w * math.sqrt(p * p + vm * vm) + 1e-3)
        wi[WI_CID, a] = a
        wi[WI_CB, a] = b
        wf[WF_T0, a] = tnow
        return
    for k in range(m):
        wf[WF_YD, a + k] = 0.0
        wf[WF_YDD, a + k] = 0.0
    # Q rows, accelerations and the projections Q^T acc0, Q^T v0 (row by row: contiguous)
    for j in range(m):
        jj = m - 1 - j if rev else j
        base = qo + jj * m
        n = a + j
        acc = net_force(u, n, s, l0th) - fd * wi[WI_ST, n]
        vel = wf[WF_V, n]
        for k in range(m):
            q = qtab[base + k]
            wq[n, k] = q
            wf[WF_YD, a + k] += q * acc
            wf[WF_YDD, a + k] += q * vel
        wi[WI_CID, n] = a
    # modal coefficients; per-mode amplitudes w R, w^3 R, w^5 R of the velocity's derivatives
    for k in range(m):
        w = omtab[wo + k]
        wf[WF_OM, a + k] = w
        beta = wf[WF_YD, a + k]
        yd = wf[WF_YDD, a + k]
        if w > 0.0:
            p = beta / (w * w)
            vm = yd / w
            wf[WF_P, a + k] = p
            wf[WF_VM, a + k] = vm
            r = w * math.sqrt(p * p + vm * vm)
            w2 = w * w
            wf[WF_YD, a + k] = r
            wf[WF_YDD, a + k] = w2 * r
            wf[WF_Y3, a + k] = w2 * w2 * r
        else:
            wf[WF_P, a + k] = beta
            wf[WF_VM, a + k] = yd
            wf[WF_YD, a + k] = abs(yd)
            wf[WF_YDD, a + k] = 0.0
            wf[WF_Y3, a + k] = 0.0
    for j in range(m):
        n = a + j
        vs = 0.0
        m2v = 0.0
        m4v = 0.0
        for k in range(m):
            q = abs(wq[n, k])
            vs += q * wf[WF_YD, a + k]
            m2v += q * wf[WF_YDD, a + k]
            m4v += q * wf[WF_Y3, a + k]
        wf[WF_M2V, n] = m2v
        wf[WF_M4V, n] = m4v
        wf[WF_TOLV, n] = EVENT_RTOL * (vs + 1e-3)
        wf[WF_HZ, n] = -_INF
    wi[WI_CB, a] = b
    wf[WF_T0, a] = tnow


@njit(cache=True, inline="always")
def _dot2(wq, n, wf, r1, r2, a, m):
    """(sum_k Q_nk wf[r1, a+k], sum_k Q_nk wf[r2, a+k]), each in four interleaved partial sums
    (independent chains: large clusters run at the multiply-add throughput, not its latency)."""
    x0 = 0.0
    x1 = 0.0
    x2 = 0.0
    x3 = 0.0
    y0 = 0.0
    y1 = 0.0
    y2 = 0.0
    y3 = 0.0
    k = 0
    while k + 4 <= m:
        c0 = wq[n, k]
        c1 = wq[n, k + 1]
        c2 = wq[n, k + 2]
        c3 = wq[n, k + 3]
        x0 += c0 * wf[r1, a + k]
        x1 += c1 * wf[r1, a + k + 1]
        x2 += c2 * wf[r1, a + k + 2]
        x3 += c3 * wf[r1, a + k + 3]
        y0 += c0 * wf[r2, a + k]
        y1 += c1 * wf[r2, a + k + 1]
        y2 += c2 * wf[r2, a + k + 2]
        y3 += c3 * wf[r2, a + k + 3]
        k += 4
    while k < m:
        c0 = wq[n, k]
        x0 += c0 * wf[r1, a + k]
        y0 += c0 * wf[r2, a + k]
        k += 1
    return (x0 + x1) + (x2 + x3), (y0 + y1) + (y2 + y3)


@njit(cache=True, inline="always")
def _mode(w, p, q, tau):
    """Mode k at tau: (y, y', y'') of y = P (1 - cos w tau) + V sin w tau (or V tau + P tau^2/2
    for the rigid mode w = 0), with 1 - cos = 2 sin^2(w tau / 2) for accuracy at small tau."""
    if w > 0.0:
        sh = math.sin(0.5 * w * tau)
        ch = math.cos(0.5 * w * tau)
        s1 = 2.0 * sh * ch
        c1 = 1.0 - 2.0 * sh * sh
        return 2.0 * p * sh * sh + q * s1, w * (p * s1 + q * c1), w * w * (p * c1 - q * s1)
    return tau * (q + 0.5 * p * tau), q + p * tau, p


@njit(cache=True, inline="always")
def _modes_at(a, m, tau, wf, ry, ryd, rydd):
    """(y, y', y'') of every mode of cluster a at tau into rows ry, ryd, rydd of wf (``_mode``)."""
    for k in range(m):
        y, yd, ydd = _mode(wf[WF_OM, a + k], wf[WF_P, a + k], wf[WF_VM, a + k], tau)
        wf[ry, a + k] = y
        wf[ryd, a + k] = yd
        wf[rydd, a + k] = ydd


@njit(cache=True, inline="always")
def _disp_vel_acc(n, a, m, tau, wf, wq):
    """(x_n(tau) - x_n(t0), v_n(tau), a_n(tau)) of slider n of the cluster starting at a."""
    dx = 0.0
    vel = 0.0
    acc = 0.0
    for k in range(m):
        y, yd, ydd = _mode(wf[WF_OM, a + k], wf[WF_P, a + k], wf[WF_VM, a + k], tau)
        c = wq[n, k]
        dx += c * y
        vel += c * yd
        acc += c * ydd
    return dx, vel, acc


@njit(cache=True, inline="always")
def _m2x(n, a, m, wf, wq):
    """Bound on |x_n''| of slider n of cluster a: sum_k |Q_nk| w_k^2 R_k (|P_0| for the rigid mode)."""
    tot = 0.0
    for k in range(m):
        w = wf[WF_OM, a + k]
        p = wf[WF_P, a + k]
        if w > 0.0:
            vm = wf[WF_VM, a + k]
            tot += abs(wq[n, k]) * w * w * math.sqrt(p * p + vm * vm)
        else:
            tot += abs(wq[n, k]) * abs(p)
    return tot


@njit(cache=True, inline="always")
def _hermite_root(t0, g0, d0, t1, g1, d1):
    """Root in (t0, t1) of the cubic Hermite interpolant of (g, g') at both ends, g0 < 0 <= g1
    (a trial point: a few Newton steps on the cubic, kept inside the bracket)."""
    h = t1 - t0
    # p(s) = g0 + d0 h s + c2 s^2 + c3 s^3, s in [0, 1]
    c2 = 3.0 * (g1 - g0) - h * (2.0 * d0 + d1)
    c3 = 2.0 * (g0 - g1) + h * (d0 + d1)
    x = -g0 / (g1 - g0)
    for it in range(6):
        p = g0 + x * (d0 * h + x * (c2 + x * c3))
        dp = d0 * h + x * (2.0 * c2 + 3.0 * x * c3)
        if dp <= 0.0:
            break
        xn = x - p / dp
        if not (0.0 < xn < 1.0):
            break
        x = xn
    return t0 + x * h


@njit(cache=True)
def _refine_start(n, a, m, f0, sg, fs, lo, hi, tguess, wf, wq):
    """Root in (lo, hi] of g(tau) = sg (f0 + x_n(tau) - x_n(t0)) - fs, increasing there with
    g(lo) < 0 <= g(hi) + tol: bracketed Halley (x_n is slider n of cluster a) from the trial
    point tguess (the middle if it is outside the bracket)."""
    tol = EVENT_RTOL * (1.0 + fs)
    t = tguess if lo < tguess < hi else 0.5 * (lo + hi)
    for it in range(200):
        dx, vel, acc = _disp_vel_acc(n, a, m, t, wf, wq)
        g = sg * (f0 + dx) - fs
        gp = sg * vel
        gpp = sg * acc
        if g >= -tol:
            hi = t
            if g <= tol:
                return t
        else:
            lo = t
        if hi - lo <= 1e-15 * (1.0 + hi):
            return hi
        tn = lo - 1.0
        if gp > 0.0:
            den = 2.0 * gp * gp - g * gpp
            tn = t - 2.0 * g * gp / den if den > 0.0 else t - g / gp
        if not (lo < tn < hi):
            tn = 0.5 * (lo + hi)
        t = tn
    return hi


@njit(cache=True, inline="always")
def _watched(a, b, st):
    """Resting neighbours of cluster [a..b] whose start only this cluster drives (bit 1: a-1,
    bit 2: b+1): at rest, with no other sliding neighbour."""
    N = st.size
    mon = 0
    if a > 0 and st[a - 1] == 0 and (a < 2 or st[a - 2] == 0):
        mon |= 1
    if b < N - 1 and st[b + 1] == 0 and (b > N - 3 or st[b + 2] == 0):
        mon |= 2
    return mon


@njit(cache=True)
def _cluster_event(a, wf, wi, wq, u, s, fs, l0th, tau0, tmax_rel):
    """The next event of cluster a at or after tau0: the first stop (some d_n v_n reaches 0) or
    the first start of a watched resting neighbour (``_watched``), whichever comes first.

    Returns (tau, slider, kind EV_STOP | EV_START, status, iterations). Until the cluster's
    first stop every position is monotone, so the force on a watched neighbour j, F_j(tau) =
    F_j(0) + x_a(tau) - x_a(0) (a its sliding neighbour), is monotone on every certified step:
    it is checked at each iterate of the stop search (its modal positions come with the
    velocities), and a crossing inside the last step is refined by ``_refine_start``.
    """
    b = wi[WI_CB, a]
    m = b - a + 1
    st = wi[WI_ST]
    mon = _watched(a, b, st)
    wi[WI_MON, a] = mon
    # watched neighbours: jl = a - 1 (driven by slider a), jr = b + 1 (driven by b); g = sg F - fs
    fl0 = net_force(u, a - 1, s, l0th) if mon & 1 else 0.0
    fr0 = net_force(u, b + 1, s, l0th) if mon & 2 else 0.0
    # (the cluster's own positions in u are those at its reference time t0 until it is
    # advanced, so these are F_j(t0), and F_j(tau) = F_j(t0) + x_n(tau) - x_n(t0))
    sgl = st[a]
    sgr = st[b]
    tols = EVENT_RTOL * (1.0 + fs)
    if m == 1:
        # one sinusoid: d v = w (d P sin(w tau) + d V cos(w tau)) = w R sin(w tau + phi)
        d = st[a]
        w = wf[WF_OM, a]
        p = d * wf[WF_P, a]
        q = d * wf[WF_VM, a]
        sn = 0.0
        cs = 1.0
        if tau0 > 0.0:
            sn = math.sin(w * tau0)
            cs = math.cos(w * tau0)
        g = w * (p * sn + q * cs)
        gp = w * w * (p * cs - q * sn)
        tol = wf[WF_TOLV, a]
        turn = False  # tau is exactly the turning point w tau + phi = pi
        if g <= -tol or (g <= tol and gp <= 0.0):
            tau = tau0
        else:
            phi = math.atan2(q, p)
            turn = phi >= 0.0
            if phi < 0.0:
                phi = 0.0
            tau = (math.pi - phi) / w
            if tau < tau0:
                tau = tau0
                turn = False
        # watched neighbours: monotone forces on [tau0, tau]
        tbest = tau
        jbest = a
        kbest = EV_STOP
        for side in range(2):
            if not (mon & (1 << side)):
                continue
            sg = sgl if side == 0 else sgr
            f0 = fl0 if side == 0 else fr0
            dx0 = 0.0
            if tau0 > 0.0:
                dx0, _v, _a = _disp_vel_acc(a, a, 1, tau0, wf, wq)
            g0 = sg * (f0 + dx0) - fs
            if g0 >= -tols:
                tc = tau0
            else:
                # at the turning point w tau + phi = pi: x - x(t0) = Q (P + d R), R = |(P, V)|
                pm = wf[WF_P, a]
                vm = wf[WF_VM, a]
                r = math.sqrt(pm * pm + vm * vm)
                if turn:
                    dx1 = wq[a, 0] * (pm + d * r)
                else:
                    dx1, _v, _a = _disp_vel_acc(a, a, 1, tau, wf, wq)
                if sg * (f0 + dx1) - fs < -tols:
                    continue
                # closed form of x(tau) - x(t0) = Q (P - R cos(w tau + psi)) = sg fs - f0,
                # then polished (the root is ill-conditioned near the turning point)
                qa = wq[a, 0]
                z = (pm - (sg * fs - f0) / qa) / r if r > 0.0 else 2.0
                tg = -1.0
                if -1.0 <= z <= 1.0:
                    base = math.acos(z)
                    psi = math.atan2(vm, pm)
                    tg = _INF
                    for sgn in (-1.0, 1.0):
                        th = sgn * base - psi
                        th += 2.0 * math.pi * math.ceil((w * tau0 - th) / (2.0 * math.pi))
                        if th / w < tg:
                            tg = th / w
                tc = _refine_start(a, a, 1, f0, sg, fs, tau0, tau, tg, wf, wq)
            if tc < tbest or (tc == tbest and kbest == EV_STOP):
                tbest = tc
                jbest = a - 1 if side == 0 else b + 1
                kbest = EV_START
        if tbest > tmax_rel:
            return tbest, -1, EV_STOP, ERR_TIME, 0
        return tbest, jbest, kbest, OK, 0
    tau = tau0
    tprev = tau0
    hprev = -1.0
    gwl = 0.0
    dwl = 0.0
    gwr = 0.0
    dwr = 0.0
    for it in range(MAX_ROOT_ITER):
        _modes_at(a, m, tau, wf, WF_Y3, WF_YD, WF_YDD)
        # watched neighbours first: a start inside the last (stop-free) step comes first
        if mon != 0:
            tbest = _INF
            jbest = -1
            for side in range(2):
                if not (mon & (1 << side)):
                    continue
                n = a if side == 0 else b
                sg = sgl if side == 0 else sgr
                f0 = fl0 if side == 0 else fr0
                dx = 0.0
                vel = 0.0
                for k in range(m):
                    c = wq[n, k]
                    dx += c * wf[WF_Y3, a + k]
                    vel += c * wf[WF_YD, a + k]
                g = sg * (f0 + dx) - fs
                gp = sg * vel
                if g >= -tols:
                    if it == 0:
                        tc = tau
                    else:
                        # trial point: the cubic Hermite root from both ends of the last step
                        g0 = gwl if side == 0 else gwr
                        d0 = dwl if side == 0 else dwr
                        tg = _hermite_root(tprev, g0, d0, tau, g, gp)
                        tc = _refine_start(n, a, m, f0, sg, fs, tprev, tau, tg, wf, wq)
                    if tc < tbest:
                        tbest = tc
                        jbest = a - 1 if side == 0 else b + 1
                if side == 0:
                    gwl = g
                    dwl = gp
                else:
                    gwr = g
                    dwr = gp
            if jbest >= 0:
                return tbest, jbest, EV_START, OK, it + 1
        hmin = _INF
        gmin = _INF
        nmin = -1
        # sliders certified beyond tau + SKIP_FACTOR * hprev are not evaluated: the step is
        # capped by their horizons instead (hskip), so it stays safe
        hcap = tau + SKIP_FACTOR * hprev if hprev > 0.0 else _INF
        hskip = _INF
        for n in range(a, b + 1):
            hz = wf[WF_HZ, n]
            if hz > hcap:
                if hz - tau < hskip:
                    hskip = hz - tau
                continue
            g, gp = _dot2(wq, n, wf, WF_YD, WF_YDD, a, m)
            d = st[n]
            g *= d
            gp *= d
            tol = wf[WF_TOLV, n]
            if g <= -tol or (g <= tol and gp <= 0.0):
                return tau, n, EV_STOP, OK, it + 1
            if g < gmin:
                gmin = g
                nmin = n
            m2 = wf[WF_M2V, n]
            # the safe step of n matters only if it is below hmin: its global quadratic bound
            # g + gp h - m2 h^2 / 2 is then negative at h = hmin (else the global step will do)
            if hmin == _INF or g + hmin * (gp - 0.5 * m2 * hmin) < 0.0:
                # f'' and f''' from y''' = -w^2 y' and y'''' = -w^2 y''
                gpp = 0.0
                g3 = 0.0
                for k in range(m):
                    w = wf[WF_OM, a + k]
                    c = wq[n, k] * w * w
                    gpp -= c * wf[WF_YD, a + k]
                    g3 -= c * wf[WF_YDD, a + k]
                h = _local_safe_step(g, gp, d * gpp, d * g3, m2, wf[WF_M4V, n])
                if h < hmin:
                    hmin = h
            else:
                h = _first_root(max(g, 0.0), gp, -m2)
            wf[WF_HZ, n] = tau + h
        if hskip < hmin:
            hmin = hskip
        if hmin <= 1e-15 * (1.0 + tau):
            return tau, nmin, EV_STOP, OK, it + 1
        tprev = tau
        tau += hmin
        hprev = hmin
        if tau > tmax_rel:
            return tau, -1, EV_STOP, ERR_TIME, it + 1
    return tau, -1, EV_STOP, ERR_ROOT, MAX_ROOT_ITER


@njit(cache=True)
def _rest_event(j, tnow, u, wf, wi, wq, s, fs, fd, l0th):
    """First t >= tnow before the next stop of the clusters next to resting slider j at which
    |F_j| reaches fs; inf if none. Returns (t, status)."""
    N = u.size
    nl = -1
    nr = -1
    thor = _INF
    if j > 0 and wi[WI_ST, j - 1] != 0:
        nl = j - 1
        thor = min(thor, wf[WF_CNT, wi[WI_CID, nl]])
    if j < N - 1 and wi[WI_ST, j + 1] != 0:
        nr = j + 1
        thor = min(thor, wf[WF_CNT, wi[WI_CID, nr]])
    if nl < 0 and nr < 0:
        return _INF, OK
    f0 = net_force(u, j, s, l0th)
    tol = EVENT_RTOL * (1.0 + fs)
    al = wi[WI_CID, nl] if nl >= 0 else 0
    ar = wi[WI_CID, nr] if nr >= 0 else 0
    ml = wi[WI_CB, al] - al + 1 if nl >= 0 else 0
    mr = wi[WI_CB, ar] - ar + 1 if nr >= 0 else 0
    tl0 = wf[WF_T0, al]
    tr0 = wf[WF_T0, ar]
    # senses of motion of the neighbours (constant until thor)
    sl = wi[WI_ST, nl] if nl >= 0 else 0
    sr = wi[WI_ST, nr] if nr >= 0 else 0
    # F_j and its first two derivatives at tnow; a cluster built now is at its reference
    # state, where x'' = F - mu_d cos(alpha) d
    f = f0
    fp = 0.0
    fpp = 0.0
    if nl >= 0:
        if tl0 == tnow:
            fp += wf[WF_V, nl]
            fpp += net_force(u, nl, s, l0th) - fd * sl
        else:
            dx, vel, acc = _disp_vel_acc(nl, al, ml, tnow - tl0, wf, wq)
            f += dx
            fp += vel
            fpp += acc
    if nr >= 0:
        if tr0 == tnow:
            fp += wf[WF_V, nr]
            fpp += net_force(u, nr, s, l0th) - fd * sr
        else:
            dx, vel, acc = _disp_vel_acc(nr, ar, mr, tnow - tr0, wf, wq)
            f += dx
            fp += vel
            fpp += acc
    if fs - f <= -tol or (fs - f <= tol and fp >= 0.0):
        return tnow, OK
    if fs + f <= -tol or (fs + f <= tol and fp <= 0.0):
        return tnow, OK
    if sl * sr >= 0:
        # F_j is monotone on [tnow, thor], in the sense sg: one threshold, at most one crossing
        sg = sl + sr
        sg = 1 if sg > 0 else -1
        thr = fs * sg
        fh = f0
        if nl >= 0:
            dx, vel, acc = _disp_vel_acc(nl, al, ml, thor - tl0, wf, wq)
            fh += dx
        if nr >= 0:
            dx, vel, acc = _disp_vel_acc(nr, ar, mr, thor - tr0, wf, wq)
            fh += dx
        gh = sg * (fh - thr)
        if gh < 0.0:
            return _INF, OK
        if gh <= tol:
            return thor, OK
        # bracketed Halley on g(t) = sg (F_j(t) - thr), increasing: g(lo) < 0 <= g(hi). The
        # neighbours' velocities often vanish at both ends (a slider that has just started, one
        # that stops at thor), so the first trial point is the root of the quadratic Taylor
        # model at tnow (the acceleration is not zero there), not a Newton step.
        lo = tnow
        hi = thor
        g = sg * (f - thr)
        h = _first_root(-g, -sg * fp, -sg * fpp)
        t = tnow + h if tnow + h < thor else 0.5 * (tnow + thor)
        for it in range(200):
            f = f0
            fp = 0.0
            fpp = 0.0
            if nl >= 0:
                dx, vel, acc = _disp_vel_acc(nl, al, ml, t - tl0, wf, wq)
                f += dx
                fp += vel
                fpp += acc
            if nr >= 0:
                dx, vel, acc = _disp_vel_acc(nr, ar, mr, t - tr0, wf, wq)
                f += dx
                fp += vel
                fpp += acc
            g = sg * (f - thr)
            gp = sg * fp
            gpp = sg * fpp
            if g >= -tol:
                hi = t
                if g <= tol:
                    return t, OK
            else:
                lo = t
            if hi - lo <= 1e-15 * (1.0 + hi):
                return hi, OK
            tn = lo - 1.0
            if gp > 0.0:
                den = 2.0 * gp * gp - g * gpp
                tn = t - 2.0 * g * gp / den if den > 0.0 else t - g / gp
            if not (lo < tn < hi):
                tn = 0.5 * (lo + hi)
            t = tn
        return hi, OK
    # between two clusters moving in opposite senses: safe steps
    m2 = _m2x(nl, al, ml, wf, wq) + _m2x(nr, ar, mr, wf, wq)
    t = tnow
    for it in range(MAX_ROOT_ITER):
        fu = fs - f
        fl = fs + f
        if fu <= -tol or (fu <= tol and fp >= 0.0):
            return t, OK
        if fl <= -tol or (fl <= tol and fp <= 0.0):
            return t, OK
        h = min(_safe_step(fu, -fp, m2), _safe_step(fl, fp, m2))
        t += h
        if t >= thor:
            return _INF, OK
        if h <= 1e-15 * (1.0 + t):
            return t, OK
        dx, vel, acc = _disp_vel_acc(nl, al, ml, t - tl0, wf, wq)
        f = f0 + dx
        fp = vel
        dx, vel, acc = _disp_vel_acc(nr, ar, mr, t - tr0, wf, wq)
        f += dx
        fp += vel
    return _INF, ERR_ROOT


@njit(cache=True)
def _advance(a, tnow, u, wf, wi, wq):
    """Move cluster a to time tnow in closed form; returns sum_n |dx_n| (for the dissipation)."""
    b = wi[WI_CB, a]
    m = b - a + 1
    tau = tnow - wf[WF_T0, a]
    _modes_at(a, m, tau, wf, WF_YD, WF_YDD, WF_Y3)
    dsum = 0.0
    for n in range(a, b + 1):
        dx, vel = _dot2(wq, n, wf, WF_YD, WF_YDD, a, m)
        u[n] += dx
        wf[WF_V, n] = vel
        dsum += abs(dx)
    wf[WF_T0, a] = tnow
    return dsum


@njit(cache=True, inline="always")
def _touches_sliding(j, st):
    return (j > 0 and st[j - 1] != 0) or (j < st.size - 1 and st[j + 1] != 0)


@njit(cache=True)
def rearrange_exact(u, wf, wi, wq, l0th, phys, qtab, omtab, qoff, woff, out):
    """Solve one rearrangement exactly; sliders with wi[WI_ST] != 0 slide (velocities wf[WF_V]).

    Accumulates dissipation, counts and sliding time into ``out``; returns a status code.
    """
    N = u.size
    s = phys[PH_SIN]
    fs = phys[PH_MUS]
    fd = phys[PH_MUD]
    tmax = phys[PH_TMAX]
    st = wi[WI_ST]
    tnow = 0.0
    diss = 0.0
    status = OK
    prof = out.size > R_SIZE
    t0 = 0
    mb = 0
    if prof:
        tr0 = ticks()
    # [alo..ahi]: first and last sliding slider (every candidate event lies in [alo-1..ahi+1])
    alo = 0
    while alo < N and st[alo] == 0:
        alo += 1
    ahi = N - 1
    while ahi >= 0 and st[ahi] == 0:
        ahi -= 1
    for n in range(alo, ahi + 1):
        wi[WI_CID, n] = -1  # set by the builds below (a stale value could name a wrong cluster)
    lo = alo
    hi = ahi
    while True:
        # (re)build the clusters of [lo..hi] and search their next stops
        n = lo
        while n <= hi:
            if st[n] == 0:
                n += 1
                continue
            a = n
            while n + 1 <= hi and st[n + 1] != 0:
                n += 1
            if prof:
                t0 = ticks()
            _build(a, n, tnow, u, wf, wi, wq, s, fd, l0th, qtab, omtab, qoff, woff)
            if prof:
                mb = P_M + 4 * m_bin(n - a + 1)
                t1 = add_ticks(out, P_T_BUILD, t0)
                out[R_SIZE + mb + 1] += t1 - t0
                t0 = t1
            tau, ne, kind, status, nit = _cluster_event(a, wf, wi, wq, u, s, fs, l0th, 0.0,
                                                         tmax - tnow)
            if prof:
                t1 = add_ticks(out, P_T_STOP, t0)
                out[R_SIZE + mb] += 1.0
                out[R_SIZE + mb + 2] += t1 - t0
                out[R_SIZE + mb + 3] += nit
            out[R_NBUILD] += 1.0
            out[R_NBUILDW] += (n - a + 1) ** 2
            out[R_NROOT] += nit
            if status != OK:
                break
            wf[WF_CNT, a] = tnow + tau
            wi[WI_CNS, a] = ne
            wi[WI_CNK, a] = kind
            n += 1
        if status != OK:
            break
        if prof:
            t0 = ticks()
        # the clusters just outside [lo..hi] watch the starts of lo-1 and hi+1 only while those
        # have no other sliding neighbour: where that changed, their search is redone from now
        for side in range(2):
            j = lo - 1 if side == 0 else hi + 1
            c = j - 1 if side == 0 else j + 1
            if j < 0 or j > N - 1 or c < 0 or c > N - 1 or st[j] != 0 or st[c] == 0:
                continue
            a = wi[WI_CID, c]
            if ((wi[WI_MON, a] >> (1 - side)) & 1) == _watched(a, wi[WI_CB, a], st) >> (1 - side) & 1:
                continue
            t0a = wf[WF_T0, a]
            tau, ne, kind, status, nit = _cluster_event(a, wf, wi, wq, u, s, fs, l0th, tnow - t0a,
                                                         tmax - t0a)
            out[R_NROOT] += nit
            if status != OK:
                break
            wf[WF_CNT, a] = t0a + tau
            wi[WI_CNS, a] = ne
            wi[WI_CNK, a] = kind
        if status != OK:
            break
        # resting sliders between two clusters: their starts are searched on their own
        for j in range(max(lo - 1, 0), min(hi + 1, N - 1) + 1):
            if st[j] == 0 and _touches_sliding(j, st):
                if j > 0 and j < N - 1 and st[j - 1] != 0 and st[j + 1] != 0:
                    t, status = _rest_event(j, tnow, u, wf, wi, wq, s, fs, fd, l0th)
                    if prof:
                        out[R_SIZE + P_N_START] += 1.0
                else:
                    t = _INF  # watched by its cluster
                wf[WF_JT, j] = t
                if status != OK:
                    break
        if prof:
            t0 = add_ticks(out, P_T_START, t0)
        if status != OK:
            break
        if alo > ahi:
            break  # every slider rests
        # the earliest event (ties: lowest slider index)
        te = _INF
        who = -1
        n = max(alo - 1, 0)
        nend = min(ahi + 1, N - 1)
        while n <= nend:
            if prof:
                out[R_SIZE + P_N_SELECT] += 1.0
            if st[n] != 0:
                if wf[WF_CNT, n] < te:
                    te = wf[WF_CNT, n]
                    who = n
                n = wi[WI_CB, n] + 1
            else:
                if _touches_sliding(n, st) and wf[WF_JT, n] < te:
                    te = wf[WF_JT, n]
                    who = n
                n += 1
        if prof:
            t0 = add_ticks(out, P_T_SELECT, t0)
        if te > tmax or who < 0:
            status = ERR_TIME
            break
        tnow = te
        if st[who] != 0:
            is_stop = wi[WI_CNK, who] == EV_STOP
            if not is_stop:
                who = wi[WI_CNS, who]  # a watched neighbour of the cluster starts
        else:
            is_stop = False
        if is_stop:
            a = who
            lo = a
            hi = wi[WI_CB, a]
            ns = wi[WI_CNS, a]
            diss += _advance(a, tnow, u, wf, wi, wq)
            wf[WF_V, ns] = 0.0
            f = net_force(u, ns, s, l0th)
            if not np.isfinite(f):
                status = ERR_NONFINITE
                break
            if abs(f) <= fs:
                st[ns] = 0
                wi[WI_CID, ns] = -1
                out[R_NSTOP] += 1.0
                while alo <= ahi and st[alo] == 0:
                    alo += 1
                while ahi >= alo and st[ahi] == 0:
                    ahi -= 1
            else:
                st[ns] = 1 if f > 0.0 else -1
                out[R_NREV] += 1.0
        else:
            j = who
            lo = j
            hi = j
            if j > 0 and st[j - 1] != 0:
                al = wi[WI_CID, j - 1]
                diss += _advance(al, tnow, u, wf, wi, wq)
                lo = al
            if j < N - 1 and st[j + 1] != 0:
                ar = wi[WI_CID, j + 1]
                diss += _advance(ar, tnow, u, wf, wi, wq)
                hi = wi[WI_CB, ar]
            f = net_force(u, j, s, l0th)
            st[j] = 1 if f > 0.0 else -1
            wf[WF_V, j] = 0.0
            out[R_NSTART] += 1.0
            if j < alo:
                alo = j
            if j > ahi:
                ahi = j
        if prof:
            add_ticks(out, P_T_ADVANCE, t0)
    if status != OK:
        # leave a consistent snapshot: every cluster moved to tnow
        n = 0
        while n < N:
            if st[n] != 0 and wi[WI_CID, n] == n:
                diss += _advance(n, tnow, u, wf, wi, wq)
                n = wi[WI_CB, n] + 1
            else:
                n += 1
    out[R_DISS] += fd * diss
    out[R_TSLIDE] += tnow
    if prof:
        add_ticks(out, P_T_REARR, tr0)
    return status
