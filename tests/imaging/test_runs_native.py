"""The native one-pass search against the numpy labelling it must equal, bit for bit."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import spg.native as native
from spg.imaging import _runs_native, runs
from spg.imaging._pairs import touching_pairs, touching_pairs_numpy
from spg.imaging.detect import DetectOptions, detect
from spg.imaging.runs import Components, label_components, label_image
from spg.imaging.search import SizeGate
from spg.imaging.threshold import Polarity, binary_view

FIELDS = ("boxes", "area", "sum", "sum_x", "sum_y", "plain_x", "plain_y", "peak")


@pytest.fixture
def kernel(monkeypatch: pytest.MonkeyPatch) -> _runs_native._Kernel:
    """The native kernel, bound even where SPG_NATIVE=0 disabled it for the rest of the suite."""
    monkeypatch.setenv("SPG_NATIVE", "1")
    lib, state = native.load()
    assert lib is not None, state.reason
    bound = _runs_native._Kernel(lib)
    monkeypatch.setattr(_runs_native, "_kernel", bound)
    monkeypatch.setattr(_runs_native, "_local", threading.local())
    return bound


def _numpy(grey: np.ndarray, t: int, polarity: Polarity) -> Components:
    return label_components(binary_view(grey, t, polarity), grey, t, polarity)


def _assert_same(found: Components, want: Components) -> None:
    for name in FIELDS:
        a, b = getattr(found, name), getattr(want, name)
        assert a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)


def _both_ways(grey: np.ndarray, t: int) -> int:
    """Compare both polarities (dark on the inverted image); return the bright count."""
    for polarity, image, level in (
        (Polarity.BRIGHT, grey, t),
        (Polarity.DARK, 255 - grey, 255 - t),
    ):
        _assert_same(label_image(image, level, polarity), _numpy(image, level, polarity))
    return int(label_image(grey, t).area.size)


@pytest.mark.parametrize("width", [1, 7, 31, 33, 64, 83, 130])
@pytest.mark.parametrize("seed", [0, 1])
def test_random_blobs_equal_the_numpy_labelling(
    kernel: _runs_native._Kernel, seed: int, width: int
) -> None:
    """Blobs that branch, join and nest; widths below, at and across the 32-byte skip."""
    rng = np.random.default_rng(seed)
    grey = cv2.GaussianBlur(rng.integers(0, 256, (47, width), dtype=np.uint8), (5, 5), 1.2)
    for pct in (50, 70, 95):
        _both_ways(grey, int(np.percentile(grey, pct)))


@settings(max_examples=60, deadline=None)
@given(arrays(np.uint8, st.tuples(st.integers(1, 12), st.integers(1, 40))), st.integers(0, 255))
def test_any_small_image_and_threshold(grey: np.ndarray, t: int) -> None:
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SPG_NATIVE", "1")
        lib, state = native.load()
        assert lib is not None, state.reason
        mp.setattr(_runs_native, "_kernel", _runs_native._Kernel(lib))
        _both_ways(grey, t)


def _shape(rows: list[str]) -> np.ndarray:
    return np.array([[200 if c == "#" else 10 for c in row] for row in rows], np.uint8)


SHAPES = {
    # Two arms joined only at the foot, a blob between them; the W joins three at the bottom.
    "U": ["#.....#.", "#.##..#.", "#.##..#.", "#.....#.", "#######."],
    "W": ["#..#..#", "#..#..#", "#..#..#", ".#.#.#.", "..###.."],
    # A spiral: its inner end is labelled first and meets the outer arm on the last row.
    "spiral": [
        "..........#",
        ".########.#",
        ".#......#.#",
        ".#.####.#.#",
        ".#.#..#.#.#",
        ".#.#....#.#",
        ".#.######.#",
        ".#........#",
        ".##########",
    ],
    # Diagonal neighbours only (8-connected), one-pixel components, runs at the row ends.
    "diagonals": ["#.#....#", ".#....#.", "#.#..#..", "......#.", "#......#"],
    "borders": ["##....##", "#......#", "........", "#......#", "##.##.##"],
}


@pytest.mark.parametrize("name", list(SHAPES))
def test_shapes_that_merge_late(kernel: _runs_native._Kernel, name: str) -> None:
    grey = _shape(SHAPES[name])
    count = _both_ways(grey, 100)
    assert count == {"U": 2, "W": 1, "spiral": 1, "diagonals": 3, "borders": 5}[name]


def test_all_bright_all_dark_and_exactly_at_the_threshold(kernel: _runs_native._Kernel) -> None:
    for value in (0, 59, 60, 61, 255):
        grey = np.full((5, 37), value, np.uint8)
        for t in (0, 60, 255):
            _both_ways(grey, t)
    found = label_image(np.full((4, 9), 255, np.uint8), 60)
    assert found.boxes.tolist() == [[0, 0, 9, 4]] and found.peak is not None
    assert found.area.tolist() == [36] and found.peak.tolist() == [255]
    assert label_image(np.zeros((4, 9), np.uint8), 60).boxes.shape == (0, 4)


def test_strided_and_non_contiguous_images(kernel: _runs_native._Kernel) -> None:
    rng = np.random.default_rng(3)
    big = cv2.GaussianBlur(rng.integers(0, 256, (60, 90), dtype=np.uint8), (5, 5), 1.2)
    t = int(np.percentile(big, 75))
    for view in (big[5:50, 3:77], big[::2, ::3], big.T, big[::-1], big[:, ::-1]):
        assert not view.flags.c_contiguous
        _assert_same(label_image(view, t), _numpy(np.ascontiguousarray(view), t, Polarity.BRIGHT))


def test_more_labels_than_the_table_holds_are_retried(
    kernel: _runs_native._Kernel, monkeypatch: pytest.MonkeyPatch
) -> None:
    grey = np.zeros((40, 60), np.uint8)
    grey[::2, ::2] = 200  # 600 one-pixel components
    monkeypatch.setattr(_runs_native, "_MIN_LABELS", 16)
    monkeypatch.setattr(_runs_native, "_PIXELS_PER_LABEL", 10**9)
    assert _both_ways(grey, 100) == 600
    monkeypatch.setattr(_runs_native, "MAX_LABELS", 100)  # beyond it: the numpy path
    assert _runs_native.label_table(grey, 100, False) is None
    _assert_same(label_image(grey, 100), _numpy(grey, 100, Polarity.BRIGHT))


def test_the_kernel_never_writes_past_its_table(kernel: _runs_native._Kernel) -> None:
    grey = np.zeros((9, 20), np.uint8)
    grey[::2, ::2] = 200  # 50 components, 50 labels
    scratch = np.zeros(int(kernel.scratch_len(20)), np.int32)
    parent = np.full(64, -7, np.int32)
    table = np.full((64, 11), -7, np.int64)
    needed = np.zeros(1, np.int64)

    def call(capacity: int, scratch_len: int = scratch.size, t: int = 100) -> int:
        return int(
            kernel.label(
                grey.ctypes.data, 9, 20, 20, t, 0, scratch.ctypes.data, scratch_len,
                parent.ctypes.data, table.ctypes.data, capacity, needed.ctypes.data,
            )
        )  # fmt: skip

    assert call(49) == _runs_native._OVERFLOW and needed[0] == 50
    assert np.all(parent[49:] == -7) and np.all(table[49:] == -7)
    assert call(50) == 50 and np.all(parent[50:] == -7) and np.all(table[50:] == -7)
    assert call(50, scratch.size - 1) == _runs_native._BAD_ARGS
    assert call(50, t=256) == _runs_native._BAD_ARGS and call(-1) == _runs_native._BAD_ARGS
    assert kernel.label(None, 9, 20, 20, 100, 0, None, 0, None, None, 0, None) == -2


def test_bad_inputs_get_a_clear_error(kernel: _runs_native._Kernel) -> None:
    with pytest.raises(ValueError, match="2-D uint8"):
        _runs_native.label_table(np.zeros((4, 4), np.uint16), 1, False)
    with pytest.raises(ValueError, match="2-D uint8"):
        _runs_native.label_table(np.zeros((2, 4, 4), np.uint8), 1, False)
    with pytest.raises(ValueError, match="non-empty"):
        _runs_native.label_table(np.zeros((0, 4), np.uint8), 1, False)
    with pytest.raises(ValueError, match="0-255"):
        _runs_native.label_table(np.zeros((4, 4), np.uint8), 300, False)


def test_threads_keep_their_own_buffers(kernel: _runs_native._Kernel) -> None:
    rng = np.random.default_rng(5)
    images = [
        cv2.GaussianBlur(rng.integers(0, 256, (80, w), dtype=np.uint8), (5, 5), 1.2)
        for w in (70, 90, 110, 130)
    ]
    want = [_numpy(g, 140, Polarity.BRIGHT) for g in images]
    errors: list[BaseException] = []

    def work(k: int) -> None:
        try:
            for _ in range(30):
                _assert_same(label_image(images[k], 140), want[k])
        except BaseException as error:  # reported to the main thread
            errors.append(error)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors


def test_detect_gives_the_same_targets_with_and_without_the_library(
    kernel: _runs_native._Kernel, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(11)
    grey = rng.integers(0, 40, (120, 161), dtype=np.uint8)
    yy, xx = np.mgrid[0:120, 0:161]
    for cx, cy in rng.uniform(5, 115, (25, 2)):
        grey = np.maximum(grey, 220 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / 6.0))
    grey = grey.astype(np.uint8)
    opts = DetectOptions(threshold=70, gate=SizeGate(2, 2, 20, 20))
    fast = detect(grey, opts)
    monkeypatch.setattr(_runs_native, "_kernel", None)
    monkeypatch.setattr(native, "library", lambda: None)
    assert not _runs_native.available()
    slow = detect(grey, opts)
    assert len(fast.targets) >= 15
    assert fast.targets.xy.tobytes() == slow.targets.xy.tobytes()
    np.testing.assert_array_equal(fast.targets.flags, slow.targets.flags)
    np.testing.assert_array_equal(fast.targets.boxes, slow.targets.boxes)
    np.testing.assert_array_equal(fast.rejected, slow.rejected)


def _pair_set(pairs: tuple[np.ndarray, np.ndarray]) -> list[tuple[int, int]]:
    return sorted(zip(pairs[0].tolist(), pairs[1].tolist(), strict=True))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_touching_pairs_by_the_sweep_equal_the_numpy_search(
    kernel: _runs_native._Kernel, seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Blocks that overlap, touch at an edge or a corner, nest, share a left column, or not."""
    rng = np.random.default_rng(seed)
    k = 300
    boxes = np.column_stack(
        [rng.integers(0, 60, k), np.sort(rng.integers(0, 60, k)), rng.integers(1, 8, (k, 2))]
    ).astype(np.int64)
    want = _pair_set(touching_pairs_numpy(boxes))
    assert len(want) > 100
    assert _pair_set(touching_pairs(boxes)) == want
    monkeypatch.setattr(_runs_native, "_PAIRS_PER_BOX", 0)  # no room at first: retried
    assert _pair_set(touching_pairs(boxes)) == want
    monkeypatch.setattr(_runs_native, "MAX_PAIRS", 10)  # too many: the numpy path
    assert _runs_native.touching_table(boxes) is None
    assert _pair_set(touching_pairs(boxes)) == want
    shuffled = boxes[rng.permutation(k)]  # tops out of order: refused, the numpy path
    assert _runs_native.touching_table(shuffled) is None
    assert _pair_set(touching_pairs(shuffled)) == _pair_set(touching_pairs_numpy(shuffled))
    assert _runs_native.touching_table(np.zeros((0, 4), np.int64)) is not None


