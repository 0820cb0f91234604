"""Weighted centre of gravity (§4.3.1) and windowed centring around predictions (§8.5)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError, ShapeError
from spg.imaging.centroid import block_moments
from spg.imaging.threshold import Polarity


def spot(
    shape: tuple[int, int], centre: tuple[float, float], peak: float, sigma: float
) -> np.ndarray:
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    g = peak * np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2 * sigma**2))
    return g


def test_threshold_is_subtracted_and_corners_get_zero_weight() -> None:
    image = np.array(
        [
            [10, 10, 10, 10],
            [10, 60, 90, 10],
            [10, 60, 10, 10],
        ],
        dtype=np.uint8,
    )
    m = block_moments(image, [[0, 0, 4, 3]], 50)
    # weights: 10 at (1,1), 40 at (2,1), 10 at (1,2); every 10 is below t and weighs nothing.
    np.testing.assert_allclose(m.xy[0], [(10 * 1 + 40 * 2 + 10 * 1) / 60, (10 + 40 + 20) / 60])
    assert m.sum[0] == 60 and m.area[0] == 3 and m.peak[0] == 90


def test_symmetric_spot_is_centred_exactly_at_pixel_centres_convention() -> None:
    image = np.full((15, 17), 5, np.uint8)
    image[6:9, 7:10] = 100
    image[7, 8] = 200
    m = block_moments(image, [[7, 6, 3, 3]], 50)
    # The centre of the top-left pixel is (0, 0): the middle pixel is at column 8, row 7.
    np.testing.assert_allclose(m.xy[0], [8.0, 7.0])


@given(st.floats(4.0, 12.0), st.floats(4.0, 12.0))
@settings(max_examples=30, deadline=None)
def test_centre_of_gravity_follows_a_subpixel_spot(cx: float, cy: float) -> None:
    image = np.rint(spot((17, 17), (cx, cy), 230.0, 1.2)).astype(np.uint8)
    m = block_moments(image, [[0, 0, 17, 17]], 0)
    np.testing.assert_allclose(m.xy[0], [cx, cy], atol=0.02)


def test_dark_polarity_weights_t_minus_g() -> None:
    image = np.full((7, 7), 200, np.uint8)
    image[2:5, 3] = 40
    image[3, 2] = 40
    bright = block_moments(255 - image, [[0, 0, 7, 7]], 255 - 100)
    dark = block_moments(image, [[0, 0, 7, 7]], 100, Polarity.DARK)
    np.testing.assert_allclose(dark.xy, bright.xy)
    assert dark.sum[0] == bright.sum[0] == 4 * 60 and dark.peak[0] == 40 and dark.area[0] == 4


def test_zero_sum_block_falls_back_to_the_pixel_mean() -> None:
    image = np.zeros((5, 5), np.uint8)
    image[1, 1] = image[1, 3] = 80
    m = block_moments(image, [[1, 1, 3, 1]], 80)
    assert m.sum[0] == 0 and m.area[0] == 2
    np.testing.assert_allclose(m.xy[0], [2.0, 1.0])


def test_large_blocks_are_centred_like_small_ones() -> None:
    rng = np.random.default_rng(5)
    image = rng.integers(0, 256, (120, 120), dtype=np.uint8)
    boxes = np.array([[3, 4, 100, 90], [10, 10, 5, 6]])
    both = block_moments(image, boxes, 100)
    for k, box in enumerate(boxes):
        one = block_moments(image, box[None], 100)
        np.testing.assert_allclose(one.xy[0], both.xy[k])
        assert one.sum[0] == both.sum[k] and one.area[0] == both.area[k]


@pytest.mark.parametrize("box", [[-1, 0, 3, 3], [0, 0, 0, 3], [8, 8, 3, 3], [0, 0, 11, 1]])
def test_blocks_outside_the_image_are_rejected(box: list[int]) -> None:
    with pytest.raises(InputError, match=r"boxes\[0\]"):
        block_moments(np.zeros((10, 10), np.uint8), [box], 10)


def test_block_arguments_are_checked() -> None:
    with pytest.raises(ShapeError):
        block_moments(np.zeros((10, 10), np.uint8), [[0, 0, 3]], 10)
    with pytest.raises(ShapeError, match="whole pixels"):
        block_moments(np.zeros((10, 10), np.uint8), [[0.5, 0, 3, 3]], 10)
    with pytest.raises(InputError, match="threshold"):
        block_moments(np.zeros((10, 10), np.uint8), [[0, 0, 3, 3]], 300)
    assert block_moments(np.zeros((4, 4), np.uint8), np.zeros((0, 4), int), 3).xy.shape == (0, 2)
