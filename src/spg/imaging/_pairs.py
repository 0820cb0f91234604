"""Candidate pairs of boxes by column range, without a K × K matrix or a Python loop."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]


def pairs_by_column(
    x0: IntArray, queries: IntArray, lo: IntArray, hi: IntArray
) -> tuple[IntArray, IntArray]:
    """All pairs ``(i, j)`` with ``i`` in ``queries`` and ``lo[q] ≤ x0[j] ≤ hi[q]``.

    Parameters
    ----------
    x0 : (N,) int64
        Left columns of all boxes.
    queries : (Q,) int64
        Box indices to find partners for.
    lo, hi : (Q,) int64
        Inclusive column range per query.

    Returns
    -------
    i, j : (P,) int64
        Pair indices (``j`` may equal ``i``; the caller filters).
    """
    by_x = np.argsort(x0, kind="stable")
    xs = x0[by_x]
    start = np.searchsorted(xs, lo, side="left")
    stop = np.searchsorted(xs, hi, side="right")
    sizes = stop - start
    total = int(sizes.sum())
    if total == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    i = np.repeat(queries, sizes)
    offsets = np.arange(total) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    j = by_x[np.repeat(start, sizes) + offsets]
    return i.astype(np.int64), j.astype(np.int64)
