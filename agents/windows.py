"""The information bound of a learned one-swing lander on the v1 position task: how wide each
chain's landing window is after a probe, and how much of it a regressor of the views hits.

    python -m slider_chain_agents.windows [--probe 1e-5] [--n 2048] [--out agents/results] [--force]

For each of the first ``n`` train entries of SliderChainRandomPosition-v1, after the probe (the
adaptive agent's, ``adaptive``): L, the smallest swing 2A after which x >= D - delta, and U, the
smallest after which x > D + delta (bisection on log 2A in ``SPAN`` x 2A*, ``lander_fit.BISECT``
halvings: ``lander_fit._window``; the one-swing landing window is [L, U) where U > L). A
regressor f of the window's log centre in units of N / l0 from the adaptive agent's features
(out of fold, ``fits.gbm``) lands a chain in one swing when |c - f| < log(U / L) / 2. The share
of chains it lands so, against the width of the windows and the regressor's error, is the
measured reason why no one-swing reader reaches the position goal; a chain it misses needs a
second swing (the chain back from -A: heat of at least A again).

**The privileged reader** (RMA's base policy, the first stage of route 1): the same regressor
given also the true context (``CONTEXT``: tan alpha, log l0, mu_s, log 2A*, read from the env's
reset info, which no policy sees) bounds what any estimate of the context from the views can add
to such a reader: it is the reader whose context estimate is exact. Both readers are measured on
the first n of ``CURVE_SIZES`` entries (out of fold within them), so that the curve says whether
more chains would close what the context does not.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .adaptive import features
from .fits import gbm, out_of_fold
from .lander_fit import ROWS, _play, _vector_env, _window
from .outputs import write_measurement
from .policy import ObservationDecoder

TASK = "random_position_v1"
#: The bisection's range, in multiples of 2A* (the lander's fit, ``lander_fit``, bisects the same
#: windows in a wider range, for the next swings).
SPAN = (0.5, 3.0)
#: The probe (the adaptive agent's and the lander's 2A).
PROBE = 1e-5
#: The context entries of the privileged reader (logs of l0 and 2A*).
CONTEXT = ("tan_alpha", "l0", "mu_s", "two_amp_critical")
#: Train entries of the readers' curve (each at most ``n``).
CURVE_SIZES = (256, 512, 1024, 2048)


def context_features(info_context: dict) -> np.ndarray:
    """[K, len(CONTEXT)] the true context of the env's reset info: tan alpha, log l0, mu_s, log 2A*."""
    cols = [np.asarray(info_context[k], dtype=np.float64) for k in CONTEXT]
    return np.stack([np.log(c) if k in ("l0", "two_amp_critical") else c for k, c in zip(CONTEXT, cols)], axis=1)


def reader_scores(X: np.ndarray, c: np.ndarray, w: np.ndarray) -> dict:
    """{"centre_r2", "residual_std", "one_swing_landed"} of the out-of-fold regressor (``fits.gbm``,
    ``KFold(5, shuffle, random_state=0)``) of the log centres ``c`` [K] from ``X`` [K, F] over the
    chains whose window width ``w`` [K] is positive; a chain lands in one swing when |c - f| < w / 2
    (the share is over all K chains: a chain without a window lands in none)."""
    has = w > 0
    return landing_scores(c, w, out_of_fold(X[has], c[has], gbm))


def landing_scores(c: np.ndarray, w: np.ndarray, predicted: np.ndarray) -> dict:
    """``reader_scores``'s dict of the predictions ``predicted`` of the centres ``c[w > 0]``."""
    has = w > 0
    r = c[has] - predicted
    return {"centre_r2": float(1 - r.var() / c[has].var()), "residual_std": float(r.std()),
            "one_swing_landed": float((np.abs(r) < 0.5 * w[has]).sum() / len(c))}


def windows(probe: float = PROBE, n: int = 2048) -> dict:
    """The measurement of the module docstring: {"probe", "n", "window_share", "width_quantiles",
    "centre_r2", "residual_std", "one_swing_landed" (the reader of the views), "privileged" (the
    same of the reader given also the true context), "curve" (both on the first n entries, n of
    ``CURVE_SIZES``)}."""
    dec = ObservationDecoder.for_task(TASK)
    D, delta = dec.target_distance, dec.delta
    O0, O1, L, U, C = [], [], [], [], []
    for s in range(0, n, ROWS):
        ent = [("train", i) for i in range(s, min(n, s + ROWS))]
        env = _vector_env(TASK, len(ent))
        pr = [np.full(len(ent), probe)]
        views, _, _, tac = _play(env, ent, pr)
        lo, hi = _window(env, ent, pr, tac, D, delta, SPAN)
        _, info = env.reset_rows(np.arange(len(ent)), None, [{"bank": b, "index": int(i)} for b, i in ent])
        C.append(context_features(info["context"]))
        env.close()
        O0.append(views[0]), O1.append(views[1]), L.append(lo), U.append(hi)
    O0, O1, L, U, C = map(np.concatenate, (O0, O1, L, U, C))
    X, log_scale = features(dec, O0, O1, probe)
    w = U - L
    has = w > 0
    c = 0.5 * (L + U) - log_scale
    XC = np.concatenate([X, C], axis=1)
    curve = [{"n": k, "observed": reader_scores(X[:k], c[:k], w[:k]), "privileged": reader_scores(XC[:k], c[:k], w[:k])}
             for k in CURVE_SIZES if k < len(L)]
    return {"task": TASK, "probe": probe, "n": len(L), "window_share": float(has.mean()),
            "width_quantiles": {str(q): float(v) for q, v in zip((0.1, 0.25, 0.5, 0.75, 0.9),
                                                                 np.quantile(w[has], [0.1, 0.25, 0.5, 0.75, 0.9]))},
            **reader_scores(X, c, w), "privileged": {"context": list(CONTEXT), **reader_scores(XC, c, w)},
            "curve": curve}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m slider_chain_agents.windows", description=__doc__.split("\n")[0])
    p.add_argument("--probe", type=float, default=PROBE,
                   help=f"the probe's 2A (default {PROBE:g}; another probe writes position_windows_v1_probe<2A>.json)")
    p.add_argument("--n", type=int, default=2048)
    p.add_argument("--out", default="slider-chain-out")
    p.add_argument("--force", action="store_true", help="replace the file --out holds")
    a = p.parse_args(argv)
    if not 0 < a.probe <= 1e-3:
        raise SystemExit(f"--probe must satisfy 0 < probe <= 1e-3, got {a.probe}")
    if not 16 <= a.n <= 4096:
        raise SystemExit(f"--n must satisfy 16 <= n <= 4096, got {a.n}")
    path = Path(a.out) / ("position_windows_v1.json" if a.probe == PROBE else f"position_windows_v1_probe{a.probe:g}.json")
    return write_measurement(path, a.force, lambda: windows(a.probe, a.n))


if __name__ == "__main__":
    raise SystemExit(main())
