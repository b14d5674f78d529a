"""The converter of an earlier version's directories of your own (``--trust-pickle``): statistics to JSON,
checked bit for bit, and the digests added to the run.json."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .. import task_spec
from .files import (
    MANIFEST,
    MAX_JSON_BYTES,
    NORM_FILE,
    PICKLE_FILE,
    TRUST,
    parse_json,
    read_bytes,
)
from .manifest import check_manifest, read_manifest, read_named, write_manifest
from .normalization import (
    load_vecnormalize,
    same_statistics,
    save_vecnormalize,
    vecnormalize_state,
)


# ---------------------------------------------------------------------------------- the converter
def _indent_of(text: str) -> int:
    lines = text.splitlines()
    return len(lines[1]) - len(lines[1].lstrip(" ")) if len(lines) > 1 and lines[1].startswith(" ") else 2


def convert_dir(directory, trust_pickle: bool = False, log=print) -> dict:
    """Rewrite a model directory of an earlier version in the current format: its
    ``vecnormalize.pkl`` (read only with ``trust_pickle``: module docstring) as
    ``vecnormalize.json``, checked to give back the same statistics bit for bit, the pickle
    removed, and the digests of model.zip and the statistics added to its run.json (every other
    key kept). A directory already converted is checked and left alone. Returns its manifest."""
    from stable_baselines3.common.vec_env import VecNormalize  # noqa: F401 - the pickle's class

    from slider_env.sb3 import SB3VecEnv

    d = Path(directory)
    model, man, pkl, js = d / "model.zip", d / MANIFEST, d / PICKLE_FILE, d / NORM_FILE
    if not model.is_file() or not man.is_file():
        raise ValueError(f"{d}: not a model directory (model.zip and run.json)")
    text = read_bytes(man, MAX_JSON_BYTES, "manifest").decode("utf-8", errors="replace")
    run = check_manifest(parse_json(text.encode(), str(man)), str(man), need_files=False)
    if "files" in run and not pkl.exists():
        read_manifest(model)
        for role in run["files"]:
            read_named(d, run, role, str(man))
        log(f"{d}: already converted")
        return run
    files = {"model": model}
    if pkl.exists():
        if not trust_pickle:
            raise ValueError(f"{pkl}: a pickle file, refused: {TRUST}")
        args = run["args"]
        kw = {k: v for k, v in run["env_kwargs"].items() if k != "bank_file"}
        venv = SB3VecEnv.from_id(task_spec(args["task"]).env_id, 1, **kw)
        if args.get("probe") is not None or args.get("pair_view"):
            from ..probe_first import ProbeFirstVecEnv

            venv = ProbeFirstVecEnv(venv, args.get("probe"), venv.venv.two_amp_max, bool(args.get("log_start")))
        old = load_vecnormalize(pkl, venv, trust_pickle=True)
        state = vecnormalize_state(old)
        tmp = js.with_name(js.name + ".new")
        save_vecnormalize(old, tmp)
        new = load_vecnormalize(tmp, venv, training=old.training)
        if not same_statistics(old, new) or vecnormalize_state(new) != state:
            tmp.unlink()
            raise ValueError(f"{pkl}: the converted statistics differ from the pickled ones; nothing changed")
        os.replace(tmp, js)
        files["vecnormalize"] = js
        venv.close()
    elif js.exists():
        files["vecnormalize"] = js
    content = {k: v for k, v in run.items() if k != "files"}
    write_manifest(man, content, files, indent=_indent_of(text))
    pkl.unlink(missing_ok=True)
    log(f"{d}: converted ({', '.join(Path(f).name for f in files.values())} named in run.json)")
    return read_manifest(model)[0]


def main(argv=None) -> int:
    """``python -m slider_chain_agents.model_dir [--trust-pickle] DIR ...``: ``convert_dir`` on each."""
    p = argparse.ArgumentParser(prog="python -m slider_chain_agents.model_dir",
                                description="Convert model directories of an earlier version (vecnormalize.pkl, "
                                            "run.json without digests) to the current format.")
    p.add_argument("dirs", nargs="+", metavar="DIR")
    p.add_argument("--trust-pickle", action="store_true",
                   help="read the directories' vecnormalize.pkl: a pickle runs any code it names when it is read, "
                        "so give this only for directories you made yourself")
    a = p.parse_args(argv)
    try:
        for x in a.dirs:
            convert_dir(x, a.trust_pickle)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0
