"""The monitoring loop's per-frame work in one native call (§8.5): every window centred
(§4.3.1), every target's linearised intersection and the tumour and entry points' transfer.

:class:`NativeFrame` fills a plan once — pointers to the buffers of a
:class:`~spg.imaging.window_centring.WindowCentring`, a
:class:`~spg.geometry.monitoring.LinearisedIntersections` and a
:class:`~spg.geometry.monitoring.PointTransfer`, each checked once for dtype, C-contiguity,
shape and index bounds (the ray table and the slots as private read-only copies, so that what
C indexes by is what was checked; every array pointed at kept alive by the kernel) — then per
frame checks the images (shape, ``uint8``, C-contiguous), sets their pointers and makes one
call of ``spg_monitor_frame`` (``spg/native/monitor.c``, no allocation; a second thread
calling while a frame is in the GIL-free call is refused).  The loop keeps its three steps:
:meth:`WindowCentring.compute` runs the kernel when one is attached
(:meth:`WindowCentring.attach_native`, done by the monitoring set-up when
:func:`spg.native.library` is loaded); :meth:`LinearisedIntersections.solve` and
:meth:`PointTransfer.update` then find their results made for this very frame (the kernel's
buffers, marked after a successful call and consumed once) and only hand them on.  The kernel
writes the buffers the numpy path writes — ``sums``, ``uv``, ``displacement``, ``residual``,
``distance_sq`` and the fit — so every check after it (tolerance, window mass, ray
consistency, the first failing target and its reason) reads them unchanged, and an exception
injected into any of the three steps still drops the permit.

The numpy path stays the reference and the fallback (no compiler at install, ``SPG_NATIVE=0``).
The two agree exactly in ``sums`` (integer sums, exact on both paths) and in ``uv`` (the same
floating-point operations in the same order; the library is compiled in ISO C mode, so
without contraction into fused multiply-adds).  The intersection's ``3 + 2n`` dot products of
``2n`` terms may be summed in another order by numpy's matrix product (OpenBLAS), so
``displacement`` and ``residual`` may differ in the last bits (tested to 1e-12 relative); a NaN
``uv`` propagates on both (an absent or edge ray makes its target's displacement NaN, a hold).
The point transfer is :func:`~spg.geometry.rotation.proper_rotation_floats` operation for
operation on a cross-covariance summed in another order than numpy's product: equal to about
1e-12 relative; where Horn's form declines, both take :meth:`PointTransfer.update`'s SVD.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Sequence
from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from spg import native
from spg.errors import ShapeError
from spg.geometry.monitoring import LinearisedIntersections, PointTransfer


class CentringBuffers(Protocol):
    """What the kernel reads of :class:`spg.imaging.window_centring.WindowCentring` (a
    protocol, so that the centring can import this module).
    """

    rays: tuple[Any, ...]
    native_rays: NDArray[np.int64]
    native_geometry: NDArray[np.float64]
    sums: NDArray[np.float64]
    uv: NDArray[np.float64]
    bright: bool

    @property
    def image_shapes(self) -> tuple[tuple[int, int], ...]: ...


__all__ = ["NativeFrame", "check_images", "native_frame"]

_UINT8 = np.dtype(np.uint8)
_RAY_COLUMNS = 12
_address = ctypes.addressof
_first_byte = ctypes.c_char.from_buffer
_ERRORS = {
    -1.0: "a window lies outside its camera's image",
    -2.0: "a target's ray slot is out of range",
    -3.0: "the plan is empty or beyond its sizes",
}


class _Plan(ctypes.Structure):
    """``spg_monitor_plan`` of monitor.c (every field 64 bits: no padding)."""

    _fields_ = [
        ("n_cameras", ctypes.c_int64),
        ("n_rays", ctypes.c_int64),
        ("n_targets", ctypes.c_int64),
        ("n_slots", ctypes.c_int64),
        ("bright", ctypes.c_int64),
        ("heights", ctypes.c_void_p),
        ("widths", ctypes.c_void_p),
        ("images", ctypes.c_void_p),
        ("rays", ctypes.c_void_p),
        ("geometry", ctypes.c_void_p),
        ("sums", ctypes.c_void_p),
        ("uv", ctypes.c_void_p),
        ("slots", ctypes.c_void_p),
        ("operators", ctypes.c_void_p),
        ("y", ctypes.c_void_p),
        ("distance_sq", ctypes.c_void_p),
        ("n_points", ctypes.c_int64),
        ("transfer", ctypes.c_void_p),
        ("cross0", ctypes.c_void_p),
        ("points", ctypes.c_void_p),
        ("fitted", ctypes.c_void_p),
    ]


def _declare(lib: ctypes.CDLL) -> Any:
    """The kernel's entry point, its argtypes and restype declared (once per library)."""
    frame = lib.spg_monitor_frame
    if getattr(frame, "restype", None) is not ctypes.c_double:
        lib.spg_monitor_plan_size.restype = ctypes.c_int64
        lib.spg_monitor_plan_size.argtypes = []
        lib.spg_monitor_ray_columns.restype = ctypes.c_int64
        lib.spg_monitor_ray_columns.argtypes = []
        frame.argtypes = [ctypes.c_void_p]
        frame.restype = ctypes.c_double
    return frame


