"""Target search on the binary image (§4.3.1): the thesis' chain-code routine and a fast path.

Both routines take the binary view (non-zero = target pixel) and return the *extent* of every
target — its bounding block ``(left, top, width, height)`` in pixels — in the order the thesis'
row-by-row scan meets them (by the raster index of each target's top-left pixel).

The thesis routine (:func:`search_chaincode`)
    Scan row by row for the first target pixel; follow the target's edge by 8-direction chain
    coding (Fig. 4.3: 1 = up, then clockwise to 8 = up-left); the first search looks towards 2,
    and after a step in direction 1-2, 3-4, 5-6 or 7-8 the next search starts at 8, 2, 4 or 6
    respectively; the edge is complete when the step returns to the starting pixel.  The extent
    accumulates over the edge pixels; the target's bounding block is then erased (written to
    zero) so it is not met again, and targets whose extent is below or above the preset sizes are
    discarded.

The fast paths
    :func:`search_components` labels the 8-connected components by runs
    (:func:`spg.imaging.runs.label_image`: the foreground pixels cut into row runs, runs
    joined to the runs they touch in the row above, with no label image and no Python work per
    target — in one native pass over the rows where the library is loaded, else in numpy, with
    OpenCV's own labelling with statistics only for binaries with very many runs, where it is
    cheaper) and takes each component's bounding box.  :func:`spg.imaging.detect.detect`
    gets the targets' centring sums from the same pass, which makes it the default and the
    fastest path.  :func:`search_contours` follows the components' outer borders with
    ``cv2.findContours`` — chain coding again, in a well-kept library.  (In the OpenCV build we
    use, ``connectedComponentsWithStats`` is pathologically slow on sparse binaries, and the
    plain ``connectedComponents`` writes a label for every pixel.)

Where they agree, and where they cannot
    For targets whose extents are apart — every real target image — all three give the same
    extents, hence (through :mod:`spg.imaging.centroid`) the same centres; the tests prove it.
    The fast paths differ from the thesis' routine, by design, where it has quirks: a
    component reached twice through its starting pixel (two lobes joined only there, as in a
    one-pixel-thin diagonal sliver) is traced only up to the first return, and the block
    erasure also erases or cuts any other target inside or across the block.  The fast paths
    drop components lying wholly inside an earlier target's block, as the erasure would, but
    keep crossing ones whole, and :mod:`spg.imaging.detect` flags targets whose extents touch
    or overlap as ``MERGED``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError, ShapeError
from spg.imaging._pairs import pairs_by_column
from spg.imaging.methods import SearchMethod
from spg.imaging.runs import Components, label_image

__all__ = [
    "EdgeTrace",
    "Extents",
    "SearchMethod",
    "SizeGate",
    "search",
    "search_chaincode",
    "search_components",
    "search_contours",
    "select_components",
    "trace_edge",
]

BoxArray = NDArray[np.int64]


@dataclass(frozen=True)
class SizeGate:
    """Preset target sizes (§4.3.1): extents outside these are discarded as non-targets.

    Parameters
    ----------
    min_width, min_height : int
        Smallest accepted extent in pixels (columns, rows).
    max_width, max_height : int or None
        Largest accepted extent; ``None`` for no upper limit.
    """

    min_width: int = 1
    min_height: int = 1
    max_width: int | None = None
    max_height: int | None = None

    def __post_init__(self) -> None:
        for name in ("min_width", "min_height"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise InputError(
                    f"must be a positive whole number of pixels, got {value}", field=name
                )
        for name, low in (("max_width", self.min_width), ("max_height", self.min_height)):
            value = getattr(self, name)
            if value is None:
                continue
            if not isinstance(value, int | np.integer) or value < low:
                raise InputError(
                    f"must be a whole number of pixels ≥ the minimum ({low}), got {value}",
                    field=name,
                )

    @classmethod
    def from_sizes(
        cls, min_size: tuple[int, int] = (1, 1), max_size: tuple[int, int] | None = None
    ) -> SizeGate:
        """Build from ``(width, height)`` pairs, as on the command line."""
        if max_size is None:
            return cls(int(min_size[0]), int(min_size[1]))
        return cls(int(min_size[0]), int(min_size[1]), int(max_size[0]), int(max_size[1]))

    def accepts(self, widths: NDArray[np.int64], heights: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Boolean mask of the extents that pass the gate."""
        ok = (widths >= self.min_width) & (heights >= self.min_height)
        if self.max_width is not None:
            ok &= widths <= self.max_width
        if self.max_height is not None:
            ok &= heights <= self.max_height
        return ok


