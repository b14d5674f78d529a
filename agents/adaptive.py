"""The adaptive agent's policy: a probe, then a swing read from the chain's response by a learned
adaptation module, then a learned retry (the fit: ``adapt_fit``).

    slider-chain evaluate --task random_unjam_v1 --policy adapt

From a chain at rest (theta = 0, v1 starts) the agent plays

1. **a probe**: 2A = ``probe`` on the first half-cycle (a dilation to theta = probe / 2). Far below
   every threshold, no spring slips: every tension shifts by -l0 d theta, so the stiffness l0 is
   read exactly (``features``); the probe's size is chosen by the fit from a grid by the heat of
   training episodes (the probe is learned, not fixed by hand);
2. **the swing** (a contraction to -A): 2A = exp(g + m + k s) x N / l0, g the adaptation
   module's estimate of the state's log threshold in units of N / l0 (the scale of 2A*), s its
   estimate of its own error |y - g| on that state (a regressor of the out-of-fold errors), m a
   log margin and k a spread factor: the margin is larger where the module is less sure;
3. **the retry**, after a swing that did not unjam: 2A = ``growth`` x the swing's 2A on every
   later half-cycle.

The adaptation module is RMA's (rapid motor adaptation): trained on the training bank, where the
true context is known, it maps what a policy has seen (the reset view and the view after the
probe) to what the privileged policy would read (the context), and its output feeds a base
regressor of the threshold; ``adapt_fit`` fits both and the end-to-end refit of the base on the
estimator's out-of-fold output. Both are ``trees.TreeEnsemble`` files (arrays, no pickle); with
the linear base (spec ``adapt-linear``) the estimators and the base are ``trees.LinearTrees``
(a ridge regression plus trees on its residual), which extrapolate beyond the training box.

Features (``features``), from the tensions T_n (n = 0..N-2) of the two views: the force of the
springs on each slider, f_n = T_n - T_{n-1} (T_{-1} = T_{N-1} = 0; the settled chain's friction
reserve), the same sorted, and log l0 = log(-median_n(T1_n - T0_n) / (probe / 2)).
"""

from __future__ import annotations

import math

import numpy as np

from .policy import (
    BaselinePolicy,
    ObservationDecoder,
    checked_module,
    log_margin,
    positive,
)
from .probe_policies import check_probe, probe_rows
from .trees import TreeEnsemble, load_ensembles, save_ensembles

#: The adaptation module's context (its regression targets on the training bank).
CONTEXT = ("tan_alpha", "mu_s")
#: Floor of the spread estimate (log units).
MIN_SPREAD = 1e-3


def slider_forces(tensions: np.ndarray) -> np.ndarray:
    """[K, N] the springs' net force on each slider, T_n - T_{n-1} with free ends."""
    T = np.asarray(tensions, dtype=np.float64)
    z = np.zeros((T.shape[0], 1))
    return np.diff(np.concatenate([z, T, z], axis=1), axis=1)


def stiffness(t0: np.ndarray, t1: np.ndarray, probe: float) -> np.ndarray:
    """[K] l0 read from the tension shift of a probe that slips nothing: -median(T1 - T0) / (probe / 2)."""
    return -np.median(np.asarray(t1, np.float64) - np.asarray(t0, np.float64), axis=1) / (0.5 * probe)


def features(decoder: ObservationDecoder, o0: np.ndarray, o1: np.ndarray, probe: float) -> tuple[np.ndarray, np.ndarray]:
    """(the adaptation module's features [K, 2N + 1], log(N / l0) [K]) of the views at reset (o0)
    and after the probe (o1) (module docstring). ``ValueError`` when the probe's response does not
    give a positive stiffness (a view that is not a probe's)."""
    t0, t1 = decoder.tensions(np.asarray(o0)), decoder.tensions(np.asarray(o1))
    f = slider_forces(t0)
    l0 = stiffness(t0, t1, probe)
    if not np.all(np.isfinite(l0) & (l0 > 0.0)):
        raise ValueError("the probe's response gives no positive stiffness l0: the views are not a probe's")
    return np.concatenate([f, np.sort(f, axis=1), np.log(l0)[:, None]], axis=1), np.log(decoder.n / l0)


