"""WindowCentring refuses a layout whose trusted window is not wholly inside its image."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import InputError
from spg.geometry.windows import RayWindow, WindowLayout
from spg.imaging.window_centring import WindowCentring


def layout(predicted_px, half_px=(4, 4), shape=(64, 80), scales=(0.01, 0.01)):
    zero = np.zeros(2)
    rays = (
        RayWindow(0, 0, np.array(predicted_px), zero, zero, zero, np.array(half_px), True),
        RayWindow(0, 1, np.array([30.0, 30.0]), zero, zero, zero, np.array([4, 4]), True),
    )
    return WindowLayout(rays, (shape,), (scales,), (0, 1), ())


@pytest.mark.parametrize(
    "predicted_px",
    [
        [3.0, 30.0],  # columns -1..7: the ring's left column is outside the image
        [30.0, 59.6],  # rows 56..64 of 64
        [75.5, 30.0],  # columns 72..80 of 80
        [np.nan, 30.0],
        [30.0, np.inf],
        [1e30, 30.0],
    ],
)
def test_a_window_not_inside_its_image_is_refused(predicted_px):
    # The clipped window lost its ring there (a target leaving through it was not held at the
    # edge) or, for a non-finite position, became garbage int64 indices.
    with pytest.raises(InputError, match="camera 0's window on target 0"):
        WindowCentring(layout(predicted_px), [100])


def test_windows_touching_the_image_edge_from_inside_are_kept():
    for predicted_px in ([4.0, 4.0], [75.4, 59.4], [4.0, 59.0]):
        centring = WindowCentring(layout(predicted_px), [100])
        centring.compute([np.zeros((64, 80), np.uint8)])
        assert np.all(centring.sums == 0.0)


@pytest.mark.parametrize("scales", [(0.0, 0.01), (0.01, -0.01), (np.nan, 0.01), (0.01, np.inf)])
def test_pixel_scales_that_are_not_positive_and_finite_are_refused(scales):
    # A zero scale made every centroid 0 mm (the loop blind to any movement), NaN held forever.
    with pytest.raises(InputError, match="camera 0's pixel scales"):
        WindowCentring(layout([30.0, 30.0], scales=scales), [100])
