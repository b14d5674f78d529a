"""The quasi-static driving protocol: half-cycles and runs of many half-cycles (numba kernels).

A half-cycle moves theta monotonically from its value to a target (+A after a contraction, -A
after a dilation). With every slider at rest only the end sliders feel theta:

    F_0(theta)     = F_0     - l0 (theta - theta_now)     (top slider, pulled up as theta grows)
    F_{N-1}(theta) = F_{N-1} + l0 (theta - theta_now)     (bottom slider, pushed down)

so the next critical dilation is in closed form: rising theta destabilises slider 0 at
|dtheta| = (F_0 + mu_s c) / l0 (it slides up) and slider N-1 at (mu_s c - F_{N-1}) / l0 (it
slides down); falling theta, slider 0 at (mu_s c - F_0) / l0 (down), slider N-1 at
(F_{N-1} + mu_s c) / l0 (up), with c = cos(alpha). Then:

1. if the nearer critical dilation lies at or beyond the target, theta goes to the target and
   the half-cycle ends;
2. else theta is set to it, the critical slider(s) start from rest and one rearrangement is
   solved (``exact`` / ``verlet`` / ``plain``) until every slider rests again; go to 1.

While theta moves at fixed positions the driving does the work W = -l0 sum_i T_i dtheta
(``forces.driving_work``). With mu_s = mu_d the half-cycle is solved by its exact quasi-static
limit (``quasistatic``).
"""

import math

import numpy as np
from numba import njit, prange

from .exact import rearrange_exact
from .forces import driving_work, elastic_energy, net_force
from .layout import (ERR_NONFINITE, ERR_REARR, OK, PH_L0, PH_MAXREARR, PH_MUS, PH_QUASI, PH_SIN,
                     PH_SOLVER, R_DEL, R_DGRAV, R_HEAT, R_JUMP, R_NEVENT, R_NREARR, R_NREV,
                     R_NSTART, R_NSTOP, R_SIZE, R_THETA, R_WORK, R_XG, SC_OFFSET, SC_THETA,
                     SOLVER_EXACT, SOLVER_VERLET, WF_A, WF_AO, WF_F, WF_FO, WF_UO, WF_V, WF_VO,
                     WI_CE, WI_CS, WI_ST)
from .profiling import P_SIZE, P_T_HALF, add_ticks, ticks
from .quasistatic import half_cycle_quasistatic
from .verlet import rearrange_plain, rearrange_verlet

#: Recentring threshold: once |mean u| exceeds it the creep is moved into the offset.
RECENTRE_MIN = 1024.0


@njit(cache=True)
def critical_step(u, theta, sigma, s, fs, l0):
    """(|dtheta| >= 0 to the next critical dilation in direction sigma, which end: 1 top, 2 bottom, 3 both)."""
    N = u.size
    l0th = l0 * theta
    f0 = net_force(u, 0, s, l0th)
    fn = net_force(u, N - 1, s, l0th)
    if sigma > 0:
        x0 = (f0 + fs) / l0
        xn = (fs - fn) / l0
    else:
        x0 = (fs - f0) / l0
        xn = (fn + fs) / l0
    x0 = max(x0, 0.0)
    xn = max(xn, 0.0)
    if x0 < xn:
        return x0, 1
    if xn < x0:
        return xn, 2
    return x0, 3


@njit(cache=True)
def recentre(u, sc):
    """Move an integer part of the creep from u into the offset, exactly (Sterbenz lemma).

    Applied only when |mean u| >= max(1024, 4 * spread of u): then every u_n lies within a factor
    2 of the shift c = floor(mean u), so u_n - c is exact and no information is lost.
    """
    N = u.size
    lo = u[0]
    hi = u[0]
    tot = 0.0
    for n in range(N):
        tot += u[n]
        lo = min(lo, u[n])
        hi = max(hi, u[n])
    mean = tot / N
    if abs(mean) < max(RECENTRE_MIN, 4.0 * (hi - lo)):
        return
    c = math.floor(mean)
    for n in range(N):
        u[n] -= c
    sc[SC_OFFSET] += c


@njit(cache=True)
def centre_of_mass(u, sc, l0):
    """x_g = (1/N) sum_n x_n with x_n = n l0 + u_n + offset."""
    N = u.size
    tot = 0.0
    for n in range(N):
        tot += u[n]
    return sc[SC_OFFSET] + tot / N + 0.5 * l0 * (N - 1)


@njit(cache=True)
def rearrange(u, wf, wi, wq, l0th, phys, qtab, omtab, qoff, woff, out):
    """One rearrangement with the solver of ``phys``, from the sliding set wi[WI_ST] and the
    velocities wf[WF_V], until every slider rests."""
    solver = int(phys[PH_SOLVER])
    st = wi[WI_ST]
    v = wf[WF_V]
    if solver == SOLVER_EXACT:
        return rearrange_exact(u, wf, wi, wq, l0th, phys, qtab, omtab, qoff, woff, out)
    if solver == SOLVER_VERLET:
        return rearrange_verlet(u, v, wf[WF_A], wf[WF_F], wf[WF_FO], st, wi[WI_CS], wi[WI_CE],
                                wf[WF_UO], wf[WF_VO], wf[WF_AO], l0th, phys, out)
    return rearrange_plain(u, v, wf[WF_A], wf[WF_F], wf[WF_FO], st, wf[WF_UO], wf[WF_VO],
                           wf[WF_AO], l0th, phys, out)


