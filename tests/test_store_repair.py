"""Repair of sweep stores: run identity, crash safety, format binding, and argument checks.

Each test damages a copy of a real, complete store (the small sweep of ``test_faults``: N = 8,
l0 = 100, two runs of 30 + 200 half-cycles in chunks of 50) the way a hand, a script or a killed
process can: run directories copied, renamed or swapped, a manifest removed, chunks swapped or
copied from another run, ``sweep --repair`` killed at any moment. It asserts the detection
(``sweep --verify`` names the fault and exits 1; ``load_run`` raises) and the repair: every run
complete again and bit-identical to the undamaged store, and nothing of the original run lost.

Crash safety is checked twice: in-process, by making every filesystem change inside the store
after the first ``n`` raise (as if the process died there; a killed ``rmtree`` leaves a partly
deleted tree), for a seeded sample of ``n`` (every ``n`` under ``-m slow``); and with real
SIGKILLs of a ``sweep --repair`` subprocess at seeded random moments.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from slider_env.sweep import (IntegrityError, StoreWarning, Sweep, SweepStore, list_runs, load_run,
                              load_state, run_sweep, verify_store)
from slider_env.sweep.store import MANIFEST, PENDING, QUARANTINE, STATE, crc32c

from inprocess_cli import run as cli

SMALL = dict(n_sliders=8, l0=100.0)


def small_sweep() -> Sweep:
    return Sweep.grid([0.021, 0.025], seeds=[1], half_cycles=200, warmup=30, chunk=50, **SMALL)


A, B = small_sweep().run_ids


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "ref.zarr"
    run_sweep(small_sweep(), path, workers=1, progress=False)
    return path


@pytest.fixture
def store(ref, tmp_path):
    """A fresh copy of the reference store (absolute path)."""
    path = tmp_path / "s.zarr"
    shutil.copytree(ref, path)
    return path.absolute()


def tree_digest(d: Path) -> str:
    """SHA-256 over the relative paths and contents of every file below ``d``."""
    h = hashlib.sha256()
    for p in sorted(d.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(d)).encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def assert_same_store(path, ref, checks=None):
    """Every run of ``ref`` is in ``path``, complete, with identical records, springs and resume
    state, and ``path`` holds no other run and no damage (``checks``: its ``verify_store``, if
    just done)."""
    for spec in small_sweep():
        a = load_run(path, spec.run_id, require_complete=True)
        b = load_run(ref, spec.run_id)
        assert np.array_equal(a.data, b.data) and np.array_equal(a.springs, b.springs)
        sa, sb = load_state(path, spec.run_id), load_state(ref, spec.run_id)
        assert np.array_equal(sa.u, sb.u) and (sa.theta, sa.offset) == (sb.theta, sb.offset)
    checks = verify_store(path) if checks is None else checks
    assert sorted(c.run_id for c in checks) == sorted(small_sweep().run_ids)
    assert all(c.ok and not c.legacy and c.info.complete for c in checks)
    for rid in small_sweep().run_ids:
        attrs = json.loads((Path(path) / "runs" / rid / "zarr.json").read_text())["attributes"]
        assert attrs.get(PENDING) is None and attrs["complete"] is True


def sweep_cli(argv) -> tuple[int, str, str]:
    """``slider-chain sweep ARGV`` through the sweep command's own parser: the code of
    ``slider-chain sweep`` without building every other subcommand's parser (which costs
    ~0.4 s per call); exceptions propagate (``cli`` maps them as ``main`` does)."""
    import argparse
    import io
    import warnings
    from contextlib import redirect_stderr, redirect_stdout

    from slider_env.sweep import cli as sweep

    parser = argparse.ArgumentParser(prog="slider-chain")
    sweep.register(parser.add_subparsers(dest="command"))
    a = parser.parse_args(["sweep", *map(str, argv)])
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("ignore", StoreWarning)
        rc = a.func(a)
    return rc, out.getvalue(), err.getvalue()


def verify(path) -> tuple[int, str]:
    rc, out, err = sweep_cli(["--verify", path])
    return rc, out


def repair(path, *extra) -> tuple[int, str, str]:
    return sweep_cli(["--repair", path, "--workers", "1", "--quiet", *extra])


def swap(p: Path, q: Path) -> None:
    tmp = p.with_name(p.name + ".swap-tmp")
    os.rename(p, tmp)
    os.rename(q, p)
    os.rename(tmp, q)


def edit_attrs(run: Path, fn) -> None:
    """Apply ``fn`` to a run's attributes, writing its zarr.json by hand (as an editor would)."""
    doc = json.loads((run / "zarr.json").read_text())
    fn(doc["attributes"])
    (run / "zarr.json").write_text(json.dumps(doc, indent=2))


