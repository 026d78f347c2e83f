"""The timer the benchmark scripts share: the median wall time of repeated calls."""

from __future__ import annotations

import statistics
import time


def median_ms(fn, repeats: int = 5) -> float:
    """Median wall time of fn() in milliseconds over ``repeats`` calls, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)
