"""Centring every trusted monitoring window on every frame, into preallocated buffers (§4.3.1,
§8.5).

The weight of a pixel is its grey value above the threshold, ``max(g − t, 0)``, and a window's
centroid is ``Σw·x/Σw`` (§4.3.1).  All windows of all cameras are laid out once as ``(R, h, w)``
blocks of the largest window's size.  Each frame then costs, per camera, one gather of whole
blocks through a strided view of the image clipped at each pixel's threshold in ``uint8`` (a
per-pixel threshold of 255 outside a ray's own window makes those pixels weigh nothing), then
for all cameras together one cast and one matrix product for the integer moments and the
windows' border weights (see :class:`WindowCentring`).
The centroid comes out directly as the *residual* observed − predicted in image mm, which is
what the intersection needs.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError
from spg.geometry.monitoring import LinearisedIntersections, PointTransfer
from spg.geometry.windows import WindowLayout
from spg.imaging.monitor_kernel import NativeFrame, check_images, native_frame
from spg.imaging.threshold import Polarity

__all__ = ["CentringStatus", "WindowCentring", "ray_status"]

_UINT8 = np.dtype(np.uint8)
_largest = np.maximum.reduce
_MAX_RING_COLUMNS = 16  # distinct window rings put into the moments' product (see __init__)
_smallest = np.minimum.reduce


class CentringStatus(enum.IntEnum):
    """What the centring of one ray found."""

    OK = 0
    ABSENT = 1
    """The window's thresholded sum is zero: the target has left it (or the lights went off)."""
    AT_EDGE = 2
    """The window has weight on its border: its target is leaving it (see the module notes)."""