def test_the_fallback_thresholds_as_binary_view() -> None:
    """runs cannot import spg.imaging.threshold (it imports the search): the same mapping."""
    ramp = np.arange(256, dtype=np.uint8).reshape(16, 16)
    for polarity in Polarity:
        for t in range(256):
            np.testing.assert_array_equal(
                runs._binary(ramp, t, polarity), binary_view(ramp, t, polarity), f"{polarity} {t}"
            )
    # Without the library label_image is exactly the numpy labelling of that binary.
    grey = cv2.GaussianBlur(
        np.random.default_rng(2).integers(0, 256, (30, 41), np.uint8), (5, 5), 1
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_runs_native, "_bound", lambda: None)
        for polarity, t in ((Polarity.BRIGHT, 140), (Polarity.DARK, 110)):
            _assert_same(label_image(grey, t, polarity), _numpy(grey, t, polarity))


def test_a_table_kept_by_the_caller_does_not_change_on_the_next_call(
    kernel: _runs_native._Kernel,
) -> None:
    # The kernel writes into this thread's reused buffer: what label_table hands out must not be
    # a view of it, or the next image would silently rewrite the targets a caller still holds.
    first = np.zeros((20, 20), np.uint8)
    first[2:5, 2:5] = 200
    second = np.zeros((20, 20), np.uint8)
    second[10:15, 1:3] = 250
    second[0, 19] = 255
    kept = _runs_native.label_table(first, 100, False)
    assert kept is not None
    before = kept.copy()
    again = _runs_native.label_table(second, 100, False)
    assert again is not None and again.shape[0] == 2
    np.testing.assert_array_equal(kept, before)
    kept[0, 0] = -1  # and the caller's copy is its own: the next call is unaffected
    np.testing.assert_array_equal(_runs_native.label_table(first, 100, False), before)


