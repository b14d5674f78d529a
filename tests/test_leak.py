"""The leak test: what the reset observation tells about the hidden context (``agents.leak``).

On the v1 ids (settled starts) the partial observation at reset and the full observation without
its tension entries are the same for every context, so their out-of-fold R^2 (gradient boosting,
2048 training entries) of log 2A* is <= 0.05 (it is the R^2 of the training folds' mean, ~0);
on the v0 ids (jammed starts, theta = +-A0 with 2A0 = 0.962-1.017 x 2A*) the same measurement
finds the leak (R^2 >= 0.95), so the test can fail. The per-state unjam amplitude target needs the
per-state bound of 2048 states (minutes): slow.
"""

import numpy as np
import pytest

from slider_chain_agents import leak as Lk

N_TRAIN = 2048


@pytest.mark.parametrize("task", ["random_unjam_v1", "random_position_v1"])
def test_v1_starts_tell_nothing_but_the_tensions(task):
    idx = list(range(N_TRAIN))
    X = Lk.reset_views(task, idx)
    y = Lk.targets(task, idx, which=("two_amp_critical",))["two_amp_critical"]
    for view in ("partial", "full without tensions"):
        assert np.all(X[view] == X[view][:1]), f"{task}: the {view} view varies at reset"
        assert Lk.oof_r2(X[view], y) <= 0.05
    assert not np.all(X["tensions"] == X["tensions"][:1])  # the physics' own state does vary


def test_the_measurement_finds_the_v0_leak():
    idx = list(range(N_TRAIN))
    X = Lk.reset_views("random_unjam", idx)
    y = Lk.targets("random_unjam", idx, which=("two_amp_critical",))["two_amp_critical"]
    assert Lk.oof_r2(X["full without tensions"], y) >= 0.95


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_train"):
        Lk.leak_report("random_unjam_v1", n_train=5)
    with pytest.raises(ValueError, match="does not vary"):
        Lk.leak_report("unjam")
    assert Lk.unjam_task_of("random_position_v1") == "random_unjam_v1"


@pytest.mark.slow
def test_v1_unjam_amplitude_is_not_leaked():
    rep = Lk.leak_report("random_unjam_v1", N_TRAIN, workers=2)
    for view in ("partial", "full without tensions"):
        assert rep["r2"]["unjam_amplitude"][view] <= 0.05
        assert rep["r2"]["two_amp_critical"][view] <= 0.05