# ---------------------------------------------------------------------------- identity
def test_duplicated_run_directory_is_quarantined_and_the_original_kept(store, ref):
    """Finding 1: `cp -r runs/R runs/R.bak`, then --repair re-created R empty, died with an
    AttributeError, and --verify then found no damage with R at 0 half-cycles."""
    runs = store / "runs"
    shutil.copytree(runs / A, runs / f"{A}.bak")
    before = tree_digest(runs / A)
    rc, out, err = cli(["sweep", "--verify", store])
    assert rc == 1 and f"DAMAGED {A}.bak" in out and f"a duplicate of runs/{A}" in out, out
    assert "1 damaged" in out                          # the original is sound
    with pytest.raises(IntegrityError, match=rf"run {A}\.bak, directory: holds run {A}"):
        list_runs(store)
    assert np.array_equal(load_run(store, A).data, load_run(ref, A).data)
    rc, out, err = cli(["sweep", "--repair", store, "--workers", "1", "--quiet"])   # via main()
    assert rc == 0 and "Traceback" not in err, (out, err)
    assert f"{A}.bak: directory: holds run {A}" in out and f"moved to {QUARANTINE}/{A}.bak" in out
    assert "no damage left" in out and "recomputed" not in out
    assert tree_digest(runs / A) == before             # the original was not touched
    assert tree_digest(store / QUARANTINE / f"{A}.bak") == before    # nor its copy
    rc, out = verify(store)
    assert rc == 0 and "no damage found" in out and f"{QUARANTINE}/{A}.bak: set aside" in out
    assert_same_store(store, ref)
    rc, out, _ = repair(store)                          # idempotent: nothing left to do
    assert rc == 0 and "0 repaired, moved or sealed, no damage left" in out


def test_swapped_run_directories_are_renamed_back(store, ref):
    """Finding 1: two swapped run directories were both re-created empty (both runs lost)."""
    runs = store / "runs"
    swap(runs / A, runs / B)
    digests = {A: tree_digest(runs / B), B: tree_digest(runs / A)}     # by the run they hold
    rc, out = verify(store)
    assert rc == 1 and "2 damaged" in out
    assert f"holds run {B} (its recorded run_id), not {A}" in out and "moves it back" in out
    with pytest.raises(IntegrityError, match=f"run {A}, directory: holds run {B}"):
        load_run(store, A)                                  # never B's rows under A's name
    with pytest.raises(IntegrityError, match=f"run {A}, directory: holds run {B}"):
        run_sweep(small_sweep(), store, workers=1, progress=False)   # a resume refuses too
    assert {tree_digest(runs / A), tree_digest(runs / B)} == set(digests.values())   # untouched
    rc, out, err = repair(store)
    assert rc == 0, (out, err)
    assert f"{A}: directory: holds run {B}: moved to runs/{B}" in out
    assert f"{B}: directory: holds run {A}: moved to runs/{A}" in out and "recomputed" not in out
    assert {rid: tree_digest(runs / rid) for rid in (A, B)} == digests
    assert not (store / QUARANTINE).exists() and sorted(os.listdir(runs)) == sorted([A, B, "zarr.json"])
    assert_same_store(store, ref)