def test_an_image_rewritten_by_another_thread_never_overruns_the_run_scratch(
    kernel: _runs_native._Kernel,
) -> None:
    # A camera thread may write a frame buffer while the search (GIL released) reads it.  The
    # result is then torn, but a pixel read as target and then as background must not make a
    # run of no pixels, nor two runs without a gap: the scratch holds ⌈W/2⌉ runs a row.
    height, width, guard = 16, 4096, 64
    grey = np.zeros((height, width), np.uint8)
    grey[:, ::2] = 200  # ⌈W/2⌉ runs a row already: any extra run writes past the scratch
    size = int(kernel.scratch_len(width))
    scratch = np.full(size + guard, 0x5A5A5A5A, np.int32)
    capacity = height * width
    parent = np.empty(capacity, np.int32)
    table = np.empty((capacity, 11), np.int64)
    needed = np.zeros(1, np.int64)
    stop = threading.Event()

    def rewrite() -> None:
        while not stop.is_set():
            np.bitwise_xor(grey, 200, out=grey)  # ufuncs release the GIL too

    writer = threading.Thread(target=rewrite)
    writer.start()
    found: list[int] = []
    try:
        deadline = time.perf_counter() + 0.4
        while time.perf_counter() < deadline:
            found.append(
                int(
                    kernel.label(
                        grey.ctypes.data, height, width, width, 100, 0, scratch.ctypes.data, size,
                        parent.ctypes.data, table.ctypes.data, capacity, needed.ctypes.data,
                    )
                )
            )  # fmt: skip
            assert np.all(scratch[size:] == 0x5A5A5A5A), "the kernel wrote past its run scratch"
    finally:
        stop.set()
        writer.join()
    assert found and all(0 <= count <= capacity for count in found)