@dataclass(frozen=True)
class Extents:
    """Targets found by a search, in scan order.

    Attributes
    ----------
    boxes : (K, 4) ndarray of int64
        Accepted extents ``(left, top, width, height)``, pixels.
    rejected : (M, 4) ndarray of int64
        Extents discarded by the size gate.
    method : SearchMethod
    """

    boxes: BoxArray
    rejected: BoxArray
    method: SearchMethod


@dataclass(frozen=True)
class EdgeTrace:
    """One target's edge as chain codes (Fig. 4.3-4.4).

    Attributes
    ----------
    start : (int, int)
        ``(column, row)`` of the first (top-left) target pixel.
    codes : tuple of int
        Directions 1-8 of the successive steps along the edge.
    start_directions : tuple of int
        The direction each step's search began at (2 for the first step, then the §4.3.1 rule).
    box : (int, int, int, int)
        Extent ``(left, top, width, height)`` accumulated over the edge pixels.
    closed : bool
        True when the trace returned to its start (always, for a finite image; kept as a check).
    """

    start: tuple[int, int]
    codes: tuple[int, ...]
    start_directions: tuple[int, ...]
    box: tuple[int, int, int, int]
    closed: bool


# Fig. 4.3: direction d → (Δrow, Δcolumn); 1 is up, then clockwise.
_DROW = (0, -1, -1, 0, 1, 1, 1, 0, -1)
_DCOL = (0, 0, 1, 1, 1, 0, -1, -1, -1)
# §4.3.1: after a step towards 1-2 search from 8, 3-4 → 2, 5-6 → 4, 7-8 → 6.
_NEXT_START = (0, 8, 8, 2, 2, 4, 4, 6, 6)
# The clockwise search order from each starting direction.
_ORDER = tuple(tuple((s - 1 + k) % 8 + 1 for k in range(8)) for s in range(9))
_FIRST_START = 2


def _as_binary(binary: NDArray[np.generic]) -> NDArray[np.uint8]:
    array = np.asarray(binary)
    if array.ndim != 2:
        raise ShapeError(f"binary must be a 2-D image, got shape {array.shape}")
    if array.size == 0:
        raise InputError("is empty", field="binary")
    if array.dtype == np.uint8:
        return np.ascontiguousarray(array, dtype=np.uint8)
    return np.ascontiguousarray(array != 0, dtype=np.uint8)


def _buffer(padded: NDArray[np.uint8]) -> memoryview:
    """A flat byte view of the (contiguous) padded binary: fast element access in the trace."""
    return memoryview(padded.reshape(-1).data)


def _trace(
    flat: memoryview,
    start: int,
    stride: int,
    max_steps: int,
    record: bool,
) -> tuple[int, int, int, int, list[int], list[int], bool]:
    """Chain-code the edge from padded flat index ``start``; extent relative to the start pixel."""
    offsets = [_DROW[d] * stride + _DCOL[d] for d in range(9)]
    codes: list[int] = []
    starts: list[int] = []
    r = c = r_min = r_max = c_min = c_max = 0
    current = start
    first = _FIRST_START
    for _ in range(max_steps):
        for d in _ORDER[first]:
            nxt = current + offsets[d]
            if flat[nxt]:
                break
        else:
            return r_min, r_max, c_min, c_max, codes, starts, True  # an isolated pixel
        if record:
            codes.append(d)
            starts.append(first)
        current = nxt
        r += _DROW[d]
        c += _DCOL[d]
        if r < r_min:
            r_min = r
        elif r > r_max:
            r_max = r
        if c < c_min:
            c_min = c
        elif c > c_max:
            c_max = c
        if current == start:
            return r_min, r_max, c_min, c_max, codes, starts, True
        first = _NEXT_START[d]
    return r_min, r_max, c_min, c_max, codes, starts, False


def _padded(binary: NDArray[np.uint8]) -> NDArray[np.uint8]:
    # One pixel of background all round, so every neighbour lookup stays inside the buffer.
    return np.asarray(
        cv2.copyMakeBorder(binary, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0), dtype=np.uint8
    )


