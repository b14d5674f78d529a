"""Fault injection on real stores: what the disk can do to a sweep store, detected and repaired.

Each test damages a copy of a real, complete store (a small sweep: N = 8, l0 = 100, two runs of
30 + 200 half-cycles in chunks of 50) the way a disk or a hand can: a chunk deleted, one bit
flipped, a chunk truncated, a resume state altered (one slider moved by 0.5, the store's own
codec checksum kept valid), a run's zarr.json garbled, an array directory deleted. It then
asserts the detection (``load_run`` raises ``IntegrityError`` with one line naming store, run,
field and chunk; ``sweep --verify`` lists it and exits 1), and the repair (``sweep --repair``
or the next resume): the repaired store equals the undamaged one bit for bit.

``tests/data/legacy_store_v1.tar.gz`` is a store written by the previous store format (1: no
manifest, no crc32c codec), by slider-chain at commit a05a565 with
``Sweep.grid([0.021, 0.025], seeds=[1], half_cycles=120, warmup=30, chunk=50, n_sliders=8,
l0=100.0)``; it checks that old stores stay readable and are sealed by the next writer.
"""

from __future__ import annotations

import json
import os
import shutil
import tarfile
import warnings
from pathlib import Path

import numpy as np
import pytest
import zarr

from slider_env.chain import ChainState, validate_state
from slider_env.physics.layout import RECORD_FIELDS
from slider_env.sweep import (IntegrityError, StoreWarning, Sweep, SweepStore, iter_segments,
                              list_runs, load_run, load_state, run_sweep, run_to_store,
                              verify_store)
from slider_env.simulate import simulate
from slider_env.sweep.store import FORMAT_VERSION, MANIFEST, STATE, chunk_seed, crc32c

from inprocess_cli import run as cli

SMALL = dict(n_sliders=8, l0=100.0)
DATA = Path(__file__).parent / "data"


def small_sweep(half_cycles=200) -> Sweep:
    return Sweep.grid([0.021, 0.025], seeds=[1], half_cycles=half_cycles, warmup=30, chunk=50,
                      **SMALL)


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "ref.zarr"
    run_sweep(small_sweep(), path, workers=1, progress=False)
    return path


@pytest.fixture
def damaged(ref, tmp_path):
    """A fresh copy of the reference store and the path of its first run."""
    path = tmp_path / "d.zarr"
    shutil.copytree(ref, path)
    rid = small_sweep()[0].run_id
    return path, rid, path / "runs" / rid


def assert_same_store(path, ref):
    """Every run of ``ref`` is in ``path``, complete, with identical records, springs and state."""
    for spec in small_sweep():
        a, b = load_run(path, spec.run_id, require_complete=True), load_run(ref, spec.run_id)
        assert np.array_equal(a.data, b.data) and np.array_equal(a.springs, b.springs)
        sa, sb = load_state(path, spec.run_id), load_state(ref, spec.run_id)
        assert np.array_equal(sa.u, sb.u) and (sa.theta, sa.offset) == (sb.theta, sb.offset)
    assert all(c.ok and not c.legacy for c in verify_store(path))


def detect(path, rid, words):
    """The damage is seen by load_run (one line naming store, run and words) and by --verify."""
    with pytest.raises(IntegrityError) as e:
        load_run(path, rid)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg and rid in msg, msg
    for w in words:
        assert w in msg, msg
    rc, out, err = cli(["sweep", "--verify", path])
    assert rc == 1 and f"DAMAGED {rid}" in out and "1 damaged" in out, (out, err)
    for w in words:
        assert w in out
    return msg


def flip_bit(p: Path, offset_fraction=0.5, bit=2):
    b = bytearray(p.read_bytes())
    b[int(len(b) * offset_fraction)] ^= 1 << bit
    p.write_bytes(bytes(b))


# ---------------------------------------------------------------------------- the manifest
def test_every_array_is_checksummed_and_the_manifest_lists_every_chunk(ref):
    for spec in small_sweep():
        g = zarr.open_group(str(ref / "runs" / spec.run_id), mode="r")
        for name in list(RECORD_FIELDS) + ["springs", STATE]:
            assert "crc32c" in [c.to_dict()["name"] for c in g[name].metadata.codecs], name
        m = g.attrs[MANIFEST]
        assert m["rows"] == 200 and m["chunk_rows"] == 50
        assert m["version"] == 2 and m["binding"] == "run_id/field/chunk"
        assert m["count"] == 4 * (len(RECORD_FIELDS) + 1)         # 4 chunks x (18 fields + springs)
        rec = load_run(ref, spec.run_id)
        rid = spec.run_id
        for k in range(4):     # each checksum starts from its (run, field, chunk) label
            assert m["chunks"]["jump"][k] == crc32c(rec.jump[50 * k:50 * (k + 1)],
                                                    chunk_seed(rid, "jump", f"c/{k}"))
            assert m["chunks"]["springs"][k] == [crc32c(rec.springs[50 * k:50 * (k + 1)],
                                                        chunk_seed(rid, "springs", f"c/{k}/0"))]
        assert m["chunks"]["jump"][1] != crc32c(rec.jump[50:100], chunk_seed(rid, "jump", "c/2"))
        slot = g.attrs["state_slot"]
        assert m["state"][slot]["done"] == 230
        assert m["state"][slot]["crc"] == crc32c(np.asarray(g[STATE][slot]),
                                                 chunk_seed(rid, STATE, f"c/{slot}/0"))
        assert m["state"][1 - slot]["done"] == 180               # the fallback: one segment back


