"""The one timing rule of the benchmarks: warm up, then the median of N runs, in ms."""

from __future__ import annotations

import statistics
import time
from typing import Callable


def median_ms(fn: Callable[[], object], runs: int, warmups: int = 1,
              clock: Callable[[], float] = time.perf_counter) -> float:
    """Wall time by default; clock=time.process_time gives the CPU the process used (all threads),
    which a machine loaded by other work inflates far less."""
    for _ in range(warmups):
        fn()  # first runs allocate (arenas, caches) and would skew a small sample
    times = []
    for _ in range(runs):
        t = clock()
        fn()
        times.append((clock() - t) * 1e3)
    return statistics.median(times)
