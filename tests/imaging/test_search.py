"""The thesis' chain-code search (§4.3.1, Fig. 4.3-4.4) and the fast component path."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError, ShapeError
from spg.imaging.search import (
    SearchMethod,
    SizeGate,
    search,
    search_chaincode,
    search_components,
    search_contours,
    trace_edge,
)

# Fig. 4.4: the target whose edge is coded 344566788122 from its top-left pixel.
FIG_4_4_ROWS = {0: (0, 1), 1: (-1, 2), 2: (-2, 3), 3: (-2, 3), 4: (-1, 2), 5: (0, 1)}


def fig_4_4(origin: tuple[int, int] = (4, 2)) -> np.ndarray:
    image = np.zeros((10, 12), np.uint8)
    col, row = origin
    for r, (a, b) in FIG_4_4_ROWS.items():
        image[row + r, col + a : col + b + 1] = 255
    return image


def test_figure_4_4_chain_code_and_start_directions() -> None:
    trace = trace_edge(fig_4_4(), 4, 2)
    assert "".join(map(str, trace.codes)) == "344566788122"
    # §4.3.1: "the starting search directions … are 2, 2, 2, 2, 4, 4, 4, 6, 6, 6, 8 and 8".
    assert trace.start_directions == (2, 2, 2, 2, 4, 4, 4, 6, 6, 6, 8, 8)
    assert trace.box == (2, 2, 6, 6) and trace.closed


def test_small_shapes_trace_and_close() -> None:
    dot = np.zeros((3, 3), np.uint8)
    dot[1, 1] = 1
    assert trace_edge(dot, 1, 1).codes == () and trace_edge(dot, 1, 1).box == (1, 1, 1, 1)
    pair = np.zeros((3, 4), np.uint8)
    pair[1, 1:3] = 1
    assert trace_edge(pair, 1, 1).codes == (3, 7)
    line = np.zeros((5, 3), bool)
    line[1:4, 1] = True
    t = trace_edge(line, 1, 1)
    assert t.codes == (5, 5, 1, 1) and t.box == (1, 1, 1, 3)


def test_trace_needs_a_target_pixel() -> None:
    with pytest.raises(InputError, match="not a target pixel"):
        trace_edge(fig_4_4(), 0, 0)
    with pytest.raises(InputError, match="not a target pixel"):
        trace_edge(fig_4_4(), 40, 2)


def _ellipse_scene(
    rng: np.random.Generator, rows: int, cols: int, cell: int
) -> tuple[np.ndarray, np.ndarray]:
    """Filled random ellipses, one per cell, each ≥ 1 px clear of its cell: (image, boxes)."""
    image = np.zeros((rows * cell, cols * cell), np.uint8)
    boxes = []
    yy, xx = np.mgrid[0:cell, 0:cell]
    for r in range(rows):
        for c in range(cols):
            if rng.random() < 0.2:
                continue
            a, b = rng.uniform(1.2, cell / 2 - 1.5, 2)
            cx, cy = rng.uniform(a + 1, cell - a - 2), rng.uniform(b + 1, cell - b - 2)
            t = rng.uniform(0, np.pi)
            u = (xx - cx) * np.cos(t) + (yy - cy) * np.sin(t)
            v = -(xx - cx) * np.sin(t) + (yy - cy) * np.cos(t)
            inside = (u / a) ** 2 + (v / b) ** 2 <= 1.0
            inside[cell - 1, :] = False
            inside[:, cell - 1] = False
            if not inside.any():
                inside[int(cy), int(cx)] = True
            # A thin ellipse may rasterise into pieces: keep its largest 8-connected piece.
            _, labels, stats, _ = cv2.connectedComponentsWithStats(inside.astype(np.uint8), 8)
            inside = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            ys, xs = np.nonzero(inside)
            image[r * cell + ys, c * cell + xs] = 255
            boxes.append(
                (
                    (ys.min() + r * cell) * image.shape[1] + xs[ys == ys.min()].min() + c * cell,
                    [xs.min() + c * cell, ys.min() + r * cell, np.ptp(xs) + 1, np.ptp(ys) + 1],
                )
            )
    boxes.sort(key=lambda item: item[0])
    return image, np.array([b for _, b in boxes], dtype=np.int64).reshape(-1, 4)


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=60, deadline=None)
def test_chaincode_and_components_agree_on_separate_targets(seed: int) -> None:
    """Filled ellipses with semi-axes ≥ 1.2 px, apart from each other: identical extents.

    (Thinner, one-pixel diagonal slivers can have their top-left pixel as a cut point, where the
    thesis' stopping rule ends the trace early: see the quirk test below.)
    """
    rng = np.random.default_rng(seed)
    image, truth = _ellipse_scene(rng, 4, 5, int(rng.integers(6, 14)))
    for method in SearchMethod:
        found = search(image, method)
        np.testing.assert_array_equal(found.boxes, truth)
        assert found.method is method


def test_size_gate_discards_too_small_and_too_large_extents() -> None:
    image = np.zeros((30, 40), np.uint8)
    image[2, 2] = 1  # 1 × 1
    image[5:8, 10:14] = 1  # 4 × 3
    image[15:28, 5:35] = 1  # 30 × 13
    gate = SizeGate(2, 2, 10, 10)
    for method in SearchMethod:
        found = search(image, method, gate)
        assert found.boxes.tolist() == [[10, 5, 4, 3]]
        assert sorted(found.rejected.tolist()) == [[2, 2, 1, 1], [5, 15, 30, 13]]


def test_target_inside_another_block_is_erased_by_all() -> None:
    image = np.zeros((20, 20), np.uint8)
    image[2:15, 2:15] = 1
    image[4:13, 4:13] = 0  # a ring …
    image[8, 8] = 1  # … with a dot inside its block
    image[17, 17] = 1
    for method in SearchMethod:
        assert search(image, method).boxes.tolist() == [[2, 2, 13, 13], [17, 17, 1, 1]]
    # Not in a hole but in the block: a "C" with a dot in its mouth.
    c_shape = np.zeros((12, 12), np.uint8)
    c_shape[1:10, 1:10] = 1
    c_shape[3:8, 5:10] = 0
    c_shape[5, 8] = 1
    for method in SearchMethod:
        assert search(c_shape, method).boxes.tolist() == [[1, 1, 9, 9]]


def test_thesis_quirk_lobes_joined_at_the_start_pixel() -> None:
    """A target reached twice through its start pixel is traced only to the first return.

    The start pixel (top-left) joins a lobe to the right and one down-left; the trace follows
    the right lobe back to the start and stops, as §4.3.1 says ("if this new current pixel is
    found to be the same as the starting pixel, the detection of the target edge is
    complete").  The block erasure leaves the rest of the left lobe to be found separately.
    The fast path sees one component.
    """
    image = np.zeros((8, 10), np.uint8)
    image[1, 4] = 1  # start pixel
    image[2:4, 5:7] = 1  # right lobe, touching the start diagonally
    image[2:5, 1:4] = 1  # left lobe, touching the start diagonally
    thesis = search_chaincode(image).boxes.tolist()
    assert thesis[0] == [4, 1, 3, 3]
    assert len(thesis) == 2
    assert search_components(image).boxes.tolist() == [[1, 1, 6, 4]]
    assert search_contours(image).boxes.tolist() == [[1, 1, 6, 4]]


def test_a_large_target_beside_small_ones_is_found_by_all() -> None:
    image = np.zeros((700, 700), np.uint8)
    image[50:600, 100:600] = 1  # 275 000 target pixels
    image[640:643, 10:14] = 1
    image[5:8, 650:652] = 1
    want = [[650, 5, 2, 3], [100, 50, 500, 550], [10, 640, 4, 3]]
    for method in SearchMethod:
        assert search(image, method).boxes.tolist() == want


def test_empty_binary_gives_no_targets_and_bad_input_is_rejected() -> None:
    for method in SearchMethod:
        found = search(np.zeros((5, 6), np.uint8), method)
        assert found.boxes.shape == (0, 4) and found.rejected.shape == (0, 4)
    with pytest.raises(ShapeError):
        search_chaincode(np.zeros((2, 2, 2), np.uint8))
    with pytest.raises(InputError, match="empty"):
        search_components(np.zeros((0, 4), np.uint8))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"min_width": 0},
        {"min_height": -1},
        {"min_width": 3, "max_width": 2},
        {"max_height": 1.5},
    ],
)
def test_size_gate_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(InputError):
        SizeGate(**kwargs)  # type: ignore[arg-type]


def test_size_gate_from_command_line_pairs() -> None:
    assert SizeGate.from_sizes((2, 3), (9, 8)) == SizeGate(2, 3, 9, 8)
    assert SizeGate.from_sizes() == SizeGate()
