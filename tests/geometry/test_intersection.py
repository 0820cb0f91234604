"""Least-squares intersection (§8.1.5, §8.3): exact recovery, σ̂0 ≈ σ, coverage, rejections."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from spg.errors import ConvergenceError, DegenerateGeometry, InputError, ShapeError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.intersection import (
    Intersections,
    TargetStatus,
    intersect,
    intersect_target,
)
from spg.geometry.lsq import gauss_newton

SIGMA = 0.001  # image mm, about a tenth of a pixel (the thesis' σ̂0 is 0.0013-0.0039 mm)


def nac_cameras(distortion: bool = True) -> list[Camera]:
    """Three cameras about 3 m from the isocentre, 90° apart, camera 1 45° above (§6.1)."""
    lens = BrownDistortion(k1=5e-3, p1=1e-4) if distortion else None
    centres = ([0.0, 2121.0, 2121.0], [3000.0, 0.0, 0.0], [0.0, 100.0, -3000.0])
    ups = ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0))
    return [
        Camera(
            Interior(c=-13.0, xp=0.02, yp=-0.01, distortion=lens),
            Exterior.look_at(c, [0, 0, 0], up),
        )
        for c, up in zip(centres, ups, strict=True)
    ]


def observe(cams: list[Camera], points: np.ndarray) -> np.ndarray:
    return np.stack([c.project(points) for c in cams])


@pytest.fixture(scope="module")
def cams() -> list[Camera]:
    return nac_cameras()


@pytest.fixture(scope="module")
def targets() -> np.ndarray:
    return np.random.default_rng(7).uniform(-150.0, 150.0, size=(8, 3))


# --- accuracy ---------------------------------------------------------------------------------


def test_noise_free_exact_recovery(cams: list[Camera], targets: np.ndarray) -> None:
    result = intersect(cams, observe(cams, targets))
    assert isinstance(result, Intersections)
    assert all(s is TargetStatus.INTERSECTED for s in result.status)
    np.testing.assert_allclose(result.points, targets, rtol=1e-9, atol=1e-9)
    assert np.all(result.sigma0 < 1e-9)
    np.testing.assert_array_equal(result.rays, 3)
    np.testing.assert_array_equal(result.dof, 3)
    assert result.residuals.shape == (3, 8, 2)
    assert np.abs(result.residuals).max() < 1e-10


def test_single_and_batch_agree(cams: list[Camera], targets: np.ndarray) -> None:
    """(The monitoring path's linearised step is held against the batch in test_monitoring.)"""
    obs = observe(cams, targets) + np.random.default_rng(1).normal(0.0, SIGMA, (3, 8, 2))
    batch = intersect(cams, obs)
    for n in range(8):
        single = intersect_target(cams, obs[:, n])
        np.testing.assert_allclose(single.point, batch.points[n], atol=1e-9)
        np.testing.assert_allclose(single.covariance, batch.covariance[n], rtol=1e-9)
        assert single.sigma0 == pytest.approx(batch.sigma0[n], rel=1e-9)


def test_matches_the_shared_least_squares_driver(cams: list[Camera], targets: np.ndarray) -> None:
    """The hand-written normal equations give the same estimate, cofactor and σ̂0 as lsq."""
    obs = observe(cams, targets[:1]) + np.random.default_rng(2).normal(0.0, SIGMA, (3, 1, 2))
    ideal = np.stack([c.undistort(obs[k]) for k, c in enumerate(cams)])[:, 0]  # (C, 2)
    Ps = [c.projection_matrix for c in cams]

    def residual(x: np.ndarray) -> np.ndarray:
        h = np.stack([P @ np.append(x, 1.0) for P in Ps])
        return (h[:, :2] / h[:, 2:] - ideal).ravel()

    def jacobian(x: np.ndarray) -> np.ndarray:
        rows = []
        for P in Ps:
            h = P @ np.append(x, 1.0)
            uv = h[:2] / h[2]
            rows.append((P[:2, :3] - uv[:, None] * P[2, :3]) / h[2])
        return np.vstack(rows)

    ref = gauss_newton(residual, jacobian, targets[0] + 1.0)
    got = intersect(cams, obs).target(0)
    np.testing.assert_allclose(got.point, ref.x, atol=1e-9)
    np.testing.assert_allclose(got.cofactor, ref.cofactor, rtol=1e-6)
    assert got.sigma0 == pytest.approx(ref.sigma0, rel=1e-6)
    assert got.dof == ref.dof == 3
    np.testing.assert_allclose(got.residuals.ravel(), ref.residuals, atol=1e-10)


def test_sigma0_estimates_the_image_noise(cams: list[Camera]) -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-150.0, 150.0, size=(400, 3))
    obs = observe(cams, pts) + rng.normal(0.0, SIGMA, (3, 400, 2))
    result = intersect(cams, obs)
    pooled = math.sqrt(np.sum(result.sigma0**2 * result.dof) / np.sum(result.dof))
    # 1200 degrees of freedom: the pooled σ̂0 is within ±2 % (1σ) of σ; allow 8 %.
    assert pooled == pytest.approx(SIGMA, rel=0.08)


