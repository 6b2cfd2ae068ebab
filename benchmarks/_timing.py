"""Shared timing helper for the benchmark scripts: medians of repeated runs, never a test."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def median_us(fn: Callable[[], object], inner: int, repeats: int = 7) -> tuple[float, float, float]:
    """Median, min and max over ``repeats`` of the mean time per call (µs) of ``inner`` calls."""
    fn()  # warm-up (JIT compile, caches)
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        per_call.append((time.perf_counter() - t0) / inner * 1e6)
    arr = np.array(per_call)
    return float(np.median(arr)), float(arr.min()), float(arr.max())


def median_wall_s(cmd: list[str], runs: int = 5) -> tuple[float, float, float]:
    """Median, min and max wall time (s) of running ``cmd`` ``runs`` times after one warm-up run."""
    import subprocess
    import time as _time

    subprocess.run(cmd, check=True, capture_output=True)  # warm the JIT cache
    times = []
    for _ in range(runs):
        t0 = _time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(_time.perf_counter() - t0)
    return float(np.median(times)), min(times), max(times)
