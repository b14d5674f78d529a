"""Golden-trajectory regression: the simulator's output is pinned (tests/golden/).

The dynamics is chaotic: a difference in the last bits grows ~30x per half-cycle (measured when
the exact solver changed from version 1 to 2: 2e-11 on x_g ~ 1.5e4 after one half-cycle, then
1.9e-10, 8.0e-9, 2.7e-6, ...), so a run on a different CPU, libm or compiler agrees with the
pinned one only for its first half-cycles: half-cycle t (t = 0, 1, 2) is compared everywhere to
a relative tolerance 1e-11 * 40^t: event times are exact to the root finders' tolerance
(EVENT_RTOL = 1e-12, the dissipation of version 2 differs from version 1 by 4e-12 after one
half-cycle), times that growth, with a margin; the whole
trajectory is compared bit for bit where the platform fingerprint matches the one that
generated the file (the CI machines). Regenerate with tests/golden/make_golden.py after a
deliberate change of the dynamics (last: exact solver version 2, see README)."""

import json
from pathlib import Path

import numpy as np
import pytest

from slider_env.simulate import simulate

GOLDEN = Path(__file__).parent / "golden"


def _load():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_golden", GOLDEN / "make_golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, np.load(GOLDEN / "trajectories.npz")


@pytest.mark.parametrize("name", ["exact_0074", "verlet_0090", "quasistatic_0080"])
def test_golden_trajectory(name):
    mod, z = _load()
    p, two_amp, n = mod.CASES[name]
    r = simulate(p, two_amp, n, warmup=0, seed=1).records
    got = {"xg": r.xg, "springs": r.springs, "work": r.work, "dissipation": r.dissipation}
    for key, val in got.items():
        ref = z[f"{name}_{key}"]
        for t in range(3):
            scale = max(1.0, float(np.abs(ref[t]).max()))
            np.testing.assert_allclose(val[t], ref[t], rtol=0, atol=1e-11 * 40.0**t * scale,
                                       err_msg=f"{name}/{key} half-cycle {t}")
    meta = json.loads(str(z["meta"]))
    if meta["fingerprint"] == mod.fingerprint():
        for key, val in got.items():
            assert np.array_equal(val, z[f"{name}_{key}"]), f"{name}/{key} differs bit for bit"
