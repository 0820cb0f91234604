"""Weighted centre of gravity on the grey image (§4.3.1) and windowed centring (§8.5).

Pixel convention: positions are ``(x, y) = (column, row)`` with the centre of the top-left pixel
at ``(0, 0)`` (as in :mod:`spg.geometry.pixel`), so a pixel's own coordinates are its indices.

The weight of a pixel is its grey value with the threshold subtracted and negative values set to
zero, ``w = max(g − t, 0)`` (dark polarity: ``max(t − g, 0)``).  Over a block (the target's
extent from the search, or a monitoring window) the centre is::

    x = Σ w·column / Σ w,     y = Σ w·row / Σ w                     (§4.3.1)

The rectangular block's corners outside the elliptical target get zero weight, exactly as the
thesis says.  In monitoring (§8.5) a window whose weights sum to zero means the target is
absent (it moved out of its window, or the lights went off): the beam must be held.

Both routines work on all blocks at once: the K blocks are gathered into one ``(K, h, w)``
array (padded to the largest block and masked), so there is no per-target Python work on the
hot path.  :class:`WindowPlan` goes one step further for monitoring, where the same windows are
centred frame after frame: it prepares the gather indices once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spg.errors import InputError, ShapeError
from spg.imaging._checks import GreyImage, as_grey, check_threshold
from spg.imaging.threshold import Polarity, weight_lut

__all__ = ["BlockMoments", "WindowCentres", "WindowPlan", "block_moments", "centre_windows"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Blocks larger than this (pixels) are centred one by one, so that one huge blob (a sunlight
# patch with no size gate) does not inflate the padded stack of all the others.
_STACK_LIMIT = 48 * 48


@dataclass(frozen=True)
class BlockMoments:
    """Weighted centres of K blocks.

    Attributes
    ----------
    xy : (K, 2) float64
        Centre ``(column, row)`` in pixels.  Where the weights sum to zero (every target pixel
        exactly at the threshold) it is the plain mean of the target pixels instead.
    sum : (K,) float64
        Σ w over the block (grey levels).
    area : (K,) int64
        Number of target pixels (``g ≥ t``, or ``g ≤ t``) in the block.
    peak : (K,) int64
        The most extreme grey value in the block (maximum, or minimum for dark polarity).
    """

    xy: FloatArray
    sum: FloatArray
    area: IntArray
    peak: IntArray


def _check_boxes(boxes: ArrayLike, shape: tuple[int, int]) -> IntArray:
    b = np.asarray(boxes)
    if b.ndim != 2 or b.shape[1] != 4:
        raise ShapeError(f"boxes must have shape (K, 4), got {b.shape}")
    if b.size and not np.issubdtype(b.dtype, np.integer):
        raise ShapeError(f"boxes must be whole pixels (integers), got dtype {b.dtype}")
    b = b.astype(np.int64)
    h, w = shape
    bad = (
        (b[:, 0] < 0)
        | (b[:, 1] < 0)
        | (b[:, 2] < 1)
        | (b[:, 3] < 1)
        | (b[:, 0] + b[:, 2] > w)
        | (b[:, 1] + b[:, 3] > h)
    )
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"block {tuple(int(v) for v in b[k])} is not inside the {w} × {h} image",
            field=f"boxes[{k}]",
        )
    return b


def block_moments(
    image: GreyImage,
    boxes: ArrayLike,
    threshold: int,
    polarity: Polarity = Polarity.BRIGHT,
) -> BlockMoments:
    """Weighted centre of gravity of each block ``(left, top, width, height)`` (§4.3.1).

    Parameters
    ----------
    image : (H, W) uint8
        The grey image (not the binary one: centring uses all the grey information).
    boxes : (K, 4) int
        Target extents from the search.
    threshold : int
        t, 0-255.
    polarity : Polarity

    Returns
    -------
    BlockMoments
    """
    grey = as_grey(image)
    t = check_threshold(threshold)
    b = _check_boxes(boxes, grey.shape)
    k = b.shape[0]
    xy = np.empty((k, 2))
    total = np.empty(k)
    area = np.empty(k, dtype=np.int64)
    peak = np.empty(k, dtype=np.int64)
    if k == 0:
        return BlockMoments(xy, total, area, peak)
    lut = weight_lut(t, polarity)
    big = b[:, 2] * b[:, 3] > _STACK_LIMIT
    small = np.flatnonzero(~big)
    if small.size:
        _stacked(grey, b[small], lut, t, polarity, xy, total, area, peak, small)
    for i in np.flatnonzero(big).tolist():
        x0, y0, w, h = (int(v) for v in b[i])
        vals = grey[y0 : y0 + h, x0 : x0 + w]
        _one(vals, x0, y0, lut, t, polarity, xy, total, area, peak, i)
    return BlockMoments(xy, total, area, peak)


def _stacked(
    grey: GreyImage,
    b: IntArray,
    lut: FloatArray,
    t: int,
    polarity: Polarity,
    xy: FloatArray,
    total: FloatArray,
    area: IntArray,
    peak: IntArray,
    where: IntArray,
) -> None:
    hmax, wmax = int(b[:, 3].max()), int(b[:, 2].max())
    dr, dc = np.arange(hmax), np.arange(wmax)
    rows = b[:, 1:2] + dr  # (K, hmax)
    cols = b[:, 0:1] + dc  # (K, wmax)
    ok_r = dr < b[:, 3:4]
    ok_c = dc < b[:, 2:3]
    # Clamp the padding into the image; the mask zeroes whatever it reads there.
    rows_c = np.minimum(rows, grey.shape[0] - 1)
    cols_c = np.minimum(cols, grey.shape[1] - 1)
    vals = grey[rows_c[:, :, None], cols_c[:, None, :]]  # (K, hmax, wmax)
    mask = ok_r[:, :, None] & ok_c[:, None, :]
    wts = lut[vals] * mask
    s = wts.sum(axis=(1, 2))
    sx = np.einsum("kj,kj->k", wts.sum(axis=1), cols)
    sy = np.einsum("ki,ki->k", wts.sum(axis=2), rows)
    is_target = (vals >= t) if polarity is Polarity.BRIGHT else (vals <= t)
    is_target &= mask
    n = is_target.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        x = sx / s
        y = sy / s
    flat = s == 0
    if np.any(flat):  # every target pixel exactly at t: fall back to the unweighted mean
        fx = np.einsum("kj,kj->k", is_target.sum(axis=1), cols) / np.maximum(n, 1)
        fy = np.einsum("ki,ki->k", is_target.sum(axis=2), rows) / np.maximum(n, 1)
        x = np.where(flat, fx, x)
        y = np.where(flat, fy, y)
    xy[where, 0] = x
    xy[where, 1] = y
    total[where] = s
    area[where] = n
    if polarity is Polarity.BRIGHT:
        peak[where] = np.where(mask, vals, 0).max(axis=(1, 2))
    else:
        peak[where] = np.where(mask, vals, 255).min(axis=(1, 2))


def _one(
    vals: GreyImage,
    x0: int,
    y0: int,
    lut: FloatArray,
    t: int,
    polarity: Polarity,
    xy: FloatArray,
    total: FloatArray,
    area: IntArray,
    peak: IntArray,
    i: int,
) -> None:
    wts = lut[vals]
    cols = x0 + np.arange(vals.shape[1])
    rows = y0 + np.arange(vals.shape[0])
    s = float(wts.sum())
    is_target = (vals >= t) if polarity is Polarity.BRIGHT else (vals <= t)
    n = int(is_target.sum())
    if s > 0:
        xy[i] = (wts.sum(axis=0) @ cols / s, wts.sum(axis=1) @ rows / s)
    else:
        xy[i] = (is_target.sum(axis=0) @ cols / max(n, 1), is_target.sum(axis=1) @ rows / max(n, 1))
    total[i] = s
    area[i] = n
    peak[i] = int(vals.max() if polarity is Polarity.BRIGHT else vals.min())


@dataclass(frozen=True)
class WindowCentres:
    """Centres found in K monitoring windows (§8.5).

    Attributes
    ----------
    xy : (K, 2) float64
        Weighted centre ``(column, row)``, pixels; NaN where the target is absent.
    sum : (K,) float64
        Σ w in each window (grey levels above the threshold).
    absent : (K,) bool
        True where the sum is zero: the target is not in its window.
    clipped : (K,) bool
        True where the window reaches past the image edge (only the inside part is used).
    """

    xy: FloatArray
    sum: FloatArray
    absent: NDArray[np.bool_]
    clipped: NDArray[np.bool_]

    @property
    def all_present(self) -> bool:
        """True when every window holds its target."""
        return not bool(self.absent.any())


class WindowPlan:
    """K fixed centring windows on images of one shape, with the gather indices prepared.

    Monitoring (§8.5) centres the same windows, around the expected image positions of the
    reference targets, in frame after frame; building the plan once leaves only a gather, one
    table look-up and three sums per frame.

    Parameters
    ----------
    shape : (int, int)
        Image shape ``(rows, columns)``.
    centres : (K, 2) array_like
        Expected positions ``(column, row)`` in pixels; each window is centred on the nearest
        pixel.  Each must lie inside the image.
    half_sizes : int, (2,) or (K, 2) array_like
        Half window sizes ``(half_width, half_height)`` in whole pixels: the window spans
        ``2·hw + 1`` columns and ``2·hh + 1`` rows (the thesis' 9 × 9 window is 4).

    Raises
    ------
    InputError
        When a centre lies outside the image or a half size is negative or not whole.
    """

    def __init__(self, shape: tuple[int, int], centres: ArrayLike, half_sizes: ArrayLike) -> None:
        if len(shape) != 2 or min(shape) < 1:
            raise ShapeError(f"shape must be (rows, columns) of a non-empty image, got {shape}")
        h, w = int(shape[0]), int(shape[1])
        c = np.asarray(centres, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 2:
            raise ShapeError(f"centres must have shape (K, 2), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ShapeError("centres contain non-finite values")
        k = c.shape[0]
        hs_raw = np.asarray(half_sizes)
        if hs_raw.dtype.kind not in "iu":
            whole = hs_raw.dtype.kind == "f" and bool(
                np.all(np.isfinite(hs_raw)) and np.all(hs_raw == np.round(hs_raw))
            )
            if not whole:
                raise InputError(f"must be whole pixels, got {half_sizes!r}", field="half_sizes")
        hs = hs_raw.astype(np.int64)
        if hs.ndim == 0 or hs.shape == (2,):
            hs = np.broadcast_to(hs, (k, 2))
        elif hs.shape != (k, 2):
            raise ShapeError(f"half_sizes must be a scalar, (2,) or ({k}, 2), got {hs.shape}")
        if np.any(hs < 0):
            raise InputError("must be ≥ 0", field="half_sizes")
        centre_px = np.rint(c).astype(np.int64)
        outside = (
            (centre_px[:, 0] < 0)
            | (centre_px[:, 0] >= w)
            | (centre_px[:, 1] < 0)
            | (centre_px[:, 1] >= h)
        )
        if np.any(outside):
            i = int(np.flatnonzero(outside)[0])
            raise InputError(
                f"window centre ({c[i, 0]:.2f}, {c[i, 1]:.2f}) lies outside the {w} × {h} image",
                field=f"centres[{i}]",
            )
        wmax = 2 * int(hs[:, 0].max(initial=0)) + 1
        hmax = 2 * int(hs[:, 1].max(initial=0)) + 1
        dc = np.arange(wmax) - wmax // 2
        dr = np.arange(hmax) - hmax // 2
        cols = centre_px[:, 0:1] + dc  # (K, wmax)
        rows = centre_px[:, 1:2] + dr  # (K, hmax)
        ok_c = (np.abs(dc) <= hs[:, 0:1]) & (cols >= 0) & (cols < w)
        ok_r = (np.abs(dr) <= hs[:, 1:2]) & (rows >= 0) & (rows < h)
        in_window_c = np.abs(dc) <= hs[:, 0:1]
        in_window_r = np.abs(dr) <= hs[:, 1:2]
        self._clipped = ~(np.all(ok_c == in_window_c, axis=1) & np.all(ok_r == in_window_r, axis=1))
        cols_c = np.clip(cols, 0, w - 1)
        rows_c = np.clip(rows, 0, h - 1)
        self._index = rows_c[:, :, None] * w + cols_c[:, None, :]  # (K, hmax, wmax)
        mask = ok_r[:, :, None] & ok_c[:, None, :]
        self._mask: NDArray[np.float64] | None = None if mask.all() else mask.astype(np.float64)
        self._cols = cols.astype(np.float64)
        self._rows = rows.astype(np.float64)
        self.shape = (h, w)
        self.centres = c.copy()
        self.half_sizes = hs.copy()

    def __len__(self) -> int:
        return int(self._index.shape[0])

    def centre(
        self, image: GreyImage, threshold: int, polarity: Polarity = Polarity.BRIGHT
    ) -> WindowCentres:
        """Centre every window on ``image`` (§8.5); zero sum ⇒ absent.

        Parameters
        ----------
        image : (H, W) uint8
            A frame of the plan's shape.
        threshold : int
            t, 0-255.
        polarity : Polarity
        """
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 2:
            image = as_grey(image)
        if image.shape != self.shape:
            raise ShapeError(f"the plan is for {self.shape} images, got {image.shape}")
        flat = image.reshape(-1)
        wts = weight_lut(threshold, polarity)[flat[self._index]]  # (K, h, w)
        if self._mask is not None:
            wts *= self._mask
        col_sums = wts.sum(axis=1)  # (K, w)
        s = col_sums.sum(axis=1)
        absent = s == 0
        with np.errstate(invalid="ignore", divide="ignore"):
            xy = np.column_stack(
                [
                    np.einsum("kj,kj->k", col_sums, self._cols) / s,
                    np.einsum("ki,ki->k", wts.sum(axis=2), self._rows) / s,
                ]
            )
        return WindowCentres(xy, s, absent, self._clipped.copy())


def centre_windows(
    image: GreyImage,
    centres: ArrayLike,
    half_sizes: ArrayLike,
    threshold: int,
    polarity: Polarity = Polarity.BRIGHT,
) -> WindowCentres:
    """Centre K windows around predicted positions in one call (§8.5).

    See :class:`WindowPlan` for the parameters; build a plan instead when the same windows are
    centred in many frames.
    """
    grey = as_grey(image)
    return WindowPlan(grey.shape, centres, half_sizes).centre(grey, threshold, polarity)
