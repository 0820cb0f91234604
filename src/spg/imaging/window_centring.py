"""Centring every trusted monitoring window on every frame, with no allocation (§4.3.1, §8.5).

The weight of a pixel is its grey value above the threshold, ``max(g − t, 0)``, and a window's
centroid is ``Σw·x/Σw`` (§4.3.1).  All windows of all cameras are laid out once as one
``(R, h, w)`` block of flat pixel indices.  Each frame then costs one ``np.take`` per camera, the
weights of every window at once and one batched product with a prepared matrix (see
:class:`WindowCentring`); nothing is allocated but the list of moments.  The centroid comes out
directly as the *residual* observed − predicted in image mm, which is what the intersection
needs: the window's pixel grid is stored as image-mm offsets from the target's predicted image
position.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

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

    Each frame: per camera one gather of the window pixels (``np.take``), then for all windows
    together the weights ``max(g − t, 0)`` and one batched product with a prepared ``(R, h·w,
    4)`` matrix whose columns are 1, the pixel's image-mm offset in x and in y from the
    predicted position, and 1 on the window's border (all zero outside a window smaller than the
    block).  The four moments per ray are::

        m0 = Σw,   m1 = Σw·Δx,   m2 = Σw·Δy,   m3 = Σw on the border

    so ``m1/m0, m2/m0`` is the centroid as observed − predicted image mm (§4.3.1), ``m0 = 0``
    means the target is absent and ``m3 > 0`` that it reaches the border.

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
        half = np.array([r.half_px for r in rays], dtype=np.int64)  # (R, 2)
        wmax = 2 * int(half[:, 0].max()) + 1
        hmax = 2 * int(half[:, 1].max()) + 1
        dc = np.arange(wmax) - wmax // 2
        dr = np.arange(hmax) - hmax // 2
        centre = np.rint(np.array([r.predicted_px for r in rays])).astype(np.int64)
        cols = centre[:, 0:1] + dc  # (R, wmax)
        rows = centre[:, 1:2] + dr  # (R, hmax)
        index = np.empty((R, hmax, wmax), dtype=np.intp)
        G = np.zeros((R, hmax, wmax, 4))
        self._slices: list[tuple[int, int]] = []
        end = 0
        for c in range(C):
            start = end
            while end < R and rays[end].camera == c:
                end += 1
            self._slices.append((start, end))
        for r, ray in enumerate(rays):
            h, w = self._shapes[ray.camera]
            cc = np.clip(cols[r], 0, w - 1)
            rr = np.clip(rows[r], 0, h - 1)
            index[r] = rr[:, None] * w + cc[None, :]
            hw, hh = int(half[r, 0]), int(half[r, 1])
            inside = (np.abs(dr)[:, None] <= hh) & (np.abs(dc)[None, :] <= hw)
            border = inside & ((np.abs(dr)[:, None] == hh) | (np.abs(dc)[None, :] == hw))
            # Offsets from the predicted observed position in image mm: x_mm = (column − cx)·sh
            # (Eq. 2.52), y_mm = (cy − row)·sv (Eq. 2.53), hence (column − predicted)·sh and
            # (predicted row − row)·sv.
            sh, sv = layout.pixel_scales[ray.camera]
            gx = (cols[r] - ray.predicted_px[0]) * sh
            gy = (ray.predicted_px[1] - rows[r]) * sv
            G[r, :, :, 0] = inside
            G[r, :, :, 1] = inside * gx[None, :]
            G[r, :, :, 2] = inside * gy[:, None]
            G[r, :, :, 3] = border
        self._index = index
        self._G = G.reshape(R, hmax * wmax, 4)
        self._threshold = np.array(
            [float(thresholds[r.camera]) for r in rays], dtype=np.float64
        ).reshape(R, 1, 1)
        # Preallocated buffers: nothing is allocated per frame but the moments' list.
        self._grey = np.empty((R, hmax, wmax), dtype=np.uint8)
        self._w = np.empty((R, hmax, wmax))
        self._w_flat = self._w.reshape(R, 1, hmax * wmax)
        self._m = np.empty((R, 1, 4))
        self.moments_array = self._m.reshape(R, 4)
        """``(R, 4)`` moments of the last frame (see the class notes)."""

    @property
    def window_shape(self) -> tuple[int, int]:
        """``(rows, columns)`` of the padded window block."""
        return int(self._index.shape[1]), int(self._index.shape[2])

    def measure(self, images: Sequence[NDArray[np.uint8]]) -> list[list[float]]:
        """Centre every trusted window of one frame (one image per camera, rig order).

        Returns
        -------
        list of [m0, m1, m2, m3]
            Per ray (moment order), as plain floats for the per-target arithmetic.

        Raises
        ------
        ShapeError
            An image of the wrong shape or type.
        """
        grey = self._grey
        for c, (s, e) in enumerate(self._slices):
            image = images[c]
            if image.shape != self._shapes[c] or image.dtype != np.uint8:
                raise ShapeError(
                    f"camera {c} delivered a {image.shape} {image.dtype} image; "
                    f"{self._shapes[c]} uint8 expected"
                )
            if s != e:
                # Indices are inside the image by construction: no bounds check, no buffering.
                np.take(image, self._index[s:e], out=grey[s:e], mode="wrap")
        w = self._w
        if self._bright:
            np.subtract(grey, self._threshold, out=w)
        else:
            np.subtract(self._threshold, grey, out=w)
        np.maximum(w, 0.0, out=w)  # §4.3.1: the threshold subtracted, negatives set to zero
        np.matmul(self._w_flat, self._G, out=self._m)
        moments: list[list[float]] = self.moments_array.tolist()
        return moments


def ray_status(m: Sequence[float]) -> CentringStatus:
    """What one ray's moments say (ABSENT, AT_EDGE or OK)."""
    if m[0] == 0.0:
        return CentringStatus.ABSENT
    if m[3] > 0.0:
        return CentringStatus.AT_EDGE
    return CentringStatus.OK
