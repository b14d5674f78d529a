"""What a one-swing reader of the v1 position task needs from the hidden context, to what
precision, and how much of it the views give.

    python -m slider_chain_agents.context_value [--n 4096] [--out agents/results] [--force]

Data: the learned lander's training windows (``lander_fit.window_data``: for each of the first
``n`` train entries of SliderChainRandomPosition-v1, after the lander's probe, the landing window
[L, U) of the next swing, bisected on the simulator) and each entry's true context (its reset
info, which no policy sees: ``windows.context_features``). A reader is ``windows.reader_scores``'s
out-of-fold regressor of the window's log centre (in units of N / l0); it lands a chain in one
swing when its error is below half the window's log width, and no reader lands more than the
chains that have a window (``window_share``).

1. **What the reader needs** (``needs``): the reader of the adaptive agent's features of the views
   (``adaptive.features``) given in addition nothing, the true context, each true context entry
   alone, and tan alpha with Gaussian noise of each std of ``NOISE``; and the true context with
   log l0 but no view of the state at all.
2. **How much the views give** (``estimates``): out-of-fold regressors (``fits.out_of_fold`` of
   ``fits.gbm``) of tan alpha and mu_s from the views after a probe of each 2A of ``PROBES``
   (``estimate_features``: the adaptive features, the force change of each slider over the probe and its sorted copy, each
   spring's slip signature and the probe's jump), their residual std, tan alpha's curve over
   ``CURVE_SIZES`` train entries, and the reader given the estimates (stacked out of fold: RMA's
   adaptation module feeding its base); and the same estimators from the view the lander's first
   swing leaves when it falls short of the window by each fraction of ``lander_fit.SHORTS``
   (``after_swing``: most sliders have slid once, as on the lander's second swing).
3. **Whether the trees limit it** (``conv``): a translation-equivariant 1-D conv net over the
   sliders (``conv_oof``) in place of the trees, for the reader of the views, the reader given the
   true context, and the tan alpha estimate.

mu_d is the context space's fixed value; 2A* = (N / l0)(mu_d cos alpha - sin alpha) is a function
of tan alpha and l0 (the probe reads l0 exactly).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .adaptive import features, slider_forces
from .fits import out_of_fold
from .lander import NEXT_ENTRIES
from .lander_fit import PROBE, ROWS, SHORTS, _play, _vector_env, window_data
from .outputs import write_measurement
from .policy import ObservationDecoder
from .windows import CONTEXT, TASK, context_features, landing_scores, reader_scores

#: The probes (2A) whose views the context estimates read (the first is the lander's).
PROBES = (PROBE, 5e-4, 2e-3)
#: Std of the Gaussian noise added to the true tan alpha in the noise curve of ``needs``.
NOISE = (5e-4, 1e-3, 2e-3, 4e-3)
#: Train entries of tan alpha's estimate curve (each at most ``n``).
CURVE_SIZES = (512, 1024, 2048, 4096)
#: The context entries the estimators are fitted to (their indices in ``windows.CONTEXT``).
ESTIMATED = ("tan_alpha", "mu_s")
#: The conv net's training: epochs, batch, learning rate, weight decay, channels, kernel width.
CONV = {"epochs": 100, "batch": 128, "lr": 1e-3, "weight_decay": 1e-4, "channels": 64, "kernel": 5}
#: Seed of the noise curve's draws.
SEED = 0


def contexts(n: int) -> np.ndarray:
    """[n, len(CONTEXT)] the true context of the first ``n`` train entries (``context_features``)."""
    out = []
    for s in range(0, n, ROWS):
        ent = [{"bank": "train", "index": i} for i in range(s, min(n, s + ROWS))]
        env = _vector_env(TASK, len(ent))
        _, info = env.reset_rows(np.arange(len(ent)), None, ent)
        out.append(context_features(info["context"]))
        env.close()
    return np.concatenate(out)


def probe_views(probe: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(views at reset [n, dim], views after a probe of 2A = ``probe`` [n, dim], the probe's jump
    [n]) of the first ``n`` train entries."""
    O0, O1, X = [], [], []
    for s in range(0, n, ROWS):
        ent = [("train", i) for i in range(s, min(n, s + ROWS))]
        env = _vector_env(TASK, len(ent))
        views, x, _, _ = _play(env, ent, [np.full(len(ent), probe)])
        env.close()
        O0.append(views[0]), O1.append(views[1]), X.append(x)
    return np.concatenate(O0), np.concatenate(O1), np.concatenate(X)


