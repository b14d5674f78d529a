"""The probe-and-read agent: a learned identification of the hidden chain from its response to a probe.

    slider-chain evaluate --task random_unjam_v1 --policy probe-read

With the context hidden, the full view at reset (the settled chain's tensions) tells a regressor
little of the unjamming amplitude (the supervised baseline). A small first swing asks the chain: every spring that does not slip shifts its tension by
-l0 d theta (u_{n+1} - u_n = T_n + l0 theta), so the view after the probe holds the spring
stiffness l0 (and the end sliders that slip respond to the friction and the slope). The agent is

1. **Probe**: the first half-cycle of an episode plays 2A = ``probe`` (default ``PROBE`` =
   5e-4, far below every 2A* of the bank: heat 2.5e-4).
2. **Read**: 2A = exp(f(o_0, o_1) + m) from the second half-cycle on, kept for the rest of the
   episode (as the supervised baseline keeps its one amplitude); o_0, o_1 the observations at
   reset and after the probe, f a gradient-boosting regressor on the features (o_0, o_1,
   o_1 - o_0) (``features``), m a log margin.
3. **Learn** (``fit_reader``), on the first ``n_supervised`` train entries only: the label of
   each state is log of its best amplitude *after the probe* (``baselines.per_state_bound`` of
   ``ProbeThenFixed`` episodes: the per-state grid x the state's 2A*, refined; the true context
   is read there to place the grid, on training entries, as the supervised baseline's label
   does); 5-fold out-of-fold predictions f_oof; the margin m of the ``margin`` grid whose
   episodes (the probe, then exp(f_oof + m)) give the best ``select_best`` on those entries; the
   final regressor fitted on all of them and saved as arrays in ``cache_dir()/reader/``.

The probe's information is what a learner may honestly use: nothing of it is in the reset view
(``slider-chain leak`` measures that view), and the agent reads only observations. It is the
supervised baseline of the same full view with one probing half-cycle before its swing; what it
learns is the identification (the map from the probe's response to the amplitude), not the
probe, whose size is an argument. The measured R^2 of the fit (by probe size, against the reset
view alone and the true context): the results page, docs/results/randomised.md.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from . import components, fits, make_env, rollouts, searches, task_spec
from .policy import ObservationDecoder
from .probe_policies import PROBE, ProbeReader, ProbeThenFixed, check_probe, features

__all__ = ["PROBE", "ProbeReader", "ProbeThenFixed", "features", "fit_reader", "probe_observations"]


def probe_observations(task: str, bank: str, indices, probe: float) -> tuple[np.ndarray, np.ndarray]:
    """(o_0, o_1) [S, dim] of bank entries: the reset view and the view after the probe."""
    env = make_env(task)
    try:
        first = ProbeThenFixed(ObservationDecoder.from_env(env), probe, probe)   # the action the agents play
        o0, o1 = [], []
        for i in indices:
            o, _ = env.reset(options={"bank": bank, "index": int(i)})
            o0.append(o)
            o1.append(env.step(first.predict(o)[0])[0])
        return np.stack(o0), np.stack(o1)
    finally:
        env.close()


def fit_reader(task: str, probe: float = PROBE, workers=None, use_cache: bool = True,
               progress: bool = False) -> searches.Search:
    """The probe-and-read agent's regressor and margin on the first ``n_supervised`` train
    entries (module docstring; ``baselines.fit_with_margin``). ``best``: the policy spec
    {"policy": "probe-read", "path", "probe", "margin", "digest"}; ``extra``: the out-of-fold
    R^2, the margin, the probe."""
    import sklearn

    c = components(task)
    if c.observer.mode != "full" or not task_spec(task).varies:
        raise ValueError(f"the probe-and-read agent reads the tensions of a varying context: {task} is not a "
                         "randomised task of the full view")
    probe = check_probe(probe, c.action.two_amp_max)
    g, t0, spec = searches.grids_of(task), time.perf_counter(), task_spec(task)
    idx = searches.train_indices(task, g.n_supervised)
    base = {"policy": "probe-fixed", "probe": probe}
    ch = searches.per_state_bound(task, "train", idx, workers, use_cache, progress, policy=base)
    X = features(*probe_observations(task, "train", idx, probe))
    y = np.log(np.array(ch["two_amp"]))
    key = (spec.env_id, spec.kwargs, rollouts.banks_of(task)["train"].fingerprint(idx), probe,
           hashlib.sha256(y.tobytes()).hexdigest(), hashlib.sha256(X.tobytes()).hexdigest(), sklearn.__version__)
    return fits.fit_with_margin("probe-read", "reader", task, idx, X, y, key, t0, base=base, label="probe-and-read margin",
                             spec_extra={"probe": probe}, extra={"probe": probe}, workers=workers,
                             use_cache=use_cache, progress=progress)
