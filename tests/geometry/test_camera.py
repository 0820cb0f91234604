"""The collinearity camera (Eq. 2.1-2.19, 2.48-2.51) and its ProjectiveCamera face."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import ConvergenceError, DegenerateGeometry, InputError, ShapeError
from spg.geometry.camera import Camera, Exterior, Interior, ProjectiveCamera, camera_centre
from spg.geometry.distortion import BrownDistortion
from spg.geometry.pixel import PixelGeometry
from spg.geometry.rotation import matrix_from_angles

finite = {"allow_nan": False, "allow_infinity": False}


def make_camera(distortion: BrownDistortion | None = None) -> Camera:
    exterior = Exterior.look_at([2500.0, 800.0, 2000.0], [0.0, 0.0, 0.0])
    interior = Interior(c=-13.0, xp=0.05, yp=-0.03, distortion=distortion)
    return Camera(interior, exterior, PixelGeometry.centred(0.01096, 0.0076, 512, 512))


def cloud(rng: np.random.Generator, n: int = 20) -> np.ndarray:
    return rng.uniform(-200.0, 200.0, size=(n, 3))


def test_collinearity_eq_2_9_2_10_written_out() -> None:
    cam = make_camera()
    X = np.array([[120.0, -40.0, 75.0]])
    R = cam.exterior.rotation
    d = X[0] - cam.exterior.centre
    R1, R2, R3 = R @ d  # Eq. 2.13-2.15
    want = [cam.interior.xp + cam.interior.c * R1 / R3, cam.interior.yp + cam.interior.c * R2 / R3]
    np.testing.assert_allclose(cam.project(X)[0], want, rtol=1e-13)
    np.testing.assert_allclose(cam.camera_frame(X)[0], [R1, R2, R3], rtol=1e-13)


def test_projection_matches_the_dlt_parameters() -> None:
    # Eq. 2.50-2.51 with b34 = 1 give the same image coordinates as the collinearity camera.
    cam = make_camera()
    b = cam.dlt_parameters()
    assert b.shape == (11,)
    X = cloud(np.random.default_rng(1))
    denom = X @ b[8:11] + 1.0
    x = (X @ b[0:3] + b[3]) / denom
    y = (X @ b[4:7] + b[7]) / denom
    np.testing.assert_allclose(np.column_stack([x, y]), cam.project(X), rtol=1e-12, atol=1e-12)


def test_projection_matrix_is_homogeneous_projection() -> None:
    cam = make_camera()
    X = cloud(np.random.default_rng(2))
    h = np.column_stack([X, np.ones(len(X))]) @ cam.projection_matrix.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], cam.project(X), rtol=1e-12, atol=1e-12)
    # The perspective centre is P's null vector.
    centre_h = np.append(cam.exterior.centre, 1.0)
    np.testing.assert_allclose(cam.projection_matrix @ centre_h, 0.0, atol=1e-9)


def test_satisfies_the_projective_protocol() -> None:
    assert isinstance(make_camera(), ProjectiveCamera)


def test_look_at_points_the_axis_at_the_target() -> None:
    cam = Camera(Interior(c=-13.0), Exterior.look_at([1000.0, 500.0, 3000.0], [10.0, 20.0, 30.0]))
    np.testing.assert_allclose(cam.project([[10.0, 20.0, 30.0]]), [[0.0, 0.0]], atol=1e-12)
    assert cam.in_front([[10.0, 20.0, 30.0]]).tolist() == [True]
    # The camera looks along −z': the target has R3 < 0 and c < 0 (positive image).
    assert cam.camera_frame([[10.0, 20.0, 30.0]])[0, 2] < 0
    # Behind the camera.
    assert cam.in_front([[2000.0, 1000.0, 6000.0]]).tolist() == [False]


def test_look_at_up_vector_is_image_plus_y() -> None:
    cam = Camera(Interior(c=-13.0), Exterior.look_at([0.0, 0.0, 3000.0], [0.0, 0.0, 0.0]))
    up, right = cam.project([[0.0, 100.0, 0.0], [100.0, 0.0, 0.0]])
    assert up[1] > 0 and abs(up[0]) < 1e-12
    # Looking down −Z with +Y up, object +X appears to the right (+x).
    assert right[0] > 0 and abs(right[1]) < 1e-12


def test_look_at_degenerate() -> None:
    with pytest.raises(DegenerateGeometry):
        Exterior.look_at([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(DegenerateGeometry):
        Exterior.look_at([0.0, 1000.0, 0.0], [0.0, 0.0, 0.0], up=(0.0, 1.0, 0.0))


@settings(max_examples=50)
@given(
    st.floats(-math.pi, math.pi, **finite),
    st.floats(-1.5, 1.5, **finite),
    st.floats(-math.pi, math.pi, **finite),
)
def test_exterior_from_matrix_round_trip(omega: float, kappa: float, phi: float) -> None:
    R = matrix_from_angles(omega, kappa, phi)
    ext = Exterior.from_matrix([1.0, 2.0, 3.0], R)
    np.testing.assert_allclose(ext.rotation, R, atol=1e-12)
    np.testing.assert_allclose(ext.centre, [1.0, 2.0, 3.0])


def test_exterior_rotation_is_read_only() -> None:
    ext = Exterior(0.0, 0.0, 0.0, 0.1, 0.2, 0.3)
    with pytest.raises(ValueError):
        ext.rotation[0, 0] = 2.0


def test_distortion_round_trip_through_the_camera() -> None:
    d = BrownDistortion(k1=2e-4, k2=-1e-6, p1=3e-5, p2=-2e-5)
    cam = make_camera(d)
    ideal_cam = make_camera()
    X = cloud(np.random.default_rng(3))
    observed = cam.project(X)
    assert np.abs(observed - ideal_cam.project(X)).max() > 1e-5  # distortion is visible
    # undistort(observed) is the ideal perspective image of P (Eq. 2.48-2.49).
    np.testing.assert_allclose(cam.undistort(observed), ideal_cam.project(X), atol=1e-11)


def test_brown_correction_eq_2_45() -> None:
    d = BrownDistortion(k1=1e-3, k2=2e-5, k3=-1e-7, p1=4e-4, p2=-3e-4)
    x, y = 1.2, -0.7
    r2 = x * x + y * y
    radial = d.k1 * r2 + d.k2 * r2**2 + d.k3 * r2**3
    want = [
        x * radial + d.p1 * (r2 + 2 * x * x) + 2 * d.p2 * x * y,
        y * radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * y * y),
    ]
    np.testing.assert_allclose(d.correction([[x, y]])[0], want, rtol=1e-14)
    np.testing.assert_allclose(d.undistort(d.distort([[x, y]])), [[x, y]], atol=1e-12)


def test_brown_jacobian_matches_finite_differences() -> None:
    xy = np.array([[1.1, -0.4], [-0.3, 0.9]])
    coeffs = np.array([1e-3, 2e-5, -1e-7, 4e-4, -3e-4])
    J = BrownDistortion(*coeffs).correction_jacobian(xy)
    for k in range(5):
        step = np.zeros(5)
        step[k] = 1e-3 * max(abs(coeffs[k]), 1e-6)
        up = BrownDistortion(*(coeffs + step)).correction(xy)
        down = BrownDistortion(*(coeffs - step)).correction(xy)
        np.testing.assert_allclose(J[:, :, k], (up - down) / (2 * step[k]), rtol=1e-6, atol=1e-12)


def test_distort_refuses_a_lens_it_cannot_invert() -> None:
    with pytest.raises(ConvergenceError):
        BrownDistortion(k1=5.0).distort([[2.0, 2.0]])


def test_project_pixel_uses_the_raster() -> None:
    cam = make_camera()
    X = cloud(np.random.default_rng(4), 5)
    np.testing.assert_allclose(
        cam.pixel.to_image_mm(cam.project_pixel(X)),  # type: ignore[union-attr]
        cam.project(X),
        atol=1e-12,
    )
    bare = Camera(cam.interior, cam.exterior)
    with pytest.raises(InputError, match="pixel"):
        bare.project_pixel(X)


def test_dlt_parameters_refuse_origin_in_principal_plane() -> None:
    # Camera at (0, 0, 1000) looking along −X: the object origin lies in its principal plane.
    cam = Camera(Interior(c=-13.0), Exterior.look_at([0.0, 0.0, 1000.0], [-1000.0, 0.0, 1000.0]))
    with pytest.raises(DegenerateGeometry, match="principal plane"):
        cam.dlt_parameters()


@pytest.mark.parametrize("c", [0.0, math.nan, math.inf])
def test_interior_rejects_bad_principal_distance(c: float) -> None:
    with pytest.raises(InputError):
        Interior(c=c)


def test_bad_point_arrays_rejected() -> None:
    cam = make_camera()
    with pytest.raises(ShapeError):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ShapeError):
        cam.undistort(np.zeros((4, 3)))
    with pytest.raises(ShapeError):
        Exterior.look_at([0.0, 0.0], [1.0, 1.0, 1.0])


def test_camera_centre_is_the_perspective_centre() -> None:
    for cam in (make_camera(), make_camera(BrownDistortion(k1=4e-4))):
        np.testing.assert_allclose(camera_centre(cam.projection_matrix), cam.exterior.centre)


def test_centre_is_invariant_to_the_scale_of_p() -> None:
    P = make_camera().projection_matrix
    np.testing.assert_allclose(camera_centre(-3.7 * P), camera_centre(P))


def test_a_camera_at_infinity_is_rejected() -> None:
    P = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])
    with pytest.raises(DegenerateGeometry, match="singular"):
        camera_centre(P)