def test_renamed_directory_without_its_zarr_json_is_found_by_its_resume_state_copy(store, ref):
    """A run directory renamed, then its zarr.json lost: the identity copy in its resume_state
    attributes says whose it is; it is moved back, then its attributes are rebuilt."""
    runs = store / "runs"
    os.rename(runs / A, runs / "old-copy")
    (runs / "old-copy" / "zarr.json").unlink()
    rc, out = verify(store)
    assert rc == 1 and "DAMAGED old-copy" in out and f"holds run {A}" in out
    assert f"moves it back to runs/{A}" in out
    rc, out, err = repair(store)
    assert rc == 0, (out, err)
    assert f"old-copy: directory: holds run {A}: moved to runs/{A}" in out
    assert f"{A}: zarr.json: missing" in out and "re-created" in out and "recomputed 1 run(s)" in out
    assert_same_store(store, ref)


def test_zarr_json_copied_from_another_run_is_damage_of_this_run(store, ref):
    """B's zarr.json copied over A's: A's directory records two runs, one of them A (its
    resume_state copy): A is rebuilt from that copy and recomputed, B is not touched."""
    runs = store / "runs"
    shutil.copy(runs / B / "zarr.json", runs / A / "zarr.json")
    before = tree_digest(runs / B)
    rc, out = verify(store)
    assert rc == 1 and f"DAMAGED {A}" in out and f"zarr.json: holds the attributes of run {B}" in out
    assert "1 damaged" in out
    rc, out, err = repair(store)
    assert rc == 0 and "re-created" in out and "recomputed 1 run(s)" in out, (out, err)
    assert tree_digest(runs / B) == before
    assert_same_store(store, ref)


def test_directory_recording_two_other_runs_is_quarantined(store, ref):
    """A third directory whose zarr.json is A's and whose resume_state is B's belongs to
    neither: it is moved to quarantine/, A and B are not touched."""
    runs = store / "runs"
    shutil.copytree(runs / A, runs / "mixed")
    shutil.rmtree(runs / "mixed" / STATE)
    shutil.copytree(runs / B / STATE, runs / "mixed" / STATE)
    before = {rid: tree_digest(runs / rid) for rid in (A, B)}
    rc, out = verify(store)
    assert rc == 1 and "DAMAGED mixed" in out and f"records run {A}, its resume_state run {B}" in out
    rc, out, err = repair(store)
    assert rc == 0 and f"mixed: directory: its zarr.json and its resume_state record two other " \
                       f"runs: moved to {QUARANTINE}/mixed" in out, (out, err)
    assert {rid: tree_digest(runs / rid) for rid in (A, B)} == before
    assert_same_store(store, ref)


# ---------------------------------------------------------------------------- format binding
def _remove_manifest(run: Path) -> None:
    edit_attrs(run, lambda a: a.pop(MANIFEST))


@pytest.mark.parametrize("also", ["nothing", "resume_state identity copy", "one codec list"])
def test_manifest_removed_and_chunks_swapped_is_damage_not_legacy(store, ref, also):
    """Finding 3: without its manifest a checksummed run was read as a legacy run: --verify
    passed, load_run returned two swapped chunks and --repair sealed them. One more edit (the
    identity copy, or one array's codec list) does not make it legacy either."""
    run = store / "runs" / A
    _remove_manifest(run)
    swap(run / "jump" / "c" / "1", run / "jump" / "c" / "2")
    if also == "resume_state identity copy":
        doc = json.loads((run / STATE / "zarr.json").read_text())
        doc["attributes"] = {}
        (run / STATE / "zarr.json").write_text(json.dumps(doc))
    elif also == "one codec list":
        doc = json.loads((run / "jump" / "zarr.json").read_text())
        doc["codecs"] = [c for c in doc["codecs"] if c["name"] != "crc32c"]
        (run / "jump" / "zarr.json").write_text(json.dumps(doc))
    with pytest.raises(IntegrityError, match=f"run {A}, manifest: missing, although the run was "
                                             "written with checksums"):
        load_run(store, A)
    rc, out = verify(store)
    assert rc == 1 and f"DAMAGED {A}" in out and "written before checksums" not in out
    rc, out, err = repair(store)
    assert rc == 0 and "re-created" in out and "no manifest: sealed" not in out, (out, err)
    assert_same_store(store, ref)