class AdaptationModule:
    """The learned map from the features to the log threshold in units of N / l0: the context
    estimators z_j(x) (one ensemble per ``CONTEXT`` entry), the base regressor g(z, x) and the
    spread s(x) (the expected |error| of g, floored at ``MIN_SPREAD``)."""

    def __init__(self, estimators: list, base, spread: TreeEnsemble, n_features: int):
        if len(estimators) != len(CONTEXT):
            raise ValueError(f"the adaptation module has {len(CONTEXT)} context estimators, got {len(estimators)}")
        for e in estimators:
            if e.n_features != n_features:
                raise ValueError(f"a context estimator reads {e.n_features} features, the module {n_features}")
        if base.n_features != n_features + len(CONTEXT):
            raise ValueError(f"the base regressor reads {base.n_features} inputs, expected {n_features + len(CONTEXT)}")
        if spread.n_features != n_features:
            raise ValueError(f"the spread regressor reads {spread.n_features} features, the module {n_features}")
        self.estimators, self.base, self.spread_model = list(estimators), base, spread
        self.n_features = int(n_features)

    def context(self, X: np.ndarray) -> np.ndarray:
        return np.stack([e.predict(X) for e in self.estimators], axis=1)

    def log_threshold(self, X: np.ndarray) -> np.ndarray:
        """[K] the base regressor on (the estimated context, the features)."""
        return self.base.predict(np.concatenate([self.context(X), X], axis=1))

    def spread(self, X: np.ndarray) -> np.ndarray:
        """[K] the expected |error| of ``log_threshold`` (>= ``MIN_SPREAD``)."""
        return np.maximum(self.spread_model.predict(X), MIN_SPREAD)

    def save(self, path) -> None:
        save_ensembles(path, {"base": self.base, "spread": self.spread_model, **dict(zip(CONTEXT, self.estimators))})

    @classmethod
    def load(cls, path) -> "AdaptationModule":
        """The module of a file written by ``save`` (arrays only: ``trees.load_ensembles``); its
        context estimators and base are ``LinearTrees`` when the file holds their affine parts (all
        of them or none)."""
        e = load_ensembles(path, ("base", "spread", *CONTEXT), maybe_linear=("base", *CONTEXT))
        if len({type(e[n]) for n in ("base", *CONTEXT)}) != 1:
            raise ValueError(f"{path}: the base and the context estimators must be all LinearTrees or all trees")
        try:
            return cls([e[c] for c in CONTEXT], e["base"], e["spread"], e[CONTEXT[0]].n_features)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None


class AdaptivePolicy(BaselinePolicy):
    """The adaptive agent (module docstring). ``module``: an ``AdaptationModule``, or ``path``
    its file (checked against ``digest`` when given); ``probe``, ``margin``, ``growth`` as chosen
    by the fit, and ``spread`` the factor k of the margin's spread term. SB3 ``state`` per row:
    (half-cycles played, the swing's 2A or NaN, o_0)."""

    name = "adapt"

    def __init__(self, decoder: ObservationDecoder, path: str | None = None, probe: float = 5e-5,
                 margin: float = 0.0, growth: float = 1.0, spread: float = 0.0, digest: str | None = None,
                 module: AdaptationModule | None = None):
        super().__init__(decoder.two_amp_max)
        if decoder.layout["tensions"] is None or not decoder.space.varies:
            raise ValueError("the adaptive agent reads the tensions of a varying context (full view)")
        if module is None:
            module = checked_module("adaptation module", path, digest, AdaptationModule.load)
        self.module, self.decoder = module, decoder
        self.probe = check_probe(probe, self.two_amp_max)
        self.margin = log_margin("margin", margin)
        self.growth = positive("growth", growth)
        if isinstance(spread, bool) or not isinstance(spread, (int, float)) or not (math.isfinite(spread)
                                                                                 and 0.0 <= spread <= 10.0):
            raise ValueError(f"spread must be a factor in [0, 10], got {spread!r}")
        self.spread = float(spread)
        self.dim = decoder.dim

    def swings(self, o0: np.ndarray, o1: np.ndarray) -> np.ndarray:
        """[K] the swing's 2A after the probe (capped at two_amp_max)."""
        X, log_scale = features(self.decoder, o0, o1, self.probe)
        m = self.margin + (self.spread * self.module.spread(X) if self.spread else 0.0)
        return np.minimum(np.exp(self.module.log_threshold(X) + log_scale + m), self.two_amp_max)

    def two_amps(self, obs, state, episode_start):
        st, read = probe_rows(obs, state, episode_start, self.dim)
        if read.any():
            st[read, 1] = self.swings(st[read, 2:], obs[read])
        out = np.where(st[:, 0] == 0.0, self.probe,
                       np.where(st[:, 0] == 1.0, st[:, 1], np.minimum(self.growth * st[:, 1], self.two_amp_max)))
        st[:, 0] += 1.0
        return out, st