def test_reported_std_covers_the_true_error_at_the_nominal_rate(cams: list[Camera]) -> None:
    """Monte Carlo: with the a-priori σ the standardized errors are N(0, 1) and the
    Mahalanobis distances χ²(3); with σ̂0 (dof 3) they follow Student's t with 3 dof."""
    rng = np.random.default_rng(4)
    n = 3000
    pts = rng.uniform(-150.0, 150.0, size=(n, 3))
    obs = observe(cams, pts) + rng.normal(0.0, SIGMA, (3, n, 2))
    prior = intersect(cams, obs, a_priori_sigma=SIGMA)
    err = prior.points - pts
    z = err / prior.std
    tol = 3.5 * math.sqrt(0.683 * 0.317 / (3 * n))
    assert np.mean(np.abs(z) <= 1.0) == pytest.approx(0.6827, abs=tol)
    assert np.mean(np.abs(z) <= 1.96) == pytest.approx(
        0.95, abs=3.5 * math.sqrt(0.05 * 0.95 / (3 * n))
    )
    d2 = np.einsum("ki,kij,kj->k", err, np.linalg.inv(prior.covariance), err)
    assert np.mean(d2 <= stats.chi2.ppf(0.95, 3)) == pytest.approx(0.95, abs=0.015)

    post = intersect(cams, obs)
    t = (post.points - pts) / post.std
    assert np.mean(np.abs(t) <= 1.0) == pytest.approx(2 * stats.t.cdf(1.0, 3) - 1, abs=tol)


# --- rays, statuses, residuals ----------------------------------------------------------------


def test_partial_visibility_and_one_ray_targets(cams: list[Camera], targets: np.ndarray) -> None:
    obs = observe(cams, targets[:4]).copy()
    obs[2, 1] = np.nan  # two rays
    obs[1:, 2] = np.nan  # one ray
    obs[:, 3] = np.nan  # not seen
    result = intersect(cams, obs)
    assert result.status == (
        TargetStatus.INTERSECTED,
        TargetStatus.INTERSECTED,
        TargetStatus.ONE_RAY,
        TargetStatus.NOT_SEEN,
    )
    assert result.rays.tolist() == [3, 2, 1, 0]
    assert result.dof.tolist() == [3, 1, 0, 0]
    assert result.intersected.tolist() == [True, True, False, False]
    np.testing.assert_allclose(result.points[:2], targets[:2], atol=1e-9)
    assert np.all(np.isnan(result.points[2:]))
    assert np.all(np.isnan(result.std[2:]))
    assert np.all(np.isnan(result.residuals[2, 1]))  # unseen ray has no residual
    assert np.all(np.isfinite(result.residuals[:2, 1]))
    one = result.target(2)
    assert not one.intersected
    assert one.rays == 1
    assert len(result) == 4


def test_residuals_are_computed_minus_observed(cams: list[Camera], targets: np.ndarray) -> None:
    obs = observe(cams, targets[:1]).copy()
    obs[0, 0, 0] += 0.01  # observed x too large in camera 0
    result = intersect(cams, obs).target(0)
    assert result.residuals[0, 0] < -0.001  # computed − observed < 0
    assert result.sigma0 > 0.001


def test_a_priori_sigma_scales_the_cofactor(cams: list[Camera], targets: np.ndarray) -> None:
    obs = observe(cams, targets) + np.random.default_rng(5).normal(0.0, SIGMA, (3, 8, 2))
    post = intersect(cams, obs)
    prior = intersect(cams, obs, a_priori_sigma=0.002)
    np.testing.assert_allclose(prior.cofactor, post.cofactor)
    np.testing.assert_allclose(prior.covariance, 0.002**2 * post.cofactor)
    np.testing.assert_allclose(post.covariance, post.sigma0[:, None, None] ** 2 * post.cofactor)
    np.testing.assert_allclose(post.std, np.sqrt(np.einsum("kii->ki", post.covariance)))


