"""All benchmarks: the simulator table (solvers, compile time, N scaling), the env table and the
seconds to score a policy by the benchmark protocol.

    python benchmarks/run.py [--quick]        # what `make bench` runs

Each benchmark runs in its own subprocess (its own numba threads and caches), one after the
other, so neither loads the machine while the other measures; each refuses to run with numba's
JIT disabled. Ratios are only ever compared within one benchmark's own run.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    rc = 0
    for script in ("bench_simulator.py", "bench_env.py", "bench_score.py"):
        print(f"\n## {script}\n", flush=True)
        t = time.perf_counter()
        r = subprocess.run([sys.executable, str(HERE / script), *argv])
        print(f"\n({script}: {time.perf_counter() - t:.0f} s wall, exit {r.returncode})", flush=True)
        rc = rc or r.returncode
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
