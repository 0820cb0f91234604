"""The monitoring loop's per-target intersection (§8.5): same answer, every rejection."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import ConvergenceError, DegenerateGeometry, ShapeError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.dlt import DLTCamera
from spg.geometry.intersection import intersect
from spg.geometry.monitoring_intersection import MonitoringIntersector, _scalar_lens
from tests.geometry.test_intersection import SIGMA, nac_cameras, observe


@pytest.fixture(scope="module")
def cams() -> list[Camera]:
    return nac_cameras()


@pytest.fixture(scope="module")
def targets() -> np.ndarray:
    return np.random.default_rng(7).uniform(-150.0, 150.0, size=(8, 3))


def test_noise_free_exact_recovery(cams: list[Camera], targets: np.ndarray) -> None:
    fast = MonitoringIntersector(cams)
    out = np.empty(3)
    obs = observe(cams, targets)
    for n in range(8):
        sigma0 = fast.intersect_into(obs[:, n], out)
        np.testing.assert_allclose(out, targets[n], rtol=1e-9, atol=1e-9)
        assert sigma0 < 1e-9


def test_agrees_with_the_batch_intersection(cams: list[Camera], targets: np.ndarray) -> None:
    obs = observe(cams, targets) + np.random.default_rng(3).normal(0.0, SIGMA, (3, 8, 2))
    batch = intersect(cams, obs)
    fast = MonitoringIntersector(cams, max_iterations=10, tolerance=1e-10)
    for n in range(8):
        point, sigma0 = fast.intersect(obs[:, n])
        np.testing.assert_allclose(point, batch.points[n], atol=1e-8)
        assert sigma0 == pytest.approx(batch.sigma0[n], rel=1e-6)


def test_refuses_a_missing_target(cams: list[Camera], targets: np.ndarray) -> None:
    obs = observe(cams, targets[:1])[:, 0].copy()
    obs[2] = np.nan
    fast = MonitoringIntersector(cams)
    with pytest.raises(ShapeError):
        fast.intersect_into(obs, np.empty(3))
    with pytest.raises(ShapeError):
        fast.intersect_into(obs[:2], np.empty(3))


def test_degenerate_rays() -> None:
    cams = [
        Camera(Interior(c=-13.0), Exterior.look_at([-3000.0, 0.0, 0.0], [0.0, 0.0, 0.0])),
        Camera(Interior(c=-13.0), Exterior.look_at([3000.0, 0.0, 0.0], [0.0, 0.0, 0.0])),
    ]
    with pytest.raises(DegenerateGeometry, match="do not fix the point"):
        MonitoringIntersector(cams).intersect_into(
            observe(cams, np.zeros((1, 3)))[:, 0], np.empty(3)
        )


def test_not_converged(cams: list[Camera], targets: np.ndarray) -> None:
    obs = observe(cams, targets) + np.random.default_rng(8).normal(0.0, 0.01, (3, 8, 2))
    with pytest.raises(ConvergenceError):
        MonitoringIntersector(cams, max_iterations=1).intersect_into(obs[:, 0], np.empty(3))


def test_needs_two_cameras(cams: list[Camera]) -> None:
    with pytest.raises(DegenerateGeometry, match="at least 2 cameras"):
        MonitoringIntersector(cams[:1])
    assert MonitoringIntersector(cams).cameras == tuple(cams)


# --- the lens shortcut ---------------------------------------------------------------------------


class _ScaledLens:
    """A ProjectiveCamera with a non-Brown correction: the intersector must call undistort()."""

    def __init__(self, cam: Camera) -> None:
        self._cam = cam

    @property
    def projection_matrix(self) -> np.ndarray:
        return self._cam.projection_matrix

    def undistort(self, image_mm: np.ndarray) -> np.ndarray:
        return np.asarray(image_mm) * 1.001

    def project(self, points: np.ndarray) -> np.ndarray:
        return self._cam.project(points) / 1.001


def test_each_cameras_own_undistortion_is_used(targets: np.ndarray) -> None:
    base = nac_cameras(distortion=True)
    mixed = [DLTCamera.from_camera(base[0]), base[1], _ScaledLens(nac_cameras(False)[2])]
    assert _scalar_lens(mixed[0]) is not None  # DLT lens unpacked and verified
    assert _scalar_lens(mixed[1]) is not None  # collinearity camera likewise
    assert _scalar_lens(mixed[2]) is None  # unknown model: falls back to undistort()
    obs = observe(mixed, targets) + np.random.default_rng(12).normal(0, SIGMA, (3, 8, 2))  # type: ignore[arg-type]
    batch = intersect(mixed, obs)  # type: ignore[arg-type]
    fast = MonitoringIntersector(mixed)  # type: ignore[arg-type]
    for n in range(8):
        point, sigma0 = fast.intersect(obs[:, n])
        np.testing.assert_allclose(point, batch.points[n], atol=1e-8)
        assert sigma0 == pytest.approx(batch.sigma0[n], rel=1e-6)


def test_a_camera_whose_undistort_disagrees_is_not_short_cut() -> None:
    class Odd(Camera):
        def undistort(self, image_mm: np.ndarray) -> np.ndarray:
            return super().undistort(image_mm) + 1e-6

    cam = nac_cameras()[0]
    assert _scalar_lens(Odd(cam.interior, cam.exterior)) is None
