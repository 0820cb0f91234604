"""The DLT camera and its decomposition (Eq. 2.50-2.51)."""

from __future__ import annotations

from importlib.resources import files

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import DegenerateGeometry, InputError, ShapeError
from spg.formats.points import parse_points
from spg.geometry.camera import Camera, Exterior, Interior, ProjectiveCamera
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import B_NAMES, DistortionModel, DLTCamera
from spg.geometry.pixel import PixelGeometry

FRAME = parse_points(files("spg.data").joinpath("control_frame_40.txt").read_text(), 3)
CENTRE = FRAME.values.mean(axis=0)
PIXEL = PixelGeometry.centred(0.01096, 0.0076, 512, 512)
# Twelve targets on three faces of the frame (front, left, right): a 3-D field.
TWELVE = ["1", "2", "3", "4", "11", "12", "13", "14", "31", "32", "33", "34"]


def make_camera(
    offset=(-900.0, 500.0, 2600.0), c=-16.0, xp=0.05, yp=-0.03, distortion=None
) -> Camera:
    exterior = Exterior.look_at(CENTRE + np.asarray(offset), CENTRE)
    return Camera(Interior(c=c, xp=xp, yp=yp, distortion=distortion), exterior, PIXEL)


def frame(ids=None):
    table = FRAME if ids is None else FRAME.subset(ids)
    return table.values, table.ids


def rel_err(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b))


# --- the camera -----------------------------------------------------------------------------


def test_dlt_camera_is_a_projective_camera_and_matches_collinearity():
    cam = make_camera(distortion=BrownDistortion(k1=2e-4, k2=-1e-6, p1=1e-5, p2=-2e-5))
    dlt = DLTCamera.from_camera(cam)
    assert isinstance(dlt, ProjectiveCamera)
    P = dlt.projection_matrix
    assert P.shape == (3, 4) and P[2, 3] == 1.0
    X, _ = frame()
    np.testing.assert_allclose(dlt.project(X), cam.project(X), atol=1e-12)
    np.testing.assert_allclose(dlt.project_pixel(X), cam.project_pixel(X), atol=1e-9)
    np.testing.assert_allclose(dlt.principal_point, [0.05, -0.03], atol=1e-12)
    # undistort(observed) is the ideal DLT projection (Eq. 2.50-2.51).
    np.testing.assert_allclose(dlt.undistort(dlt.project(X)), dlt.project_ideal(X), atol=1e-12)
    with pytest.raises(ValueError):
        dlt.projection_matrix[0, 0] = 1.0


def test_dlt_camera_rejects_bad_parameters():
    with pytest.raises(ShapeError):
        DLTCamera(np.ones(10))
    with pytest.raises(ShapeError):
        DLTCamera(np.r_[np.ones(10), np.nan])
    with pytest.raises(InputError, match="perspective"):
        DLTCamera(np.r_[np.ones(8), 0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="perspective"):
        DLTCamera(np.ones(11))  # rank-1 3×3 block
    with pytest.raises(InputError, match="pixel"):
        DLTCamera(make_camera().dlt_parameters()).project_pixel(np.zeros((1, 3)))


def test_from_projection_matrix_normalises_and_detects_principal_plane():
    dlt = DLTCamera.from_camera(make_camera())
    again = DLTCamera.from_projection_matrix(-3.7 * dlt.projection_matrix)
    np.testing.assert_allclose(again.b, dlt.b, rtol=1e-14)
    P = dlt.projection_matrix.copy()
    P[2, 3] = 0.0
    with pytest.raises(DegenerateGeometry, match="principal plane"):
        DLTCamera.from_projection_matrix(P)


def test_parameters_dict():
    dlt = DLTCamera.from_camera(make_camera(distortion=BrownDistortion(k1=1e-4)))
    p = dlt.parameters()
    assert list(p) == [*B_NAMES, "k1"]
    assert list(dlt.parameters(DistortionModel.BROWN)) == [*B_NAMES, "k1", "k2", "p1", "p2"]
    assert DistortionModel.from_names(["k2", "k1"]) is DistortionModel.K1K2
    with pytest.raises(InputError):
        DistortionModel.from_names(["k3"])


# --- decomposition --------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    dx=st.floats(-3000, 3000),
    dy=st.floats(-3000, 3000),
    dz=st.floats(1500, 4000),
    roll=st.floats(-3.0, 3.0),
    c=st.floats(-50.0, -4.0),
    xp=st.floats(-0.5, 0.5),
    yp=st.floats(-0.5, 0.5),
)
def test_decomposition_of_camera_dlt_returns_the_same_camera(dx, dy, dz, roll, c, xp, yp):
    up = (np.sin(roll), np.cos(roll), 0.0)
    try:
        exterior = Exterior.look_at(CENTRE + np.array([dx, dy, dz]), CENTRE, up)
    except DegenerateGeometry:
        return
    cam = Camera(Interior(c=c, xp=xp, yp=yp), exterior)
    dec = DLTCamera(cam.dlt_parameters()).decompose()
    got = dec.camera
    assert got.interior.c == pytest.approx(c, rel=1e-9)
    assert got.interior.xp == pytest.approx(xp, abs=1e-9)
    assert got.interior.yp == pytest.approx(yp, abs=1e-9)
    assert dec.aspect == pytest.approx(1.0, abs=1e-10)
    assert dec.skew == pytest.approx(0.0, abs=1e-10)
    np.testing.assert_allclose(got.exterior.centre, exterior.centre, atol=1e-6)
    np.testing.assert_allclose(got.exterior.rotation, exterior.rotation, atol=1e-10)
    X, _ = frame()
    np.testing.assert_allclose(got.project(X), cam.project(X), atol=1e-9)


def test_decomposition_recovers_aspect_and_skew():
    cam = make_camera(c=-12.0, xp=0.2, yp=-0.1)
    R, C = cam.exterior.rotation, cam.exterior.centre
    aspect, skew = 1.31, 0.004
    K = np.array([[-12.0, -12.0 * skew, 0.2], [0.0, -12.0 * aspect, -0.1], [0.0, 0.0, 1.0]])
    dlt = DLTCamera.from_projection_matrix(K @ np.hstack([R, -(R @ C)[:, None]]))
    dec = dlt.decompose()
    assert dec.aspect == pytest.approx(aspect, rel=1e-10)
    assert dec.skew == pytest.approx(skew, rel=1e-8)
    assert dec.camera.interior.c == pytest.approx(-12.0, rel=1e-10)
    np.testing.assert_allclose(dec.camera.exterior.centre, C, atol=1e-6)
    np.testing.assert_allclose(dec.camera.exterior.rotation, R, atol=1e-10)


# --- the adjustment's Jacobian --------------------------------------------------------------
