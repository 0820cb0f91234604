"""8-connected component labelling by runs, with every target's centring sums in the same pass.

The labelling behind :data:`~spg.imaging.methods.SearchMethod.COMPONENTS`.  The foreground
pixels (``cv2.findNonZero``, in raster order) are cut into *runs* — maximal horizontal stretches
of one row — and a run is joined to every run of the row above whose columns reach within one
pixel of its own (8-connectivity); the connected groups of runs are the components.  Everything
after the pixel scan works on arrays of runs or pixels with no Python loop per target, so the cost
is that of the scan plus a few vector passes over the foreground; no label image is written (the
plain ``cv2.connectedComponents`` writes one of 4 bytes a pixel, and its ``WithStats`` variant is
pathologically slow in the OpenCV build we use).  ``cv2.findNonZero`` stays the front end:
sparse ones that skip the background (packed bits, 4-byte words, run ends by XOR, 8 × 8 block
maxima, ``np.flatnonzero``) cost 1.3× (the run ends alone, before the pixels between them are
rebuilt) to 27× as much from 512² to 4096² (``benchmarks/bench_search_front.py``).

Given the grey image as well, the same pass adds up, per component and over its own pixels, the
§4.3.1 centring sums ``Σw``, ``Σw·column``, ``Σw·row`` with ``w = max(g − t, 0)``
(``max(t − g, 0)`` for dark targets), the plain ``Σcolumn``, ``Σrow`` and the peak grey value.
They are sums of whole numbers, exact in float64, so a centre taken from them is bit for bit the
one :func:`spg.imaging.centroid.block_moments` computes over the component's extent whenever no
other component's pixels lie in that extent.

:func:`label_image` is the search's entry point from a grey image: the native one-pass kernel
(``src/spg/native/search.c`` through :mod:`spg.imaging._runs_native`: threshold, runs, union and
sums in one pass over the rows, no binary image or pixel list) where the library is loaded, else
:func:`~spg.imaging.threshold.binary_view`'s thresholding and :func:`label_components`, the
reference the tests compare it with.  Both give the same components and the same sums, bit for bit.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from spg.imaging import _runs_native
from spg.imaging._checks import GreyImage
from spg.imaging.methods import Polarity

__all__ = ["Components", "label_components", "label_image", "overlapping"]

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]

_ROW = 1 << 32  # the key step from a pixel to the one below it
_COLUMN = _ROW - 1  # the column bits of a key

#: OpenCV's labelling (with its statistics) takes over when there is more than one run per this
#: many image pixels: its cost grows with the image, ours with the runs.
_DENSE_RUNS = 32


@dataclass(frozen=True)
class Components:
    """The 8-connected components of a binary image, in scan order.

    Scan order is the order of each component's first pixel in the row-by-row scan (§4.3.1).

    Attributes
    ----------
    boxes : (K, 4) int64
        Bounding blocks ``(left, top, width, height)``, pixels.
    area : (K,) int64
        Pixels in each component.
    sum, sum_x, sum_y : (K,) float64 or None
        ``Σw``, ``Σw·column`` and ``Σw·row`` over each component's pixels (grey levels, grey
        levels × pixels); ``None`` when labelled without a grey image.
    plain_x, plain_y : (K,) float64 or None
        ``Σcolumn`` and ``Σrow`` over each component's pixels (the unweighted centre's sums).
    peak : (K,) int64 or None
        The most extreme grey value of each component (maximum; minimum for dark targets).
    """

    boxes: IntArray
    area: IntArray
    sum: FloatArray | None = None
    sum_x: FloatArray | None = None
    sum_y: FloatArray | None = None
    plain_x: FloatArray | None = None
    plain_y: FloatArray | None = None
    peak: IntArray | None = None


def _empty(with_sums: bool) -> Components:
    none_f = np.zeros(0) if with_sums else None
    none_i = np.zeros(0, dtype=np.int64) if with_sums else None
    return Components(
        np.zeros((0, 4), dtype=np.int64),
        np.zeros(0, dtype=np.int64),
        none_f,
        none_f,
        none_f,
        none_f,
        none_f,
        none_i,
    )


def _run_components(start_key: IntArray, end_key: IntArray) -> tuple[IntArray, IntArray]:
    """Component of every run, ``(R,)`` int64 numbered in scan order, and each one's first run.

    Runs are in raster order, with keys ``row · 2³² + column``.  Each run is linked to the runs
    of the row above that reach within one column of it, and the links make a forest in which
    every run points at one of lower index and a root at itself: each run first points at the
    first run it touches above, then pointer jumping takes every run straight to its root; a
    run touching several above (where two branches join) adds links, whose two roots are hooked
    under the smaller and the pointers jump again, until every link joins one root.  A
    component's root is its first run, so numbering the roots in order numbers the components
    in scan order.
    """
    n_runs = start_key.size
    # The first run of the row above ending at or after this run's first column − 1; it and the
    # runs after it touch this one while they start at or before its last column + 1.  The
    # range reaches no other row: there are no pixels at columns −1 or 2³² − 1.
    first = np.searchsorted(end_key, start_key - (_ROW + 1), side="left")
    reach = end_key - (_ROW - 1)
    parent = np.arange(n_runs)
    lower = np.flatnonzero(first < n_runs)
    upper = first[lower]
    touch = start_key[upper] <= reach[lower]
    lower, upper = lower[touch], upper[touch]
    parent[lower] = upper
    parent = _to_roots(parent)
    # Runs touching more than one above (where two branches join) give further links.
    extra_lower, extra_upper = [], []
    while lower.size:
        upper = upper + 1
        ok = upper < n_runs
        lower, upper = lower[ok], upper[ok]
        touch = start_key[upper] <= reach[lower]
        lower, upper = lower[touch], upper[touch]
        extra_lower.append(lower)
        extra_upper.append(upper)
    if extra_lower and sum(e.size for e in extra_lower):
        lower, upper = np.concatenate(extra_lower), np.concatenate(extra_upper)
        for _ in range(n_runs):  # each pass joins at least two roots
            ra, rb = parent[lower], parent[upper]
            apart = ra != rb
            if not np.any(apart):
                break
            ra, rb = ra[apart], rb[apart]
            low = np.minimum(ra, rb)
            np.minimum.at(parent, ra, low)
            np.minimum.at(parent, rb, low)
            parent = _to_roots(parent)
    root = parent == np.arange(n_runs)
    return (np.cumsum(root) - 1)[parent], np.flatnonzero(root)


def _to_roots(parent: IntArray) -> IntArray:
    """Pointer jumping on a forest whose every pointer goes to a lower index, until at roots."""
    while True:
        up = parent[parent]
        if np.array_equal(up, parent):
            return parent
        parent = up


def _pixel_keys(points: NDArray[np.int32]) -> IntArray:
    """``row · 2³² + column`` of every ``(column, row)`` point, ``(N,)`` int64."""
    if sys.byteorder == "little":  # the int32 pair (column, row) read as one int64 is the key
        return points.reshape(-1).view(np.int64)
    return (points[:, 1].astype(np.int64) << 32) | points[:, 0]


def label_image(
    grey: GreyImage, threshold: int, polarity: Polarity = Polarity.BRIGHT
) -> Components:
    """Label the 8-connected target components of a grey image, with their centring sums.

    Target pixels are ``g ≥ t`` (bright) or ``g ≤ t`` (dark), as
    :func:`~spg.imaging.threshold.binary_view` makes them; the result is
    :func:`label_components` of that binary with ``grey``, from the native kernel when the
    library is loaded (:func:`spg.native.status`), else from exactly that numpy path.

    Parameters
    ----------
    grey : (H, W) uint8
    threshold : int
        t, 0-255.
    polarity : Polarity

    Returns
    -------
    Components
        With the sums (``sum`` … ``peak`` not None).
    """
    table = _runs_native.label_table(grey, threshold, polarity is Polarity.DARK)
    if table is None:
        return label_components(_binary(grey, threshold, polarity), grey, threshold, polarity)
    sums = np.ascontiguousarray(table[:, 5:10].T, dtype=np.float64)
    return Components(
        boxes=table[:, 0:4].copy(),
        area=table[:, 4].copy(),
        sum=sums[0],
        sum_x=sums[1],
        sum_y=sums[2],
        plain_x=sums[3],
        plain_y=sums[4],
        peak=table[:, 10].copy(),
    )


def _binary(grey: GreyImage, threshold: int, polarity: Polarity) -> NDArray[np.uint8]:
    """:func:`spg.imaging.threshold.binary_view`'s mapping (which imports the search lazily,
    so it cannot be imported here): ``g ≥ t`` (bright) or ``g ≤ t`` (dark) → 255, else 0.
    """
    if not 0 <= threshold <= 255:
        raise ValueError(f"threshold must be 0-255, got {threshold}")
    if polarity is Polarity.BRIGHT:
        _, out = cv2.threshold(grey, threshold - 1, 255, cv2.THRESH_BINARY)
    else:
        _, out = cv2.threshold(grey, threshold, 255, cv2.THRESH_BINARY_INV)
    return np.asarray(out, dtype=np.uint8)


def label_components(
    binary: NDArray[np.uint8],
    grey: GreyImage | None = None,
    threshold: int = 0,
    polarity: Polarity = Polarity.BRIGHT,
) -> Components:
    """Label the 8-connected components of ``binary`` by runs; with ``grey``, their sums too.

    Parameters
    ----------
    binary : (H, W) uint8
        Non-zero = target pixel (C-contiguous).
    grey : (H, W) uint8, optional
        The grey image the binary was thresholded from; gives the centring sums.
    threshold : int
        t, 0-255 (with ``grey``): the weights are ``g − t`` (bright) or ``t − g`` (dark), and
        every target pixel must be at or beyond it, as :func:`spg.imaging.threshold.binary_view`
        makes them.
    polarity : Polarity

    Returns
    -------
    Components
    """
    found = cv2.findNonZero(binary)  # (N, 2) int32 (column, row) in raster order, or None
    if found is None:
        return _empty(grey is not None)
    points = np.ascontiguousarray(found.reshape(-1, 2), dtype=np.int32)
    key = _pixel_keys(points)
    n_px = key.size
    new_run = np.empty(n_px, dtype=bool)
    new_run[0] = True
    np.not_equal(np.diff(key), 1, out=new_run[1:])
    run_start = np.flatnonzero(new_run)
    if run_start.size * _DENSE_RUNS > binary.size:
        return _dense(binary, points, grey, threshold, polarity)
    run_end = np.empty_like(run_start)
    run_end[:-1] = run_start[1:] - 1
    run_end[-1] = n_px - 1
    start_key, end_key = key[run_start], key[run_end]
    label, first_run = _run_components(start_key, end_key)
    n = first_run.size
    run_row = start_key >> 32
    run_x0 = start_key & _COLUMN
    run_x1 = end_key & _COLUMN
    run_len = run_x1 - run_x0 + 1
    # A component's first run (its root) holds its first pixel and top row.
    top = run_row[first_run]
    left = np.full(n, _COLUMN)
    np.minimum.at(left, label, run_x0)
    right = np.zeros(n, dtype=np.int64)
    np.maximum.at(right, label, run_x1)
    bottom = np.zeros(n, dtype=np.int64)
    np.maximum.at(bottom, label, run_row)
    boxes = np.column_stack([left, top, right - left + 1, bottom - top + 1])
    area = np.bincount(label, weights=run_len, minlength=n).astype(np.int64)
    if grey is None:
        return Components(boxes, area)
    width = binary.shape[1]
    values = grey.reshape(-1).take((key >> 32) * width + (key & _COLUMN))
    xs = points[:, 0]

    def per_run(per_pixel: NDArray[np.uint8] | IntArray) -> IntArray:
        total = np.cumsum(per_pixel, dtype=np.int64)
        return total[run_end] - total[run_start] + per_pixel[run_start].astype(np.int64)

    run_g = per_run(values)  # Σ g
    run_gx = per_run(np.multiply(values, xs, dtype=np.int64))  # Σ g · column
    run_x = (run_x0 + run_x1) * run_len // 2  # Σ column
    if polarity is Polarity.BRIGHT:
        run_w, run_wx = run_g - threshold * run_len, run_gx - threshold * run_x
        peak = np.zeros(n, dtype=np.int64)
        np.maximum.at(peak, label, np.maximum.reduceat(values, run_start).astype(np.int64))
    else:
        run_w, run_wx = threshold * run_len - run_g, threshold * run_x - run_gx
        peak = np.full(n, 255, dtype=np.int64)
        np.minimum.at(peak, label, np.minimum.reduceat(values, run_start).astype(np.int64))

    def per_component(sums: IntArray) -> FloatArray:
        return np.asarray(np.bincount(label, weights=sums, minlength=n), dtype=np.float64)

    return Components(
        boxes=boxes,
        area=area,
        sum=per_component(run_w),
        sum_x=per_component(run_wx),
        sum_y=per_component(run_w * run_row),
        plain_x=per_component(run_x),
        plain_y=per_component(run_row * run_len),
        peak=peak,
    )


def _weights(values: IntArray, threshold: int, polarity: Polarity) -> IntArray:
    """§4.3.1 weights of target pixels (all at or beyond t, so no clipping is needed)."""
    return values - threshold if polarity is Polarity.BRIGHT else threshold - values


def _dense(
    binary: NDArray[np.uint8],
    points: NDArray[np.int32],
    grey: GreyImage | None,
    threshold: int,
    polarity: Polarity,
) -> Components:
    """Many runs for the image's size (noise, a low threshold): OpenCV's labelling is cheaper."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    xs, ys = points[:, 0].astype(np.int64), points[:, 1].astype(np.int64)
    lab = labels[ys, xs].astype(np.int64) - 1
    first = np.full(n - 1, np.iinfo(np.int64).max)
    np.minimum.at(first, lab, ys * binary.shape[1] + xs)
    scan = np.argsort(first, kind="stable")
    boxes = stats[1:, :4].astype(np.int64)[scan]
    area = stats[1:, cv2.CC_STAT_AREA].astype(np.int64)[scan]
    if grey is None:
        return Components(boxes, area)
    values = grey[ys, xs].astype(np.int64)
    weights = _weights(values, threshold, polarity)
    if polarity is Polarity.BRIGHT:
        peak = np.zeros(n - 1, dtype=np.int64)
        np.maximum.at(peak, lab, values)
    else:
        peak = np.full(n - 1, 255, dtype=np.int64)
        np.minimum.at(peak, lab, values)

    def per_component(per_pixel: IntArray) -> FloatArray:
        sums = np.bincount(lab, weights=per_pixel, minlength=n - 1)[scan]
        return np.asarray(sums, dtype=np.float64)

    return Components(
        boxes=boxes,
        area=area,
        sum=per_component(weights),
        sum_x=per_component(weights * xs),
        sum_y=per_component(weights * ys),
        plain_x=per_component(xs),
        plain_y=per_component(ys),
        peak=peak[scan],
    )


def overlapping(pairs: tuple[IntArray, IntArray], boxes: IntArray) -> NDArray[np.bool_]:
    """Which blocks share a pixel with another, ``(K,)`` bool.

    Parameters
    ----------
    pairs : (P,) int64, (P,) int64
        The blocks' :func:`~spg.imaging._pairs.touching_pairs`.
    boxes : (K, 4) int64
        Blocks ``(left, top, width, height)``.
    """
    i, j = pairs
    x0, y0, w, h = boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]
    both = (x0[j] < x0[i] + w[i]) & (y0[j] < y0[i] + h[i]) & (y0[i] < y0[j] + h[j])
    hit = np.zeros(boxes.shape[0], dtype=bool)
    hit[i[both]] = True
    hit[j[both]] = True
    return hit
