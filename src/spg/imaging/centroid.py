"""Weighted centre of gravity on the grey image (§4.3.1).

Pixel convention: positions are ``(x, y) = (column, row)`` with the centre of the top-left pixel
at ``(0, 0)`` (as in :mod:`spg.geometry.pixel`), so a pixel's own coordinates are its indices.

The weight of a pixel is its grey value with the threshold subtracted and negative values set to
zero, ``w = max(g − t, 0)`` (dark polarity: ``max(t − g, 0)``).  Over a block (the target's
extent from the search, or a monitoring window) the centre is::

    x = Σ w·column / Σ w,     y = Σ w·row / Σ w                     (§4.3.1)

The rectangular block's corners outside the elliptical target get zero weight, exactly as the
thesis says.  In monitoring (§8.5) a window whose weights sum to zero means the target is
absent (it moved out of its window, or the lights went off): the beam must be held.

:func:`block_moments` works on all blocks at once: the K blocks are gathered into one
``(K, h, w)`` array (padded to the largest block and masked), so there is no per-target Python
work on the hot path.  The monitoring windows, centred frame after frame, are laid out once by
:class:`spg.imaging.window_centring.WindowCentring`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spg.errors import InputError, ShapeError
from spg.imaging._checks import GreyImage, as_grey, check_threshold
from spg.imaging.threshold import Polarity, weight_lut

__all__ = ["BlockMoments", "block_moments"]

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
