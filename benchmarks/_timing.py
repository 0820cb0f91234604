"""The benchmarks' shared timing contract: warm up, time each call, report median and spread."""

from __future__ import annotations

import argparse
import contextlib
import time
from collections.abc import Callable, Iterator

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


def repeat_argument(doc: str | None, default: int) -> int:
    """The benchmark's one optional argument, the number of timed runs (``--help`` explains it).

    A value that is not a positive integer is refused by argparse with a one-line error.
    """

    def positive(text: str) -> int:
        value = int(text)
        if value < 1:
            raise ValueError(text)
        return value

    parser = argparse.ArgumentParser(description=(doc or "").strip().splitlines()[0])
    parser.add_argument(
        "repeat", nargs="?", type=positive, default=default, help=f"timed runs (default {default})"
    )
    return int(parser.parse_args().repeat)


@contextlib.contextmanager
def numpy_kernels() -> Iterator[None]:
    """Run SPG's numpy reference paths: the native library hidden from every kernel binding
    (:func:`spg.native.library`, and the search's binding, which keeps its kernel once bound),
    restored afterwards."""
    import spg.native
    from spg.imaging import _runs_native

    library, bound = spg.native.library, _runs_native._bound
    spg.native.library = lambda: None  # type: ignore[assignment]
    _runs_native._bound = lambda: None  # type: ignore[assignment]
    try:
        yield
    finally:
        spg.native.library = library  # type: ignore[assignment]
        _runs_native._bound = bound  # type: ignore[assignment]
