"""Golden episodes: every registered id (single env, native vector env, SB3 adapter) gives the
observations, rewards, flags and infos pinned in ``tests/golden/episodes.json`` bit for bit.

The file was recorded on the project's machines (``tests/golden/make_episodes.py``); the ids
promise the same numbers across refactors of the env stack. The dynamics is chaotic, so another
CPU or libm may differ in the last bits after a creeping half-cycle: the comparison is exact
where the platform fingerprint matches the recording's, and only structural (keys, types,
shapes, flags) elsewhere.
"""

import importlib.util
import json
from pathlib import Path

import pytest

import slider_env  # noqa: F401  (registers the ids)

GOLDEN = Path(__file__).parent / "golden"


def _mod():
    spec = importlib.util.spec_from_file_location("make_episodes", GOLDEN / "make_episodes.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MOD = _mod()
REF = json.loads((GOLDEN / "episodes.json").read_text())
FINGERPRINT_FILE = GOLDEN / "episodes.fingerprint"


def _structure(x):
    """The encoding with every value's bits dropped (keys, types, dtypes and shapes kept)."""
    if isinstance(x, dict):
        if "hex" in x:
            return {"dtype": x["dtype"], "shape": x["shape"]}
        if "float" in x:
            return {"type": x["type"]}
        if "bool" in x:
            return x
        return {k: _structure(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_structure(v) for v in x]
    return x


@pytest.mark.parametrize("name,thunk", MOD.scenarios(), ids=[n for n, _ in MOD.scenarios()])
def test_golden_episode(name, thunk):
    got = MOD.enc(thunk())
    ref = REF[name]
    exact = FINGERPRINT_FILE.read_text().strip() == MOD.fingerprint()
    if exact:
        assert got == ref, f"{name}: differs from the golden episode"
    else:
        assert _structure(got) == _structure(ref), f"{name}: structure differs from the golden episode"


def test_every_scenario_is_recorded():
    assert sorted(REF) == sorted(n for n, _ in MOD.scenarios())