def _manifest(run: Path) -> dict:
    return json.loads((run / "zarr.json").read_text())["attributes"][MANIFEST]


def _set_manifest(run: Path, m: dict) -> None:
    edit_attrs(run, lambda a: a.__setitem__(MANIFEST, m))


@pytest.mark.parametrize("fault", ["chunk copied", "chunk copied with its manifest entry",
                                   "chunks swapped with their manifest entries",
                                   "resume slots swapped with their manifest entries"])
def test_moved_or_copied_chunks_fail_their_binding(store, ref, fault):
    """Each checksum is bound to its run, field and chunk: a chunk moved within a field or
    copied from another run fails even when its manifest entry is moved with it."""
    ra, rb = store / "runs" / A, store / "runs" / B
    if fault == "chunk copied":
        shutil.copy(rb / "jump" / "c" / "1", ra / "jump" / "c" / "1")
        words = ["field jump, chunk c/1", "content differs"]
    elif fault == "chunk copied with its manifest entry":
        shutil.copy(rb / "jump" / "c" / "1", ra / "jump" / "c" / "1")
        m = _manifest(ra)
        m["chunks"]["jump"][1] = _manifest(rb)["chunks"]["jump"][1]
        _set_manifest(ra, m)
        words = ["field jump, chunk c/1", "content differs"]
    elif fault == "chunks swapped with their manifest entries":
        swap(ra / "xg" / "c" / "1", ra / "xg" / "c" / "2")
        m = _manifest(ra)
        m["chunks"]["xg"][1], m["chunks"]["xg"][2] = m["chunks"]["xg"][2], m["chunks"]["xg"][1]
        _set_manifest(ra, m)
        words = ["field xg, chunk c/1", "field xg, chunk c/2"]
    else:
        swap(ra / STATE / "c" / "0" / "0", ra / STATE / "c" / "1" / "0")
        m = _manifest(ra)      # the checksums follow their slots (each slot keeps its done)
        m["state"][0]["crc"], m["state"][1]["crc"] = m["state"][1]["crc"], m["state"][0]["crc"]
        _set_manifest(ra, m)
        words = ["field resume_state", "content differs"]
    rc, out = verify(store)
    assert rc == 1 and f"DAMAGED {A}" in out and "1 damaged" in out, out
    for w in words:
        assert w in out, out
    if not fault.startswith("resume"):
        with pytest.raises(IntegrityError, match=words[0]):
            load_run(store, A)
    rc, out, err = repair(store)
    assert rc == 0, (out, err)
    assert_same_store(store, ref)


def downgrade_to_manifest_v1(path: Path) -> None:
    """Rewrite a store as slider-chain wrote it before checksums were bound (store format 2,
    manifests of format 1: unseeded checksums, no ``binding``)."""
    for run in sorted((path / "runs").iterdir()):
        if not run.is_dir():
            continue
        g = zarr.open_group(str(run), mode="r")
        m = copy.deepcopy(g.attrs[MANIFEST])
        C, rows = m["chunk_rows"], m["rows"]
        for name, lst in m["chunks"].items():
            for k in range(len(lst)):
                vals = np.asarray(g[name][k * C:min((k + 1) * C, rows)])
                if vals.ndim == 1:
                    lst[k] = crc32c(vals)
                else:
                    cols = m["springs_cols"]
                    lst[k] = [crc32c(vals[:, j:j + cols]) for j in range(0, vals.shape[1], cols)]
        for s, e in enumerate(m["state"]):
            if e:
                e["crc"] = crc32c(np.asarray(g[STATE][s]))
        m["version"] = 1
        del m["binding"]
        _set_manifest(run, m)
    doc = json.loads((path / "zarr.json").read_text())
    doc["attributes"]["slider_chain_store"]["version"] = 2
    (path / "zarr.json").write_text(json.dumps(doc))


