"""Run-length labelling against OpenCV's, and the one-pass centring against the block centring."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from spg.imaging import runs
from spg.imaging.detect import DetectOptions, detect
from spg.imaging.runs import label_components
from spg.imaging.search import SearchMethod, SizeGate
from spg.imaging.threshold import Polarity, binary_view


def _reference(binary: np.ndarray, grey: np.ndarray, t: int, polarity: Polarity) -> dict:
    """OpenCV's labels, then every sum by brute force per component, in scan order."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    ys, xs = np.nonzero(labels)
    lab = labels[ys, xs]
    first = {}
    for k, y, x in zip(lab.tolist(), ys.tolist(), xs.tolist(), strict=True):
        first.setdefault(k, y * binary.shape[1] + x)
    order = sorted(range(1, n), key=lambda k: first[k])
    g = grey[ys, xs].astype(np.int64)
    w = g - t if polarity is Polarity.BRIGHT else t - g
    out: dict[str, list] = {key: [] for key in ("boxes", "area", "sum", "sum_x", "sum_y")}
    out.update(plain_x=[], plain_y=[], peak=[])
    for k in order:
        m = lab == k
        out["boxes"].append(stats[k, :4].tolist())
        out["area"].append(int(m.sum()))
        out["sum"].append(float(w[m].sum()))
        out["sum_x"].append(float((w[m] * xs[m]).sum()))
        out["sum_y"].append(float((w[m] * ys[m]).sum()))
        out["plain_x"].append(float(xs[m].sum()))
        out["plain_y"].append(float(ys[m].sum()))
        out["peak"].append(int(g[m].max() if polarity is Polarity.BRIGHT else g[m].min()))
    return out


