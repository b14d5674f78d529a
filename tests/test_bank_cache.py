"""Bank caches (v0 banks-<hash>.npz, context banks, pinned states): damaged files are detected on
any read error, reported with a BankCacheWarning and regenerated; generation on the pool with a
progress bar (issue 13, items 6 and 8)."""

import dataclasses
import struct
import warnings

import numpy as np
import pytest

from slider_env.envs import SliderChainEnv
from slider_env.envs import banks as B
from slider_env.envs.context import Context, ContextSpace
from slider_env.params import ChainParams

SMALL = dict(n_sliders=6, l0=200.0, mu_s=0.65)


def truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def bad_crc(path):
    """Flip the stored CRC-32 of the first member in the zip's central directory: the data
    decompresses, and zipfile's check against the CRC fails ('Bad CRC-32')."""
    data = bytearray(path.read_bytes())
    i = data.index(b"PK\x01\x02")
    crc = struct.unpack_from("<I", data, i + 16)[0]
    struct.pack_into("<I", data, i + 16, crc ^ 0xFFFFFFFF)
    path.write_bytes(bytes(data))


def flip_data_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10
    path.write_bytes(bytes(data))


def garbage(path):
    path.write_bytes(b"not a zip file at all")


DAMAGES = {"truncated": truncate, "bad_crc": bad_crc, "flipped_byte": flip_data_byte, "garbage": garbage}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SLIDER_CHAIN_CACHE", str(tmp_path))
    monkeypatch.setenv(B.WORKERS_ENV, "1")
    monkeypatch.setattr(B, "CACHED_SIZES", {"train": 3, "eval": 2})
    monkeypatch.setattr(B, "_MEMORY", {})
    return tmp_path


