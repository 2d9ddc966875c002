"""Timers the benchmarks share (run from this folder's scripts: `python benchmarks/bench_x.py`)."""

from __future__ import annotations

import time
from collections.abc import Callable


def wall_s(fn: Callable[[], object]) -> float:
    """Seconds `fn()` took on the wall clock."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def kernel_s(fn: Callable[[], object]) -> float:
    """Seconds the CUDA kernels launched by `fn` ran (CUDA events; no host work, copies or allocations)."""
    import warp as wp

    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    fn()
    return sum(r.elapsed for r in wp.timing_end()) / 1000.0
