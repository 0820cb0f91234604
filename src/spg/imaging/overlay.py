"""Operator overlays: circles and names drawn over a grey image (§4.2.4), as an RGB array.

The thesis wrote circles and target names into the MVP's overlay frame buffer; here the overlay
is an ``(H, W, 3)`` uint8 RGB copy of the grey image (write it with
:func:`spg.imaging.io.write_rgb`).  Circles are drawn at sub-pixel centres (OpenCV's fixed-point
``shift``), so a circle sits where the centre was measured, not on the nearest pixel.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from spg.errors import InputError, ShapeError
from spg.imaging._checks import GreyImage, as_grey

__all__ = ["draw_overlay"]

_SHIFT = 4  # 1/16 pixel; cv2 puts integer point (x, y) on the centre of column x, row y


def draw_overlay(
    image: GreyImage,
    centres: ArrayLike,
    names: Sequence[str] | None = None,
    *,
    radii: ArrayLike | float = 6.0,
    colour: tuple[int, int, int] = (0, 255, 0),
    boxes: ArrayLike | None = None,
    box_colour: tuple[int, int, int] = (255, 128, 0),
) -> NDArray[np.uint8]:
    """Draw a circle (and name) at each centre, optionally rectangles for other extents.

    Parameters
    ----------
    image : (H, W) uint8
    centres : (K, 2) array_like
        ``(column, row)`` pixels; NaN rows (absent targets) are skipped.
    names : sequence of str, optional
        One label per centre, written beside its circle.
    radii : float or (K,) array_like
        Circle radii, pixels.
    colour : (int, int, int)
        RGB of circles and names.
    boxes : (M, 4) array_like, optional
        Extents ``(left, top, width, height)`` to outline, e.g. rejected blobs.
    box_colour : (int, int, int)

    Returns
    -------
    (H, W, 3) uint8
        RGB image.
    """
    grey = as_grey(image)
    c = np.asarray(centres, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ShapeError(f"centres must have shape (K, 2), got {c.shape}")
    k = c.shape[0]
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (k,))
    if np.any(~np.isfinite(r)) or np.any(r <= 0):
        raise InputError("radii must be positive", field="radii")
    if names is not None and len(names) != k:
        raise InputError(f"{len(names)} names for {k} centres", field="names")
    rgb = np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))
    scale = 1 << _SHIFT
    font_scale = max(0.3, min(grey.shape) / 1400.0)
    for i in range(k):
        if not np.all(np.isfinite(c[i])):
            continue
        centre = (round(float(c[i, 0]) * scale), round(float(c[i, 1]) * scale))
        cv2.circle(
            rgb, centre, round(float(r[i]) * scale), colour, 1, lineType=cv2.LINE_AA, shift=_SHIFT
        )
        if names is not None:
            org = (int(c[i, 0] + r[i] + 2), int(c[i, 1] - r[i] - 1))
            cv2.putText(
                rgb,
                str(names[i]),
                org,
                cv2.FONT_HERSHEY_SIMPLEX,
                font_scale,
                colour,
                1,
                cv2.LINE_AA,
            )
    if boxes is not None:
        b = np.asarray(boxes).astype(np.int64).reshape(-1, 4)
        for x0, y0, w, h in b.tolist():
            cv2.rectangle(rgb, (x0, y0), (x0 + w - 1, y0 + h - 1), box_colour, 1)
    return rgb
