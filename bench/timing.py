"""The one timing rule of the benchmarks: warm up, then the median of N runs, in ms."""

from __future__ import annotations

import statistics
import time
from typing import Callable


def median_ms(fn: Callable[[], object], runs: int, warmups: int = 1) -> float:
    for _ in range(warmups):
        fn()  # first runs allocate (arenas, caches) and would skew a small sample
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)
