"""Long runs of the fixed-amplitude protocol: ``simulate(params, two_amp, half_cycles, ...)``.

The run is executed in chunks of many half-cycles per compiled call (no Python work per
half-cycle); between chunks a progress bar advances (on a terminal) and an optional callback
receives each chunk (used by the resumable sweep store to write results as they come).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from .chain import Chain, ChainState, fixed_amplitude_targets, warm_up
from .params import ChainParams, validate_two_amp
from .physics import layout as L
from .records import HalfCycleRecords

#: Half-cycles per compiled call.
DEFAULT_CHUNK = 2000


@dataclass
class SimulationResult:
    records: HalfCycleRecords
    final_state: ChainState
    wall_s: float
    compile_s: float

    @property
    def half_cycles_per_s(self) -> float:
        return len(self.records) / self.wall_s if self.wall_s > 0 else float("inf")

    def summary(self) -> dict:
        d = self.records.summary()
        d["half_cycles_per_s"] = self.half_cycles_per_s
        d["compile_s"] = self.compile_s
        d["wall_s"] = self.wall_s
        return d


def _validate_count(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def next_target_sign(state: ChainState) -> float:
    """The fixed protocol alternates: after a dilation (theta > 0) comes a contraction."""
    return -1.0 if state.theta > 0 else 1.0


def simulate(params: ChainParams | None = None, two_amp: float = 0.0074, half_cycles: int = 2000,
             warmup: int = 0, seed=0, state: ChainState | None = None,
             record_springs: bool = True, progress: bool | None = None,
             chunk: int = DEFAULT_CHUNK, on_chunk=None) -> SimulationResult:
    """Cycle theta between -A and +A (2A = ``two_amp``) and record every half-cycle.

    Args:
        params: chain and solver (the paper's defaults, exact solver, if None).
        two_amp: peak-to-peak dilation 2A, 0 <= 2A < 2.
        half_cycles: number of recorded half-cycles (>= 0).
        warmup: half-cycles run first and not recorded (>= 0).
        seed: seed of the initial perturbation (ignored when ``state`` is given).
        state: start from this state instead (validated: shape, finite, at rest).
        record_springs: keep the spring lengths after each half-cycle.
        progress: show a progress bar (default: on a terminal, for runs of > 2 chunks).
        chunk: half-cycles per compiled call.
        on_chunk: called as on_chunk(first_index, rec, springs, chain) after each recorded chunk.
    """
    params = params if params is not None else ChainParams()
    two_amp = validate_two_amp(two_amp)
    half_cycles = _validate_count("half_cycles", half_cycles, 0)
    warmup = _validate_count("warmup", warmup, 0)
    chunk = _validate_count("chunk", chunk, 1)
    compile_s = warm_up(params)
    chain = Chain(params, state=state, seed=seed)
    start_state = chain.state
    total = warmup + half_cycles
    if progress is None:
        progress = sys.stderr.isatty() and total > 2 * chunk
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="half-cycle", desc=f"2A={two_amp:g}", leave=False)
    t0 = time.perf_counter()
    done = 0
    while done < warmup:
        n = min(chunk, warmup - done)
        chain.run(fixed_amplitude_targets(two_amp, n, next_target_sign(chain.state)), record_springs=False)
        done += n
        if bar:
            bar.update(n)
    nspr = params.n_sliders - 1 if record_springs else 1
    data = np.zeros((half_cycles, L.R_SIZE))
    springs = np.zeros((half_cycles if record_springs else 0, nspr))
    i = 0
    while i < half_cycles:
        n = min(chunk, half_cycles - i)
        rec = data[i:i + n]
        spr = springs[i:i + n] if record_springs else None
        chain.run(fixed_amplitude_targets(two_amp, n, next_target_sign(chain.state)),
                  record_springs=record_springs, rec=rec, springs=spr)
        if on_chunk is not None:
            on_chunk(i, rec, spr, chain)
        i += n
        if bar:
            bar.update(n)
    wall = time.perf_counter() - t0
    if bar:
        bar.close()
    meta = {"two_amp": two_amp, "seed": None if state is not None else seed, "warmup": warmup,
            "half_cycles": half_cycles, "start_theta": start_state.theta}
    records = HalfCycleRecords(data, springs, params, meta)
    return SimulationResult(records, chain.state, wall, compile_s)
