"""Repository growth per regenerated table: the bytes a re-saved evaluation adds to git's history.

    python benchmarks/bench_table_growth.py [--task random_unjam_v1]

In a temporary clone of the repository's HEAD: the task's committed result is read, its rows
are saved again as ``evaluate`` saves them (``publish.save_rows`` into the package's reference
folder, ``write_result`` for ``agents/results/<task>_eval.json``, with a new wall-clock time as
a real re-run records), and committed; the packed size of the clone (``git gc --aggressive``,
``git count-objects``) is measured before and after. Also: the same with one row's outcomes
changed (a new row), and the size the earlier single-file format re-added per table (its
``.json.gz``, gzip'd JSON with every episode, changed whenever any number did).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def git(cwd, *args) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout


def packed(cwd) -> int:
    git(cwd, "gc", "-q", "--aggressive", "--prune=now")
    out = git(cwd, "count-objects", "-v")
    kv = dict(line.split(": ") for line in out.strip().splitlines())
    return 1024 * (int(kv["size-pack"]) + int(kv["size"]))


def resave(clone: Path, task: str, change_row: bool) -> None:
    code = f"""
import sys, json
sys.path.insert(0, {str(clone)!r})
import numpy as np
from pathlib import Path
from slider_chain_agents import publish as P
res = P.load_result(Path({str(clone)!r}) / "agents/results/{task}_eval.json")
res["wall_s"] = res.get("wall_s", 0.0) + 1.234
if {change_row}:
    r = res["rows"][-1]
    r["outcomes"]["eval"]["heat"] = r["outcomes"]["eval"]["heat"] * (1 + 1e-9)
folder = (Path({str(clone)!r}) / "agents/results" / res["rows_dir"]).resolve()
entries = P.save_rows(folder, res["task"], res["rows"], res["sets"], res["replicas"])
saved = {{**{{k: v for k, v in res.items() if k != "rows"}},
         "rows": [{{**{{k: v for k, v in r.items() if k not in ("outcomes", "episodes")}}, "file": e["file"],
                   "sha256": e["sha256"]}} for r, e in zip(res["rows"], entries)]}}
P.write_result(Path({str(clone)!r}) / "agents/results/{task}_eval.json", saved)
"""
    subprocess.run([sys.executable, "-c", code], check=True, cwd=clone)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="random_unjam_v1")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "clone"
        git(tmp, "clone", "-q", "--no-local", str(ROOT), str(clone))
        git(clone, "config", "user.email", "bench@localhost")
        git(clone, "config", "user.name", "bench")
        base = packed(clone)
        resave(clone, a.task, False)
        git(clone, "add", "-A")
        git(clone, "commit", "-q", "-m", "re-saved", "--allow-empty")
        same = packed(clone) - base
        files = git(clone, "show", "--stat", "--format=", "HEAD").strip().splitlines()
        base2 = packed(clone)
        resave(clone, a.task, True)
        git(clone, "add", "-A")
        git(clone, "commit", "-q", "-m", "one row changed")
        one = packed(clone) - base2
        old = git(clone, "log", "--format=%H", "-1", "--", f"agents/results/{a.task}_eval.json.gz").strip()
        old_size = None
        if old:
            blob = git(clone, "rev-parse", f"{old}^:agents/results/{a.task}_eval.json.gz").strip()
            old_size = int(git(clone, "cat-file", "-s", blob))
    out = {"task": a.task, "resaved_same_numbers_bytes": same, "resaved_files": files,
           "one_row_changed_bytes": one, "single_file_format_bytes_per_resave": old_size}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