def test_damage_helpers_really_break_the_file(cache):
    SliderChainEnv(**SMALL)
    (f,) = cache.glob("banks-*.npz")
    good = f.read_bytes()
    for name, damage in DAMAGES.items():
        f.write_bytes(good)
        damage(f)
        with pytest.raises(Exception):
            B.load_banks(f)
    f.write_bytes(good)
    B.load_banks(f)


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_damaged_v0_cache_is_regenerated_with_a_warning(cache, monkeypatch, damage):
    env = SliderChainEnv(**SMALL)
    (f,) = cache.glob("banks-*.npz")
    ref = {k: v.arrays() for k, v in env.banks.items()}
    DAMAGES[damage](f)
    monkeypatch.setattr(B, "_MEMORY", {})  # a new process
    with pytest.warns(B.BankCacheWarning, match=r"banks-.*\.npz.* is damaged or stale.*regenerating"):
        env2 = SliderChainEnv(**SMALL)
    for name, arrays in ref.items():
        for k, a in arrays.items():
            assert np.array_equal(a, env2.banks[name].arrays()[k]), k
    # the file was rewritten: the next process reads it without a warning
    monkeypatch.setattr(B, "_MEMORY", {})
    monkeypatch.setattr(B, "make_banks", lambda *a, **k: pytest.fail("regenerated a good file"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SliderChainEnv(**SMALL).reset(seed=0)


def test_stale_cache_file_for_other_sizes_is_regenerated(cache, monkeypatch):
    SliderChainEnv(**SMALL)
    (f,) = cache.glob("banks-*.npz")
    banks, space, meta = B.load_banks(f)
    wrong = dataclasses.replace(banks["train"], name="eval")  # 3 eval entries instead of 2
    B.save_banks(f, {"train": banks["train"], "eval": wrong}, ChainParams(**SMALL), 0)
    monkeypatch.setattr(B, "_MEMORY", {})
    with pytest.warns(B.BankCacheWarning, match="entries"):
        env = SliderChainEnv(**SMALL)
    assert len(env.banks["eval"]) == 2


def test_generation_shows_a_progress_bar_and_pool_equals_in_process(cache, monkeypatch, capfd):
    env = SliderChainEnv(**SMALL)
    err = capfd.readouterr().err
    assert "generating bank" in err and "train" in err and "3/3" in err
    # the same bank on a pool of 2 workers, bit for bit (attempts in order)
    pool = B.make_banks(ChainParams(**SMALL), {"train": 3, "eval": 2}, 0, progress=False, workers=2)
    for name in B.BANK_NAMES:
        for k, a in env.banks[name].arrays().items():
            assert np.array_equal(a, pool[name].arrays()[k]), k


def test_bank_workers_env_variable(monkeypatch):
    monkeypatch.setenv(B.WORKERS_ENV, "3")
    assert B.bank_workers() == 3
    monkeypatch.setenv(B.WORKERS_ENV, "0")
    with pytest.raises(ValueError, match=B.WORKERS_ENV):
        B.bank_workers()
    monkeypatch.setenv(B.WORKERS_ENV, "two")
    with pytest.raises(ValueError, match=B.WORKERS_ENV):
        B.bank_workers()
    monkeypatch.delenv(B.WORKERS_ENV)
    assert B.bank_workers() is None


# ---------------------------------------------------------------------------- context banks
SPACE = dict(n_sliders=8, tan_alpha_range=(0.2, 0.3), l0_range=(150.0, 250.0))


@pytest.fixture
def ccache(cache, monkeypatch):
    monkeypatch.setattr(B, "CONTEXT_CACHED_SIZES", {"train": 2, "eval": 1, "extrap": 1})
    monkeypatch.setattr(B, "_MEMORY", {})
    monkeypatch.setattr(B, "_PINNED", {})
    return cache


@pytest.mark.parametrize("damage", ["truncated", "bad_crc", "garbage"])
def test_damaged_context_cache_is_regenerated(ccache, monkeypatch, capfd, damage):
    space = ContextSpace(**SPACE)
    banks = B.get_banks(space)
    assert "generating context banks" in capfd.readouterr().err
    (f,) = ccache.glob("context-banks-*.npz")
    assert {k: len(b) for k, b in banks.items()} == {"train": 2, "eval": 1, "extrap": 1}
    DAMAGES[damage](f)
    monkeypatch.setattr(B, "_MEMORY", {})
    with pytest.warns(B.BankCacheWarning, match="context-banks-"):
        again = B.get_banks(space)
    for name, b in banks.items():
        for k, a in b.arrays().items():
            assert np.array_equal(a, again[name].arrays()[k]), k
    monkeypatch.setattr(B, "_MEMORY", {})
    monkeypatch.setattr(B, "make_context_banks", lambda *a, **k: pytest.fail("regenerated a good file"))
    B.get_banks(space)


@pytest.mark.parametrize("damage", ["truncated", "bad_crc"])
def test_damaged_pinned_state_is_regenerated(ccache, monkeypatch, damage):
    space = ContextSpace(**SPACE)
    ctx = Context(0.22, 180.0, 0.61, 0.5)
    u, theta, offset = B.pinned_state(space, ctx, 3)[:3]
    (f,) = ccache.glob("context-state-*.npz")
    monkeypatch.setattr(B, "_PINNED", {})
    monkeypatch.setattr(B, "jammed_state", lambda *a, **k: pytest.fail("regenerated a good file"))
    u2 = B.pinned_state(space, ctx, 3)[0]
    assert np.array_equal(u, u2)
    monkeypatch.undo()
    monkeypatch.setenv("SLIDER_CHAIN_CACHE", str(ccache))
    monkeypatch.setattr(B, "_PINNED", {})
    DAMAGES[damage](f)
    with pytest.warns(B.BankCacheWarning, match="context-state-"):
        u3, theta3, offset3 = B.pinned_state(space, ctx, 3)[:3]
    assert np.array_equal(u, u3) and theta3 == theta and offset3 == offset


@pytest.mark.parametrize("which", ["v0", "context"])
def test_damaged_shipped_bank_is_one_clear_error(tmp_path, monkeypatch, which):
    """A truncated shipped bank file is a ValueError naming the file and how to restore it (not
    a zip traceback, and not a silent regeneration: the shipped banks are data)."""
    key = ("point", "jammed") if which == "v0" else ("box", "jammed")
    data = B.SHIPPED[key].read_bytes()
    bad = tmp_path / B.SHIPPED[key].name
    bad.write_bytes(data[: len(data) // 2])
    monkeypatch.setitem(B.SHIPPED, key, bad)
    monkeypatch.setattr(B, "_MEMORY", {})
    with pytest.raises(ValueError, match=r"unreadable .*restore the shipped file"):
        if which == "v0":
            B.get_banks(ChainParams())
        else:
            B.get_banks(ContextSpace())