def estimate_features(decoder: ObservationDecoder, o0: np.ndarray, o1: np.ndarray, jump: np.ndarray,
                      probe: float) -> np.ndarray:
    """[K, 2N + 1 + 2N + (N - 1) + 1] the context estimators' features: ``adaptive.features``, the
    change of each slider's force over the probe and the same sorted, each spring's slip signature
    (T1 - T0) / (-l0 probe / 2) - 1 (0 for a spring neither of whose sliders slipped) and the
    probe's jump."""
    X, _ = features(decoder, o0, o1, probe)
    t0, t1 = decoder.tensions(np.asarray(o0, np.float64)), decoder.tensions(np.asarray(o1, np.float64))
    df = slider_forces(t1) - slider_forces(t0)
    l0 = np.exp(X[:, -1])
    sig = (t1 - t0) / (-l0[:, None] * 0.5 * probe) - 1.0
    return np.concatenate([X, df, np.sort(df, axis=1), sig, np.asarray(jump, np.float64)[:, None]], axis=1)


def _fit_scores(y: np.ndarray, oof: np.ndarray) -> dict:
    r = y - oof
    return {"r2": float(1 - r.var() / y.var()), "residual_std": float(r.std())}


def conv_oof(per_slider: np.ndarray, extra: np.ndarray, y: np.ndarray, conv: dict = CONV, seed: int = 0) -> np.ndarray:
    """Out-of-fold predictions [K] of ``y`` (``KFold(5, shuffle, random_state=0)``, as the trees) by
    a 1-D conv net: three convolutions of width ``kernel`` over the sliders (``per_slider``
    [K, C, N], standardised per channel), GELU, their flattened output and ``extra`` [K, E]
    (standardised) into a hidden layer of 256 and a linear output; AdamW on the squared error of
    the standardised target, cosine schedule, minibatches of ``batch``; torch seeded with
    ``seed + fold`` on one thread (the same call gives the same predictions on one machine)."""
    import torch
    from sklearn.model_selection import KFold
    from torch import nn

    P, E, Y = (np.asarray(a, np.float64) for a in (per_slider, extra, y))
    K, C, N = P.shape
    h, k = int(conv["channels"]), int(conv["kernel"])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    oof = np.zeros(K)
    try:
        for fold, (tr, te) in enumerate(KFold(5, shuffle=True, random_state=0).split(P)):
            torch.manual_seed(seed + fold)
            pm, ps = P[tr].mean((0, 2), keepdims=True), P[tr].std((0, 2), keepdims=True) + 1e-12
            em, es = E[tr].mean(0), E[tr].std(0) + 1e-12
            ym, ys = Y[tr].mean(), Y[tr].std() + 1e-12

            def tensor(a):
                return torch.tensor(a, dtype=torch.float32)

            p, e, t = tensor((P[tr] - pm) / ps), tensor((E[tr] - em) / es), tensor((Y[tr] - ym) / ys)
            body = nn.Sequential(nn.Conv1d(C, h, k, padding=k // 2), nn.GELU(), nn.Conv1d(h, h, k, padding=k // 2),
                                 nn.GELU(), nn.Conv1d(h, h, k, padding=k // 2), nn.GELU(), nn.Flatten())
            head = nn.Sequential(nn.Linear(h * N + E.shape[1], 256), nn.GELU(), nn.Linear(256, 1))
            params = list(body.parameters()) + list(head.parameters())
            opt = torch.optim.AdamW(params, lr=conv["lr"], weight_decay=conv["weight_decay"])
            sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, int(conv["epochs"]))
            for _ in range(int(conv["epochs"])):
                perm = torch.randperm(len(tr))
                for b in range(0, len(tr), int(conv["batch"])):
                    i = perm[b:b + int(conv["batch"])]
                    loss = ((head(torch.cat([body(p[i]), e[i]], 1)).squeeze(1) - t[i]) ** 2).mean()
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                sched.step()
            with torch.no_grad():
                out = head(torch.cat([body(tensor((P[te] - pm) / ps)), tensor((E[te] - em) / es)], 1)).squeeze(1)
            oof[te] = out.numpy().astype(np.float64) * ys + ym
    finally:
        torch.set_num_threads(threads)
    return oof


def conv_reader_scores(per_slider: np.ndarray, extra: np.ndarray, c: np.ndarray, w: np.ndarray,
                       conv: dict = CONV) -> dict:
    """``windows.reader_scores`` with ``conv_oof`` in place of the trees."""
    has = w > 0
    return landing_scores(c, w, conv_oof(per_slider[has], extra[has], c[has], conv))


def _slider_channels(f: np.ndarray) -> np.ndarray:
    """[K, 3, N] the conv net's channels of the forces ``f`` [K, N]: the forces, the same sorted and
    the slider's place along the chain in [-1, 1] (the chain is not periodic: its ends drive it)."""
    pos = np.broadcast_to(np.linspace(-1.0, 1.0, f.shape[1]), f.shape)
    return np.stack([f, np.sort(f, axis=1), pos], axis=1)


def needs(X: np.ndarray, C: np.ndarray, c: np.ndarray, w: np.ndarray) -> dict:
    """Part 1 of the module docstring: reader scores by what the reader is given beside ``X``."""
    rng = np.random.default_rng(SEED)
    tan = C[:, [CONTEXT.index("tan_alpha")]]
    return {"views": reader_scores(X, c, w),
            "views + true context": reader_scores(np.concatenate([X, C], 1), c, w),
            "true context + log l0, no state": reader_scores(np.concatenate([X[:, -1:], C], 1), c, w),
            "views + one true entry": {k: reader_scores(np.concatenate([X, C[:, [j]]], 1), c, w)
                                       for j, k in enumerate(CONTEXT)},
            "views + noisy tan_alpha": {f"{s:g}": reader_scores(np.concatenate([X, tan + s * rng.normal(size=tan.shape)], 1), c, w)
                                        for s in NOISE}}


def estimates(dec: ObservationDecoder, C: np.ndarray, n: int) -> tuple[dict, dict]:
    """Part 2 of the module docstring: ({probe: {entry: scores}, "tan_alpha curve"}, {entry: the
    out-of-fold estimate [n] after the lander's probe})."""
    out, oof_first = {}, {}
    for probe in PROBES:
        o0, o1, x = probe_views(probe, n)
        F = estimate_features(dec, o0, o1, x, probe)
        row = {}
        for k in ESTIMATED:
            y = C[:, CONTEXT.index(k)]
            oof = out_of_fold(F, y)
            row[k] = _fit_scores(y, oof)
            if probe == PROBE:
                oof_first[k] = oof
        if probe == PROBE:
            y = C[:, CONTEXT.index("tan_alpha")]
            row["tan_alpha curve"] = [{"n": m, **_fit_scores(y[:m], out_of_fold(F[:m], y[:m]))} for m in CURVE_SIZES if m < n]
        out[f"{probe:g}"] = {"moved_share": float(np.mean(np.abs(x) > 0.0)), **row}
    return out, oof_first


def after_swing(dec: ObservationDecoder, d: dict, C: np.ndarray, X: np.ndarray) -> dict:
    """{short: {"rows", entry: scores}}: the estimators of ``ESTIMATED`` from the view after the
    first swing that fell short of the window by ``short`` (``lander_fit.window_data``'s o2, on the
    rows still in play): its sliders' forces and the same sorted, ``lander.NEXT_ENTRIES``, and the
    adaptive features ``X`` of the views before it."""
    out = {}
    for j, short in enumerate(SHORTS):
        live = d["live"][:, j]
        o2 = np.asarray(d["o2"][:, j], np.float64)
        f2 = slider_forces(dec.tensions(o2))
        F = np.concatenate([f2, np.sort(f2, axis=1), o2[:, [dec.layout[k] for k in NEXT_ENTRIES]], X], axis=1)[live]
        out[f"{short:g}"] = {"rows": int(live.sum()),
                             **{k: _fit_scores(C[live, CONTEXT.index(k)], out_of_fold(F, C[live, CONTEXT.index(k)]))
                                for k in ESTIMATED}}
    return out


def measure(n: int = 4096, conv: bool = True) -> dict:
    """The measurement of the module docstring on the first ``n`` train entries."""
    dec = ObservationDecoder.for_task(TASK)
    d = window_data(TASK, n)
    C = contexts(n)
    X, log_scale = features(dec, d["o0"], d["o1"], PROBE)
    w = d["U1"] - d["L1"]
    c = 0.5 * (d["L1"] + d["U1"]) - log_scale
    res = {"task": TASK, "probe": PROBE, "n": n, "context": list(CONTEXT), "window_share": float((w > 0).mean()),
           "needs": needs(X, C, c, w)}
    est, oof = estimates(dec, C, n)
    res["estimates"] = est
    res["estimates after the first swing"] = after_swing(dec, d, C, X)
    res["views + estimated context"] = reader_scores(np.concatenate([X, np.stack([oof[k] for k in ESTIMATED], 1)], 1), c, w)
    if conv:
        f = slider_forces(dec.tensions(np.asarray(d["o0"], np.float64)))
        P = _slider_channels(f)
        tan = C[:, CONTEXT.index("tan_alpha")]
        res["conv"] = {"settings": dict(CONV),
                       "views": conv_reader_scores(P, X[:, -1:], c, w),
                       "views + true context": conv_reader_scores(P, np.concatenate([X[:, -1:], C], 1), c, w),
                       "tan_alpha estimate": _fit_scores(tan, conv_oof(P, X[:, -1:], tan))}
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m slider_chain_agents.context_value", description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=4096, help="train entries (16 <= n <= 4096, default 4096)")
    p.add_argument("--no-conv", action="store_true", help="skip the conv net (part 3: ~15 of the run's ~19 minutes on 2 cores)")
    p.add_argument("--out", default="slider-chain-out")
    p.add_argument("--force", action="store_true", help="replace the file --out holds")
    a = p.parse_args(argv)
    if not 16 <= a.n <= 4096:
        raise SystemExit(f"--n must satisfy 16 <= n <= 4096 (the train bank), got {a.n}")
    path = Path(a.out) / "position_context_v1.json"
    return write_measurement(path, a.force, lambda: measure(a.n, not a.no_conv))


if __name__ == "__main__":
    raise SystemExit(main())
