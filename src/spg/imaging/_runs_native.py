"""The native one-pass search (``src/spg/native/search.c``): threshold, runs, union, sums.

The C kernel reads the grey image once, row by row: it thresholds, cuts the target pixels into
runs, joins them into 8-connected components by union-find and adds up every component's
§4.3.1 centring sums, without a binary image, a pixel list or a label image.  Its table of
components (:func:`label_table`) becomes :func:`spg.imaging.runs.label_image`'s
:class:`~spg.imaging.runs.Components`, the same as :func:`spg.imaging.runs.label_components`
gives on the thresholded image (the numpy reference; the tests compare the two): every sum is of
whole numbers, exact in int64 and converted once to float64, so the figures are equal bit for bit.

Buffers: two rows of runs, the union-find parents and the per-label table, kept per thread and
per image width.  An image needing more labels than the table holds (noise, a very low
threshold) is reported by the kernel with the count it needs, and labelled again with buffers of
that size up to :data:`MAX_LABELS`; beyond that :func:`label_table` returns None and the caller
uses the numpy path.
"""

from __future__ import annotations

import ctypes
import threading

import numpy as np
from numpy.typing import NDArray

from spg import native

__all__ = [
    "COLUMNS",
    "MAX_LABELS",
    "MAX_PAIRS",
    "MAX_PIXELS",
    "MAX_SIDE",
    "available",
    "label_table",
    "touching_table",
]

#: The most labels a retry allocates for (88 bytes each: about 92 MB).
MAX_LABELS = 1 << 20

#: The most touching pairs :func:`touching_table` allocates for before leaving them to numpy.
MAX_PAIRS = 1 << 22
_PAIRS_PER_BOX = 4  # the first try's room

#: Labels the per-thread table holds before a retry: one per this many pixels, at least
#: :data:`_MIN_LABELS`.
_PIXELS_PER_LABEL = 256
_MIN_LABELS = 4096

#: The largest image the kernel labels (search.c's MAX_SIDE and MAX_PIXELS, which keep its sums
#: exact in int64); a larger one takes the numpy path.
MAX_SIDE = 1 << 20
MAX_PIXELS = 1 << 34

#: The table's columns, in order.
COLUMNS = (
    "left",
    "top",
    "width",
    "height",
    "area",
    "sum",
    "sum_x",
    "sum_y",
    "plain_x",
    "plain_y",
    "peak",
)
_COLUMNS = len(COLUMNS)
_OVERFLOW, _BAD_ARGS = -1, -2

_c_int64_p = ctypes.POINTER(ctypes.c_int64)


class _Kernel:
    """The bound C function, its argument types declared once."""

    def __init__(self, lib: ctypes.CDLL) -> None:
        lib.spg_search_columns.restype = ctypes.c_int
        lib.spg_search_columns.argtypes = []
        if lib.spg_search_columns() != _COLUMNS:
            raise RuntimeError("the native search kernel's table layout differs from this module's")
        lib.spg_search_scratch.restype = ctypes.c_int64
        lib.spg_search_scratch.argtypes = [ctypes.c_int64]
        fn = lib.spg_search_label
        fn.restype = ctypes.c_int64
        fn.argtypes = [
            ctypes.c_void_p,  # grey
            ctypes.c_int64,  # height
            ctypes.c_int64,  # width
            ctypes.c_int64,  # stride
            ctypes.c_int,  # threshold
            ctypes.c_int,  # dark
            ctypes.c_void_p,  # scratch (int32)
            ctypes.c_int64,  # scratch length
            ctypes.c_void_p,  # parent (int32)
            ctypes.c_void_p,  # table (int64, capacity × 11)
            ctypes.c_int64,  # capacity
            ctypes.c_void_p,  # needed (int64)
        ]
        self.label = fn
        self.scratch_len = lib.spg_search_scratch
        pairs = lib.spg_search_touching
        pairs.restype = ctypes.c_int64
        pairs.argtypes = [
            ctypes.c_void_p,  # boxes (int64, count × 4)
            ctypes.c_int64,  # count
            ctypes.c_void_p,  # out_i (int64)
            ctypes.c_void_p,  # out_j (int64)
            ctypes.c_int64,  # capacity
            ctypes.c_void_p,  # needed (int64)
        ]
        self.touching = pairs


class _Buffers:
    """Pre-allocated buffers for one image width and label capacity, their pointers cached."""

    def __init__(self, kernel: _Kernel, width: int, capacity: int) -> None:
        self.width = width
        self.capacity = capacity
        self.scratch = np.empty(max(int(kernel.scratch_len(width)), 1), dtype=np.int32)
        self.parent = np.empty(max(capacity, 1), dtype=np.int32)
        self.table = np.empty((max(capacity, 1), _COLUMNS), dtype=np.int64)
        self.needed = np.zeros(1, dtype=np.int64)
        self.pointers = (
            self.scratch.ctypes.data,
            self.scratch.size,
            self.parent.ctypes.data,
            self.table.ctypes.data,
            capacity,
            self.needed.ctypes.data,
        )


