"""The learned policies of the baselines, with the SB3 ``predict`` interface: ``Supervised``
(one swing regressed on the reset view, ``fits.fit_supervised``) and ``ModelPolicy`` (the
model-based agent's inverted quantile models of the jump, ``model_based``). Their model files
are tree ensembles as arrays (``trees``: no pickle is read), checked against the digest their
spec names before they are read, and predict as scikit-learn did bit for bit (``sequential``)."""

from __future__ import annotations

import math

import numpy as np

from .policy import BaselinePolicy, ObservationDecoder, load_regressor_file, one_thread
from .policy import row_state as _row_state


def quantile_name(q: float) -> str:
    """The name of the ensemble of the quantile level ``q`` in a model-based agent's file."""
    return f"q{float(q)!r}"


def quantile_levels(path, names: list) -> tuple:
    """The sorted quantile levels of the ensembles ``names`` of a model-based agent's file
    (each ``quantile_name`` of a level in (0, 1), at least three); ``ValueError`` otherwise."""
    levels = []
    for n in names:
        try:
            q = float(n[1:]) if n.startswith("q") else math.nan
        except ValueError:
            q = math.nan
        if not (0.0 < q < 1.0) or quantile_name(q) != n:
            raise ValueError(f"{path}: the model-based agent's file holds ensembles q<level>, level in (0, 1); got {n!r}")
        levels.append(q)
    if len(levels) < 3:
        raise ValueError(f"{path}: the model-based agent needs at least 3 quantile models, the file holds {len(levels)}")
    return tuple(sorted(levels))


# ---------------------------------------------------------------------------------- policies
class Supervised(BaselinePolicy):
    """The "read the chain" baseline: at the start of an episode 2A = exp(f(obs) + margin), kept
    for the whole episode, with f a regressor of the log of each training state's per-state best
    amplitude from its reset observation (``fit_supervised``: gradient boosting, trained on
    training entries only, the margin chosen out of fold). SB3 ``state``: the 2A per row."""

    name = "supervised"

    def __init__(self, decoder: ObservationDecoder, path: str, margin: float = 0.0, digest: str | None = None):
        super().__init__(decoder.two_amp_max)
        self.model = load_regressor_file(path, ("model",), digest, "supervised model", decoder.dim, "the view's entries")["model"]
        self.margin = float(margin)

    def two_amps(self, obs, state, episode_start):
        st, starts = _row_state(state, episode_start, obs.shape[0], 1)
        if starts.any():
            with one_thread():
                st[starts, 0] = np.exp(self.model.predict(obs[starts].astype(np.float64), sequential=True) + self.margin)
        return st[:, 0].copy(), st


class ModelPolicy(BaselinePolicy):
    """The model-based agent's policy (``model_based``): a learned model of the jump of the next
    half-cycle, quantile regressors j_q(obs, 2A) (q in ``quantiles``), inverted on a dense grid of
    2A over (0, 2A_max] at every step. Unjam: the smallest 2A whose q-quantile jump reaches the
    distance left (``q``: an index of ``quantiles``). Position: the 2A whose median jump lands at
    the window's centre minus ``kappa`` x the half-width of its (low, high) quantile interval
    (the median when kappa = 0; aiming short when the model is unsure, to land with the next
    swing). ``q`` and ``kappa`` are tuned on training entries. SB3 ``state``: unused."""

    name = "model"
    GRID = 160

    def __init__(self, decoder: ObservationDecoder, path: str, q: int = 1, kappa: float = 0.0,
                 digest: str | None = None):
        super().__init__(decoder.two_amp_max)
        ens = load_regressor_file(path, lambda found: [quantile_name(q) for q in quantile_levels(path, found)], digest,
                                  "model-based agent's model", decoder.dim + 1, "the view and log 2A")
        self.quantiles = quantile_levels(path, list(ens))
        self.models = [ens[quantile_name(q)] for q in self.quantiles]
        self.decoder, self.q, self.kappa = decoder, int(q), float(kappa)
        self.grid = np.linspace(0.0, self.two_amp_max, self.GRID + 1)[1:]

    def jumps(self, obs: np.ndarray, which) -> np.ndarray:
        """[K, len(which), GRID] predicted jumps (quantile models ``which``) of every grid 2A
        (features: the observation and log 2A, as ``model_based.collect`` records them)."""
        K, G = obs.shape[0], self.grid.size
        X = np.concatenate([np.repeat(obs.astype(np.float64), G, axis=0),
                            np.tile(np.log(self.grid), K)[:, None]], axis=1)
        with one_thread():
            return np.stack([self.models[i].predict(X, sequential=True).reshape(K, G) for i in which], axis=1)

    def two_amps(self, obs, state, episode_start):
        x = self.decoder.displacement(obs)
        out = np.empty(obs.shape[0])
        D = self.decoder.target_distance
        if self.decoder.task == "unjam":
            J = self.jumps(obs, [self.q])[:, 0]
            for k in range(obs.shape[0]):
                ok = np.flatnonzero(x[k] + J[k] >= D)
                out[k] = self.grid[ok[0]] if ok.size else self.grid[-1]
            return out, state
        lo, mid, hi = 0, len(self.quantiles) // 2, len(self.quantiles) - 1
        J = self.jumps(obs, [lo, mid, hi])
        for k in range(obs.shape[0]):
            aim = D - self.kappa * 0.5 * (J[k, 2] - J[k, 0])
            out[k] = self.grid[int(np.argmin(np.abs(x[k] + J[k, 1] - aim)))]
        return out, state