@njit(cache=True)
def half_cycle(u, sc, target, phys, wf, wi, wq, qtab, omtab, qoff, woff, out):
    """Drive theta from sc[SC_THETA] to ``target``; fill the record ``out``; return a status."""
    N = u.size
    prof = out.size > R_SIZE
    if prof:
        th0 = ticks()
        for k in range(R_SIZE + P_SIZE):
            out[k] = 0.0
    for k in range(R_SIZE):
        out[k] = 0.0
    s = phys[PH_SIN]
    fs = phys[PH_MUS]
    l0 = phys[PH_L0]
    maxr = phys[PH_MAXREARR]
    theta = sc[SC_THETA]
    xsum0 = 0.0
    for n in range(N):
        xsum0 += u[n]
    e0 = elastic_energy(u, l0 * theta)
    out[R_HEAT] = abs(target - theta)
    st = wi[WI_ST]
    v = wf[WF_V]
    status = OK
    if target != theta:
        sigma = 1.0 if target > theta else -1.0
        if phys[PH_QUASI] != 0.0:
            theta, status = half_cycle_quasistatic(u, theta, target, phys, out)
        else:
            while True:
                x, which = critical_step(u, theta, sigma, s, fs, l0)
                if x >= abs(target - theta):
                    out[R_WORK] += driving_work(u, l0, theta, target)
                    theta = target
                    break
                thc = theta + sigma * x
                out[R_WORK] += driving_work(u, l0, theta, thc)
                theta = thc
                out[R_NREARR] += 1.0
                if out[R_NREARR] > maxr:
                    status = ERR_REARR
                    break
                for n in range(N):
                    st[n] = 0
                    v[n] = 0.0
                if which & 1:
                    st[0] = -1 if sigma > 0 else 1
                    out[R_NSTART] += 1.0
                if which & 2:
                    st[N - 1] = 1 if sigma > 0 else -1
                    out[R_NSTART] += 1.0
                status = rearrange(u, wf, wi, wq, l0 * theta, phys, qtab, omtab, qoff, woff, out)
                if status != OK:
                    break
    sc[SC_THETA] = theta
    xsum1 = 0.0
    finite = True
    for n in range(N):
        xsum1 += u[n]
        if not np.isfinite(u[n]):
            finite = False
    if status == OK and not finite:
        status = ERR_NONFINITE
    out[R_JUMP] = (xsum1 - xsum0) / N
    out[R_THETA] = theta
    out[R_DEL] = elastic_energy(u, l0 * theta) - e0
    out[R_DGRAV] = -s * (xsum1 - xsum0)
    out[R_NEVENT] = out[R_NSTART] + out[R_NSTOP] + out[R_NREV]
    if status == OK:
        recentre(u, sc)
    out[R_XG] = centre_of_mass(u, sc, l0)
    if prof:
        add_ticks(out, P_T_HALF, th0)
    return status


@njit(cache=True)
def run_half_cycles(u, sc, targets, phys, wf, wi, wq, qtab, omtab, qoff, woff, rec, springs,
                    record_springs):
    """Run len(targets) half-cycles in one compiled call; returns (status, half-cycles done).

    rec[i] receives the record of half-cycle i, springs[i] its spring lengths
    l_i = x_{i+1} - x_i = l0 + u_{i+1} - u_i (if record_springs).
    """
    N = u.size
    l0 = phys[PH_L0]
    for i in range(targets.size):
        status = half_cycle(u, sc, targets[i], phys, wf, wi, wq, qtab, omtab, qoff, woff, rec[i])
        if record_springs:
            for k in range(N - 1):
                springs[i, k] = l0 + (u[k + 1] - u[k])
        if status != OK:
            return status, i
    return OK, targets.size


@njit(cache=True, parallel=True)
def run_batch(U, SC, targets, PHYS, WF, WI, WQ, qtab, omtab, qoff, woff, REC, STATUS):
    """One half-cycle for each of K independent chains (rows), in parallel over cores.

    ``PHYS`` [K, PH_SIZE]: each chain's own parameters (row e is ``phys`` of chain e, as
    ``chain.kernel_params`` builds it), so the chains of one batch may differ in l0, alpha and
    friction. They share N (the arrays' width) and the mode tables, which depend on N only; a
    row with ``PH_QUASI`` set is solved by the quasi-static limit and ignores WQ and the tables.
    """
    K = U.shape[0]
    for e in prange(K):
        STATUS[e] = half_cycle(U[e], SC[e], targets[e], PHYS[e], WF[e], WI[e], WQ[e], qtab, omtab,
                               qoff, woff, REC[e])
