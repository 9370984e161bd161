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


def medians_ms(fns: dict[str, Callable[[], object]], runs: int, warmups: int = 1) -> dict[str, float]:
    """median_ms of each, their runs interleaved (a, b, c, a, b, c, ...): on a machine that others load
    in bursts, every variant then meets the same load, so their difference is the code's."""
    for fn in fns.values():
        for _ in range(warmups):
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(runs):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append((time.perf_counter() - t) * 1e3)
    return {k: statistics.median(v) for k, v in times.items()}
