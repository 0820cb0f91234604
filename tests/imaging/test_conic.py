"""The perspective ellipse of a circular target and its centre bias."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import DegenerateGeometry
from spg.geometry.distortion import BrownDistortion
from spg.imaging.conic import disc_conics, ellipse_centre_px, plane_basis, tilt_bias_mm

from .conftest import thesis_camera


def test_plane_basis_is_orthonormal_and_normal_to_n() -> None:
    rng = np.random.default_rng(4)
    n = rng.normal(size=(50, 3))
    n[0] = (1, 0, 0)
    u, v = plane_basis(n)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    for a, b in ((u, v), (u, n), (v, n)):
        np.testing.assert_allclose(np.einsum("ki,ki->k", a, b), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1)


def test_rim_points_lie_on_the_conic_and_centres_project() -> None:
    cam = thesis_camera(np.array([400.0, 300.0, 3000.0]), np.zeros(3))
    rng = np.random.default_rng(1)
    centres = rng.uniform(-300, 300, (10, 3))
    normals = rng.normal(size=(10, 3))
    normals[:, 2] = np.abs(normals[:, 2]) + 1.0
    conics = disc_conics(cam, centres, normals, np.full(10, 8.0))
    u, v = plane_basis(normals)
    for k in range(10):
        t = np.linspace(0, 2 * np.pi, 16)
        rim = centres[k] + 4.0 * (np.cos(t)[:, None] * u[k] + np.sin(t)[:, None] * v[k])
        ideal = cam.project(rim) - [cam.interior.xp, cam.interior.yp]
        h = np.column_stack([ideal, np.ones(16)])
        q = np.einsum("ni,ij,nj->n", h, conics.conic[k], h)
        np.testing.assert_allclose(q, 0, atol=1e-10)
    ideal_centres = cam.project(centres) - [cam.interior.xp, cam.interior.yp]
    np.testing.assert_allclose(conics.projected, ideal_centres, atol=1e-12)


def test_on_axis_tilt_bias_matches_the_closed_form() -> None:
    cam = thesis_camera(np.array([0.0, 0.0, 3000.0]), np.zeros(3))
    for tilt in np.radians([0.0, 20.0, 45.0, 70.0]):
        n = np.array([[0.0, np.sin(tilt), np.cos(tilt)]])
        conics = disc_conics(cam, np.zeros((1, 3)), n, [8.0])
        shift = conics.centre[0] - conics.projected[0]
        assert shift[0] == pytest.approx(0.0, abs=1e-15)
        assert abs(shift[1]) == pytest.approx(abs(tilt_bias_mm(-13.0, 8.0, 3000.0, tilt)), rel=1e-9)
    # The thesis' target, 45°: about a thousandth of a (7.8 µm) pixel.
    assert abs(tilt_bias_mm(-13.0, 8.0, 3000.0, np.radians(45))) / 0.0078 < 0.002


def test_ellipse_centre_in_pixels_applies_distortion_like_projection() -> None:
    dist = BrownDistortion(k1=2e-3, p2=1e-4)
    cam = thesis_camera(np.array([200.0, 100.0, 3000.0]), np.zeros(3), dist)
    centres = np.array([[250.0, -180.0, 10.0], [0.0, 0.0, 0.0]])
    normals = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]])
    # A tiny disc's ellipse centre converges on the projected centre.
    conics = disc_conics(cam, centres, normals, [1e-3, 1e-3])
    np.testing.assert_allclose(
        ellipse_centre_px(cam, conics), cam.project_pixel(centres), atol=1e-9
    )


def test_edge_on_disc_is_degenerate() -> None:
    cam = thesis_camera(np.array([0.0, 0.0, 3000.0]), np.zeros(3))
    with pytest.raises(DegenerateGeometry, match="edge-on"):
        disc_conics(cam, np.zeros((1, 3)), [[1.0, 0.0, 0.0]], [8.0])
