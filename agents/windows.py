"""The information bound of a learned one-swing lander on the v1 position task: how wide each
chain's landing window is after a probe, and how much of it a regressor of the views hits.

    python -m slider_chain_agents.windows [--probe 1e-5] [--n 2048] [--out agents/results]

For each of the first ``n`` train entries of SliderChainRandomPosition-v1, after the probe (the
adaptive agent's, ``adaptive``): L, the smallest swing 2A after which x >= D - delta, and U, the
smallest after which x > D + delta (bisection on log 2A in ``SPAN`` x 2A*, ``lander_fit.BISECT``
halvings: ``lander_fit._window``; the one-swing landing window is [L, U) where U > L). A
regressor f of the window's log centre in units of N / l0 from the adaptive agent's features
(out of fold, ``fits.gbm``) lands a chain in one swing when |c - f| < log(U / L) / 2. The share
of chains it lands so, against the width of the windows and the regressor's error, is the
measured reason why no one-swing reader reaches the position goal; a chain it misses needs a
second swing (the chain back from -A: heat of at least A again).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .adaptive import features
from .fits import gbm
from .lander_fit import ROWS, _play, _vector_env, _window
from .outputs import write_file
from .policy import ObservationDecoder

TASK = "random_position_v1"
#: The bisection's range, in multiples of 2A* (the lander's fit, ``lander_fit``, bisects the same
#: windows in a wider range, for the next swings).
SPAN = (0.5, 3.0)


def windows(probe: float = 1e-5, n: int = 2048) -> dict:
    """The measurement of the module docstring: {"probe", "n", "window_share", "width_quantiles",
    "centre_r2", "residual_std", "one_swing_landed"}."""
    from sklearn.model_selection import KFold, cross_val_predict

    dec = ObservationDecoder.for_task(TASK)
    D, delta = dec.target_distance, dec.delta
    O0, O1, L, U = [], [], [], []
    for s in range(0, n, ROWS):
        ent = [("train", i) for i in range(s, min(n, s + ROWS))]
        env = _vector_env(TASK, len(ent))
        pr = [np.full(len(ent), probe)]
        views, _, _, tac = _play(env, ent, pr)
        lo, hi = _window(env, ent, pr, tac, D, delta, SPAN)
        env.close()
        O0.append(views[0]), O1.append(views[1]), L.append(lo), U.append(hi)
    O0, O1, L, U = map(np.concatenate, (O0, O1, L, U))
    X, log_scale = features(dec, O0, O1, probe)
    w = U - L
    has = w > 0
    c = 0.5 * (L + U) - log_scale
    oof = cross_val_predict(gbm(), X[has], c[has], cv=KFold(5, shuffle=True, random_state=0))
    r = c[has] - oof
    return {"task": TASK, "probe": probe, "n": len(L), "window_share": float(has.mean()),
            "width_quantiles": {str(q): float(v) for q, v in zip((0.1, 0.25, 0.5, 0.75, 0.9),
                                                                 np.quantile(w[has], [0.1, 0.25, 0.5, 0.75, 0.9]))},
            "centre_r2": float(1 - r.var() / c[has].var()), "residual_std": float(r.std()),
            "one_swing_landed": float((np.abs(r) < 0.5 * w[has]).sum() / len(L))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m slider_chain_agents.windows", description=__doc__.split("\n")[0])
    p.add_argument("--probe", type=float, default=1e-5)
    p.add_argument("--n", type=int, default=2048)
    p.add_argument("--out", default="slider-chain-out")
    p.add_argument("--force", action="store_true", help="replace the file --out holds")
    a = p.parse_args(argv)
    if not 0 < a.probe <= 1e-3:
        raise SystemExit(f"--probe must satisfy 0 < probe <= 1e-3, got {a.probe}")
    if not 16 <= a.n <= 4096:
        raise SystemExit(f"--n must satisfy 16 <= n <= 4096, got {a.n}")
    path = Path(a.out) / "position_windows_v1.json"
    if path.exists() and not a.force:
        raise SystemExit(f"{path} exists (--force replaces it)")
    res = windows(a.probe, a.n)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_file(path, json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