def test_depth_is_the_weak_direction_with_two_cameras() -> None:
    # Two cameras 20° apart looking along −Z: Z (depth) is far less precise than X and Y.
    cams = [
        Camera(Interior(c=-13.0), Exterior.look_at([x, 0.0, 3000.0], [0.0, 0.0, 0.0]))
        for x in (-530.0, 530.0)
    ]
    obs = observe(cams, np.zeros((1, 3))) + np.random.default_rng(6).normal(0, SIGMA, (2, 1, 2))
    r = intersect(cams, obs, a_priori_sigma=SIGMA).target(0)
    assert r.dof == 1
    assert r.std[2] > 4 * r.std[0]
    assert r.std[2] > 4 * r.std[1]


def test_result_is_frozen_and_read_only(cams: list[Camera], targets: np.ndarray) -> None:
    result = intersect(cams, observe(cams, targets))
    with pytest.raises(AttributeError):
        result.points = np.zeros((8, 3))  # type: ignore[misc]
    with pytest.raises(ValueError):
        result.points[0, 0] = 1.0
    with pytest.raises(AttributeError):
        result.target(0).sigma0 = 1.0  # type: ignore[misc]


def test_distortion_is_removed_before_intersecting(targets: np.ndarray) -> None:
    cams = nac_cameras(distortion=True)
    ideal = nac_cameras(distortion=False)
    obs = observe(cams, targets)
    assert np.abs(obs - observe(ideal, targets)).max() > 1e-4
    np.testing.assert_allclose(intersect(cams, obs).points, targets, atol=1e-9)
    # Treating the distorted observations as ideal gives a visibly wrong answer.
    assert np.abs(intersect(ideal, obs).points - targets).max() > 1e-3


# --- rejections -------------------------------------------------------------------------------


def test_rays_along_one_line_are_degenerate() -> None:
    # Both cameras on the X axis, looking at each other: a target on that axis is not fixed.
    cams = [
        Camera(Interior(c=-13.0), Exterior.look_at([-3000.0, 0.0, 0.0], [0.0, 0.0, 0.0])),
        Camera(Interior(c=-13.0), Exterior.look_at([3000.0, 0.0, 0.0], [0.0, 0.0, 0.0])),
    ]
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 200.0, 100.0]])
    result = intersect(cams, observe(cams, pts))
    assert result.status[0] is TargetStatus.DEGENERATE
    assert result.status[1] is TargetStatus.INTERSECTED  # the other target is unaffected
    assert np.all(np.isnan(result.points[0]))
    with pytest.raises(DegenerateGeometry, match="do not fix the point"):
        intersect_target(cams, observe(cams, pts[:1])[:, 0])


def test_too_few_rays_raise_for_a_single_target(cams: list[Camera], targets: np.ndarray) -> None:
    obs = observe(cams, targets[:1])[:, 0].copy()
    obs[1:] = np.nan
    with pytest.raises(DegenerateGeometry, match="seen by 1 camera"):
        intersect_target(cams, obs)


def test_not_converged_is_reported(cams: list[Camera], targets: np.ndarray) -> None:
    obs = observe(cams, targets) + np.random.default_rng(8).normal(0.0, 0.01, (3, 8, 2))
    result = intersect(cams, obs, max_iterations=1)
    assert all(s is TargetStatus.NOT_CONVERGED for s in result.status)
    assert np.all(np.isnan(result.points))
    with pytest.raises(ConvergenceError):
        intersect_target(cams, obs[:, 0], max_iterations=1)


def test_needs_two_cameras(cams: list[Camera]) -> None:
    with pytest.raises(DegenerateGeometry, match="at least 2 cameras"):
        intersect(cams[:1], np.zeros((1, 1, 2)))


def test_rejects_objects_that_are_not_cameras(cams: list[Camera]) -> None:
    with pytest.raises(InputError, match="not a ProjectiveCamera"):
        intersect([cams[0], object()], np.zeros((2, 1, 2)))  # type: ignore[list-item]


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((2, 4, 2)),  # wrong number of cameras
        np.zeros((3, 4, 3)),  # three coordinates
        np.zeros((3, 4)),
        np.array([[[np.inf, 0.0]]] * 3),  # infinite, not NaN
        np.array([[[np.nan, 0.0]], [[0.0, 0.0]], [[0.0, 0.0]]]),  # half a NaN
    ],
)
def test_bad_observation_arrays(cams: list[Camera], bad: np.ndarray) -> None:
    with pytest.raises(ShapeError):
        intersect(cams, bad)


@pytest.mark.parametrize("sigma", [0.0, -1.0, math.nan, math.inf])
def test_bad_a_priori_sigma(cams: list[Camera], targets: np.ndarray, sigma: float) -> None:
    with pytest.raises(InputError, match="a_priori_sigma"):
        intersect(cams, observe(cams, targets), a_priori_sigma=sigma)
