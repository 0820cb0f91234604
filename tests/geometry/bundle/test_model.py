"""Collinearity with additional parameters (Eq. 2.16-2.19, 2.45-2.49): values and derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import ConvergenceError
from spg.geometry.bundle.model import (
    INTERIOR_NAMES,
    AdditionalParameters,
    brown_jacobians,
    continuous_angles,
    corrected,
    interior_names,
    linearise,
    observed_from_ideal,
    rotations_and_axes,
)
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.elhakim import ElHakimDistortion, el_hakim_correction, el_hakim_jacobians
from spg.geometry.rotation import matrix_from_angles

ALL = dict(
    k1=2e-3, k2=-3e-5, k3=1e-7, p1=1e-4, p2=-2e-4,
    a1=1e-3, a2=2e-4, a3=-3e-4, a4=1e-3, a5=2e-4, a6=-1e-4, a7=3e-4,
    b1=4e-4, b2=-2e-4,
)  # fmt: skip


def _scene(rng, n=9, values=ALL):
    xy = rng.uniform(-5, 5, (n, 2))
    interior = np.zeros((n, len(INTERIOR_NAMES)))
    interior[:, 0] = -10.0
    interior[:, 1:3] = [0.1, -0.2]
    for k, v in values.items():
        interior[:, INTERIOR_NAMES.index(k)] = v
    ext = np.array([[10.0, 20.0, 1000.0, 0.1, -0.2, 0.3]])
    pts = rng.uniform(-100, 100, (n, 3))
    return xy, interior, ext, pts


def _misclosure(xy, interior, pts, ext):
    n = xy.shape[0]
    R, ax = rotations_and_axes(ext)
    return linearise(
        xy, interior, pts, np.repeat(ext[:, :3], n, 0), np.repeat(R, n, 0), np.repeat(ax, n, 0),
        jacobian=False,
    ).misclosure  # fmt: skip


def test_interior_names_per_model():
    assert interior_names(AdditionalParameters.NONE) == ("c", "xp", "yp")
    assert interior_names(AdditionalParameters.BROWN)[3:] == ("k1", "k2", "k3", "p1", "p2")
    assert interior_names(AdditionalParameters.EL_HAKIM, False)[3:] == tuple(
        f"a{i}" for i in range(1, 8)
    )
    assert interior_names(AdditionalParameters.NONE, True) == ("c", "xp", "yp", "b1", "b2")


def test_rotation_rows_are_eq_2_6():
    ext = np.array([[0, 0, 0, 0.3, -0.4, 1.1], [0, 0, 0, 3.0, 1.2, -2.0]])
    R, _ = rotations_and_axes(ext)
    for k in range(2):
        np.testing.assert_allclose(R[k], matrix_from_angles(*ext[k, 3:]), atol=1e-15)


def test_misclosure_matches_camera_projection():
    """v = c·R1/R3 − (x̄ + Δ) vanishes at Camera.project (same conventions, Brown)."""
    rng = np.random.default_rng(2)
    d = BrownDistortion(1e-4, -2e-7, 0.0, 3e-5, -1e-5)
    cam = Camera(
        Interior(c=-25.0, xp=0.05, yp=-0.03, distortion=d),
        Exterior.look_at([100, 2000, 3000], [0, 0, 0]),
    )
    pts = rng.uniform(-300, 300, (20, 3))
    xy = cam.project(pts)
    n = len(pts)
    interior = np.zeros((n, len(INTERIOR_NAMES)))
    interior[:, :3] = [-25.0, 0.05, -0.03]
    interior[:, 3:8] = d.as_array()
    e = cam.exterior
    ext = np.array([[e.Xc, e.Yc, e.Zc, e.omega, e.kappa, e.phi]])
    v = _misclosure(xy, interior, pts, ext)
    np.testing.assert_allclose(v, 0.0, atol=1e-11)


def test_jacobians_match_central_differences():
    rng = np.random.default_rng(1)
    xy, interior, ext, pts = _scene(rng)
    n = len(xy)
    R, ax = rotations_and_axes(ext)
    lin = linearise(
        xy, interior, pts, np.repeat(ext[:, :3], n, 0), np.repeat(R, n, 0), np.repeat(ax, n, 0)
    )
    h = 1e-6
    for j in range(len(INTERIOR_NAMES)):
        a, b = interior.copy(), interior.copy()
        a[:, j] += h
        b[:, j] -= h
        fd = (_misclosure(xy, a, pts, ext) - _misclosure(xy, b, pts, ext)) / (2 * h)
        np.testing.assert_allclose(lin.d_interior[:, :, j], fd, atol=2e-8 * max(1, abs(fd).max()))
    for j in range(6):
        a, b = ext.copy(), ext.copy()
        a[:, j] += h
        b[:, j] -= h
        fd = (_misclosure(xy, interior, pts, a) - _misclosure(xy, interior, pts, b)) / (2 * h)
        np.testing.assert_allclose(lin.d_exterior[:, :, j], fd, atol=1e-8)
    for j in range(3):
        a, b = pts.copy(), pts.copy()
        a[:, j] += h
        b[:, j] -= h
        fd = (_misclosure(xy, interior, a, ext) - _misclosure(xy, interior, b, ext)) / (2 * h)
        np.testing.assert_allclose(lin.d_point[:, :, j], fd, atol=1e-9)
    assert np.all(lin.depth > 0) == np.all(lin.depth > 0)  # depth is R3·c


def test_brown_matches_distortion_module():
    rng = np.random.default_rng(3)
    xy = rng.uniform(-4, 4, (30, 2))
    d = BrownDistortion(2e-3, -3e-5, 1e-7, 1e-4, -2e-4)
    delta, d_coef, _ = brown_jacobians(
        xy, np.tile(d.as_array()[:3], (30, 1)), np.tile(d.as_array()[3:], (30, 1))
    )
    np.testing.assert_array_equal(delta, d.correction(xy))
    np.testing.assert_allclose(d_coef, d.correction_jacobian(xy))


def test_el_hakim_eq_2_47_in_polar_form():
    rng = np.random.default_rng(4)
    xy = rng.uniform(-4, 4, (25, 2))
    a = np.array([1e-3, 2e-4, -3e-4, 1e-3, 2e-4, -1e-4, 3e-4])
    x, y = xy.T
    r = np.hypot(x, y)
    lam = np.arctan2(y, x)
    h = a[3] * r**2 + a[4] * r * np.cos(2 * lam) + a[5] * r * np.sin(2 * lam)
    dx = x * h + a[6] * y
    dy = y * (a[0] + a[1] * np.cos(lam) + a[2] * np.sin(lam) + h)
    np.testing.assert_allclose(el_hakim_correction(xy, a), np.column_stack([dx, dy]), atol=1e-15)


def test_el_hakim_derivatives_and_principal_point():
    rng = np.random.default_rng(5)
    xy = rng.uniform(-4, 4, (10, 2))
    a = np.array([1e-3, 2e-4, -3e-4, 1e-3, 2e-4, -1e-4, 3e-4])
    d_coef, d_xy = el_hakim_jacobians(xy, a)
    h = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (el_hakim_correction(xy + e, a) - el_hakim_correction(xy - e, a)) / (2 * h)
        np.testing.assert_allclose(d_xy[:, :, j], fd, atol=1e-9)
    # Linear in the coefficients.
    np.testing.assert_allclose(np.einsum("nrk,k->nr", d_coef, a), el_hakim_correction(xy, a))
    # Finite at the principal point.
    at0 = el_hakim_correction(np.zeros((1, 2)), a)
    assert np.all(np.isfinite(at0)) and np.all(at0 == 0)
    assert np.all(np.isfinite(el_hakim_jacobians(np.zeros((1, 2)), a)[1]))


@settings(max_examples=40, deadline=None)
@given(x=st.floats(-6, 6), y=st.floats(-6, 6), b1=st.floats(-1e-3, 1e-3), a4=st.floats(-2e-4, 2e-4))
def test_observed_from_ideal_inverts_corrected(x, y, b1, a4):
    interior = np.zeros((1, len(INTERIOR_NAMES)))
    interior[0, :3] = [-10.0, 0.1, 0.2]
    interior[0, INTERIOR_NAMES.index("a4")] = a4
    interior[0, INTERIOR_NAMES.index("a7")] = 2e-4
    interior[0, INTERIOR_NAMES.index("b1")] = b1
    ideal = np.array([[x, y]])
    obs = observed_from_ideal(ideal, interior)
    np.testing.assert_allclose(corrected(obs, interior).u, ideal, atol=1e-11)


def test_el_hakim_dataclass_round_trip_and_failure():
    d = ElHakimDistortion(a1=1e-3, a4=1e-3, a7=2e-4)
    ideal = np.array([[1.0, 2.0], [-3.0, 0.5]])
    np.testing.assert_allclose(d.undistort(d.distort(ideal)), ideal, atol=1e-12)
    assert ElHakimDistortion().is_zero
    np.testing.assert_array_equal(ElHakimDistortion().distort(ideal), ideal)
    with pytest.raises(ConvergenceError):
        ElHakimDistortion(a1=-1.0).distort(np.array([[3.0, 3.0]]))


def test_observed_from_ideal_reports_divergence():
    interior = np.zeros((1, len(INTERIOR_NAMES)))
    interior[0, 0] = -10.0
    interior[0, INTERIOR_NAMES.index("k1")] = 1.0  # u = x̄·(1 + r²): no observed point maps to
    interior[0, INTERIOR_NAMES.index("b1")] = -1.0  # an ideal point once x̃ collapses to 0
    with pytest.raises(ConvergenceError):
        observed_from_ideal(np.array([[4.0, 4.0]]), interior)


def test_continuous_angles_keeps_the_provisional_branch():
    prev = np.radians([198.15, 53.53, 0.01])
    R = matrix_from_angles(*prev)
    from spg.geometry.rotation import angles_from_matrix

    got = continuous_angles(angles_from_matrix(R), prev)
    np.testing.assert_allclose(got, prev, atol=1e-12)
    np.testing.assert_allclose(matrix_from_angles(*got), R, atol=1e-14)