# ---------------------------------------------------------------------------- faults
def test_deleted_chunk_is_detected_and_the_rerun_recomputes_it(damaged, ref):
    """Finding 1: a deleted chunk read as NaN and the rerun called the run complete."""
    path, rid, run = damaged
    os.unlink(run / "jump" / "c" / "1")
    detect(path, rid, ["field jump", "chunk c/1", "rows 50-99", "missing"])
    with pytest.raises(IntegrityError, match="field jump, chunk c/1"):
        list_runs(path)                                   # the structure check sees it too
    with pytest.warns(StoreWarning, match="chunk c/1 .*missing; re-creating the run"):
        rep = run_sweep(small_sweep(), path, workers=1, progress=False)
    assert rep.completed == [rid]                         # recomputed, not skipped
    assert_same_store(path, ref)


def test_flipped_bit_is_detected_and_repaired(damaged, ref):
    """Finding 1: one flipped bit in a compressed chunk returned a wrong value silently."""
    path, rid, run = damaged
    flip_bit(run / "xg" / "c" / "2")
    detect(path, rid, ["field xg", "chunk c/2", "rows 100-149", "checksum mismatch"])
    rc, out, err = cli(["sweep", "--repair", path])
    assert rc == 0, (out, err)
    assert f"{rid}: field xg, chunk c/2" in out and "re-created" in out and "no damage left" in out
    assert_same_store(path, ref)


def test_truncated_chunk_is_detected_and_repaired_from_the_other_resume_slot(damaged, ref):
    """Finding 1: a truncated chunk raised a blosc traceback naming no run, field or file. The
    last chunk's damage lies after the previous commit, whose resume slot is intact: the run
    only recomputes its last segment."""
    path, rid, run = damaged
    p = run / "springs" / "c" / "3" / "0"
    p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    detect(path, rid, ["field springs", "chunk c/3/0", "rows 150-199", "checksum mismatch"])
    with pytest.warns(StoreWarning, match="resume state after 180 half-cycles"):
        rep = run_sweep(small_sweep(), path, workers=1, progress=False)
    assert rep.half_cycles == 50                           # one segment, not the whole run
    assert_same_store(path, ref)


def _alter_state(run: Path, slot=None, du=0.5, n=3):
    g = zarr.open_group(str(run), mode="a")
    slot = g.attrs["state_slot"] if slot is None else slot
    v = np.array(g[STATE][slot])
    v[n] += du
    g[STATE][slot] = v      # written through zarr: the chunk's own crc32c is valid
    return v


def _interrupted_run(path: Path, done: int = 130):
    """The first run of ``small_sweep`` committed up to ``done`` half-cycles, then left (a stop)."""
    spec = small_sweep()[0]
    with SweepStore(path, mode="a") as st:
        w = st.prepare(spec)
        for seg in iter_segments(w.spec):
            w.commit(seg["start"], seg["n"], seg["rec"], seg["springs"], seg["state"])
            if w.done >= done:
                break
    return spec


def test_altered_resume_state_is_refused_and_the_run_falls_back(tmp_path, ref):
    """Finding 2: a resume state altered to a valid-looking one (one slider moved by 0.5) was
    continued from, and the run extended with wrong rows and marked complete. Here on an
    interrupted run: its current slot fails the manifest's checksum (and validate_state), the
    other slot is intact, the run resumes from it and ends bit-identical."""
    path = tmp_path / "i.zarr"
    spec = _interrupted_run(path)
    run = path / "runs" / spec.run_id
    v = _alter_state(run)
    with pytest.raises(ValueError, match="not at rest"):
        validate_state(ChainState(v[:-2], v[-2], v[-1]), spec.params)
    with pytest.raises(IntegrityError, match=r"field resume_state, chunk c/\d/0: .*altered"):
        load_state(path, spec.run_id)
    rc, out, _ = cli(["sweep", "--verify", path])
    assert rc == 1 and "slot" in out and "after 130 half-cycles" in out
    with pytest.warns(StoreWarning, match="resume state after 80 half-cycles"):
        run_to_store(path, spec.params, spec.two_amp, 200, warmup=30, seed=1, chunk=50, progress=False)
    a, b = load_run(path, spec.run_id, require_complete=True), load_run(ref, spec.run_id)
    assert np.array_equal(a.data, b.data) and np.array_equal(a.springs, b.springs)


