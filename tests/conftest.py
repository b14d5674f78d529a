"""Shared fixtures."""

import pytest

#: Sizes of the small context bank the tests use (the shipped file has 4096 + 512 + 512).
SMALL_CONTEXT_SIZES = {"train": 8, "eval": 4, "extrap": 4}


@pytest.fixture(scope="session")
def context_bank_file(tmp_path_factory):
    """A small bank of (context, jammed state) pairs for the default ranges (N = 30, seed 0),
    generated once per test process with the real procedure (~5 s), so that no test needs the
    shipped slider_env/data/context_banks.npz nor generates the cached banks."""
    from slider_env.envs import context_banks as CB
    from slider_env.envs.context import ContextSpace

    path = tmp_path_factory.mktemp("context_banks") / "small.npz"
    banks = CB.make_context_banks(ContextSpace(), SMALL_CONTEXT_SIZES, seed=0, workers=1, progress=False)
    CB.save_context_banks(path, banks, ContextSpace(), 0)
    return str(path)