def test_the_pairs_binding_passes_aligned_blocks_and_refuses_overflowing_ones(
    kernel: _runs_native._Kernel, monkeypatch: pytest.MonkeyPatch
) -> None:
    raw = np.zeros(8 * 8 + 1, np.uint8)
    boxes = np.frombuffer(raw.data, dtype=np.int64, offset=1).reshape(2, 4)
    boxes[:] = [[0, 0, 3, 3], [2, 1, 3, 3]]
    assert boxes.flags.c_contiguous and not boxes.flags.aligned
    passed: list[int] = []
    touching = kernel.touching

    def record(*args: object) -> object:
        passed.append(int(args[0]))  # type: ignore[call-overload]
        return touching(*args)

    monkeypatch.setattr(kernel, "touching", record)
    assert _pair_set(_runs_native.touching_table(boxes)) == [(0, 1)]  # type: ignore[arg-type]
    assert passed and all(address % 8 == 0 for address in passed), "a misaligned int64*"
    # Blocks whose right or bottom edge would overflow int64 in C: the numpy path instead.
    huge = np.array([[0, 2**62, 2**62, 2**62], [1, 2**62 + 1, 2**62, 2**62]], np.int64)
    assert _runs_native.touching_table(huge) is None


def test_an_image_beyond_the_kernels_limits_takes_the_numpy_path(
    kernel: _runs_native._Kernel,
) -> None:
    # search.c keeps its sums exact up to 2^20 pixels a side; a longer line (a line-scan strip)
    # is labelled by numpy instead of failing with "the kernel refused its arguments".
    grey = np.zeros((1, (1 << 20) + 1), np.uint8)
    grey[0, 5:9] = 200
    grey[0, -3:] = 255
    assert _runs_native.label_table(grey, 100, False) is None
    _assert_same(label_image(grey, 100), _numpy(grey, 100, Polarity.BRIGHT))
    assert label_image(grey, 100).area.tolist() == [4, 3]
