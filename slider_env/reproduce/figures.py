"""One function per figure of the paper: load its runs, analyse, plot, compare with the paper.

Each ``fig_N(runs, load, out_dir)`` receives the figure's runs (role -> RunSpec), a loader
(RunSpec -> HalfCycleRecords) and the output folder; it writes ``fig_N.png`` and returns a
``FigureResult`` whose rows (quantity, paper's value, ours, verdict) go into REPRODUCTION.md.
No simulation happens here; the analysis is ``slider_env.analysis``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from .. import analysis as A
from ..params import ChainParams
from .plan import FIG4_A, FIG4_B, FIG6_AMPS, FIG7_AMPS

PAPER = ChainParams()
#: Labels in matplotlib's mathtext: the paper's symbols rendered, not spelt out.
TWO_A = r"$2A_\theta$"
CAPTION = r"$N = 30$, $\ell_0 = 10^3$, $\mu_d = 0.5$, $\mu_s = 0.6$, $\tan\alpha = 0.25$"
CAPTION_1011 = (r"$N = 30$, $\ell_0 = 10^3$, $\mu_d = 0.5$, $\tan\alpha = 0.25$, $\mu_s$ as labelled; "
                r"(b) $\mu_s = 0.6$, $N \ell_0 = 3 \times 10^4$")


@dataclass
class Row:
    quantity: str
    paper: str
    ours: str
    run: str
    verdict: str


@dataclass
class FigureResult:
    number: int
    title: str
    png: str
    rows: list = field(default_factory=list)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.dpi": 110, "font.size": 9, "axes.titlesize": 9})
    return plt


def _save(fig, out_dir, n, caption):
    fig.suptitle(caption, fontsize=7, color="0.3", y=1.0)
    fig.tight_layout()
    path = Path(out_dir) / f"fig_{n}.png"
    fig.savefig(path, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name


def _len(spec):
    return f"{spec.half_cycles} hc (+{spec.warmup} warm-up), seed {spec.seed}"


def _fmt_ci(x, ci, digits=3):
    lo, hi = ci
    f = lambda v: "inf" if not math.isfinite(v) else f"{v:.{digits}g}"
    return f"{x:.{digits}g} [{f(lo)}, {f(hi)}]"


def _solver_legend(label: str) -> str:
    """The plot's form of ``_solver_label``: "Verlet, $\\Delta t$ = 0.005"."""
    return label.replace("Verlet dt=", r"Verlet, $\Delta t$ = ")


def _solver_label(spec):
    p = spec.params
    return "exact" if p.solver == "exact" else f"Verlet dt={p.dt:g}"


def _amplitudes(k: int) -> str:
    return f"{k} amplitude" + ("" if k == 1 else "s")


def _tau_verdict(fits) -> str:
    """Verdict on tau_cut ~ 205: CIs open to infinity (a pure power law not rejected) carry no
    evidence either way and are counted apart, as are fits without a CI (NaN: not measured)."""
    def kind(f):
        lo, hi = f.tau_cut_ci
        if math.isnan(lo) or math.isnan(hi):
            return "nan"
        if not math.isfinite(hi):
            return "open"
        return "ok" if lo <= 205 <= hi else "bad"

    kinds = [kind(f) for f in fits]
    ok, bad, open_, nan = (kinds.count(k) for k in ("ok", "bad", "open", "nan"))
    finite = [f.tau_cut for f in fits if math.isfinite(f.tau_cut)]
    span = f"; finite estimates {min(finite):.3g} ... {max(finite):.3g}" if finite else ""
    parts = [f"205 inside a bounded CI at {_amplitudes(ok)}", f"outside it at {bad}",
             f"CI unbounded (pure power law not rejected) at {open_}"]
    if nan:
        parts.append(f"no CI (not measured) at {nan}")
    counts = ", ".join(parts) + f"; {_amplitudes(len(fits))} in all{span}"
    if ok and not bad:
        head = "agrees" if not (open_ or nan) else "agrees where bounded"
    elif bad and not ok:
        head = "differs"
    elif bad:
        head = "partly"
    else:
        head = "not measured"
    return f"{head}: {counts}"


def _finite(*xs) -> bool:
    """Every statistic a number (a NaN or None means: not measured)."""
    return all(x is not None and math.isfinite(float(x)) for x in xs)


def _g(x, spec: str = ".2g") -> str:
    """A statistic in the table; NaN (too few data to compute it) as "not measured"."""
    return format(x, spec) if _finite(x) else "not measured"


def _min_p(ps) -> tuple[float, int]:
    """(the smallest finite p-value, NaN if none; how many are NaN: not measured)."""
    finite = [float(p) for p in ps if _finite(p)]
    return (min(finite) if finite else float("nan")), len(ps) - len(finite)


def _gof_verdict(ps, agree: str, differ: str, detail: str = "") -> str:
    """Goodness of fit over amplitudes at the 0.1 % level: "agrees" if every measured p-value
    passes, "differs" with the smallest, "not measured" when no p-value could be computed;
    amplitudes without a p-value are counted in the verdict."""
    pmin, n_nan = _min_p(ps)
    if not _finite(pmin):
        return "not measured (too few periods for the binned test at every amplitude)"
    head = agree if pmin > 0.001 else f"{differ} (min p = {pmin:.2g}){detail}"
    if n_nan:
        head += f"; not measured at {_amplitudes(n_nan)} of {len(ps)} (too few periods for the binned test)"
    return head


