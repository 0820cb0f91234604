"""Paired timing for a shared machine: ours and the peers called in turn, ratios per round.

Calling each case once per round, in rotating order, lets a change of load hit every case alike;
the ratio of two cases is the median of their per-round ratios, so it holds even where the
absolute figures are disturbed.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def paired(
    cases: dict[str, Callable[[], object]], rounds: int, warmup: int = 20
) -> tuple[dict[str, dict[str, float]], dict[str, np.ndarray]]:
    """Time every case once per round; figures in microseconds.

    Returns the per-case median, interquartile range, 5th and 95th percentiles and run count, and
    the raw samples (for :func:`ratio`).
    """
    names = list(cases)
    for _ in range(warmup):
        for name in names:
            cases[name]()
    samples = {name: np.empty(rounds) for name in names}
    for i in range(rounds):
        order = names[i % len(names) :] + names[: i % len(names)]
        for name in order:
            fn = cases[name]
            t0 = time.perf_counter_ns()
            fn()
            samples[name][i] = (time.perf_counter_ns() - t0) / 1e3
    stats = {}
    for name, s in samples.items():
        q05, q25, q50, q75, q95 = np.percentile(s, [5, 25, 50, 75, 95])
        stats[name] = {
            "median_us": float(q50),
            "iqr_us": float(q75 - q25),
            "p05_us": float(q05),
            "p95_us": float(q95),
            "runs": rounds,
        }
    return stats, samples


def ratio(samples: dict[str, np.ndarray], ours: str, peer: str) -> float:
    """Median over the rounds of ``ours / peer`` (below 1: ours is faster)."""
    return float(np.median(samples[ours] / samples[peer]))