def test_stores_with_format1_manifests_verify_load_resume_and_are_upgraded(store, ref):
    """Stores written before checksums were bound still verify, load and resume (their writer
    keeps their format); the next writer upgrades a sound run to bound checksums."""
    downgrade_to_manifest_v1(store)
    v1 = {rid: _manifest(store / "runs" / rid) for rid in (A, B)}
    rc, out = verify(store)
    assert rc == 0 and "2 run(s) with manifests of format 1" in out and "no damage found" in out
    for rid in (A, B):
        assert np.array_equal(load_run(store, rid).data, load_run(ref, rid).data)
    # damage in the last chunk of B: the resume rewinds it (format 1 kept) and recomputes it
    p = store / "runs" / B / "heat" / "c" / "3"
    p.write_bytes(p.read_bytes()[:-3])
    with pytest.warns(StoreWarning, match="resume state after 180 half-cycles"):
        rep = run_sweep(small_sweep(), store, workers=1, progress=False)
    assert rep.completed == [B] and rep.half_cycles == 50
    assert _manifest(store / "runs" / A)["version"] == 2      # sound: upgraded by prepare
    assert _manifest(store / "runs" / B) == v1[B]             # recomputed in format 1
    rc, out, err = repair(store)
    assert rc == 0 and f"{B}: manifest of format 1: checksums bound" in out, (out, err)
    for rid in (A, B):
        assert _manifest(store / "runs" / rid) == _manifest(ref / "runs" / rid)
    assert_same_store(store, ref)
    # one edit of the manifest's version does not downgrade it silently: it fails
    edit_attrs(store / "runs" / A, lambda a: a[MANIFEST].__setitem__("version", 1))
    rc, out = verify(store)
    assert rc == 1 and f"DAMAGED {A}" in out and "content differs" in out


def test_run_marked_complete_must_have_all_its_rows(store, ref):
    """A commit record edited back (done 180, its manifest consistent) while the run still says
    complete: --verify reports it, --repair completes it."""
    with SweepStore(store, mode="a") as st:
        from slider_env.sweep.store import _Run
        r = _Run(st, A).check("full")
        st._rewind(r, 180, [s for s, d in r.resume_points.items() if d == 180][0])
    edit_attrs(store / "runs" / A, lambda a: a.__setitem__("complete", True))
    rc, out = verify(store)
    assert rc == 1 and "marked complete, but only 180 of its 230 half-cycles are committed" in out
    rc, out, err = repair(store)
    assert rc == 0 and "recomputed 1 run(s)" in out, (out, err)
    assert_same_store(store, ref)


def test_run_without_its_commit_record_is_not_taken_for_a_new_one(store, ref):
    """A run whose done/state_slot were removed although it holds data is damage (it was read as
    a run killed while being created: skipped by --verify and overwritten)."""
    edit_attrs(store / "runs" / A, lambda a: (a.pop("done"), a.pop("state_slot")))
    rc, out = verify(store)
    assert rc == 1 and f"DAMAGED {A}" in out and "commit record (done, state_slot) missing" in out
    rc, out, err = repair(store)
    assert rc == 0 and "recomputed 1 run(s)" in out, (out, err)
    assert_same_store(store, ref)


# ---------------------------------------------------------------------------- crash safety
class Killed(Exception):
    """Raised by every filesystem change after the process 'died' (``killed_after``)."""