def trace_edge(binary: NDArray[np.generic], column: int, row: int) -> EdgeTrace:
    """Chain-code one target's edge from its top-left pixel ``(column, row)`` (Fig. 4.3-4.4).

    The pixel must be a target pixel with no target pixel before it in its row or in the row
    above it within reach (as the row scan guarantees for the first pixel found).
    """
    b = _as_binary(binary)
    h, w = b.shape
    if not (0 <= row < h and 0 <= column < w) or not b[row, column]:
        raise InputError(
            f"({column}, {row}) is not a target pixel of the binary image", field="start"
        )
    padded = _padded(b)
    stride = w + 2
    start = (row + 1) * stride + column + 1
    max_steps = 4 * int(np.count_nonzero(b)) + 8
    r0, r1, c0, c1, codes, starts, closed = _trace(_buffer(padded), start, stride, max_steps, True)
    box = (column + c0, row + r0, c1 - c0 + 1, r1 - r0 + 1)
    return EdgeTrace((column, row), tuple(codes), tuple(starts), box, closed)


def search_chaincode(binary: NDArray[np.generic], gate: SizeGate | None = None) -> Extents:
    """The thesis' search (§4.3.1): row scan, chain-coded edge, block erasure, size gate.

    Parameters
    ----------
    binary : (H, W) array
        The thresholded image; non-zero pixels are target pixels.  Not modified.
    gate : SizeGate, optional
        Preset sizes; default accepts every extent.

    Returns
    -------
    Extents
    """
    gate = gate or SizeGate()
    padded = _padded(_as_binary(binary))
    stride = padded.shape[1]
    points = cv2.findNonZero(padded)  # (N, 1, 2) of (x, y) in raster order, or None
    boxes: list[tuple[int, int, int, int]] = []
    if points is not None:
        pts = points.reshape(-1, 2).astype(np.int64)
        order = (pts[:, 1] * stride + pts[:, 0]).tolist()
        flat = _buffer(padded)
        max_steps = 4 * len(order) + 8
        for p in order:
            if not flat[p]:
                continue  # erased with an earlier target's block
            r0, r1, c0, c1, _, _, _ = _trace(flat, p, stride, max_steps, False)
            row, col = divmod(p, stride)
            top, left = row + r0, col + c0
            bottom, right = row + r1, col + c1
            padded[top : bottom + 1, left : right + 1] = 0  # erase the bounding block
            boxes.append((left - 1, top - 1, right - left + 1, bottom - top + 1))
    return _gated(np.array(boxes, dtype=np.int64).reshape(-1, 4), gate, SearchMethod.CHAINCODE)


def search_components(binary: NDArray[np.generic], gate: SizeGate | None = None) -> Extents:
    """The fast path: 8-connected components (labelled by runs) and their bounding boxes.

    Components are reported in the thesis' scan order; a component lying wholly inside the
    bounding block of an earlier one is dropped, as the thesis' block erasure would drop it.
    The labelling is :func:`spg.imaging.runs.label_image` at threshold 1 (non-zero): the
    native one-pass kernel, or :func:`spg.imaging.runs.label_components` without the library.

    Parameters
    ----------
    binary : (H, W) array
        The thresholded image; non-zero pixels are target pixels.
    gate : SizeGate, optional

    Returns
    -------
    Extents
    """
    return select_components(label_image(_as_binary(binary), 1), gate)[0]


def select_components(
    components: Components,
    gate: SizeGate | None = None,
    pairs: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
) -> tuple[Extents, NDArray[np.int64]]:
    """The targets among labelled components: nested ones dropped, then the size gate.

    ``pairs`` are the components' :func:`~spg.imaging._pairs.touching_pairs`, where at hand.

    Returns
    -------
    extents : Extents
    accepted : (K,) int64
        Index into ``components`` of each accepted extent.
    """
    gate = gate or SizeGate()
    boxes = components.boxes
    kept = np.flatnonzero(~_inside_earlier(boxes, components.area, pairs))
    ok = gate.accepts(boxes[kept, 2], boxes[kept, 3])
    extents = Extents(
        np.ascontiguousarray(boxes[kept[ok]]),
        np.ascontiguousarray(boxes[kept[~ok]]),
        SearchMethod.COMPONENTS,
    )
    return extents, kept[ok]