@pytest.mark.parametrize("dense_runs", [10**9, 1], ids=["runs", "opencv"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_labels_and_sums_match_opencv_labelling(
    seed: int, dense_runs: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Random blobs that branch, join and nest, either polarity, both labelling paths."""
    monkeypatch.setattr(runs, "_DENSE_RUNS", dense_runs)
    rng = np.random.default_rng(seed)
    grey = rng.integers(0, 256, (61, 83), dtype=np.uint8)
    grey = cv2.GaussianBlur(grey, (5, 5), 1.2)  # blobs with ragged edges rather than salt
    for polarity in Polarity:
        t = int(np.percentile(grey, 70 if polarity is Polarity.BRIGHT else 30))
        binary = binary_view(grey, t, polarity)
        found = label_components(binary, grey, t, polarity)
        want = _reference(binary, grey, t, polarity)
        assert len(want["area"]) > 10
        for name, values in want.items():
            np.testing.assert_array_equal(getattr(found, name), values, err_msg=name)
        bare = label_components(binary)
        np.testing.assert_array_equal(bare.boxes, found.boxes)
        assert bare.sum is None


def test_runs_at_the_ends_of_adjacent_rows_stay_apart() -> None:
    """The last column of one row and the first of the next are neighbours in memory only."""
    binary = np.zeros((4, 6), np.uint8)
    binary[0, 5] = binary[1, 0] = 255  # raster neighbours, image columns 5 apart
    binary[2, 4:6] = binary[3, 0:2] = 255
    found = label_components(binary)
    assert found.boxes.tolist() == [[5, 0, 1, 1], [0, 1, 1, 1], [4, 2, 2, 1], [0, 3, 2, 1]]
    binary[1, 4] = 255  # a diagonal neighbour of (0, 5) and of the run below it
    assert label_components(binary).boxes.tolist()[:2] == [[4, 0, 2, 3], [0, 1, 1, 1]]


def test_a_u_shape_joins_its_branches_into_one_component() -> None:
    binary = np.zeros((7, 9), np.uint8)
    binary[0:6, 1] = binary[0:6, 7] = binary[5, 1:8] = 255  # a U: two branches met at the foot
    binary[1:3, 3:6] = 255  # a blob between the arms
    found = label_components(binary)
    assert found.boxes.tolist() == [[1, 0, 7, 6], [3, 1, 3, 2]]
    assert found.area.tolist() == [17, 6]
    assert label_components(np.zeros((3, 3), np.uint8)).boxes.shape == (0, 4)


def _edge_scenes() -> dict[str, np.ndarray]:
    """Grey images whose foreground sits where a labelling's bookkeeping is likeliest to slip."""
    edges = np.full((9, 12), 20, np.uint8)
    edges[0, 0] = edges[0, 11] = edges[8, 0] = edges[8, 11] = 60  # one pixel in each corner,
    edges[4, 0:2] = 255  # saturated, on the left border,
    edges[3:6, 11] = 61  # on the right border,
    edges[0, 4:8] = 200  # along the top
    edges[8, 3:9] = 60  # and the bottom, exactly at the threshold,
    edges[4, 5] = 60  # a lone pixel inside
    return {
        "edges": edges,
        "one pixel": np.where(np.arange(35).reshape(5, 7) == 17, 255, 0).astype(np.uint8),
        "all foreground": np.full((6, 10), 60, np.uint8),
        "all saturated, one row": np.full((1, 13), 255, np.uint8),
        "one column": np.where(np.arange(8) % 3 == 0, 90, 10).astype(np.uint8).reshape(8, 1),
    }


@pytest.mark.parametrize("dense_runs", [10**9, 1], ids=["runs", "opencv"])
@pytest.mark.parametrize("scene", list(_edge_scenes()))
def test_labels_and_sums_at_the_edges(
    scene: str, dense_runs: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Borders, corners, one-pixel targets, g == t, saturation, all and no foreground."""
    monkeypatch.setattr(runs, "_DENSE_RUNS", dense_runs)
    grey = _edge_scenes()[scene]
    for polarity, image, t in ((Polarity.BRIGHT, grey, 60), (Polarity.DARK, 255 - grey, 195)):
        binary = binary_view(image, t, polarity)
        found = label_components(binary, image, t, polarity)
        want = _reference(binary, image, t, polarity)
        assert want["area"], scene
        for name, values in want.items():
            np.testing.assert_array_equal(getattr(found, name), values, err_msg=name)
        none = label_components(np.zeros_like(binary), image, t, polarity)
        assert none.area.size == 0 and none.sum is not None and none.sum.size == 0


def _crowded_scene() -> np.ndarray:
    rng = np.random.default_rng(7)
    grey = rng.integers(0, 40, (90, 120), dtype=np.uint8)
    yy, xx = np.mgrid[0:90, 0:120]
    for cx, cy, r in ((20, 20, 5), (45, 22, 4), (80, 60, 6), (100, 20, 3)):
        grey = np.maximum(grey, (200 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / r**2)))
    grey = grey.astype(np.uint8)
    grey[40:70, 10:40] = 120  # a ring whose block holds a dot …
    grey[45:65, 15:35] = 10
    grey[55, 25] = 130
    grey[10:30, 60:62] = 150  # … a thin L whose block holds one blob and another reaches into …
    grey[28:30, 60:75] = 150
    grey[12:16, 68:71] = 180
    grey[20:24, 72:80] = 170
    grey[75:80, 60:66] = 60  # … a flat target exactly at the threshold …
    grey[0:4, 115:120] = 255  # … and a saturated one on the border
    return grey


@pytest.mark.parametrize("polarity", list(Polarity))
def test_one_pass_centres_equal_the_block_centring_bit_for_bit(polarity: Polarity) -> None:
    grey = _crowded_scene()
    if polarity is Polarity.DARK:
        grey = 255 - grey
    t = 60 if polarity is Polarity.BRIGHT else 195
    gate = SizeGate(2, 2, 40, 40)
    fast = detect(grey, DetectOptions(threshold=t, polarity=polarity, gate=gate))
    assert fast.method is SearchMethod.COMPONENTS
    slow = detect(
        grey,
        DetectOptions(threshold=t, polarity=polarity, gate=gate, method=SearchMethod.CONTOURS),
    )
    assert len(fast.targets) >= 8
    for field in dataclasses.fields(fast.targets):
        np.testing.assert_array_equal(
            getattr(fast.targets, field.name), getattr(slow.targets, field.name), field.name
        )
    np.testing.assert_array_equal(fast.rejected, slow.rejected)
    flags = fast.targets.flags
    assert np.any(flags & 8) and np.any(flags & 16) and np.any(flags & 2)  # merged, zero, sat.