_kernel: _Kernel | None = None
_kernel_lock = threading.Lock()
_local = threading.local()


def _bound() -> _Kernel | None:
    global _kernel
    if _kernel is None:
        lib = native.library()
        if lib is None:
            return None
        with _kernel_lock:
            if _kernel is None:
                _kernel = _Kernel(lib)
    return _kernel


def available() -> bool:
    """Whether the native search runs in this process (see :func:`spg.native.status`)."""
    return _bound() is not None


def _buffers(kernel: _Kernel, width: int, capacity: int) -> _Buffers:
    cached: _Buffers | None = getattr(_local, "buffers", None)
    if cached is None or cached.width != width or cached.capacity < capacity:
        cached = _Buffers(kernel, width, capacity)
        _local.buffers = cached
    return cached


def _run(
    kernel: _Kernel, grey: NDArray[np.uint8], t: int, dark: bool, buffers: _Buffers
) -> tuple[int, int]:
    height, width = grey.shape
    count = int(
        kernel.label(
            grey.ctypes.data, height, width, grey.strides[0], t, int(dark), *buffers.pointers
        )
    )
    return count, int(buffers.needed[0])


def label_table(grey: NDArray[np.uint8], threshold: int, dark: bool) -> NDArray[np.int64] | None:
    """Every component of ``grey ≥ t`` (``≤ t`` when ``dark``) with its sums, in scan order.

    Parameters
    ----------
    grey : (H, W) uint8
        Rows may be strided (a crop); any other layout is copied first.
    threshold : int
        t, 0-255.
    dark : bool
        Dark targets: ``g ≤ t`` with weights ``t − g`` and the minimum as the peak.

    Returns
    -------
    (K, 11) int64 or None
        One row per component, the columns :data:`COLUMNS`: the caller's own copy (the kernel
        writes into a buffer this thread reuses on its next call, so a view of it would change
        under a caller keeping the result); None when the library is absent, the image is
        larger than :data:`MAX_SIDE` a side or :data:`MAX_PIXELS`, or it needs more than
        :data:`MAX_LABELS` labels.

    Raises
    ------
    ValueError
        For an array that is not a non-empty 2-D uint8 image, or a threshold outside 0-255.
    """
    kernel = _bound()
    if kernel is None:
        return None
    if not isinstance(grey, np.ndarray) or grey.dtype != np.uint8 or grey.ndim != 2:
        raise ValueError("the native search needs a 2-D uint8 array")
    if grey.size == 0:
        raise ValueError(f"the native search needs a non-empty image, got shape {grey.shape}")
    if not 0 <= threshold <= 255:
        raise ValueError(f"threshold must be 0-255, got {threshold}")
    height, width = grey.shape
    if height > MAX_SIDE or width > MAX_SIDE or height * width > MAX_PIXELS:
        return None
    if grey.strides[1] != 1 or grey.strides[0] < grey.shape[1]:
        grey = np.ascontiguousarray(grey)
    capacity = max(_MIN_LABELS, height * width // _PIXELS_PER_LABEL)
    buffers = _buffers(kernel, width, capacity)
    count, needed = _run(kernel, grey, threshold, dark, buffers)
    if count == _OVERFLOW:
        if needed > MAX_LABELS:
            return None
        buffers = _Buffers(kernel, width, needed)  # once, for this image: not kept
        count, needed = _run(kernel, grey, threshold, dark, buffers)
    if count < 0:
        raise RuntimeError(f"the native search kernel refused its arguments (code {count})")
    return buffers.table[:count].copy()


def touching_table(boxes: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """The blocks' touching pairs by a sweep down their tops, or None for the numpy path.

    The same pairs as :func:`spg.imaging._pairs.touching_pairs` (perhaps in another order), for
    blocks in scan order (tops non-decreasing); None when the library is absent, the tops are
    out of order, a coordinate is beyond ±2⁶¹ (the kernel's sums would overflow), or there are
    more than :data:`MAX_PAIRS` pairs.

    Parameters
    ----------
    boxes : (K, 4) int64
        Blocks ``(left, top, width, height)``.
    """
    kernel = _bound()
    if kernel is None:
        return None
    if boxes.dtype != np.int64 or boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(
            f"the native pairs need (K, 4) int64 blocks, got {boxes.dtype} {boxes.shape}"
        )
    boxes = np.require(boxes, requirements=["C", "A"])  # C reads an aligned int64*
    count = boxes.shape[0]
    needed = np.zeros(1, dtype=np.int64)
    capacity = _PAIRS_PER_BOX * count + 64
    for _ in range(2):
        out = np.empty((2, capacity), dtype=np.int64)
        found = int(
            kernel.touching(
                boxes.ctypes.data, count, out[0].ctypes.data, out[1].ctypes.data, capacity,
                needed.ctypes.data,
            )
        )  # fmt: skip
        if found >= 0:
            return out[0, :found], out[1, :found]
        if found != _OVERFLOW or int(needed[0]) > MAX_PAIRS:
            return None
        capacity = int(needed[0])
    return None
