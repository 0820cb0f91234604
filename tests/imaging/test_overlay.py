"""Circles and names over a grey image (§4.2.4)."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import InputError, ShapeError
from spg.imaging.overlay import draw_overlay


def test_circles_are_drawn_at_the_subpixel_centres() -> None:
    image = np.full((60, 80), 30, np.uint8)
    rgb = draw_overlay(image, [[20.5, 30.25], [np.nan, np.nan]], radii=5)
    assert rgb.shape == (60, 80, 3) and rgb.dtype == np.uint8
    green = (rgb[:, :, 1] > 100) & (rgb[:, :, 0] < 60)
    ys, xs = np.nonzero(green[:, :40])
    ring = (np.hypot(xs - 20.5, ys - 30.25) > 3.5) & (np.hypot(xs - 20.5, ys - 30.25) < 6.5)
    assert ring.mean() > 0.8  # the circle is round the centre …
    assert green[22:40, 20:28].any()
    np.testing.assert_array_equal(rgb[:, 60:, 0], 30)  # … and the NaN centre is skipped
    named = draw_overlay(image, [[20.5, 30.25]], ["A"], radii=5)
    assert (named[:, 26:40] != rgb[:, 26:40]).any()  # the name is written beside the circle
    boxed = draw_overlay(image, np.zeros((0, 2)), boxes=[[50, 10, 5, 4]])
    assert (boxed[10, 50:55] != 30).any()


def test_overlay_arguments_are_checked() -> None:
    image = np.zeros((10, 10), np.uint8)
    with pytest.raises(ShapeError):
        draw_overlay(image, [1, 2])
    with pytest.raises(InputError, match="names"):
        draw_overlay(image, [[1, 2]], ["a", "b"])
    with pytest.raises(InputError, match="radii"):
        draw_overlay(image, [[1, 2]], radii=0)
