"""DLT calibration from control points (§2.3, §8.1.5, Eq. 2.50-2.51)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from spg.errors import InputError, ShapeError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import B_NAMES, DistortionModel, DLTCamera
from spg.geometry.dlt_calibration import calibrate_dlt
from spg.geometry.dlt_problem import DLTProblem

from .test_dlt import CENTRE, PIXEL, TWELVE, frame, make_camera, rel_err


@pytest.mark.parametrize("model", list(DistortionModel))
def test_analytic_jacobian_matches_finite_differences(model):
    cam = make_camera(distortion=BrownDistortion(k1=3e-4, k2=-2e-6, k3=1e-8, p1=2e-5, p2=-1e-5))
    X, _ = frame()
    problem = DLTProblem(X, cam.project(X), model.names)
    beta, _ = problem.linear()
    assert beta is not None
    rng = np.random.default_rng(0)
    theta = np.concatenate([beta, rng.normal(0.0, 0.05, problem.k)])
    J = problem.jacobian(theta)
    h = 1e-7
    numeric = np.column_stack(
        [
            (problem.residual(theta + h * e) - problem.residual(theta - h * e)) / (2 * h)
            for e in np.eye(theta.size)
        ]
    )
    np.testing.assert_allclose(J, numeric, rtol=1e-5, atol=1e-7)


# --- calibration: accuracy ------------------------------------------------------------------


def test_noise_free_recovers_b_to_1e9():
    cam = make_camera()
    truth = cam.dlt_parameters()
    X, ids = frame(TWELVE)
    cal = calibrate_dlt(X, cam.project(X), ids, pixel=PIXEL)
    assert cal.accepted, cal.reason
    assert rel_err(cal.camera.b, truth) < 1e-9
    assert cal.sigma0 < 1e-9
    assert cal.dof == 24 - 11
    assert list(cal.parameters) == list(B_NAMES)
    assert cal.ids == tuple(ids)
    assert cal.camera.pixel is PIXEL
    assert cal.suspects == () and cal.gross_errors == () and cal.removed == ()
    assert cal.provisional == "linear"
    assert 1.0 <= cal.condition < 100.0
    assert np.max(np.abs(cal.residuals)) < 1e-9


@pytest.mark.parametrize(
    ("model", "distortion"),
    [
        (DistortionModel.K1, BrownDistortion(k1=3e-4)),
        (DistortionModel.K1K2, BrownDistortion(k1=3e-4, k2=-5e-6)),
        (DistortionModel.BROWN, BrownDistortion(k1=3e-4, k2=-5e-6, p1=2e-5, p2=-3e-5)),
        (DistortionModel.FULL, BrownDistortion(k1=3e-4, k2=-5e-6, k3=1e-7, p1=2e-5, p2=-3e-5)),
    ],
)
def test_noise_free_with_distortion_recovers_parameters(model, distortion):
    cam = make_camera(distortion=distortion)
    X, ids = frame()
    cal = calibrate_dlt(X, cam.project(X), ids, distortion=model, max_condition=1e9)
    assert cal.accepted, cal.reason
    assert rel_err(cal.camera.b, cam.dlt_parameters()) < 1e-9
    for name in model.names:
        assert cal.parameters[name] == pytest.approx(getattr(distortion, name), rel=1e-6)
    np.testing.assert_allclose(cal.camera.project(X), cam.project(X), atol=1e-10)


def test_unmodelled_distortion_shows_in_sigma0_and_k1_removes_it():
    cam = make_camera(distortion=BrownDistortion(k1=1e-3))
    X, ids = frame()
    x = cam.project(X)
    plain = calibrate_dlt(X, x, ids)
    with_k1 = calibrate_dlt(X, x, ids, distortion=DistortionModel.K1)
    assert plain.sigma0 > 1e-3
    assert with_k1.sigma0 < 1e-9


def test_sigma0_estimates_the_image_noise():
    cam = make_camera()
    X, ids = frame()
    rng = np.random.default_rng(1)
    sigma = 0.002
    s2 = [
        calibrate_dlt(X, cam.project(X) + rng.normal(0, sigma, (40, 2)), ids).sigma0 ** 2
        for _ in range(20)
    ]
    assert math.sqrt(np.mean(s2)) == pytest.approx(sigma, rel=0.05)


def test_reported_std_covers_true_errors_at_nominal_rate():
    """Monte Carlo over 200 calibrations with 12 points: |b̂ − b| < σ̂_b about 66 % of the time."""
    cam = make_camera()
    truth = cam.dlt_parameters()
    X, ids = frame(TWELVE)
    x = cam.project(X)
    rng = np.random.default_rng(2)
    inside = []
    for _ in range(200):
        cal = calibrate_dlt(X, x + rng.normal(0, 0.003, x.shape), ids)
        std = np.array([cal.std[n] for n in B_NAMES])
        inside.append(np.abs(cal.camera.b - truth) < std)
    rate = np.mean(inside, axis=0)
    expected = 2 * stats.t.cdf(1.0, 13) - 1  # σ̂0 estimated with f = 13
    assert np.all(np.abs(rate - expected) < 0.1), rate
    assert abs(rate.mean() - expected) < 0.04


def test_correlation_matrix_is_a_correlation_matrix():
    cam = make_camera()
    X, ids = frame(TWELVE)
    rng = np.random.default_rng(3)
    cal = calibrate_dlt(X, cam.project(X) + rng.normal(0, 0.002, (12, 2)), ids)
    C = cal.correlation
    assert C.shape == (11, 11)
    np.testing.assert_allclose(np.diag(C), 1.0)
    np.testing.assert_allclose(C, C.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(C) > -1e-10)


def test_residual_sign_is_computed_minus_observed():
    cam = make_camera()
    X, ids = frame()
    x = cam.project(X)
    x[5, 0] += 0.01  # observed too far right: computed − observed < 0
    cal = calibrate_dlt(X, x, ids)
    assert cal.residuals[5, 0] < -0.005
    np.testing.assert_allclose(cal.camera.project(X) - x, cal.residuals, atol=1e-12)


# --- calibration: provisional values (§8.1.5) -----------------------------------------------


def test_starts_from_initial_parameters():
    cam = make_camera()
    X, ids = frame()
    rng = np.random.default_rng(4)
    x = cam.project(X) + rng.normal(0, 0.002, (40, 2))
    previous = DLTCamera.from_camera(make_camera(offset=(-905.0, 497.0, 2610.0)))
    cal = calibrate_dlt(X, x, ids, initial=previous)
    reference = calibrate_dlt(X, x, ids)
    assert cal.accepted and cal.provisional == "initial"
    assert rel_err(cal.camera.b, reference.camera.b) < 1e-9


def test_far_off_initial_still_reaches_the_solution():
    cam = make_camera()
    X, ids = frame()
    x = cam.project(X)
    wrong = DLTCamera.from_camera(make_camera(offset=(2500.0, 300.0, 1500.0), c=-40.0))
    cal = calibrate_dlt(X, x, ids, initial=wrong)
    assert cal.accepted, cal.reason
    assert rel_err(cal.camera.b, cam.dlt_parameters()) < 1e-9


# --- calibration: honest rejection ----------------------------------------------------------


def test_rejects_fewer_than_six_points():
    cam = make_camera()
    X, ids = frame(TWELVE[:5])
    cal = calibrate_dlt(X, cam.project(X), ids)
    assert not cal.accepted
    assert "at least 6" in cal.reason
    assert cal.camera is None and cal.parameters == {}


def test_rejects_too_few_points_for_the_distortion_model():
    cam = make_camera()
    X, ids = frame(TWELVE[:7])
    cal = calibrate_dlt(X, cam.project(X), ids, distortion=DistortionModel.FULL)
    assert not cal.accepted and "at least 9" in cal.reason


@pytest.mark.parametrize("flatness", [0.0, 1e-4])
def test_rejects_coplanar_control_with_condition_number(flatness):
    cam = make_camera()
    rng = np.random.default_rng(5)
    X = rng.uniform(-300, 300, (12, 3))
    X[:, 2] *= flatness
    X += CENTRE
    cal = calibrate_dlt(X, cam.project(X) + rng.normal(0, 0.001, (12, 2)))
    assert not cal.accepted
    assert "coplanar" in cal.reason and "condition number" in cal.reason
    assert cal.condition > 1e6


def test_rejects_collinear_control():
    cam = make_camera()
    t = np.linspace(-300, 300, 10)[:, None]
    X = CENTRE + t * np.array([1.0, 0.5, 0.2])
    cal = calibrate_dlt(X, cam.project(X))
    assert not cal.accepted and "condition number" in cal.reason


def test_rejects_a_distortion_model_the_points_cannot_carry():
    cam = make_camera()
    X, ids = frame(TWELVE)
    cal = calibrate_dlt(X, cam.project(X), ids, distortion=DistortionModel.K1K2K3)
    assert not cal.accepted
    assert "condition number" in cal.reason and "distortion" in cal.reason
    assert cal.camera is not None  # the estimate is kept for inspection


def test_rejects_when_the_object_origin_is_in_the_principal_plane():
    # A camera at z = 0 looking along −z: its principal plane z = 0 holds the object origin.
    exterior = Exterior.look_at([0.0, 0.0, 0.0], [0.0, 0.0, -3000.0])
    cam = Camera(Interior(c=-16.0), exterior)
    rng = np.random.default_rng(6)
    X = rng.uniform(-400, 400, (12, 3)) + np.array([0.0, 0.0, -3000.0])
    cal = calibrate_dlt(X, cam.project(X))
    assert not cal.accepted and "principal plane" in cal.reason


def test_rejects_no_convergence():
    cam = make_camera(distortion=BrownDistortion(k1=1e-3))
    X, ids = frame()
    rng = np.random.default_rng(7)
    x = cam.project(X) + rng.normal(0, 0.002, (40, 2))
    cal = calibrate_dlt(X, x, ids, distortion=DistortionModel.K1, max_iterations=1)
    assert not cal.accepted and "no convergence" in cal.reason


def test_rejects_sigma0_above_the_limit_but_keeps_the_estimate():
    cam = make_camera()
    X, ids = frame()
    rng = np.random.default_rng(8)
    x = cam.project(X) + rng.normal(0, 0.03, (40, 2))
    cal = calibrate_dlt(X, x, ids)
    assert not cal.accepted
    assert "sigma0" in cal.reason and "0.0100" in cal.reason
    assert cal.sigma0 > 0.01 and cal.camera is not None
    assert calibrate_dlt(X, x, ids, sigma0_limit=0.05).accepted


def test_bad_arguments_raise():
    X, ids = frame(TWELVE)
    x = make_camera().project(X)
    with pytest.raises(ShapeError):
        calibrate_dlt(X, x[:5], ids)
    with pytest.raises(ShapeError):
        calibrate_dlt(X[:, :2], x, ids)
    with pytest.raises(InputError, match="duplicate"):
        calibrate_dlt(X, x, ["1"] * 12)
    with pytest.raises(InputError, match="ids"):
        calibrate_dlt(X, x, ids[:3])
    with pytest.raises(InputError, match="sigma0_limit"):
        calibrate_dlt(X, x, ids, sigma0_limit=0.0)
    with pytest.raises(InputError, match="DistortionModel"):
        calibrate_dlt(X, x, ids, distortion="k1")  # type: ignore[arg-type]


# --- calibration: gross errors --------------------------------------------------------------


def _blundered():
    cam = make_camera()
    X, ids = frame()
    rng = np.random.default_rng(9)
    x = cam.project(X) + rng.normal(0, 0.002, (40, 2))
    x[ids.index("12"), 1] += 0.03  # 15 σ in y
    return cam, X, x, ids


def test_gross_error_is_the_prime_suspect():
    _, X, x, ids = _blundered()
    cal = calibrate_dlt(X, x, ids)
    assert cal.suspects
    first = cal.suspects[0]
    assert (first.id, first.axis) == ("12", "y")
    assert abs(first.w) > cal.critical
    assert cal.gross_errors == ("12",)
    assert cal.removed == ()
    assert "Pope" in cal.test
    ws = [abs(s.w) for s in cal.suspects]
    assert ws == sorted(ws, reverse=True)


def test_gross_error_removed_and_readjusted():
    cam, X, x, ids = _blundered()
    cal = calibrate_dlt(X, x, ids, remove_gross_errors=True)
    assert cal.accepted
    assert cal.removed == ("12",) and cal.gross_errors == ("12",)
    assert cal.suspects == ()
    assert "12" not in cal.ids and len(cal.ids) == 39
    assert cal.sigma0 == pytest.approx(0.002, rel=0.3)
    X_ok = np.delete(X, ids.index("12"), axis=0)
    np.testing.assert_allclose(cal.camera.project(X_ok), cam.project(X_ok), atol=0.003)


def test_baarda_test_with_a_priori_sigma():
    _, X, x, ids = _blundered()
    cal = calibrate_dlt(X, x, ids, a_priori_sigma=0.002)
    assert cal.suspects[0].id == "12"
    assert cal.critical == pytest.approx(3.29, abs=0.01)
    assert "Baarda" in cal.test and "0.002 mm" in cal.test


def test_removal_stops_at_max_removed_and_when_too_few_points_remain():
    cam = make_camera()
    X, ids = frame(TWELVE[:7])
    rng = np.random.default_rng(10)
    x = cam.project(X) + rng.normal(0, 0.001, (7, 2))
    x[2, 0] += 0.05
    x[4, 1] -= 0.08
    kept = calibrate_dlt(X, x, ids, remove_gross_errors=True, max_removed=0, a_priori_sigma=0.001)
    assert kept.removed == () and kept.suspects
    cal = calibrate_dlt(X, x, ids, remove_gross_errors=True, a_priori_sigma=0.001)
    assert not cal.accepted
    assert "at least 6" in cal.reason and "after removing" in cal.reason
    # Seven points leave 3 degrees of freedom: snooping may blame a neighbour, but what it
    # removed is reported and the calibration is refused once too few points remain.
    assert len(cal.removed) == 2 and cal.gross_errors == cal.removed