def _rho_verdict(rho, negative: bool) -> str:
    """Spearman trend: |rho| > 0.5 in the expected direction; NaN (a constant series) is "not
    measured"."""
    if not _finite(rho):
        return "not measured (Spearman rho undefined)"
    return "agrees" if (rho < -0.5 if negative else rho > 0.5) else "differs"


def _ks_verdict(p, n_ref: int, n: int, what: str = "the creep jumps") -> str:
    """Two-sample KS verdict at the 1 % level; a NaN p-value (too few values to test) is "not
    measured", never "agrees"."""
    if not _finite(p):
        return f"not measured (too few of {what} for the KS test: {n} vs {n_ref} in the reference run)"
    return f"agrees (KS p >= 0.01 on {what})" if p >= 0.01 else f"differs (KS p < 0.01 on {what})"


def _point_lengths(runs) -> str:
    """Run length per point of a scan, from the specs: '10000 hc (mu_s=0.55, ...); 5000 hc (...)'."""
    groups = {}
    for role, spec in runs.items():
        groups.setdefault(spec.half_cycles, set()).add(role.split()[0])
    return "per point: " + "; ".join(f"{n} hc ({', '.join(sorted(g))})"
                                     for n, g in sorted(groups.items(), reverse=True))


def _amplitude_axis(ax):
    """2A tick labels that do not overlap (amplitudes 1e-4 apart)."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.tick_params(axis="x", labelrotation=20)


# ------------------------------------------------------------------------------- fig. 2
def fig_2(runs, load, out_dir):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    rows = []
    for ax, a in zip(axes, (0.0074, 0.008)):
        means = {}
        for role, spec in runs.items():
            if not role.startswith(f"2A={a} "):
                continue
            r = load(spec)
            t = np.arange(1, len(r) + 1) / 2.0
            ax.plot(t, r.xg - r.xg[0] + r.jump[0], lw=1, label=_solver_legend(_solver_label(spec)))
            # batch means (10 batches): creep near 2A* is intermittent, so the naive
            # std/sqrt(n) underestimates the error of the mean many times over
            means[_solver_label(spec)] = (r.jump.mean(), A.batch_means_se(r.jump, n_batches=10), len(r))
        ax.set_xlabel(r"$t$ (thermal cycles)")
        ax.set_ylabel(r"$\tilde x_g(t) - \tilde x_g(0)$")
        ax.set_title(f"{TWO_A} = {a} ($2A^*$ = {PAPER.two_amp_critical:.6f})")
        ax.legend(fontsize=7)
        vals = "; ".join(f"{k}: {m:.3g} +- {s:.2g} ({n} hc)" for k, (m, s, n) in means.items())
        vals += " (+- batch-means SE, 10 batches)"
        spread = max(m for m, _, _ in means.values()) - min(m for m, _, _ in means.values())
        se = math.sqrt(sum(s**2 for _, s, _ in means.values()))
        verdict = ("not measured (no batch-means error)" if not _finite(spread, se) else
                   "agrees: trajectories differ (chaos), mean creep consistent across dt"
                   if spread <= 3 * se + 0.05 else f"differs: mean creep spread {spread:.3g} > 3 SE "
                   f"(batch-means SE, combined {se:.2g})")
        rows.append(Row(f"fig. 2, 2A = {a}: mean creep per half-cycle by solver", "chaotic, slow creep near 2A*; "
                        "statistics independent of dt", vals, "from the same seeded state", verdict))
    return FigureResult(2, "Centre of mass x_g(t) for three time steps", _save(fig, out_dir, 2, CAPTION), rows)


# ------------------------------------------------------------------------------- fig. 3
def fig_3(runs, load, out_dir):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.4))
    data = {}
    for role, spec in runs.items():
        r = load(spec)
        data[_solver_label(spec)] = (r.jump, spec)
    edges = np.linspace(-1, 8, 46)
    for label, (j, spec) in data.items():
        h, _ = np.histogram(j, bins=edges, density=True)
        ax.plot(0.5 * (edges[1:] + edges[:-1]), np.where(h > 0, h, np.nan), "o-", ms=3, lw=0.8,
                label=f"{_solver_legend(label)} ({len(j)} hc)")
    ax.set_yscale("log")
    ax.set_xlabel(r"$\tilde s_g$")
    ax.set_ylabel(r"$P(\tilde s_g)$")
    ax.set_title(f"{TWO_A} = 0.0073")
    ax.legend(fontsize=7)
    rows = []
    ref_label = "exact"
    ref = data[ref_label][0]
    for label, (j, spec) in data.items():
        if label == ref_label:
            continue
        ks = stats.ks_2samp(ref, j)
        creep_ref, creep = ref[np.abs(ref) >= 0.7], j[np.abs(j) >= 0.7]
        rf = (np.mean(np.abs(ref) < 0.7), np.mean(np.abs(j) < 0.7))
        ks_c = stats.ks_2samp(creep_ref, creep).pvalue if creep_ref.size > 5 and creep.size > 5 else float("nan")
        verdict = _ks_verdict(ks_c, creep_ref.size, creep.size)
        ks_c_text = (f"{ks_c:.2g}" if _finite(ks_c) else
                     f"not measured ({creep.size} creep jumps vs {creep_ref.size}; the test needs more than 5 each)")
        rows.append(Row(f"fig. 3: jump distribution, {label} vs exact",
                        "same distribution for dt = 5e-3, 1e-3, 1e-4",
                        f"rest fraction {rf[1]:.3f} vs {rf[0]:.3f}; KS p (all jumps) {ks.pvalue:.2g}, "
                        f"KS p (|s| >= 0.7) {ks_c_text}",
                        _len(spec), verdict + "; all-jump KS assumes independence, which the long "
                        "quiescent periods violate"))
    return FigureResult(3, "Jump-size distribution at 2A = 0.0073 for several time steps",
                        _save(fig, out_dir, 3, CAPTION), rows)


# ------------------------------------------------------------------------------- fig. 4
def fig_4(runs, load, out_dir):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    rows = []
    stats_a = []
    for a in FIG4_A:
        r = load(runs[f"a 2A={a}"])
        h = A.jump_histogram(r.jump, bins=np.linspace(-2, 60, 125))
        axes[0].plot(h.centres, np.where(h.density > 0, h.density, np.nan), lw=0.9, label=f"{a}")
        stats_a.append((a, r.jump.mean(), r.jump.std(ddof=1), np.mean(np.abs(r.jump) < 0.7), runs[f"a 2A={a}"]))
    axes[0].set_yscale("log")
    axes[0].set_xlabel(r"$\tilde s_g$")
    axes[0].set_ylabel(r"$P(\tilde s_g)$")
    axes[0].set_title(f"(a) {TWO_A} = 0.007 ... 0.013")
    axes[0].legend(fontsize=6, ncol=2, title=TWO_A, title_fontsize=7)
    stats_b = []
    for a in FIG4_B:
        r = load(runs[f"b 2A={a}"])
        h = A.jump_histogram(r.jump, bins=np.linspace(-1, 8, 46))
        axes[1].plot(h.centres, np.where(h.density > 0, h.density, np.nan), lw=0.9, label=f"{a}")
        stats_b.append((a, r.jump.mean(), r.jump.std(ddof=1), np.mean(np.abs(r.jump) < 0.7), runs[f"b 2A={a}"]))
    axes[1].set_yscale("log")
    axes[1].set_xlabel(r"$\tilde s_g$")
    axes[1].set_title(f"(b) {TWO_A} = 0.0071 ... 0.008")
    axes[1].legend(fontsize=6, ncol=2, title=TWO_A, title_fontsize=7)
    far = [s for s in stats_a if s[0] >= 0.009]
    dev = [abs(m / PAPER.eq11_creep(a) - 1) for a, m, _, _, _ in far]
    rows.append(Row("fig. 4a: 2A >= 0.009, single peak, mean vs eq. 11",
                    "single peak, mean increasing linearly per eq. 11",
                    "; ".join(f"{a}: mean {m:.3g} (eq. 11 {PAPER.eq11_creep(a):.3g}), rest {f:.2f}" for a, m, _, f, _ in far),
                    _len(far[0][4]), "agrees" if max(dev) < 0.05 and all(f == 0 for *_, f, _ in far)
                    else f"differs (max deviation {max(dev):.1%})"))
    inter = [s for s in stats_b if 0.0071 < s[0] < 0.008]
    bimodal = [a for a, m, sd, f, _ in inter if 0.0 < f < 1.0]
    rows.append(Row("fig. 4b: bimodal (peak at 0 and a creep peak) for 0.0071 < 2A < 0.008",
                    "bimodal in 0.0071 < 2A < 0.008",
                    "rest fractions " + ", ".join(f"{a}: {f:.2f}" for a, _, _, f, _ in inter),
                    _len(inter[0][4]), f"agrees for {len(bimodal)}/{len(inter)} amplitudes"
                    + ("" if len(bimodal) == len(inter) else " (the others show a single peak in this run length)")))
    low = [s for s in stats_a + stats_b if s[0] <= 0.0071]
    rows.append(Row("fig. 4: 2A <= 0.0071, only the peak at 0",
                    "only the peak at 0 below 2A = 0.0071",
                    ", ".join(f"{a}: rest fraction {f:.3f}" for a, _, _, f, _ in low), _len(low[0][4]),
                    "agrees" if all(f > 0.97 for *_, f, _ in low) else "differs (creep below 0.0071)"))
    return FigureResult(4, "Jump-size distributions", _save(fig, out_dir, 4, CAPTION), rows)


# ------------------------------------------------------------------------------- figs. 5-6
def _durations(runs, load, kind):
    out = {}
    for a in FIG6_AMPS:
        spec = runs[f"2A={a}"]
        r = load(spec)
        out[a] = (A.durations(r.jump, kind), spec)
    return out


def fig_5(runs, load, out_dir):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    d = _durations(runs, load, "creep")
    fits = {}
    for a, (dur, spec) in d.items():
        if dur.complete.size < 3:
            continue
        f = A.fit_geometric(dur.complete, dur.censored)
        fits[a] = (f, dur, spec)
        t = np.arange(1, max(dur.complete.max(), 2) + 1)
        sf = np.array([(dur.complete >= k).mean() for k in t])
        axes[0].plot(t, sf, "o", ms=2.5, label=f"{a}")
        axes[0].plot(t, (1 - f.p) ** (t - 1), "-", lw=0.7, color=axes[0].lines[-1].get_color())
    axes[0].set_yscale("log")
    axes[0].set_xlabel("creep-period duration $t$ (half-cycles)")
    axes[0].set_ylabel(r"$P(T \geq t)$")
    axes[0].legend(fontsize=6, ncol=2, title=TWO_A, title_fontsize=7)
    amps = sorted(fits)
    if amps:
        axes[1].errorbar(amps, [fits[a][0].mean for a in amps],
                         yerr=np.array([[fits[a][0].mean - fits[a][0].mean_ci[0], fits[a][0].mean_ci[1] - fits[a][0].mean]
                                        for a in amps]).T, fmt="o-")
    axes[1].set_xlabel(TWO_A)
    _amplitude_axis(axes[1])
    axes[1].set_yscale("log")  # it spans two decades between 0.0073 and 0.0079
    axes[1].set_ylabel("mean survival time of creep (half-cycles)")
    rows = []
    gofs, kss = [], []
    tail = []  # the geometric law for t >= 2 (durations shifted by one), and P(1) against it
    for a in amps:
        f, dur, spec = fits[a]
        try:
            g = A.binned_goodness_of_fit(dur.complete, f, n_params=1)
            gofs.append(g.p_value)
        except ValueError:
            gofs.append(float("nan"))
        kss.append(A.ks_distance(dur.complete, f))
        c2, k2 = dur.complete[dur.complete >= 2] - 1, dur.censored[dur.censored >= 2] - 1
        if c2.size < 3:
            continue
        f2 = A.fit_geometric(c2, k2)
        try:
            p2 = A.binned_goodness_of_fit(c2, f2, n_params=1).p_value
        except ValueError:
            p2 = float("nan")
        tail.append((a, p2, np.sum(dur.complete == 1) / (dur.complete.size * f.p)))
    if len(amps) >= 3:
        rho = stats.spearmanr(amps, [fits[a][0].mean for a in amps])
        spec = fits[amps[0]][2]
        rows.append(Row("fig. 5: creep durations exponential (geometric MLE, binned chi2 p-values)",
                        "exponential for every A",
                        ", ".join(f"{a}: p={_g(g)}, KS D={k:.3f} (n={fits[a][1].complete.size})"
                                  for a, g, k in zip(amps, gofs, kss)),
                        _len(spec), _gof_verdict(gofs, "agrees", "differs at some amplitudes",
                                                 f", by at most {max(kss):.3f} in the CDF (KS distance)")))
        if tail:
            rows.append(Row("fig. 5: creep durations t >= 2 geometric; P(t = 1) against the geometric law",
                            "exponential for every A",
                            ", ".join(f"{a}: p(t >= 2) = {_g(p2)}, P(1) obs/geometric = {one:.2f}"
                                      for a, p2, one in tail), _len(spec),
                            _gof_verdict([p for _, p, _ in tail], "agrees for t >= 2", "differs for t >= 2 too")
                            + f"; one-half-cycle creep periods {min(o for *_, o in tail):.2f}"
                              f"-{max(o for *_, o in tail):.2f} x the geometric law"))
        rows.append(Row("fig. 5 inset: mean survival time of creep vs 2A",
                        "grows with 2A",
                        ", ".join(f"{a}: {_fmt_ci(fits[a][0].mean, fits[a][0].mean_ci)}" for a in amps)
                        + f"; Spearman rho = {_g(rho.statistic, '.2f')}", _len(spec),
                        _rho_verdict(rho.statistic, negative=False)))
    else:
        rows.append(Row("fig. 5", "exponential; mean survival grows with 2A", "too few creep periods",
                        "-", "not measured (run too short)"))
    return FigureResult(5, "Durations of creep periods", _save(fig, out_dir, 5, CAPTION), rows)


def fig_6(runs, load, out_dir):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    d = _durations(runs, load, "quiescent")
    fits = {}
    dens_min = 1.0
    for a, (dur, spec) in d.items():
        if dur.complete.size < 10:
            continue
        try:
            # the tail law holds above a t_min chosen by KS distance (Clauset et al.); below it
            # are the short rests between creep jumps, another population
            sel = A.select_t_min(dur.complete, dur.censored, min_tail=min(100, dur.complete.size))
        except ValueError:
            continue
        f = sel.fit
        fits[a] = (f, dur, spec)
        tmax = int(dur.complete.max())
        edges = np.unique(np.round(np.logspace(0, math.log10(tmax + 1), 30)).astype(int))
        cnt, _ = np.histogram(dur.complete, bins=edges)
        widths = np.diff(edges)
        centers = np.sqrt(edges[:-1] * np.maximum(edges[1:] - 1, edges[:-1]))
        dens = cnt / widths / dur.complete.size
        axes[0].plot(centers, np.where(dens > 0, dens, np.nan), "o", ms=2.5, label=f"{a}")
        dens_min = min(dens_min, dens[dens > 0].min())
        # the fit, scaled to the fraction of durations >= t_min, over the observed range
        t = np.unique(np.round(np.geomspace(f.t_min, tmax, 200)).astype(int))
        w = np.mean(dur.complete >= f.t_min)
        axes[0].plot(t, w * f.pmf(t), "-", lw=0.7, color=axes[0].lines[-1].get_color())
    axes[0].set_xscale("log")
    axes[0].set_yscale("log")
    axes[0].set_xlabel("quiescent-period duration $t$ (half-cycles)")
    axes[0].set_ylabel(r"$P(t)$")
    axes[0].set_ylim(dens_min / 10, 2.0)
    axes[0].legend(fontsize=6, ncol=2, title=TWO_A, title_fontsize=7)
    amps = sorted(fits)
    rows = []
    if amps:
        b = [fits[a][0].b for a in amps]
        bci = np.array([fits[a][0].b_ci for a in amps])
        axes[1].errorbar(amps, b, yerr=np.abs(bci.T - np.array(b)), fmt="o-")
        axes[1].set_xlabel(TWO_A)
        _amplitude_axis(axes[1])
        axes[1].set_ylabel(r"exponent $b$ of $t^b e^{-t/\tau_{cut}}$")
        spec = fits[amps[0]][2]
        taus = ", ".join(f"{a}: {_fmt_ci(fits[a][0].tau_cut, fits[a][0].tau_cut_ci)} (t >= {fits[a][0].t_min}, "
                         f"n = {fits[a][0].n_complete})" for a in amps)
        rows.append(Row("fig. 6: cut-off tau_cut of a t^b exp(-t/tau_cut) (MLE above a KS-chosen t_min, 95% profile CI)",
                        "tau_cut ~ 205 half-cycles, constant in 2A", taus, _len(spec),
                        _tau_verdict([fits[a][0] for a in amps])))
        rho = stats.spearmanr(amps, b) if len(amps) >= 3 else None
        rows.append(Row("fig. 6 inset: exponent b vs 2A", "b decreases as 2A grows",
                        ", ".join(f"{a}: {_fmt_ci(fits[a][0].b, fits[a][0].b_ci)}" for a in amps)
                        + (f"; Spearman rho = {_g(rho.statistic, '.2f')}" if rho else ""), _len(spec),
                        _rho_verdict(rho.statistic, negative=True) if rho else "not measured (fewer than 3 amplitudes)"))
        eo = []
        for a in amps:
            f, dur, spec = fits[a]
            try:
                r = A.local_even_odd_ratio(dur.complete, censored=dur.censored, t_lo=2, t_hi=60)
                eo.append((a, r))
            except ValueError:
                pass
        if eo:
            pooled_ok = sum(1 for _, r in eo if r.ci[0] > 1.0)
            rows.append(Row("fig. 6: even durations more likely than odd (local even/odd ratio, 2 <= t <= 60)",
                            "even durations more likely than odd",
                            ", ".join(f"{a}: {_fmt_ci(r.ratio, r.ci)}" for a, r in eo), _len(spec),
                            ("agrees" if pooled_ok == len(eo) else "partly") +
                            f": ratio > 1 significantly for {pooled_ok}/{len(eo)} amplitudes"))
    else:
        rows.append(Row("fig. 6", "power law with cut-off, tau_cut ~ 205", "too few quiescent periods", "-",
                        "not measured (run too short)"))
    return FigureResult(6, "Durations of quiescent periods", _save(fig, out_dir, 6, CAPTION), rows)


# ------------------------------------------------------------------------------- fig. 7
def fig_7(runs, load, out_dir):
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.2), sharey=False)
    rows = []
    down, up = A.predicted_slopes(PAPER.mu_d, PAPER.tan_alpha)
    for ax, a in zip(axes, FIG7_AMPS):
        spec = runs[f"2A={a}"]
        r = load(spec)
        q = np.abs(r.jump) < 0.7
        i = np.arange(1, r.springs.shape[1] + 1)
        for mask, color in ((q, "0.7"), (~q, "k")):
            if mask.any():
                ax.plot(np.tile(i, (mask.sum(), 1)).ravel(), r.springs[mask].ravel(), ".", ms=0.8, color=color)
        ax.set_xlabel("spring $i$")
        ax.set_title(f"{TWO_A} = {a}")
        ks = A.key_sliders(r.xg, r.springs, r.theta)
        bs = A.branch_slopes(r.springs, r.theta, PAPER.mu_d, PAPER.tan_alpha)
        rows.append(Row(f"fig. 7, 2A = {a}: key sliders (from the data)", "8 (after dilation), 23 (after contraction)",
                        f"{ks.dilation}, {ks.contraction}", _len(spec),
                        "agrees" if (ks.dilation, ks.contraction) == (8, 23) else "differs"))
        if a == 0.009:
            dil, con = bs["dilation"], bs["contraction"]
            rows.append(Row("fig. 7d: branch slopes k Dl (median over sliders moving up / down)",
                            f"up {up:.3f}, down {down:.3f} (-mu_d c - s, mu_d c - s)",
                            f"{_branch_summary(dil, up, down)}; {_branch_summary(con, up, down)}", _len(spec),
                            "agrees" if _branch_ok(dil, up, down) and _branch_ok(con, up, down) else "differs"))
    axes[0].set_ylabel(r"$l_i$")
    return FigureResult(7, "Spring lengths after each half-cycle", _save(fig, out_dir, 7, CAPTION), rows)


def _branch_summary(b, up, down):
    nu, nd = int(np.sum(b.direction < 0)), int(np.sum(b.direction > 0))
    return f"{b.branch}: up {b.up_slope:.3f} ({nu} sliders), down {b.down_slope:.3f} ({nd} sliders)"


def _branch_ok(b, up, down):
    return (np.sum(b.direction < 0) >= 5 and np.sum(b.direction > 0) >= 5
            and abs(b.up_slope - up) < 0.05 and abs(b.down_slope - down) < 0.05)


# ------------------------------------------------------------------------------- fig. 8
def fig_8(runs, load, out_dir):
    """Delta l_m against the age inside quiescent and creep periods. The summary statistic is
    the rise of the mean Delta l_m from age 1 to age 10 (standard errors from the spread over
    periods): the paper's "grows during rest, not during creep"; the pooled regression slope
    (``analysis.ageing_trend``) is reported beside it."""
    plt = _plt()
    spec = runs["2A=0.0074"]
    r = load(spec)
    dlm = A.delta_lm(r.springs)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    rows = []
    rise = {}
    for ax, kind in zip(axes, ("quiescent", "creep")):
        prof = A.age_profile(dlm, r.jump, kind, max_age=500 if kind == "quiescent" else 30)
        ok = prof.count >= 5
        ax.errorbar(prof.age[ok], prof.mean[ok], yerr=prof.sem[ok], fmt="o", ms=2, lw=0.6, elinewidth=0.6)
        if kind == "quiescent":
            ax.set_xscale("log")
        ax.set_xlabel(f"age inside the {kind} period (half-cycles)")
        ax.set_ylabel(r"$\Delta \tilde l_m$")
        ax.set_title(f"({'a' if kind == 'quiescent' else 'b'}) {kind}, {TWO_A} = 0.0074")
        if prof.count[0] >= 5 and prof.count[9] >= 5:
            d = prof.mean[9] - prof.mean[0]
            se = math.hypot(prof.sem[9], prof.sem[0])
            rise[kind] = (d, se, int(prof.count[9]))
            try:
                tr = A.ageing_trend(dlm, r.jump, kind, max_age=10)
                slope = f"; pooled slope over ages 1-10 {_fmt_ci(tr.slope, tr.ci)}"
            except ValueError:
                slope = ""
            rows.append(Row(f"fig. 8{'a' if kind == 'quiescent' else 'b'}: rise of mean Delta l_m from age 1 to 10 ({kind})",
                            "grows during rest (ageing)" if kind == "quiescent" else "does not grow during creep",
                            f"{d:.4f} +- {se:.4f} ({rise[kind][2]} periods reach age 10){slope}", _len(spec), ""))
        else:
            rows.append(Row(f"fig. 8 ({kind})", "-", "too few periods reach age 10", _len(spec), "not measured"))
    q, c = rise.get("quiescent"), rise.get("creep")
    if q and rows and rows[0].verdict == "":
        rows[0].verdict = ("not measured (no standard error)" if not _finite(*q[:2]) else
                           "agrees" if q[0] > 3 * q[1] else "differs")
    if c and rows[-1].verdict == "" and not _finite(*c[:2]):
        rows[-1].verdict = "not measured (no standard error)"
    if c and rows[-1].verdict == "":
        grows = c[0] > 3 * c[1] and (not q or c[0] > q[0] / 3)
        rows[-1].verdict = "differs (grows)" if grows else ("agrees" + (f" (rise {c[0] / q[0]:.0%} of the quiescent one)" if q else ""))
    return FigureResult(8, "Ageing of Delta l_m at 2A = 0.0074", _save(fig, out_dir, 8, CAPTION), rows)


# ------------------------------------------------------------------------------- fig. 9
def fig_9(runs, load, out_dir):
    plt = _plt()
    spec = runs["2A=0.0076"]
    r = load(spec)
    dlm = A.delta_lm(r.springs)
    fig, ax = plt.subplots(figsize=(5, 3.4))
    rows = []
    try:
        x, y = A.first_jump_pairs(r.jump, dlm)
        c = A.first_jump_correlation(r.jump, dlm)
        ax.plot(x, y, ".", ms=3)
        xx = np.linspace(min(x), max(x), 10)
        ax.plot(xx, c.intercept + c.slope * xx, "--", color="0.4")
        rows.append(Row("fig. 9: first jump of a creep period vs Delta l_m at the end of the previous rest",
                        "positive correlation",
                        f"Pearson r = {_fmt_ci(c.pearson_r, c.pearson_ci, 2)}, p = {c.pearson_p:.2g}; "
                        f"Spearman {c.spearman_rho:.2f} (n = {c.n})", _len(spec),
                        "not measured (Pearson r undefined)" if not _finite(c.pearson_r, c.pearson_p) else
                        "agrees" if c.pearson_r > 0 and c.pearson_p < 0.01 else "differs"))
    except (ValueError, AttributeError) as e:
        rows.append(Row("fig. 9", "positive correlation", f"not measured: {e}", _len(spec), "not measured"))
    ax.set_xlabel(r"$\Delta \tilde l_m$ at the end of the quiescent period")
    ax.set_ylabel(r"first jump $\tilde s_g$ of the creep period")
    ax.set_title(f"{TWO_A} = 0.0076")
    return FigureResult(9, "First jump of a creep period vs Delta l_m", _save(fig, out_dir, 9, CAPTION), rows)


# ------------------------------------------------------------------------------- figs. 10-11
def _scan(runs, load, prefix):
    """{group value: [(2A, records, spec)]} for the runs whose role starts with prefix."""
    out = {}
    for role, spec in runs.items():
        if not role.startswith(prefix):
            continue
        group = role.split()[0].split("=")[1]
        out.setdefault(group, []).append((spec.two_amp, load(spec), spec))
    for g in out:
        out[g].sort(key=lambda t: t[0])
    return out


def fig_10(runs, load, out_dir):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    rows = []
    mus = _scan(runs, load, "mu_s=")
    for g, items in sorted(mus.items(), key=lambda t: float(t[0])):
        a = [t[0] for t in items]
        v = [t[1].jump.mean() for t in items]
        axes[0].plot(a, v, "o-", ms=3, lw=0.8, label=f"$\\mu_s$ = {g}")
    amps = np.linspace(PAPER.two_amp_critical, max(t[0] for it in mus.values() for t in it), 10)
    axes[0].plot(amps, [PAPER.eq11_creep(x) for x in amps], "k-", lw=1, label="eq. 11")
    axes[0].set_xlabel(TWO_A)
    _amplitude_axis(axes[0])
    axes[0].set_ylabel(r"$\langle \tilde v_g \rangle$ (per half-cycle)")
    axes[0].legend(fontsize=6)
    below = []
    for g, items in mus.items():
        for a, r, spec in items:
            if a < PAPER.two_amp_critical:
                below.append((float(g), a, r.jump.mean()))
    ns = _scan(runs, load, "N=")
    for g, items in sorted(ns.items(), key=lambda t: int(t[0])):
        p = items[0][2].params
        a = [t[0] / p.two_amp_critical for t in items]
        v = [t[1].jump.mean() / p.eq11_slope / p.two_amp_critical for t in items]
        axes[1].plot(a, v, "o-", ms=3, lw=0.8, label=f"$N$ = {g}, $\\ell_0$ = {p.l0:g}")
    rel_max = max((t[0] / t[2].params.two_amp_critical for it in ns.values() for t in it), default=1.3)
    xx = np.linspace(1, max(1.3, rel_max), 5)
    axes[1].plot(xx, xx - 1, "k-", lw=1, label="eq. 11")
    axes[1].set_xlabel(TWO_A + r" / $2A^*$")
    axes[1].set_ylabel(r"$\langle \tilde v_g \rangle \,/\, (\ell_0 N \tan\alpha \; 2A^* / 2\mu_d)$")
    axes[1].legend(fontsize=6)
    if below:
        rows.append(Row("fig. 10a: <v_g> near and below 2A* (eq. 11 predicts 0 below 2A*)",
                        "departs from eq. 11 in the vicinity of the transition",
                        ", ".join(f"mu_s={m}, 2A={a}: {v:.3g}" for m, a, v in sorted(below) if a >= 0.0071),
                        _point_lengths(runs), "agrees" if any(v > 0.05 for _, a, v in below
                                                                       if a >= 0.0071) else "differs"))
    return FigureResult(10, "Mean creep per half-cycle vs 2A", _save(fig, out_dir, 10,
                        CAPTION_1011), rows)


@dataclass(frozen=True)
class Peak:
    """The largest value of a curve on its grid, and the span of the grid points above half of
    it. ``at_edge``: the largest value is at the grid's first or last point, so the peak may
    lie beyond the grid; ``lo_cut`` / ``hi_cut``: the span reaches the grid's first / last point,
    so the range above half maximum may extend beyond it (its width is a lower bound)."""

    at: float
    height: float
    lo: float
    hi: float
    at_edge: bool
    lo_cut: bool
    hi_cut: bool

    @property
    def cut(self) -> bool:
        return self.lo_cut or self.hi_cut

    def describe(self, digits: int = 4) -> str:
        f = lambda v: f"{v:.{digits}g}"  # noqa: E731
        edge = " (at the grid's edge: the peak may lie beyond)" if self.at_edge else ""
        lo = f"<= {f(self.lo)}" if self.lo_cut else f(self.lo)
        hi = f">= {f(self.hi)}" if self.hi_cut else f(self.hi)
        return f"peak {f(self.at)}{edge}, range [{lo}, {hi}]"


def _peak(a, m2) -> Peak | None:
    """The ``Peak`` of m2 over the grid a (sorted); None when no value is finite."""
    a, m2 = np.asarray(a, dtype=float), np.asarray(m2, dtype=float)
    ok = np.isfinite(m2)
    if not ok.any():
        return None
    a, m2 = a[ok], m2[ok]
    i = int(np.argmax(m2))
    above = a[m2 >= m2[i] / 2]
    return Peak(float(a[i]), float(m2[i]), float(above.min()), float(above.max()),
                at_edge=i in (0, len(a) - 1), lo_cut=bool(above.min() == a[0]), hi_cut=bool(above.max() == a[-1]))


def _range_verdict(peaks: dict, increasing: bool, name: str) -> str:
    """Verdict on "the range above half maximum narrows" from ``peaks`` (group value -> Peak or
    None), ordered by the group value: widths must not decrease (``increasing``) or not increase
    along it. Only ranges inside the grid are compared (a range cut by the grid's edge has a
    width that is a lower bound); peaks at the grid's edge are named."""
    keys = sorted(k for k, p in peaks.items() if p is not None)
    inside = [k for k in keys if not peaks[k].cut]
    cut = [k for k in keys if peaks[k].cut]
    edge = [k for k in keys if peaks[k].at_edge]
    names = lambda ks: ", ".join(f"{name}={k}" for k in ks)  # noqa: E731
    if len(inside) < 2:
        head = ("not measured: " + (f"the range above half maximum reaches the grid's edge at {names(cut)}"
                                    if cut else "fewer than two curves")
                + (f"; only {names(inside)} has it inside the grid" if inside else ""))
    else:
        d = np.diff([peaks[k].hi - peaks[k].lo for k in inside])
        ok = np.all(d >= 0) if increasing else np.all(d <= 0)
        head = "agrees" if ok else "partly (not monotone at this resolution of the 2A grid)"
        if cut:
            head += f" for {names(inside)}, whose range lies inside the grid (at {names(cut)} it reaches the grid's edge)"
    if edge:
        head += f"; peak at the grid's edge (the peak may lie beyond) at {names(edge)}"
    return head


