"""Pixel ↔ image-millimetre coordinates, Eq. 2.52-2.53."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from spg.errors import InputError, ShapeError
from spg.geometry.pixel import PixelGeometry

# The Philips cameras of §2.4: 512 × 512 image pixels, sh/sv = 0.01096/0.0076 mm.
PHILIPS = PixelGeometry.centred(0.01096, 0.0076, 512, 512)


def test_eq_2_52_2_53_values() -> None:
    pixel = np.array([[256.0, 256.0], [356.0, 256.0], [256.0, 156.0], [0.0, 512.0]])
    got = PHILIPS.to_image_mm(pixel)
    np.testing.assert_allclose(got[0], [0.0, 0.0])
    # x = (column − h/2)·sh
    assert got[1, 0] == pytest.approx(100 * 0.01096)
    assert got[1, 1] == 0.0
    # y = (v/2 − row)·sv: rows grow downwards, image y grows upwards.
    assert got[2, 1] == pytest.approx(100 * 0.0076)
    np.testing.assert_allclose(got[3], [-256 * 0.01096, -256 * 0.0076])


def test_aspect_ratio_and_chip_scales() -> None:
    assert PHILIPS.aspect_ratio == pytest.approx(0.01096 / 0.0076)
    chip = PixelGeometry.from_chip(6.0, 4.5, 512, 512)  # §2.4: 6.0 by 4.5 mm chip
    assert chip.sh == pytest.approx(6.0 / 512)
    assert chip.sv == pytest.approx(4.5 / 512)
    assert (chip.cx, chip.cy) == (256.0, 256.0)


def test_any_origin_can_be_configured() -> None:
    g = PixelGeometry(sh=0.01, sv=0.02, cx=100.5, cy=40.25, width=640, height=480)
    np.testing.assert_allclose(g.to_image_mm([[100.5, 40.25]]), [[0.0, 0.0]])
    np.testing.assert_allclose(g.to_image_mm([[110.5, 30.25]]), [[0.1, 0.2]])


coords = arrays(
    np.float64,
    st.tuples(st.integers(1, 20), st.just(2)),
    elements=st.floats(-1000.0, 1000.0, allow_nan=False, allow_infinity=False),
)


@given(coords)
def test_pixel_image_round_trip(pixel: np.ndarray) -> None:
    back = PHILIPS.to_pixel(PHILIPS.to_image_mm(pixel))
    np.testing.assert_allclose(back, pixel, atol=1e-10)


@given(coords)
def test_image_pixel_round_trip(image_mm: np.ndarray) -> None:
    g = PixelGeometry(sh=0.0123, sv=0.0087, cx=320.0, cy=239.5, width=640, height=480)
    np.testing.assert_allclose(g.to_image_mm(g.to_pixel(image_mm)), image_mm, atol=1e-10)


def test_contains_uses_pixel_edges() -> None:
    g = PixelGeometry.centred(0.01, 0.01, 10, 8)
    inside = g.contains([[-0.5, -0.5], [9.5, 7.5], [-0.51, 3], [4, 7.51], [5, 4]])
    assert inside.tolist() == [True, True, False, False, True]
    assert g.contains([[0.0, 0.0], [2.0, 2.0]], margin=1.0).tolist() == [False, True]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"sh": 0.0}, "sh"),
        ({"sv": -0.01}, "sv"),
        ({"sh": math.nan}, "sh"),
        ({"cx": math.inf}, "cx"),
        ({"cy": math.nan}, "cy"),
        ({"width": 0}, "width"),
        ({"height": 10.5}, "height"),
    ],
)
def test_invalid_geometry_rejected(kwargs: dict[str, float], field: str) -> None:
    base = {"sh": 0.01, "sv": 0.01, "cx": 5.0, "cy": 5.0, "width": 10, "height": 10}
    base.update(kwargs)
    with pytest.raises(InputError) as info:
        PixelGeometry(**base)  # type: ignore[arg-type]
    assert info.value.field == field


@pytest.mark.parametrize("bad", [np.zeros((3,)), np.zeros((2, 3)), [[np.nan, 1.0]]])
def test_bad_arrays_rejected(bad: object) -> None:
    with pytest.raises(ShapeError):
        PHILIPS.to_image_mm(bad)  # type: ignore[arg-type]
    with pytest.raises(ShapeError):
        PHILIPS.to_pixel(bad)  # type: ignore[arg-type]


def test_geometry_is_frozen() -> None:
    with pytest.raises(AttributeError):
        PHILIPS.sh = 1.0  # type: ignore[misc]
