"""Centring every trusted monitoring window on every frame, with no allocation (§4.3.1, §8.5).

The weight of a pixel is its grey value above the threshold, ``max(g − t, 0)``, and a window's
centroid is ``Σw·x/Σw`` (§4.3.1).  All windows of all cameras are laid out once as ``(R, h, w)``
blocks of the largest window's size.  Each frame then costs, per camera, one gather of whole
blocks through a strided view of the image, the 8-bit weights of every window at once (a
per-pixel threshold of 255 outside a ray's own window makes those pixels weigh nothing) and two
small matrix products for the integer moments (see :class:`WindowCentring`).  The centroid comes
out directly as the *residual* observed − predicted in image mm, which is what the intersection
needs.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError, ShapeError
from spg.geometry.windows import WindowLayout
from spg.imaging.threshold import Polarity

__all__ = ["CentringStatus", "WindowCentring", "ray_status"]


class CentringStatus(enum.IntEnum):
    """What the centring of one ray found."""

    OK = 0
    ABSENT = 1
    """The window's thresholded sum is zero: the target has left it (or the lights went off)."""
    AT_EDGE = 2
    """The window has weight on its border: its target is leaving it (see the module notes)."""


class WindowCentring:
    """All trusted windows of a :class:`WindowLayout`, centred frame after frame (§8.5).

    Each frame (:meth:`compute`): per camera one strided gather of the window blocks, the
    weights ``max(g − t, 0)`` of every window at once in ``uint8`` (§4.3.1), the window mask,
    and two small matrix products that give, per ray, the integer sums::

        S0 = Σw,   S1 = Σw·j,   S2 = Σw·i,   m3 = Σw on the border

    (``j``, ``i`` the column and row offsets from the block's centre).  The weights and offsets
    are integers, so every sum is exact in ``float32`` (the bound is checked when the layout
    is prepared; ``float64`` is used beyond it): the result does not depend on the order of
    the additions, and is the same as the thesis' double-precision sums.  From them
    :attr:`uv` is the centroid as observed − predicted image mm, ``(R, 2)``, with NaN in the
    rows of a ray that is absent (``S0 = 0``) or reaches its border (``m3 > 0``), so that the
    displacement computed from it is NaN, i.e. a hold.  Nothing is allocated per frame.

    Parameters
    ----------
    layout : WindowLayout
    thresholds : sequence of int
        Threshold per camera (0-255), as kept from positioning.
    polarity : Polarity
        BRIGHT for retro-reflective targets (weight ``g − t``), DARK for dark ones (``t − g``).

    Attributes
    ----------
    rays : tuple of RayWindow
        The trusted rays, in moment order (camera-major).
    uv : (R + 1, 2) ndarray
        After :meth:`compute`: per ray the centroid's offset from the predicted position,
        observed image mm (x, y; Eq. 2.52-2.53), NaN for an absent or edge ray; the last row
        is zero (padding for the per-target gather).
    sums : (R, 4) ndarray
        After :meth:`compute`: ``S0, S1, S2, m3`` per ray (exact integers, float64).
    """

    def __init__(
        self,
        layout: WindowLayout,
        thresholds: Sequence[int],
        polarity: Polarity = Polarity.BRIGHT,
    ) -> None:
        rays = layout.usable_rays()
        C = len(layout.image_shapes)
        if len(thresholds) != C:
            raise InputError(f"{len(thresholds)} thresholds for {C} cameras", field="thresholds")
        for t in thresholds:
            if isinstance(t, bool) or int(t) != t or not 0 <= int(t) <= 255:
                raise InputError(f"must be an integer 0-255, got {t!r}", field="thresholds")
        if not rays:
            raise InputError("no trusted window to monitor", field="layout")
        self.rays = rays
        self._shapes = layout.image_shapes
        self._bright = polarity is Polarity.BRIGHT
        R = len(rays)
        half = np.array([r.half_px for r in rays], dtype=np.int64)  # (R, 2): columns, rows
        wb = 2 * int(half[:, 0].max()) + 1  # the block: the largest window, every ray
        hb = 2 * int(half[:, 1].max()) + 1
        centre = np.rint(np.array([r.predicted_px for r in rays])).astype(np.int64)
        predicted = np.array([r.predicted_px for r in rays], dtype=np.float64)
        self._slices: list[tuple[int, int]] = []
        end = 0
        for c in range(C):
            start = end
            while end < R and rays[end].camera == c:
                end += 1
            self._slices.append((start, end))
        # Block origin per ray, kept inside the image (a trusted window lies inside it, the
        # padded block of a small window near the edge may not): the window then sits off the
        # block's centre by `shift`.
        origin = np.empty((R, 2), dtype=np.int64)  # (column, row) of the block's first pixel
        self._views: list[tuple[tuple[int, int, int], tuple[int, int, int]]] = [
            ((0, hb, wb), (1, 1, 1))
        ] * C
        starts = np.empty(R, dtype=np.intp)
        inside = np.zeros((R, hb, wb), dtype=np.uint8)
        n_border = 2 * (wb + hb)
        border = np.full((R, n_border), R * hb * wb, dtype=np.intp)  # padding: the zero element
        jj = np.arange(wb)
        ii = np.arange(hb)
        for r, ray in enumerate(rays):
            h, w = self._shapes[ray.camera]
            if h < hb or w < wb:
                raise InputError(
                    f"camera {ray.camera}'s image {w}×{h} is smaller than a window {wb}×{hb}",
                    field="layout",
                )
            c0 = min(max(int(centre[r, 0]) - wb // 2, 0), w - wb)
            r0 = min(max(int(centre[r, 1]) - hb // 2, 0), h - hb)
            origin[r] = (c0, r0)
            starts[r] = r0 * w + c0
            hw, hh = int(half[r, 0]), int(half[r, 1])
            dcol = c0 + jj - centre[r, 0]  # column offset of each block column from the centre
            drow = r0 + ii - centre[r, 1]
            ins = (np.abs(drow)[:, None] <= hh) & (np.abs(dcol)[None, :] <= hw)
            ring = ins & ((np.abs(drow)[:, None] == hh) | (np.abs(dcol)[None, :] == hw))
            inside[r] = ins
            flat = np.flatnonzero(ring) + r * hb * wb
            border[r, : flat.size] = flat
        for c in range(C):
            s, e = self._slices[c]
            if s == e:
                continue
            h, w = self._shapes[c]
            # Every (hb, wb) block of the image, by its first pixel's flat index.
            self._views[c] = ((h * w - ((hb - 1) * w + wb) + 1, hb, wb), (1, w, 1))
        self._starts = starts
        self._border = border
        # Offsets from the block's centre: exact integer moments, then image mm per ray.
        jc = (jj - wb // 2).astype(np.float64)
        ic = (ii - hb // 2).astype(np.float64)
        bound = 255.0 * hb * wb * max(wb // 2, hb // 2, 1)
        self._dtype: type[np.floating[Any]] = np.float32 if bound < 2.0**24 else np.float64
        dt = self._dtype
        self._B = np.stack([np.ones(wb), jc], axis=1).astype(dt)  # (wb, 2): Σ over a row
        Cm = np.zeros((hb, 2, 3))
        Cm[:, 0, 0] = 1.0  # S0 = Σ rows' Σw
        Cm[:, 1, 1] = 1.0  # S1 = Σ rows' Σw·j
        Cm[:, 0, 2] = ic  # S2 = Σ rows' Σw · i
        self._C = Cm.reshape(hb * 2, 3).astype(dt)
        # The block's centre relative to the predicted position, pixels (column, row).
        base = origin + np.array([wb // 2, hb // 2]) - predicted
        scale = np.array([layout.pixel_scales[r.camera] for r in rays], dtype=np.float64)
        # x_mm = (column − cx)·sh (Eq. 2.52), y_mm = (cy − row)·sv (Eq. 2.53): the observed −
        # predicted offset is (Δcolumn·sh, −Δrow·sv).
        self._base = base
        self._scale = scale * np.array([1.0, -1.0])
        per_ray = np.array([thresholds[r.camera] for r in rays], dtype=np.uint8).reshape(R, 1, 1)
        outside = np.uint8(255 if self._bright else 0)
        self._t = np.where(inside.astype(bool), per_ray, outside).astype(np.uint8)  # (R, hb, wb)
        # Preallocated buffers: nothing is allocated per frame.
        self._grey = np.empty((R, hb, wb), dtype=np.uint8)
        self._w8_flat = np.zeros(R * hb * wb + 1, dtype=np.uint8)  # last element: always 0
        self._w8 = self._w8_flat[:-1].reshape(R, hb, wb)
        self._wf = np.empty((R * hb, wb), dtype=dt)
        self._rows = np.empty((R * hb, 2), dtype=dt)
        self._S = np.empty((R, 3), dtype=dt)
        self._b8 = np.empty((R, n_border), dtype=np.uint8)
        self._bf = np.empty((R, n_border), dtype=dt)
        self._ones_border = np.ones(n_border, dtype=dt)
        self._m3 = np.empty(R, dtype=dt)
        self.sums = np.empty((R, 4))
        self._inv = np.empty((R, 1))
        self._ok = np.empty(R, dtype=bool)
        self._tmp = np.empty(R)
        self.uv = np.zeros((R + 1, 2))
        self._uv = self.uv[:R]
        self.moments_array = np.empty((R, 4))
        """``(R, 4)`` moments of the last :meth:`measure` (see there)."""

    @property
    def window_shape(self) -> tuple[int, int]:
        """``(rows, columns)`` of the padded window block."""
        return int(self._grey.shape[1]), int(self._grey.shape[2])

    def compute(self, images: Sequence[NDArray[np.uint8]]) -> None:
        """Centre every trusted window of one frame (one image per camera, rig order).

        Fills :attr:`sums` and :attr:`uv` (see the class notes).

        Raises
        ------
        ShapeError
            An image of the wrong shape or type, or not C-contiguous.
        """
        grey = self._grey
        for c, (s, e) in enumerate(self._slices):
            image = images[c]
            if (
                image.shape != self._shapes[c]
                or image.dtype != np.uint8
                or not image.flags.c_contiguous
            ):
                raise ShapeError(
                    f"camera {c} delivered a {image.shape} {image.dtype} image; "
                    f"{self._shapes[c]} uint8 expected (C-contiguous)"
                )
            if s != e:
                shape, strides = self._views[c]
                # Every block of this frame's pixels as one strided view (no copy), then one
                # gather of whole blocks.
                blocks = np.ndarray(shape, np.uint8, image, 0, strides)
                grey[s:e] = blocks[self._starts[s:e]]
        w8 = self._w8
        t = self._t
        # §4.3.1: the threshold subtracted, negatives set to zero; outside its window a pixel's
        # threshold is 255 (bright) or 0 (dark), so that its weight is 0 (no mask pass).
        if self._bright:
            np.maximum(grey, t, out=w8)
            np.subtract(w8, t, out=w8)
        else:
            np.minimum(grey, t, out=w8)
            np.subtract(t, w8, out=w8)
        wf = self._wf
        np.copyto(wf, w8.reshape(wf.shape))
        np.matmul(wf, self._B, out=self._rows)  # per block row: Σw, Σw·j
        np.matmul(self._rows.reshape(len(grey), -1), self._C, out=self._S)
        np.take(self._w8_flat, self._border, out=self._b8)
        np.copyto(self._bf, self._b8)
        np.matmul(self._bf, self._ones_border, out=self._m3)
        sums = self.sums
        sums[:, :3] = self._S
        sums[:, 3] = self._m3
        # Trusted: S0 > 0 and no border weight (S0 ≤ 255·h·w ≪ 1e30, m3 ≥ 1 when not zero).
        ok = self._ok
        np.multiply(sums[:, 3], 1e30, out=self._tmp)
        np.greater(sums[:, 0], self._tmp, out=ok)
        inv = self._inv
        inv.fill(math.nan)
        np.divide(1.0, sums[:, 0:1], out=inv, where=ok[:, None])
        uv = self._uv
        np.multiply(sums[:, 1:3], inv, out=uv)  # the centroid from the block's centre, pixels
        uv += self._base
        uv *= self._scale

    def measure(self, images: Sequence[NDArray[np.uint8]]) -> list[list[float]]:
        """:meth:`compute`, then the moments per ray as plain floats.

        Returns
        -------
        list of [m0, m1, m2, m3]
            ``m0 = Σw``, ``m1 = Σw·Δx``, ``m2 = Σw·Δy`` (Δ: observed − predicted image mm) and
            ``m3`` the weight on the window's border, per ray (moment order); also in
            :attr:`moments_array`.
        """
        self.compute(images)
        m = self.moments_array
        s = self.sums
        m[:, 0] = s[:, 0]
        m[:, 1:3] = (s[:, 1:3] + s[:, 0:1] * self._base) * self._scale
        m[:, 3] = s[:, 3]
        moments: list[list[float]] = m.tolist()
        return moments


def ray_status(m: Sequence[float]) -> CentringStatus:
    """What one ray's moments say (ABSENT, AT_EDGE or OK)."""
    if m[0] == 0.0:
        return CentringStatus.ABSENT
    if m[3] > 0.0:
        return CentringStatus.AT_EDGE
    return CentringStatus.OK