def fig_11(runs, load, out_dir):
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    rows = []
    mus = _scan(runs, load, "mu_s=")
    widths = {}
    for g, items in sorted(mus.items(), key=lambda t: float(t[0])):
        a = [t[0] for t in items]
        m2 = [A.central_second_moment(t[1].jump) for t in items]
        axes[0].plot(a, np.array(m2) / (float(g) - PAPER.mu_d), "o-", ms=3, lw=0.8, label=f"$\\mu_s$ = {g}")
        widths[float(g)] = _peak(a, m2)
    axes[0].set_xlabel(TWO_A)
    _amplitude_axis(axes[0])
    axes[0].set_ylabel(r"$\sigma^2(\tilde s_g) / (\mu_s - \mu_d)$")
    axes[0].legend(fontsize=6)
    ns = _scan(runs, load, "N=")
    nwidth = {}
    for g, items in sorted(ns.items(), key=lambda t: int(t[0])):
        p = items[0][2].params
        a = [t[0] / p.two_amp_critical for t in items]
        m2 = [A.central_second_moment(t[1].jump) / (p.n_sliders * p.l0) for t in items]
        axes[1].plot(a, m2, "o-", ms=3, lw=0.8, label=f"$N$ = {g}")
        nwidth[int(g)] = _peak(a, m2)
    axes[1].set_xlabel(TWO_A + r" / $2A^*$")
    axes[1].set_ylabel(r"$\sigma^2(\tilde s_g) / (N \ell_0)$")
    axes[1].legend(fontsize=6)
    if widths:
        ms = sorted(widths)
        rows.append(Row("fig. 11a: peak of the jump variance (2A at the peak; range above half maximum)",
                        "peak in the intermittent range; range narrows as mu_s - mu_d falls",
                        ", ".join(f"mu_s={m}: " + (widths[m].describe(4) if widths[m] else "not measured") for m in ms),
                        _point_lengths(runs), _range_verdict(widths, increasing=True, name="mu_s")))
    if nwidth:
        nn = sorted(nwidth)
        rows.append(Row("fig. 11b: variance peak vs N (2A/2A* at the peak; range above half maximum)",
                        "range narrows as N grows",
                        ", ".join(f"N={n}: " + (nwidth[n].describe(3) if nwidth[n] else "not measured") for n in nn),
                        _point_lengths(runs), _range_verdict(nwidth, increasing=False, name="N")))
    return FigureResult(11, "Second moment (variance) of the jump distribution", _save(fig, out_dir, 11,
                        CAPTION_1011), rows)


FIGURE_FUNCTIONS = {2: fig_2, 3: fig_3, 4: fig_4, 5: fig_5, 6: fig_6, 7: fig_7, 8: fig_8, 9: fig_9,
                    10: fig_10, 11: fig_11}