def test_both_resume_slots_altered_restart_the_run(damaged, ref):
    path, rid, run = damaged
    _alter_state(run, slot=0, du=1e-9)       # tiny: only the checksums can see it
    _alter_state(run, slot=1, du=1e-9)
    rc, out, _ = cli(["sweep", "--verify", path])
    assert rc == 1 and "field resume_state" in out
    with pytest.warns(StoreWarning, match="recomputed from its start"):
        run_sweep(small_sweep(), path, workers=1, progress=False)
    assert_same_store(path, ref)


def test_damaged_inactive_slot_is_no_damage(damaged, ref):
    """After a kill between writing the free slot and the commit, the inactive slot holds an
    uncommitted state: a mismatch there is expected, never reported, never used."""
    path, rid, run = damaged
    g = zarr.open_group(str(run), mode="r")
    _alter_state(run, slot=1 - g.attrs["state_slot"], du=7.0)
    assert all(c.ok for c in verify_store(path))
    assert_same_store(path, ref)


def test_garbled_zarr_json_is_named_and_rebuilt_from_the_spec_copy(damaged, ref):
    """Finding 7: a garbled run zarr.json gave a traceback naming no path."""
    path, rid, run = damaged
    (run / "zarr.json").write_text('{"attributes": {"run_id": ')
    msg = detect(path, rid, ["zarr.json", "unreadable"])
    assert "JSONDecodeError" in msg
    rc, out, err = cli(["sweep", "--store", path, "--list"])   # the table, one line per damaged run
    assert rc == 2 and "DAMAGED" in out and "Traceback" not in err
    assert err.count("\n") == 1 and str(path) in err and rid in err and "zarr.json" in err
    # --repair needs no grid: the spec is read back from the resume_state array's copy
    rc, out, err = cli(["sweep", "--repair", path])
    assert rc == 0 and "re-created" in out, (out, err)
    assert_same_store(path, ref)


def test_deleted_array_directory_is_named_and_repaired(damaged, ref):
    """Finding 7: a store whose array directory was deleted gave a traceback."""
    path, rid, run = damaged
    shutil.rmtree(run / "heat")
    detect(path, rid, ["field heat", "array missing"])
    rc, out, err = cli(["sweep", "--store", path, "--list"])
    assert rc == 2 and err.count("\n") == 1 and "field heat: array missing" in err
    # reproduce --draw-only reads the store too
    out_dir = path.parent / "repro"
    out_dir.mkdir()
    shutil.copytree(path, out_dir / "store.zarr")
    rc, out, err = cli(["reproduce", "--quick", "--figs", "7", "--draw-only", "--out", out_dir])
    assert rc == 2 and err.count("\n") == 1 and "field heat" in err and "Traceback" not in err
    with pytest.warns(StoreWarning, match="field heat: array missing"):
        run_sweep(small_sweep(), path, workers=1, progress=False)
    assert_same_store(path, ref)


def test_simulate_store_repairs_a_damaged_complete_run(tmp_path):
    """Finding 1 end to end: `simulate --store` printed jump_mean nan for a deleted chunk; now
    it recomputes the chunk (one warning line) and prints the undamaged result."""
    args = ["simulate", "--two-amp", "0.021", "--n-sliders", "8", "--l0", "100",
            "--half-cycles", "120", "--warmup", "10", "--chunk", "40", "--json"]
    rc, plain, _ = cli(args)
    store = tmp_path / "s.zarr"
    assert cli(args + ["--store", store])[0] == 0
    rid = json.loads(cli(args + ["--store", store])[1])["run_id"]
    os.unlink(store / "runs" / rid / "jump" / "c" / "1")
    rc, out, err = cli(args + ["--store", store])
    assert rc == 0, err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and "warning" in lines[0] and "field jump, chunk c/1" in lines[0]
    d, p = json.loads(out), json.loads(plain)
    assert d["jump_mean"] == p["jump_mean"] and d["jump_std"] == p["jump_std"]