def _inside_earlier(
    boxes: BoxArray,
    counts: NDArray[np.int64],
    pairs: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
) -> NDArray[np.bool_]:
    """Which boxes lie wholly inside an earlier box (scan order).

    Containment is transitive, so "inside any earlier box" is exactly what the thesis' erasure of
    the earlier blocks removes.  Only boxes with room for another component (at least 3 × 3 and
    not completely filled) can contain one, which keeps this cheap on noisy binaries.  ``pairs``
    (from :func:`~spg.imaging._pairs.touching_pairs`) saves finding the candidates again.
    """
    n = boxes.shape[0]
    drop = np.zeros(n, dtype=bool)
    if n < 2:
        return drop
    x0, y0, w, h = boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]
    can_hold = (w >= 3) & (h >= 3) & (counts < w * h)
    if pairs is None:
        containers = np.flatnonzero(can_hold)
        if containers.size == 0:
            return drop
        i, j = pairs_by_column(x0, containers, x0[containers], x0[containers] + w[containers] - 1)
    else:
        i, j = pairs
        keep = can_hold[i]
        i, j = i[keep], j[keep]
    nested = (
        (j > i) & (x0[j] + w[j] <= x0[i] + w[i]) & (y0[j] >= y0[i]) & (y0[j] + h[j] <= y0[i] + h[i])
    )
    drop[j[nested]] = True
    return drop


def _gated(boxes: BoxArray, gate: SizeGate, method: SearchMethod) -> Extents:
    ok = gate.accepts(boxes[:, 2], boxes[:, 3])
    return Extents(np.ascontiguousarray(boxes[ok]), np.ascontiguousarray(boxes[~ok]), method)


def search_contours(binary: NDArray[np.generic], gate: SizeGate | None = None) -> Extents:
    """The fastest path: OpenCV's border following (Suzuki & Abe 1985) of the outer edges.

    ``cv2.findContours`` with ``RETR_EXTERNAL`` chain-codes the outer border of every
    8-connected component — the thesis' own idea, in a well-kept library — and skips
    components inside another's hole; each border's bounding rectangle is the component's
    extent.  Results are those of :func:`search_components`.

    Parameters
    ----------
    binary : (H, W) array
        The thresholded image; non-zero pixels are target pixels.
    gate : SizeGate, optional
    """
    gate = gate or SizeGate()
    b = _as_binary(binary)
    contours, _ = cv2.findContours(b, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    k = len(contours)
    if k == 0:
        empty = np.zeros((0, 4), dtype=np.int64)
        return Extents(empty, empty, SearchMethod.CONTOURS)
    w = b.shape[1]
    # Every border's points in one array, each border a segment of it: the bounding boxes and
    # first pixels are segment reductions, with no Python work per target.
    lengths = np.fromiter(map(len, contours), dtype=np.int64, count=k)
    starts = np.concatenate(([0], np.cumsum(lengths[:-1])))
    pts = np.concatenate(contours).reshape(-1, 2).astype(np.int64)
    xs, ys = pts[:, 0], pts[:, 1]
    left = np.minimum.reduceat(xs, starts)
    top = np.minimum.reduceat(ys, starts)
    right = np.maximum.reduceat(xs, starts)
    bottom = np.maximum.reduceat(ys, starts)
    boxes = np.column_stack([left, top, right - left + 1, bottom - top + 1])
    # The component's first pixel in scan order: its top row's leftmost pixel, which lies on the
    # outer border (an end point of the compressed top run), so the smallest raster index there.
    first = np.minimum.reduceat(ys * w + xs, starts)
    scan = np.argsort(first, kind="stable")
    boxes = boxes[scan]
    # Pixel counts are not at hand: every box of 3 × 3 or more may hold another component.
    boxes = boxes[~_inside_earlier(boxes, np.zeros(k, dtype=np.int64))]
    return _gated(boxes, gate, SearchMethod.CONTOURS)


def search(
    binary: NDArray[np.generic],
    method: SearchMethod = SearchMethod.COMPONENTS,
    gate: SizeGate | None = None,
) -> Extents:
    """Find target extents with the chosen routine (see the module notes)."""
    if method is SearchMethod.CHAINCODE:
        return search_chaincode(binary, gate)
    if method is SearchMethod.COMPONENTS:
        return search_components(binary, gate)
    return search_contours(binary, gate)