def _pointer(array: NDArray[Any], dtype: Any, shape: tuple[int, ...], name: str) -> int:
    """The data pointer of a buffer the kernel reads or writes, after checking it."""
    if array.dtype != np.dtype(dtype) or array.shape != shape or not array.flags.c_contiguous:
        raise ShapeError(
            f"native monitoring kernel: {name} is {array.shape} {array.dtype}"
            f"{'' if array.flags.c_contiguous else ' (not C-contiguous)'}; "
            f"{shape} {np.dtype(dtype)} C-contiguous expected"
        )
    if not array.flags.aligned:
        raise ShapeError(f"native monitoring kernel: {name} is not aligned")
    return int(array.ctypes.data)


def check_images(images: Sequence[NDArray[np.uint8]], shapes: Sequence[tuple[int, int]]) -> None:
    """Refuse a frame whose camera ``c`` image is not ``shapes[c]`` C-contiguous uint8 (both
    kernels' per-frame check).

    Raises
    ------
    ShapeError
        Naming the first such camera.
    """
    for c in range(len(shapes)):
        image = images[c]
        if image.shape != shapes[c] or image.dtype != _UINT8 or not image.flags.c_contiguous:
            raise ShapeError(
                f"camera {c} delivered a {image.shape} {image.dtype} image; "
                f"{shapes[c]} uint8 expected (C-contiguous)"
            )


