"""Profiling counters of the exact solver that cost nothing when off.

A half-cycle record is ``R_SIZE`` floats (``layout``). When a caller passes records that are
``R_SIZE + P_SIZE`` wide (``profile_record_width()``), the kernels also accumulate, in the extra
columns, CPU time-stamp-counter ticks spent in each part of the solver and event counts per
cluster size m; with the normal width every profiling site is one comparison of the record's
length, so nothing else changes, and the trajectory is the same bit for bit either way (the
counters are written, never read, by the physics).

Columns (offsets from ``R_SIZE``):

    P_T_HALF      ticks of the whole half-cycle (``driving.half_cycle``)
    P_T_REARR     ticks inside ``exact.rearrange_exact`` (all its rearrangements)
    P_T_BUILD     cluster builds (modal projections, bounds)                    O(m^2)
    P_T_STOP      stop searches (safe-step / closed-form roots of d_n v_n)      O(iter m^2)
    P_T_START     start searches of resting neighbours (Newton-bisection)       O(iter m)
    P_T_SELECT    choice of the earliest event over the chain
    P_T_ADVANCE   advancing clusters to the event and applying the transition
    P_N_START_IT  iterations of the start searches
    P_N_START     start searches run
    P_N_SELECT    sliders and clusters visited by the event choice
    P_M + 4 m + 0 builds of clusters of size m (m = 1..P_MMAX-1; m >= P_MMAX in the last bin)
    P_M + 4 m + 1 ticks of those builds
    P_M + 4 m + 2 ticks of their stop searches
    P_M + 4 m + 3 root iterations of their stop searches

``ticks()`` is the x86 time-stamp counter (``llvm.readcyclecounter``: constant rate on CPUs with
``constant_tsc``; the profiler calibrates it against ``time.perf_counter``). Reading it costs
~20 ns, a few per cent of an event: the profiler reports the profiled and unprofiled rates.
"""

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from .layout import R_SIZE

P_T_HALF = 0
P_T_REARR = 1
P_T_BUILD = 2
P_T_STOP = 3
P_T_START = 4
P_T_SELECT = 5
P_T_ADVANCE = 6
P_N_START_IT = 7
P_N_START = 8
P_N_SELECT = 9
P_M = 10
P_MMAX = 65
P_SIZE = P_M + 4 * (P_MMAX + 1)
PROFILE_SECTIONS = ("half_cycle", "rearrange", "build", "stop_search", "start_search", "select",
                    "advance")


def profile_record_width() -> int:
    """Width of a record that switches the profiling counters on."""
    return R_SIZE + P_SIZE


@intrinsic
def _readcyclecounter(typingctx):
    sig = types.int64()

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
        return builder.call(fn, [])

    return sig, codegen


@njit(cache=True, inline="always")
def ticks():
    """The CPU's time-stamp counter (ticks at a constant rate)."""
    return _readcyclecounter()


@njit(cache=True, inline="always")
def profiling(out):
    """True when ``out`` is a profiling record (wider than R_SIZE)."""
    return out.size > R_SIZE


@njit(cache=True, inline="always")
def add_ticks(out, slot, t0):
    """out[R_SIZE + slot] += ticks() - t0; returns the new tick count."""
    t1 = _readcyclecounter()
    out[R_SIZE + slot] += t1 - t0
    return t1


@njit(cache=True, inline="always")
def m_bin(m):
    return m if m < P_MMAX else P_MMAX