@contextlib.contextmanager
def killed_after(root: Path, n: int | None):
    """Count the filesystem changes below ``root`` (rename, replace, unlink, rmdir, mkdir of a
    new directory, link; a whole ``shutil.rmtree`` is one change); from the ``n``-th on
    (0-based) each raises
    ``Killed`` instead, as if the process had been killed just before it. A killed ``rmtree``
    first deletes every other file of the tree (a kill half-way through). Yields the list of
    changes done; its ``fired`` says whether the kill happened. ``n=None``: count only."""
    root = os.path.abspath(root)

    class Done(list):
        fired = False

    done = Done()
    lock = threading.Lock()
    real = {name: getattr(os, name) for name in ("rename", "replace", "unlink", "rmdir", "mkdir", "link")}
    real_rmtree = shutil.rmtree
    depth = threading.local()

    def inside(args) -> bool:
        return any(isinstance(a, (str, os.PathLike))
                   and os.path.abspath(os.fspath(a)).startswith(root) for a in args[:2])

    def step(what) -> None:
        with lock:
            if n is not None and len(done) >= n:
                done.fired = True
                raise Killed(what)
            done.append(what)

    def wrap(name):
        f = real[name]

        def g(*args, **kw):
            if not getattr(depth, "n", 0) and "dir_fd" not in kw and inside(args) \
                    and not (name == "mkdir" and os.path.isdir(args[0])):   # no-op: no step
                step((name, os.fspath(args[0])))
            return f(*args, **kw)
        return g

    def rmtree(path, *args, **kw):
        if inside((path,)):
            with lock:
                dead = n is not None and len(done) >= n
            if dead:
                done.fired = True
                files = sorted(str(p) for p in Path(path).rglob("*") if p.is_file())
                for f in files[::2]:
                    real["unlink"](f)
                raise Killed(("rmtree", os.fspath(path)))
            step(("rmtree", os.fspath(path)))
        depth.n = getattr(depth, "n", 0) + 1
        try:
            return real_rmtree(path, *args, **kw)
        finally:
            depth.n -= 1

    saved = dict(real, rmtree=real_rmtree)
    try:
        for name in real:
            setattr(os, name, wrap(name))
        shutil.rmtree = rmtree
        yield done
    finally:
        for name in real:
            setattr(os, name, saved[name])
        shutil.rmtree = saved["rmtree"]


def damage_for_repair(path: Path) -> None:
    """The reviewer's case, plus relocation work: a chunk deleted in each complete run, the two
    run directories swapped, and a duplicate of one of them."""
    runs = path / "runs"
    (runs / A / "jump" / "c" / "1").unlink()
    (runs / B / "xg" / "c" / "0").unlink()
    shutil.copytree(runs / A, runs / f"{A}.bak")
    swap(runs / A, runs / B)


def killed_repair(path: Path, n: int) -> bool:
    """Run ``sweep --repair`` in this process, 'killed' at its ``n``-th filesystem change; True
    if the kill happened (False: the repair finished first). Once the kill happened, whatever
    the code does is moot (a killed process does nothing more): an exception it raises then,
    however wrapped, is the kill's; one raised before is a failure."""
    with killed_after(path, n) as done:
        try:
            repair(path)
        except Exception:
            if not done.fired:
                raise
    return done.fired


def assert_nothing_silently_wrong(path: Path) -> None:
    """After a kill: ``sweep --verify`` finds no damage only if every run is in place and
    complete (no run silently left incomplete), and both runs' rows are still in runs/ (under
    their name or, mid-relocation, another one)."""
    rc, out = verify(path)
    with SweepStore(path) as st:
        checks = st.verify(level="structure")        # completion of every directory
    if rc == 0:
        assert "no damage found" in out
        assert sorted(c.run_id for c in checks) == sorted([A, B])
        assert all(c.ok and c.info.complete for c in checks), checks
    else:
        assert rc == 1 and "damaged" in out and "no damage found" not in out, out
    recorded = set()
    for d in (path / "runs").iterdir():
        doc = json.loads((d / "zarr.json").read_text()) if (d / "zarr.json").is_file() else {}
        recorded.add(doc.get("attributes", {}).get("run_id"))
    assert {A, B} <= recorded


