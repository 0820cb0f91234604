"""The benchmarks' shared timing contract: warm up, time each call, report median and spread."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def timeit(fn: Callable[[], object], repeat: int, warmup: int | None = None) -> dict[str, float]:
    """Time ``repeat`` calls of ``fn`` after a warm-up; figures in microseconds.

    Returns the median, the interquartile range, the 5th and 95th percentiles and the run count.
    """
    for _ in range(max(5, repeat // 20) if warmup is None else warmup):
        fn()
    samples = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter_ns()
        fn()
        samples[i] = (time.perf_counter_ns() - t0) / 1e3
    q05, q25, q50, q75, q95 = np.percentile(samples, [5, 25, 50, 75, 95])
    return {
        "median_us": float(q50),
        "iqr_us": float(q75 - q25),
        "p05_us": float(q05),
        "p95_us": float(q95),
        "runs": repeat,
    }
