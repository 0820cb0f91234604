"""Two-view geometry: fundamental matrices, epipolar distances, cheirality."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import DegenerateGeometry, ShapeError
from spg.geometry.camera import Camera, Exterior, Interior, camera_centre
from spg.geometry.dlt import DLTCamera
from spg.identify.epipolar import epipolar_distance, fundamental_matrix, in_front

from .scenes import make_cameras


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_corresponding_points_lie_on_their_epipolar_lines(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cams = make_cameras(distorted=False)
    X = rng.uniform(-100, 100, size=(6, 3))
    a, b = cams[0].project(X), cams[2].project(X)
    F = fundamental_matrix(cams[0].projection_matrix, cams[2].projection_matrix)
    d = epipolar_distance(F, a, b)
    assert d.shape == (6, 6)
    np.testing.assert_allclose(np.diag(d), 0.0, atol=1e-9)
    # the transpose maps the other way
    np.testing.assert_allclose(np.diag(epipolar_distance(F.T, b, a)), 0.0, atol=1e-9)
    # F from the other direction is F transposed (up to sign and scale)
    G = fundamental_matrix(cams[2].projection_matrix, cams[0].projection_matrix)
    assert min(np.abs(G - F.T).max(), np.abs(G + F.T).max()) < 1e-9


def test_distance_grows_with_the_offset_from_the_line() -> None:
    cams = make_cameras(distorted=False)
    X = np.array([[10.0, 20.0, 30.0]])
    F = fundamental_matrix(cams[0].projection_matrix, cams[1].projection_matrix)
    a, b = cams[0].project(X), cams[1].project(X)
    line = np.array([*a[0], 1.0]) @ F.T
    normal = line[:2] / np.hypot(*line[:2])
    for offset in (0.01, 0.05, 0.2):
        d = epipolar_distance(F, a, b + offset * normal)
        assert d[0, 0] == pytest.approx(offset, rel=1e-9)


def test_in_front_agrees_with_the_collinearity_camera() -> None:
    rng = np.random.default_rng(3)
    X = rng.uniform(-4000, 4000, size=(200, 3))
    for cam in make_cameras():
        np.testing.assert_array_equal(in_front(cam.projection_matrix, X), cam.in_front(X))
        # a DLT's P is only known up to scale, of either sign
        np.testing.assert_array_equal(in_front(-0.02 * cam.projection_matrix, X), cam.in_front(X))


def test_cameras_sharing_a_centre_have_no_epipolar_geometry() -> None:
    ext = Exterior.look_at((2500.0, 0.0, 0.0), (0, 0, 0), (0, 0, 1))
    other = Exterior.look_at((2500.0, 0.0, 0.0), (0, 300, 0), (0, 0, 1))
    a = Camera(Interior(-25.0), ext).projection_matrix
    b = Camera(Interior(-25.0), other).projection_matrix
    with pytest.raises(DegenerateGeometry, match="perspective centre"):
        fundamental_matrix(a, b)


def test_the_epipole_has_no_epipolar_line() -> None:
    cams = make_cameras(distorted=False)
    A, B = cams[0].projection_matrix, cams[1].projection_matrix
    F = fundamental_matrix(A, B)
    e = A @ np.append(camera_centre(B), 1.0)  # epipole in image 0: image of centre 1
    with pytest.raises(DegenerateGeometry, match="epipole"):
        epipolar_distance(F, (e[:2] / e[2])[None, :], np.zeros((1, 2)))


def test_bad_shapes_are_rejected() -> None:
    with pytest.raises(ShapeError):
        fundamental_matrix(np.eye(3), np.eye(3))
    with pytest.raises(ShapeError):
        epipolar_distance(np.eye(3), np.zeros((2, 3)), np.zeros((2, 2)))
    with pytest.raises(ShapeError):
        in_front(make_cameras()[0].projection_matrix, np.zeros((2, 2)))


def test_in_front_holds_for_a_dlt_camera_of_either_sign() -> None:
    """The DLT normalises ``b34 = 1``, which may flip the sign of P; the rule must not care."""
    rng = np.random.default_rng(4)
    X = rng.uniform(-4000, 4000, size=(200, 3))
    for cam in make_cameras():
        dlt = DLTCamera.from_camera(cam)
        np.testing.assert_array_equal(in_front(dlt.projection_matrix, X), cam.in_front(X))