class WindowCentring:
    """All trusted windows of a :class:`WindowLayout`, centred frame after frame (§8.5).

    Each frame (:meth:`compute`): per camera one strided gather of the window blocks clipped at
    the threshold, ``max(g, t)`` (§4.3.1; the window mask is in the per-pixel ``t``), kept in
    ``uint8``; then for every block at once one cast and one matrix product (its further
    columns: each distinct window ring), that give, per ray, the integer sums::

        S0 = Σw,   S1 = Σw·j,   S2 = Σw·i,   m3 = Σw on the border

    (``w = max(g, t) − t``; ``j``, ``i`` the column and row offsets from the block's centre).
    The product sums ``max(g, t)``; the threshold's own share ``Σt·(1, j, i, border)`` is a
    constant of the layout, computed once and subtracted.  The values and offsets are
    integers, so every sum is exact in ``float32`` (the bound is checked when the layout is
    prepared; ``float64`` is used beyond it): the result does not depend on the order of the
    additions, and is the same as the thesis' double-precision sums.  From them
    :attr:`uv` is the centroid as observed − predicted image mm, ``(R, 2)``, with NaN in the
    rows of a ray that is absent (``S0 = 0``) or reaches its border (``m3 > 0``), so that the
    displacement computed from it is NaN, i.e. a hold (a frame whose every ray is trusted, the
    common case, skips the masked division).  Every result goes into a buffer allocated with
    the layout (only the gather's block copy is made per camera and frame).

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
        for c, scales in enumerate(layout.pixel_scales):
            # A zero scale would make every centroid 0 mm: a monitoring blind to any movement.
            if len(scales) != 2 or not all(math.isfinite(v) and v > 0.0 for v in scales):
                raise InputError(
                    f"camera {c}'s pixel scales {tuple(scales)} must be two positive finite mm",
                    field="layout",
                )
        half = np.array([r.half_px for r in rays], dtype=np.int64)  # (R, 2): columns, rows
        for ray in rays:  # a trusted window lies wholly inside its image (plan_windows' rule)
            h, w = self._shapes[ray.camera]
            p = np.asarray(ray.predicted_px, dtype=np.float64)
            hx, hy = (int(v) for v in ray.half_px)
            if not (
                np.isfinite(p).all()
                and hx >= 0
                and hy >= 0
                and 0 <= round(p[0]) - hx
                and round(p[0]) + hx < w
                and 0 <= round(p[1]) - hy
                and round(p[1]) + hy < h
            ):
                raise InputError(
                    f"camera {ray.camera}'s window on target {ray.target} (centre {p.tolist()} px, "
                    f"half size {hx}×{hy}) is not wholly inside its {w}×{h} image",
                    field="layout",
                )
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
        self._views: list[tuple[tuple[int, int], tuple[int, int]]] = [((0, hb), (1, 1))] * C
        self._row_item = np.dtype(f"V{wb}")  # one block row of wb grey values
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
            # Every (hb, wb) block of the image, by its first pixel's flat index, as hb rows of
            # one wb-byte item each (a gather then copies whole rows, not single pixels).
            self._views[c] = ((h * w - ((hb - 1) * w + wb) + 1, hb), (1, w))
        self._starts = starts
        # Offsets from the block's centre: exact integer moments, then image mm per ray.
        jc = (jj - wb // 2).astype(np.float64)
        ic = (ii - hb // 2).astype(np.float64)
        bound = 255.0 * hb * wb * max(wb // 2, hb // 2, 1)
        self._dtype: type[np.floating[Any]] = np.float32 if bound < 2.0**24 else np.float64
        dt = self._dtype
        # The moments' operator on a block's clipped grey values: S0 = Σw, S1 = Σw·j,
        # S2 = Σw·i, then the border's ring columns (below); for dark targets the weight is
        # t − min(g, t), hence the sign.
        P = hb * wb
        sign = 1.0 if self._bright else -1.0
        M = np.zeros((P, 4))
        M[:, 0] = 1.0
        M[:, 1] = np.tile(jc, hb)
        M[:, 2] = np.repeat(ic, wb)
        M *= sign
        # The border weight m3 = Σw over each window's ring (signed like M for dark targets).
        # Windows of one size at one place in their block share a ring: each distinct ring is
        # a further column of the moments' operator, so that the one product gives the border
        # weights too, and a gather picks each ray's own ring column (none when all rays share
        # one).  Beyond _MAX_RING_COLUMNS distinct rings, a row-wise dot product with each
        # ray's ring mask.
        ring = np.zeros((R, P))
        ring.reshape(-1)[border[border < R * P]] = sign
        rings, ring_of = np.unique(ring, axis=0, return_inverse=True)
        G = len(rings)
        self._ring_mask: NDArray[Any] | None = None
        self._pick: NDArray[np.intp] | None = None
        if G > _MAX_RING_COLUMNS:
            self._ring_mask = ring.astype(dt)
            G = 1  # the operator's ring column stays zero; the dot product fills it
        else:
            M[:, 3] = rings[0]
            # Zero columns up to a multiple of 4: BLAS kernels are several times slower on odd
            # widths (7 columns took 2.4 times as long as 8 for 436 blocks of 25 × 25).
            width = 4 * ((3 + G + 3) // 4)
            M = np.hstack([M, rings[1:].T, np.zeros((P, width - 3 - G))])
            if G > 1:
                columns = np.where(np.arange(4) < 3, np.arange(4), 3 + ring_of.reshape(-1, 1))
                self._pick = (np.arange(R).reshape(-1, 1) * width + columns).astype(np.intp)
        self._M = M.astype(dt)
        # The block's centre relative to the predicted position, pixels (column, row).
        base = origin + np.array([wb // 2, hb // 2]) - predicted
        scale = np.array([layout.pixel_scales[r.camera] for r in rays], dtype=np.float64)
        # x_mm = (column − cx)·sh (Eq. 2.52), y_mm = (cy − row)·sv (Eq. 2.53): the observed −
        # predicted offset is (Δcolumn·sh, −Δrow·sv).
        self._base = base
        self._scale = scale * np.array([1.0, -1.0])
        # The same plan for the native kernel (spg/native/monitor.c, :mod:`monitor_kernel`):
        # per ray its camera, its window clipped to its block (image rows and columns,
        # inclusive), the block's centre, the window's centre and half sizes, the threshold.
        lo_row = np.maximum(centre[:, 1] - half[:, 1], origin[:, 1])
        hi_row = np.minimum(centre[:, 1] + half[:, 1], origin[:, 1] + hb - 1)
        lo_col = np.maximum(centre[:, 0] - half[:, 0], origin[:, 0])
        hi_col = np.minimum(centre[:, 0] + half[:, 0], origin[:, 0] + wb - 1)
        self.native_rays = np.column_stack(
            [
                [r.camera for r in rays],
                lo_row,
                hi_row,
                lo_col,
                hi_col,
                origin[:, 1] + hb // 2,
                origin[:, 0] + wb // 2,
                centre[:, 1],
                centre[:, 0],
                half[:, 1],
                half[:, 0],
                [int(thresholds[r.camera]) for r in rays],
            ]
        ).astype(np.int64)
        """``(R, 12)`` int64: the native kernel's ray table (``RAY_*`` in monitor.c)."""
        self.native_geometry = np.ascontiguousarray(np.column_stack([base, self._scale]))
        """``(R, 4)``: per ray the block centre's offset from the prediction (column, row,
        pixels) and the image mm per pixel (x, −y), as :meth:`compute` applies them."""
        self.bright = self._bright
        per_ray = np.array([thresholds[r.camera] for r in rays], dtype=np.uint8).reshape(R, 1, 1)
        outside = np.uint8(255 if self._bright else 0)
        self._t = np.where(inside.astype(bool), per_ray, outside).astype(np.uint8)  # (R, hb, wb)
        # What the threshold alone contributes (a pixel at the threshold weighs nothing): the
        # same sums of the thresholds themselves, exact in integers, subtracted every frame.
        t_flat = np.append(self._t.reshape(-1).astype(np.float64), 0.0)
        const = np.empty((R, 4))
        const[:, :3] = t_flat[:-1].reshape(R, P) @ M[:, :3]
        const[:, 3] = sign * t_flat[border].sum(axis=1)
        self._const = const.astype(dt)
        # Preallocated buffers: nothing is allocated per frame but each camera's gathered
        # blocks.  The clipped grey values stay uint8 per camera (no cast inside the gather)
        # and are cast to the moments' type once, for every camera together.
        self._clipped = np.empty((R, hb, wb), dtype=np.uint8)
        self._X = np.zeros((R, P), dtype=dt)
        self._blocks = self._X.reshape(R, hb, wb)
        self._per_camera = tuple(
            (
                c,
                self._views[c][0],
                self._views[c][1],
                self._starts[s:e],
                self._t[s:e].reshape(e - s, P),
                self._clipped[s:e].reshape(e - s, P),
            )
            for c, (s, e) in enumerate(self._slices)
            if s != e
        )
        self._raw = np.empty((R, 4), dtype=dt)
        self._raw_m3 = self._raw[:, 3]
        self._product = self._raw if self._pick is None else np.empty((R, M.shape[1]), dt)
        self._window_shape = (hb, wb)
        self.sums = np.empty((R, 4))
        self._s0_view = self.sums[:, 0]  # views made once, not per frame
        self._s0_column = self.sums[:, 0:1]
        self._s12_view = self.sums[:, 1:3]
        self._m3_view = self.sums[:, 3]
        self._inv = np.empty((R, 1))
        self._ok = np.empty(R, dtype=bool)
        self._ok_column = self._ok[:, None]
        self._tmp = np.empty(R)
        self.uv = np.zeros((R + 1, 2))
        self._uv = self.uv[:R]
        self.moments_array = np.empty((R, 4))
        """``(R, 4)`` moments of the last :meth:`measure` (see there)."""
        self._native: NativeFrame | None = None

    def attach_native(self, targets: LinearisedIntersections, transfer: PointTransfer) -> bool:
        """Let :meth:`compute` run the native frame kernel (:mod:`spg.imaging.monitor_kernel`)
        for these targets and this point transfer, when the library is loaded.

        Returns
        -------
        bool
            True when the native kernel is attached, False when the numpy path stays
            (:func:`spg.native.status` says why).
        """
        self._native = native_frame(self, targets, transfer)
        return self._native is not None

    @property
    def native(self) -> bool:
        """Whether :meth:`compute` runs the native frame kernel."""
        return self._native is not None

    @property
    def image_shapes(self) -> tuple[tuple[int, int], ...]:
        """``(rows, columns)`` of each camera's image, rig order."""
        return tuple(self._shapes)

    @property
    def window_shape(self) -> tuple[int, int]:
        """``(rows, columns)`` of the padded window block."""
        return self._window_shape

    def compute(self, images: Sequence[NDArray[np.uint8]]) -> None:
        """Centre every trusted window of one frame (one image per camera, rig order).

        Fills :attr:`sums` and :attr:`uv` (see the class notes).  With the native kernel
        attached (:meth:`attach_native`) one call does this frame's intersection and point
        transfer too; :meth:`LinearisedIntersections.solve` and :meth:`PointTransfer.update`
        then hand its results on.

        Raises
        ------
        ShapeError
            An image of the wrong shape or type, or not C-contiguous.
        """
        kernel = self._native
        if kernel is not None:
            kernel(images)
            return
        check_images(images, self._shapes)  # every camera's image, also one without a ray
        clip = np.maximum if self._bright else np.minimum
        row = self._row_item
        for c, shape, strides, starts, t, out in self._per_camera:
            # Every block of this frame's pixels as one strided view (no copy), one gather of
            # whole blocks (their rows as items), clipped at each pixel's threshold (§4.3.1):
            # max(g, t) for bright targets.  Outside its window a pixel's threshold is 255
            # (bright) or 0 (dark), so that it is clipped to a constant and weighs nothing.
            blocks = np.ndarray(shape, row, images[c], 0, strides)[starts]
            clip(blocks.view(_UINT8), t, out=out)
        X = self._X
        np.copyto(self._blocks, self._clipped)  # exact: integers 0-255
        np.matmul(X, self._M, out=self._product)  # the moments and the border weights
        if self._pick is not None:  # each ray's own ring column
            self._product.take(self._pick, out=self._raw)
        elif self._ring_mask is not None:  # many distinct rings: one dot product per ray
            np.einsum("rp,rp->r", X, self._ring_mask, out=self._raw_m3)
        # Σ(max(g, t) − t)·m = Σmax(g, t)·m − Σt·m: the threshold's part is a constant.
        sums = self.sums
        np.subtract(self._raw, self._const, out=sums)
        uv = self._uv
        inv = self._inv
        if _largest(self._m3_view) == 0.0 and _smallest(self._s0_view) > 0.0:
            np.divide(1.0, self._s0_column, out=inv)  # every ray trusted (the common frame)
        else:
            # Trusted: S0 > 0 and no border weight (S0 ≤ 255·h·w ≪ 1e30, m3 ≥ 1 when not 0).
            np.multiply(self._m3_view, 1e30, out=self._tmp)
            np.greater(self._s0_view, self._tmp, out=self._ok)
            inv.fill(math.nan)
            np.divide(1.0, self._s0_column, out=inv, where=self._ok_column)
        np.multiply(self._s12_view, inv, out=uv)  # the centroid from the block's centre, pixels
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
