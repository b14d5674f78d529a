"""The learned lander's policy on the v1 position task: a probe, then swings read from the chain's
views by two learned window readers, until the chain lands (the fit: ``lander_fit``).

    slider-chain evaluate --task random_position_v1 --policy land

A swing of 2A lands the chain of a position task when x ends in [D - delta, D + delta]; for a
chain at rest, the swings that do form its landing window [L, U) (L the smallest swing after which
x >= D - delta, U the smallest after which x > D + delta; a chain whose next burst jumps over the
window has none, U <= L). From a chain at rest at theta = 0 (v1 starts) the agent plays

1. **a probe**: 2A = ``probe`` on the first half-cycle, far below every threshold (no spring
   slips: the stiffness l0 is read from the tension shift, ``adaptive.features``);
2. **the first swing**: 2A = exp(f(x) + m_1) x N / l0, f the first reader's estimate of the log
   of L in units of N / l0 from the adaptation features x of the reset view and the probe's
   (``adaptive.features``), m_1 a log margin into the window;
3. **every later swing**, while the chain has not landed: 2A = exp(g(y) + m_2) x N / l0, g the next
   reader's estimate of the log of the next swing's L from the view the last swing left
   (``next_features``: the springs' forces on each slider, sorted too, log l0, the last swing
   in units of N / l0, theta, the phase, the last jump and the distance left); a swing that
   would take the episode's heat (the sum of its swings) beyond ``heat_cap`` is 2A = 0 instead.

Both readers are regressors fitted on training chains whose true windows were bisected on the
simulator (``lander_fit``); at run time the agent reads only the observation (no simulator and no
identification). The readers are ``trees.LinearTrees`` (a ridge regression plus gradient boosting
of its residual) saved as arrays (no pickle).
"""

from __future__ import annotations

import math

import numpy as np

from .adaptive import features, slider_forces
from .policy import (
    BaselinePolicy,
    ObservationDecoder,
    checked_module,
    log_margin,
    row_state,
)
from .probe_policies import check_probe
from .trees import load_ensembles, save_ensembles

#: The two readers of a lander module file.
READERS = ("first", "next")
#: The observation entries the next reader reads beside the forces (their layout keys).
NEXT_ENTRIES = ("theta", "phase", "jump", "progress")


def next_features(decoder: ObservationDecoder, obs: np.ndarray, last_swing: np.ndarray, log_scale: np.ndarray,
                  log_l0: np.ndarray) -> np.ndarray:
    """[K, 2N + 2 + len(NEXT_ENTRIES)] the next reader's features of the views ``obs`` a swing of
    2A = ``last_swing`` [K] left (module docstring, step 3); ``log_scale`` = log(N / l0) and
    ``log_l0`` from the probe (``adaptive.features``)."""
    o = np.asarray(obs, dtype=np.float64)
    f = slider_forces(decoder.tensions(o))
    last = np.asarray(last_swing, dtype=np.float64)
    if not np.all(np.isfinite(last) & (last > 0.0)):
        raise ValueError("the last swing must be a positive 2A on every row")
    extra = o[:, [decoder.layout[k] for k in NEXT_ENTRIES]]
    return np.concatenate([f, np.sort(f, axis=1), np.asarray(log_l0, np.float64)[:, None],
                           (np.log(last) - log_scale)[:, None], extra], axis=1)


class LanderModule:
    """The two readers (``READERS``): ``first`` of the adaptation features, ``next`` of
    ``next_features``; each predicts a log 2A in units of N / l0."""

    def __init__(self, first, nxt, n_sliders: int):
        n = int(n_sliders)
        if first.n_features != 2 * n + 1:
            raise ValueError(f"the first reader reads {first.n_features} features, the adaptation features are {2 * n + 1}")
        if nxt.n_features != 2 * n + 2 + len(NEXT_ENTRIES):
            raise ValueError(f"the next reader reads {nxt.n_features} features, next_features gives "
                             f"{2 * n + 2 + len(NEXT_ENTRIES)}")
        self.first, self.next, self.n_sliders = first, nxt, n

    def save(self, path) -> None:
        save_ensembles(path, {"first": self.first, "next": self.next})

    @classmethod
    def load(cls, path, n_sliders: int) -> LanderModule:
        """The module of a file written by ``save`` (arrays only, every array checked:
        ``trees.load_ensembles``; ``ValueError`` naming the file otherwise)."""
        e = load_ensembles(path, READERS, READERS)
        try:
            return cls(e["first"], e["next"], n_sliders)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None


class LanderPolicy(BaselinePolicy):
    """The learned lander (module docstring). ``module``: a ``LanderModule``, or ``path`` its file
    (checked against ``digest`` when given); ``probe``, ``margin_first``, ``margin_next`` as chosen
    by the fit; ``heat_cap`` the heat beyond which it plays 2A = 0. SB3 ``state`` per row:
    (half-cycles played, the last swing's 2A, the heat played, log(N / l0), log l0, o_0)."""

    name = "land"

    def __init__(self, decoder: ObservationDecoder, path: str | None = None, probe: float = 1e-5,
                 margin_first: float = 0.0, margin_next: float = 0.0, heat_cap: float = 0.03,
                 digest: str | None = None, module: LanderModule | None = None):
        super().__init__(decoder.two_amp_max)
        if decoder.layout["tensions"] is None or not decoder.space.varies:
            raise ValueError("the lander reads the tensions of a varying context (full view)")
        if module is None:
            module = checked_module("lander module", path, digest, lambda p: LanderModule.load(p, decoder.n))
        self.module, self.decoder = module, decoder
        self.probe = check_probe(probe, self.two_amp_max)
        self.margin_first = log_margin("margin_first", margin_first)
        self.margin_next = log_margin("margin_next", margin_next)
        if isinstance(heat_cap, bool) or not isinstance(heat_cap, (int, float)) or not (
                math.isfinite(heat_cap) and 0.0 < heat_cap <= 1.0):
            raise ValueError(f"heat_cap must satisfy 0 < heat_cap <= 1, got {heat_cap!r}")
        self.heat_cap = float(heat_cap)
        self.dim = decoder.dim

    def two_amps(self, obs, state, episode_start):
        K, d = obs.shape[0], self.dim
        st, starts = row_state(state, episode_start, K, 5 + d)
        st[starts, 0:3] = 0.0
        st[starts, 5:] = obs[starts]
        out = np.zeros(K)
        k = st[:, 0]
        out[k == 0] = self.probe
        first = k == 1
        if first.any():
            X, ls = features(self.decoder, st[first, 5:], obs[first], self.probe)
            st[first, 3], st[first, 4] = ls, X[:, -1]
            out[first] = np.exp(self.module.first.predict(X) + ls + self.margin_first)
        later = k >= 2
        if later.any():
            Y = next_features(self.decoder, obs[later], st[later, 1], st[later, 3], st[later, 4])
            out[later] = np.exp(self.module.next.predict(Y) + st[later, 3] + self.margin_next)
        out = np.minimum(out, self.two_amp_max)
        out = np.where(st[:, 2] + out > self.heat_cap, 0.0, out)
        # the last swing the next reader reads: the last one played that was not 0 (a capped row plays 0 on)
        st[:, 1] = np.where((k >= 1) & (out > 0.0), out, np.where(k == 0, self.probe, st[:, 1]))
        st[:, 2] += out
        st[:, 0] += 1.0
        return out, st