def count_repair_steps(ref, tmp_path) -> int:
    path = (tmp_path / "count.zarr").absolute()
    shutil.copytree(ref, path)
    damage_for_repair(path)
    with killed_after(path, None) as done:
        rc, out, err = repair(path)
    assert rc == 0, (out, err)
    assert_same_store(path, ref)
    return len(done)


def _kill_then_repair(ref, tmp_path, kills: list[int], tag: str) -> None:
    path = (tmp_path / f"k{tag}.zarr").absolute()
    shutil.copytree(ref, path)
    damage_for_repair(path)
    for n in kills:
        killed_repair(path, n)
        assert_nothing_silently_wrong(path)
    rc, out, err = repair(path)
    assert rc == 0 and "no damage left" in out, (kills, out, err)
    assert_same_store(path, ref)
    assert sorted(os.listdir(path / QUARANTINE)) == [f"{A}.bak"]     # the copy, not a run
    shutil.rmtree(path)


def test_repair_killed_at_any_step_then_rerun_is_complete_and_bit_identical(ref, tmp_path):
    """Finding 2: a repair killed after discarding rows left complete runs at 25 % and 0 %
    that --verify and a second --repair called sound. Here the repair is 'killed' at its n-th
    filesystem change, for a seeded sample of n, and sometimes again in the next repair; every
    state in between is reported, and the final repair leaves the undamaged store."""
    total = count_repair_steps(ref, tmp_path)
    assert total > 100                     # relocation, re-creation and recomputation
    rng = np.random.default_rng(20240611)
    firsts = [0, 2, 5] + sorted(int(x) for x in rng.integers(8, total, size=3))   # relocation, then later
    for i, n in enumerate(firsts):
        kills = [n] + ([int(rng.integers(0, total))] if i % 3 == 2 else [])
        _kill_then_repair(ref, tmp_path, kills, str(i))


@pytest.mark.slow
def test_repair_killed_at_every_step(ref, tmp_path):
    total = count_repair_steps(ref, tmp_path)
    for n in range(total):
        _kill_then_repair(ref, tmp_path, [n], str(n))


def _progress(path: Path) -> tuple:
    """A snapshot of what a repair changes: run directories and their commit records."""
    out = []
    for d in sorted((path / "runs").iterdir()):
        if d.is_dir():
            try:
                a = json.loads((d / "zarr.json").read_text())["attributes"]
            except (OSError, ValueError, KeyError):
                a = {}
            out.append((d.name, a.get("done"), json.dumps(a.get(PENDING))))
    return tuple(out)


def _sigkill_repairs(ref, tmp_path, n_kills: int, seed: int, workers: str) -> int:
    path = (tmp_path / "sk.zarr").absolute()
    shutil.copytree(ref, path)
    damage_for_repair(path)
    rng = np.random.default_rng(seed)
    cmd = [sys.executable, "-m", "slider_env.cli", "sweep", "--repair", str(path),
           "--workers", workers, "--quiet"]
    mid = 0
    for _ in range(n_kills):
        before = _progress(path)
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        t0 = time.monotonic()
        while _progress(path) == before and proc.poll() is None:   # wait for its first change
            if time.monotonic() - t0 > 120:
                proc.kill()
                pytest.fail("the repair did not start")
            time.sleep(0.002)
        time.sleep(float(rng.uniform(0.0, 0.3)))
        proc.send_signal(signal.SIGKILL)        # (nothing if it has ended and was reaped)
        proc.wait()
        proc.stderr.close()
        if proc.returncode == -signal.SIGKILL:
            mid += 1
        assert_nothing_silently_wrong(path)
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "no damage left" in done.stdout, done.stdout + done.stderr
    assert_same_store(path, ref)
    return mid