def test_damage_outside_committed_rows_is_ignored(damaged, ref):
    """Chunks beyond the committed rows (a segment in flight when the writer died) are not
    committed data: damage there is no damage (they are rewritten on resume)."""
    path, rid, run = damaged
    # move the commit point back to mid-run, as a kill during the last segment leaves it
    with SweepStore(path, mode="a") as st:
        from slider_env.sweep.store import _Run
        r = _Run(st, rid).check("full")
        st._rewind(r, 180, [s for s, d in r.resume_points.items() if d == 180][0])
    flip_bit(run / "jump" / "c" / "3")        # rows 150-199: beyond the commit point now
    assert all(c.ok for c in verify_store(path))
    run_sweep(small_sweep(), path, workers=1, progress=False)
    assert_same_store(path, ref)


# ---------------------------------------------------------------------------- legacy stores
@pytest.fixture
def legacy(tmp_path):
    with tarfile.open(DATA / "legacy_store_v1.tar.gz") as t:
        t.extractall(tmp_path, filter="data")
    return tmp_path / "legacy.zarr"


def test_legacy_store_is_readable_with_one_warning_and_sealed_by_the_next_writer(legacy, tmp_path):
    with pytest.warns(StoreWarning, match="written before checksums") as rec:
        infos = list_runs(legacy)
        recs = [load_run(legacy, i.run_id) for i in infos]
        load_run(legacy, infos[0].run_id)
    assert sum(issubclass(w.category, StoreWarning) for w in rec) == 1      # once per store
    assert [len(r) for r in recs] == [120, 120] and all(np.isfinite(r.data).all() for r in recs)
    assert all(c.ok and c.legacy for c in verify_store(legacy))
    rc, out, _ = cli(["sweep", "--verify", legacy])
    assert rc == 0 and "2 run(s) written before checksums" in out
    # the next writer (an extension to 200 half-cycles) seals the runs and extends them: the
    # stored rows are kept and the new ones continue from the stored state with this version's
    # solver (the legacy store was written by solver version 1, so a store written from
    # scratch now differs from it in the last bits, then more: the dynamics is chaotic)
    states = {i.run_id: load_state(legacy, i.run_id) for i in infos}
    run_sweep(small_sweep(), legacy, workers=1, progress=False)
    for spec, old in zip(small_sweep(), recs):
        a = load_run(legacy, spec.run_id)
        assert np.array_equal(a.data[:120], old.data) and np.array_equal(a.springs[:120], old.springs)
        cont = simulate(spec.params, spec.two_amp, 80, state=states[spec.run_id]).records
        assert np.array_equal(a.data[120:], cont.data) and np.array_equal(a.springs[120:], cont.springs)
    checks = verify_store(legacy)
    assert all(c.ok and not c.legacy for c in checks)
    assert json.loads((legacy / "zarr.json").read_text())["attributes"]["slider_chain_store"]["version"] \
        == FORMAT_VERSION == 3
    # sealed: from now on a changed value is detected, although the arrays have no crc32c codec
    rid = small_sweep()[0].run_id
    g = zarr.open_group(str(legacy / "runs" / rid), mode="a")
    g["theta"][5] = g["theta"][5] * (1 + 1e-15)
    with pytest.raises(IntegrityError, match="field theta, chunk c/0 .*manifest's checksum"):
        load_run(legacy, rid)


def test_legacy_damage_is_detected_without_a_manifest(legacy):
    rid = sorted(p.name for p in (legacy / "runs").iterdir())[0]
    run = legacy / "runs" / rid
    os.unlink(run / "work" / "c" / "1")
    _alter_state(run)                        # not at rest: validate_state refuses it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StoreWarning)
        with pytest.raises(IntegrityError, match="field work, chunk c/1 .*missing"):
            load_run(legacy, rid)
        with pytest.raises(IntegrityError, match="refused by validate_state .*not at rest"):
            load_state(legacy, rid)
        (c,) = [c for c in verify_store(legacy) if c.run_id == rid]
        assert {d.field for d in c.damage} == {"work", STATE}
        with pytest.warns(StoreWarning, match="re-creating the run"):
            run_sweep(Sweep.grid([0.021], seeds=[1], half_cycles=120, warmup=30, chunk=50, **SMALL),
                      legacy, workers=1, progress=False)
    assert all(c.ok for c in verify_store(legacy) if c.run_id == rid)


def test_a_deleted_resume_state_chunk_is_reported_missing(tmp_path):
    """A deleted chunk of the resume state reads as zeros: it is reported as missing (its file
    was deleted), not as content that differs from the manifest."""
    path = tmp_path / "m.zarr"
    spec = _interrupted_run(path)
    run = path / "runs" / spec.run_id
    slot = zarr.open_group(str(run), mode="r").attrs["state_slot"]
    os.unlink(run / STATE / "c" / str(slot) / "0")
    (c,) = [c for c in verify_store(path) if c.run_id == spec.run_id]
    assert any(d.field == STATE and "missing" in d.what and "differs" not in d.what for d in c.damage), c.damage
