"""Candidate pairs of boxes by column range, without a K × K matrix or a Python loop."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from spg.imaging import _runs_native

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


def touching_pairs(boxes: IntArray) -> tuple[IntArray, IntArray]:
    """Pairs of blocks ``(left, top, width, height)`` that overlap or touch, ``i ≠ j``.

    Every such pair appears at least once, as ``(i, j)`` with ``left[i] ≤ left[j]`` (both ways
    round where the left columns are equal); the pairs that overlap, or where one block holds
    the other, are among them.  For blocks in scan order (the labelling's) the native sweep
    down their tops finds them (:func:`spg.imaging._runs_native.touching_table`) where the
    library is loaded; this numpy search by columns is its reference and fallback.
    """
    native = _runs_native.touching_table(boxes)
    return touching_pairs_numpy(boxes) if native is None else native


def touching_pairs_numpy(boxes: IntArray) -> tuple[IntArray, IntArray]:
    """:func:`touching_pairs` by columns in numpy (the reference; any order of blocks)."""
    k = boxes.shape[0]
    x0, y0, h = boxes[:, 0], boxes[:, 1], boxes[:, 3]
    i, j = pairs_by_column(x0, np.arange(k), x0, x0 + boxes[:, 2])
    near = (j != i) & (y0[j] <= y0[i] + h[i]) & (y0[j] + h[j] >= y0[i])
    return i[near], j[near]
