"""The one-swing window measurement (``agents/windows.py``): the privileged reader's context is
the env's own, and the landing share counts a chain as landed exactly when the reader's error is
within half its window."""

import numpy as np
import pytest
from slider_chain_agents import windows as W
from slider_chain_agents.adapt_fit import _vector_env


def test_the_privileged_context_is_the_env_s_reset_context_of_each_entry():
    env = _vector_env(W.TASK, 3, "NextStep")
    _, info = env.reset_rows(np.arange(3), None, [{"bank": "train", "index": i} for i in (4, 0, 9)])
    C = W.context_features(info["context"])
    env.close()
    for row, i in enumerate((4, 0, 9)):
        one = _vector_env(W.TASK, 1, "NextStep")
        _, alone = one.reset_rows(np.arange(1), None, [{"bank": "train", "index": i}])
        one.close()
        ctx = alone["context"]
        want = [ctx["tan_alpha"][0], np.log(ctx["l0"][0]), ctx["mu_s"][0], np.log(ctx["two_amp_critical"][0])]
        assert C[row].tolist() == want
    assert C.shape == (3, len(W.CONTEXT)) and len(set(C[:, 3])) == 3   # three contexts, three 2A*


def test_the_landing_share_is_the_share_read_within_half_a_window():
    r = np.random.default_rng(0)
    c = r.uniform(-1, 1, 400)
    w = np.where(np.arange(400) % 4 == 0, 0.0, 0.5)          # a quarter without a window
    exact = W.reader_scores(c[:, None], c, w)                   # the feature is the centre: error << w / 2
    assert exact["one_swing_landed"] == pytest.approx(0.75) and exact["centre_r2"] > 0.99
    blind = W.reader_scores(r.normal(size=(400, 1)), c, np.where(w > 0, 0.02, 0.0))   # noise, narrow windows
    # a blind reader's error is ~ the spread of c (std 0.58): |error| < 0.01 on ~2 % of the chains
    assert blind["one_swing_landed"] < 0.05 and blind["centre_r2"] < 0.1