class NativeFrame:
    """One frame's centring, intersection and point transfer in one call of
    ``spg_monitor_frame`` (see the module notes).

    Raises
    ------
    ShapeError
        At construction, when a buffer has the wrong type, shape or layout, a window is not
        inside its image or a ray slot is out of range; per frame, when an image is not the
        camera's shape, ``uint8`` and C-contiguous.
    RuntimeError
        When the library's plan layout is not this binding's (a library from other sources);
        per frame, when the kernel refuses its plan or another thread is in a call.
    """

    native = True

    def __init__(
        self,
        centring: CentringBuffers,
        targets: LinearisedIntersections,
        transfer: PointTransfer,
        lib: ctypes.CDLL,
    ) -> None:
        self._frame = _declare(lib)
        if ctypes.sizeof(ctypes.c_void_p) != 8 or lib.spg_monitor_plan_size() != ctypes.sizeof(
            _Plan
        ):
            raise RuntimeError("native monitoring kernel: the plan's layout does not match")
        if lib.spg_monitor_ray_columns() != _RAY_COLUMNS:
            raise RuntimeError("native monitoring kernel: the ray table's layout does not match")
        shapes = centring.image_shapes
        C = len(shapes)
        R = len(centring.rays)
        K = len(targets)
        slots = targets.ray_slots
        n = slots.shape[1]
        self._shapes = shapes
        self._n_cameras = C
        # Private, read-only copies of the tables that hold indices: the kernel reads exactly
        # what was checked here, whatever happens later to the centring's or the targets' own.
        rays = np.array(centring.native_rays, dtype=np.int64, order="C")
        rays.flags.writeable = False
        slots = np.array(slots, dtype=np.intp, order="C")
        slots.flags.writeable = False
        heights = np.array([h for h, _ in shapes], dtype=np.int64)
        widths = np.array([w for _, w in shapes], dtype=np.int64)
        cameras = rays[:, 0]
        if (
            rays.shape != (R, _RAY_COLUMNS)
            or (cameras < 0).any()
            or (cameras >= C).any()
            or (rays[:, 1] < 0).any()
            or (rays[:, 2] < rays[:, 1]).any()
            or (rays[:, 2] >= heights[np.clip(cameras, 0, C - 1)]).any()
            or (rays[:, 3] < 0).any()
            or (rays[:, 4] < rays[:, 3]).any()
            or (rays[:, 4] >= widths[np.clip(cameras, 0, C - 1)]).any()
            or (rays[:, 11] < 0).any()
            or (rays[:, 11] > 255).any()
            or _beyond_limits(rays)
            # centres and half sizes near the window (monitor.c's overflow bounds)
            or (np.abs(rays[:, 1:2] - rays[:, [5, 7]]) >= 2**20).any()
            or (np.abs(rays[:, 3] - rays[:, 8]) >= 2**20).any()
            or (rays[:, 9:11] < 0).any()
            or (rays[:, 9:11] >= 2**20).any()
        ):
            raise ShapeError(
                "native monitoring kernel: a window lies outside its image "
                "(or is 1024 pixels or more)"
            )
        if (slots < 0).any() or (slots > R).any():
            raise ShapeError("native monitoring kernel: a ray slot is out of range")
        # Every array the plan points at is kept here, so that its buffer lives as long as the
        # plan (also when the centring that made it is gone: native_frame returns the kernel).
        self._rays = rays
        self._slots = slots
        self._keep = (
            heights,
            widths,
            centring.native_geometry,
            centring.sums,
            centring.uv,
            targets.operators,
            targets.stacked,
            targets.distance_sq,
        )
        self._pointers = (ctypes.c_void_p * C)()
        plan = _Plan()
        plan.n_cameras = C
        plan.n_rays = R
        plan.n_targets = K
        plan.n_slots = n
        plan.bright = 1 if centring.bright else 0
        plan.heights = _pointer(heights, np.int64, (C,), "heights")
        plan.widths = _pointer(widths, np.int64, (C,), "widths")
        plan.images = ctypes.addressof(self._pointers)
        plan.rays = _pointer(rays, np.int64, (R, _RAY_COLUMNS), "the ray table")
        plan.geometry = _pointer(centring.native_geometry, np.float64, (R, 4), "the ray geometry")
        plan.sums = _pointer(centring.sums, np.float64, (R, 4), "sums")
        plan.uv = _pointer(centring.uv, np.float64, (R + 1, 2), "uv")
        plan.slots = _pointer(slots, np.intp, (K, n), "ray_slots")
        plan.operators = _pointer(targets.operators, np.float64, (K, 3 + 2 * n, 2 * n), "Q")
        plan.y = _pointer(targets.stacked, np.float64, (K, 3 + 2 * n, 1), "the solution")
        plan.distance_sq = _pointer(targets.distance_sq, np.float64, (K,), "distance_sq")
        reference, cross0, points = transfer.plan
        P = points.shape[0]
        self._fitted = np.zeros(13 + P)
        self._transfer_keep = (reference, cross0, points)
        plan.n_points = P
        plan.transfer = _pointer(reference, np.float64, (K, 4), "the transfer's reference")
        plan.cross0 = _pointer(cross0, np.float64, (10,), "H0")
        plan.points = _pointer(points, np.float64, (P, 3), "the points")
        plan.fitted = _pointer(self._fitted, np.float64, (13 + P,), "the fit")
        self._transfer = transfer
        self._targets = targets
        self._uv = centring.uv
        self._fit = (targets.displacement, self._fitted)
        if np.dtype(np.intp).itemsize != 8:
            raise RuntimeError("native monitoring kernel: needs a 64-bit platform")
        self._plan = plan
        self._plan_address = ctypes.addressof(plan)
        self._busy = threading.Lock()

    def __call__(self, images: Sequence[NDArray[np.uint8]]) -> float:
        """Centre, intersect and transfer one frame; the largest squared displacement, mm²
        (NaN: a hold).

        Raises
        ------
        ShapeError
            An image of the wrong shape or type, or not C-contiguous.
        """
        # The call releases the GIL: a second caller meanwhile would repoint the image table
        # and rewrite the buffers under the first, so it is refused (never waited for).
        if not self._busy.acquire(blocking=False):
            raise RuntimeError(
                "native monitoring kernel: called from another thread while a frame is in it"
            )
        try:
            targets = self._targets
            transfer = self._transfer
            targets.kernel_uv = None  # nothing of this frame is trusted until the kernel returned
            transfer.kernel_fit = None
            shapes = self._shapes
            pointers = self._pointers
            for c in range(self._n_cameras):
                image = images[c]
                if (
                    image.shape != shapes[c]
                    or image.dtype != _UINT8
                    or not image.flags.c_contiguous
                ):
                    check_images(images, shapes)  # raises, naming the camera
                try:  # the address of a writable image's first byte, 4 times quicker than .ctypes
                    pointers[c] = _address(_first_byte(cast(Any, image)))
                except TypeError:  # a read-only image
                    pointers[c] = image.ctypes.data
            largest = self._frame(self._plan_address)
            if largest < 0.0:
                raise RuntimeError(f"native monitoring kernel: {_ERRORS.get(largest, largest)}")
            targets.kernel_uv = self._uv  # solve(uv) of this uv is done: see there
            transfer.kernel_fit = self._fit  # update(displacement) likewise
            return float(largest)
        finally:
            self._busy.release()


def _beyond_limits(rays: NDArray[np.int64]) -> bool:
    """Whether a window of the ray table is 1024 pixels or more (the kernel's 16-bit offsets)."""
    return bool(
        (rays[:, 2] - rays[:, 1] >= 1024).any()
        or (rays[:, 4] - rays[:, 3] >= 1024).any()
        or (np.abs(rays[:, 3:5] - rays[:, 6:7]) >= 1024).any()
    )


def native_frame(
    centring: CentringBuffers, targets: LinearisedIntersections, transfer: PointTransfer
) -> NativeFrame | None:
    """The native frame kernel for these objects, or None when :func:`spg.native.library` is
    not loaded (``spg.native.status()`` says why) or a window is beyond the kernel's limits
    (1024 pixels or more, ``WindowConfig.max_half_px`` ≥ 512): the numpy path then runs.
    """
    lib = native.library()
    if lib is None or _beyond_limits(np.asarray(centring.native_rays, dtype=np.int64)):
        return None
    return NativeFrame(centring, targets, transfer, lib)