def test_sigkill_during_repair_then_rerun_is_bit_identical(ref, tmp_path):
    """Finding 2 with real kills: `sweep --repair` SIGKILLed at seeded random moments after it
    started changing the store, repeatedly; the next --repair completes every run."""
    assert _sigkill_repairs(ref, tmp_path, n_kills=2, seed=7, workers="1") >= 1


@pytest.mark.slow
def test_many_sigkills_during_repair(ref, tmp_path):
    assert _sigkill_repairs(ref, tmp_path, n_kills=12, seed=11, workers="2") >= 6


# ---------------------------------------------------------------------------- arguments
@pytest.mark.parametrize("value", [1.5, True, False, -5, 0, "3", np.float64(2.0), [3]])
def test_load_run_refuses_a_bad_half_cycles(ref, value):
    """Finding 4: half_cycles=1.5 or True returned one row, -5 a raw numpy error."""
    with pytest.raises(ValueError) as e:
        load_run(ref, A, half_cycles=value)
    msg = str(e.value)
    assert msg == f"half_cycles must be None or an integer >= 1, got {value!r}", msg


def test_load_run_takes_numpy_integers(ref):
    assert len(load_run(ref, A, half_cycles=np.int64(70))) == 70
    assert len(load_run(ref, A, half_cycles=10**6)) == 200      # at most the stored rows


SWEEP = ["--two-amp", "0.021", "--n-sliders", "8", "--l0", "100", "--half-cycles", "20",
         "--warmup", "0", "--chunk", "10", "--workers", "1", "--quiet"]


def one_line_error(rc, out, err, *words):
    lines = [x for x in err.splitlines() if x.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, (rc, out, err)
    assert lines[0].startswith("slider-chain sweep: error: "), lines
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_address_without_the_ray_engine_leaves_no_directory(tmp_path):
    path = tmp_path / "new" / "deeper" / "s.zarr"
    one_line_error(*cli(["sweep", "--store", path, "--address", "x", *SWEEP]),
                   "--address 'x' is only used with --engine ray")
    assert not (tmp_path / "new").exists()


def test_bad_ray_address_leaves_no_directory(tmp_path):
    """Finding 5: `sweep --engine ray --address x` failed but left the store directory."""
    pytest.importorskip("ray")
    path = tmp_path / "new" / "s.zarr"
    one_line_error(*cli(["sweep", "--store", path, "--engine", "ray", "--address", "x", *SWEEP]),
                   "--address 'x': cannot join a Ray cluster", "Invalid address format")
    assert not (tmp_path / "new").exists()


def test_a_sweep_failing_before_any_commit_removes_the_store_it_created(tmp_path, monkeypatch):
    import slider_env.sweep.engines as engines

    def fail(todo, driver):
        raise ValueError("the engine failed")

    monkeypatch.setattr(engines, "_run_inprocess", fail)
    path = tmp_path / "new" / "s.zarr"
    one_line_error(*cli(["sweep", "--store", path, *SWEEP]), "the engine failed")
    assert not (tmp_path / "new").exists()
    empty = tmp_path / "empty"          # a directory that existed (empty) stays, empty
    empty.mkdir()
    one_line_error(*cli(["sweep", "--store", empty, *SWEEP]), "the engine failed")
    assert empty.is_dir() and not any(empty.iterdir())


def test_a_sweep_failing_after_a_commit_keeps_its_store(tmp_path, monkeypatch):
    import slider_env.sweep.engines as engines
    from slider_env.sweep import iter_segments

    def one_segment_then_fail(todo, driver):
        w = todo[0]
        driver.segment(next(iter_segments(w.spec, w.done, w.resume_state())))
        raise ValueError("the engine failed")

    monkeypatch.setattr(engines, "_run_inprocess", one_segment_then_fail)
    path = tmp_path / "s.zarr"
    one_line_error(*cli(["sweep", "--store", path, *SWEEP]), "the engine failed")
    (info,) = list_runs(path)
    assert info.done == 10 and not info.complete
