"""What every benchmark script shares: the refusal to time numba's pure-Python fallback."""

from __future__ import annotations

import numba


def assert_jit_active(*kernels) -> None:
    """Exit unless numba's JIT is on and every kernel (default: the half-cycle kernels) is a
    compiled dispatcher with at least one signature (benchmarks never time the fallback)."""
    if not kernels:
        from slider_env.physics.driving import run_batch, run_half_cycles

        kernels = (run_half_cycles, run_batch)
    if numba.config.DISABLE_JIT:
        raise SystemExit("numba JIT is disabled (NUMBA_DISABLE_JIT): refusing to benchmark the "
                         "pure-Python fallback")
    for f in kernels:
        if not isinstance(f, numba.core.registry.CPUDispatcher) or not f.signatures:
            raise SystemExit(f"{getattr(f, '__name__', f)} is not a compiled numba dispatcher")
