"""Shared fixtures."""

import os

import pytest

# The one-line notice of a numba compilation (slider_env.physics.compile_notice) is for users: off
# in the test processes and their subprocesses (on a fresh clone the first test to step a chain
# compiles, and some tests compare stderr), on in the tests of the notice (tests/test_newcomer.py).
os.environ.setdefault("SLIDER_CHAIN_COMPILE_NOTICE", "0")

#: two_amp_max of the registered randomised ids.
TWO_AMP_MAX_RANDOM = 0.03


def RandomChainEnv(task="unjam", **kw):
    """The randomised chains as their registration configures them (context box, 2A_max 0.03)."""
    from slider_env.envs.slider_chain import SliderChainEnv

    kw.setdefault("two_amp_max", TWO_AMP_MAX_RANDOM)
    return SliderChainEnv(task, context="random", **kw)


def RandomChainVectorEnv(num_envs=1, task="unjam", **kw):
    from slider_env.envs.vector import SliderChainVectorEnv

    kw.setdefault("two_amp_max", TWO_AMP_MAX_RANDOM)
    return SliderChainVectorEnv(num_envs=num_envs, task=task, context="random", **kw)


#: Sizes of the small context bank the tests use (the shipped file has 4096 + 512 + 512).
SMALL_CONTEXT_SIZES = {"train": 8, "eval": 4, "extrap": 4}


@pytest.fixture(scope="session")
def context_bank_file(tmp_path_factory):
    """A small bank of (context, jammed state) pairs for the default ranges (N = 30, seed 0),
    generated once per test process with the real procedure (~5 s), so that no test needs the
    shipped slider_env/data/context_banks.npz nor generates the cached banks."""
    from slider_env.envs import banks as B
    from slider_env.envs.context import ContextSpace

    path = tmp_path_factory.mktemp("context_banks") / "small.npz"
    banks = B.make_context_banks(ContextSpace(), SMALL_CONTEXT_SIZES, seed=0, workers=1, progress=False)
    B.save_banks(path, banks, ContextSpace(), 0)
    return str(path)


@pytest.fixture(scope="session")
def settled_bank_file(context_bank_file, tmp_path_factory):
    """The small bank of ``context_bank_file`` carried to the settled start (theta = 0)."""
    from slider_env.envs import banks as B

    banks, space, meta = B.load_banks(context_bank_file)
    path = tmp_path_factory.mktemp("context_banks") / "small_settled.npz"
    B.save_banks(path, B.settle_banks(space, banks), space, 0, "settled")
    return str(path)
