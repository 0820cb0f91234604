"""Shared least squares (Eq. 2.24-2.28)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from spg.errors import ConvergenceError, DegenerateGeometry, InputError, ShapeError
from spg.geometry.lsq import gauss_newton, linear_lsq


def _line_fit(rng: np.random.Generator, m: int = 30, sigma: float = 0.1):
    t = np.linspace(-1.0, 2.0, m)
    A = np.column_stack([np.ones(m), t, t**2])
    x_true = np.array([1.0, -2.0, 0.5])
    l = A @ x_true + rng.normal(0.0, sigma, m)
    return A, l, x_true


# --- linear_lsq -----------------------------------------------------------------------------


def test_linear_matches_numpy_lstsq_and_eq_2_27():
    A, l, _ = _line_fit(np.random.default_rng(1))
    res = linear_lsq(A, l)
    x_np = np.linalg.lstsq(A, l, rcond=None)[0]
    np.testing.assert_allclose(res.x, x_np, rtol=1e-12)
    v = A @ res.x - l
    np.testing.assert_allclose(res.residuals, v)
    assert res.dof == A.shape[0] - 3
    assert res.sigma0 == pytest.approx(math.sqrt(v @ v / res.dof))
    np.testing.assert_allclose(res.cofactor, np.linalg.inv(A.T @ A), rtol=1e-9)
    np.testing.assert_allclose(res.covariance, res.sigma0**2 * res.cofactor)
    np.testing.assert_allclose(res.std, np.sqrt(np.diag(res.covariance)))
    np.testing.assert_allclose(np.diag(res.correlation), 1.0)
    assert res.iterations == 1 and res.converged
    assert 1.0 <= res.condition < 1e3


def test_linear_weights_diagonal_equal_full_matrix():
    rng = np.random.default_rng(2)
    A, l, _ = _line_fit(rng)
    p = rng.uniform(0.5, 4.0, A.shape[0])
    diag = linear_lsq(A, l, p)
    full = linear_lsq(A, l, np.diag(p))
    np.testing.assert_allclose(diag.x, full.x, rtol=1e-12)
    np.testing.assert_allclose(diag.covariance, full.covariance, rtol=1e-10)
    assert diag.sigma0 == pytest.approx(full.sigma0)
    # Weighted normal equations by hand (Eq. 2.25).
    N = A.T @ (p[:, None] * A)
    np.testing.assert_allclose(diag.x, np.linalg.solve(N, A.T @ (p * l)), rtol=1e-10)


def test_linear_sigma0_estimates_sigma():
    rng = np.random.default_rng(3)
    A, l, _ = _line_fit(rng, m=4000, sigma=0.25)
    assert linear_lsq(A, l).sigma0 == pytest.approx(0.25, rel=0.05)


def test_linear_rank_deficient_raises_with_condition():
    A = np.column_stack([np.ones(10), np.arange(10.0), 2 * np.arange(10.0)])
    with pytest.raises(DegenerateGeometry, match="condition number"):
        linear_lsq(A, np.zeros(10))


def test_linear_zero_column_and_too_few_observations():
    A = np.column_stack([np.ones(5), np.zeros(5)])
    with pytest.raises(DegenerateGeometry, match="no influence"):
        linear_lsq(A, np.ones(5))
    with pytest.raises(DegenerateGeometry, match="cannot determine"):
        linear_lsq(np.ones((2, 3)), np.ones(2))


def test_linear_bad_input():
    with pytest.raises(ShapeError):
        linear_lsq(np.ones((4, 2)), np.ones(3))
    with pytest.raises(ShapeError):
        linear_lsq(np.array([[1.0, np.nan], [0.0, 1.0], [1.0, 1.0]]), np.ones(3))
    with pytest.raises(InputError, match="positive"):
        linear_lsq(np.eye(3), np.ones(3), weights=np.array([1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match="positive definite"):
        linear_lsq(np.eye(3), np.ones(3), weights=-np.eye(3))
    with pytest.raises(InputError, match="shape"):
        linear_lsq(np.eye(3), np.ones(3), weights=np.ones(4))


def test_dof_zero_gives_nan_sigma0():
    res = linear_lsq(np.eye(2), np.array([1.0, 2.0]))
    assert res.dof == 0 and math.isnan(res.sigma0)
    np.testing.assert_allclose(res.x, [1.0, 2.0])


# --- gauss_newton ---------------------------------------------------------------------------


def _exp_model(rng: np.random.Generator, sigma: float = 0.0):
    t = np.linspace(0.0, 3.0, 25)
    truth = np.array([2.0, -0.7, 0.3])
    y = truth[0] * np.exp(truth[1] * t) + truth[2] + rng.normal(0.0, sigma, t.size)

    def residual(x):
        return x[0] * np.exp(x[1] * t) + x[2] - y

    def jacobian(x):
        e = np.exp(x[1] * t)
        return np.column_stack([e, x[0] * t * e, np.ones_like(t)])

    return residual, jacobian, truth


def test_gauss_newton_noise_free_recovers_truth():
    residual, jacobian, truth = _exp_model(np.random.default_rng(4))
    res = gauss_newton(residual, jacobian, [1.0, -0.2, 0.0])
    assert res.converged
    np.testing.assert_allclose(res.x, truth, rtol=1e-11)
    assert np.max(np.abs(res.residuals)) < 1e-12
    assert res.jacobian.shape == (25, 3)


def test_gauss_newton_matches_scipy_least_squares():
    from scipy.optimize import least_squares

    residual, jacobian, _ = _exp_model(np.random.default_rng(5), sigma=0.05)
    res = gauss_newton(residual, jacobian, [1.0, -0.2, 0.0])
    ref = least_squares(residual, [1.0, -0.2, 0.0], jac=jacobian, xtol=1e-15, ftol=1e-15)
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-8)
    assert res.sigma0 == pytest.approx(math.sqrt(2 * ref.cost / 22), rel=1e-8)


def test_damping_rescues_a_bad_start_that_plain_gauss_newton_cannot():
    residual, jacobian, truth = _exp_model(np.random.default_rng(6))
    start = [0.5, -3.0, 1.0]
    with pytest.raises(DegenerateGeometry):  # plain Gauss-Newton overshoots into exp overflow
        gauss_newton(residual, jacobian, start, damping=False)
    res = gauss_newton(residual, jacobian, start)
    assert res.converged
    np.testing.assert_allclose(res.x, truth, rtol=1e-9)


def test_not_converged_is_reported_not_hidden():
    residual, jacobian, _ = _exp_model(np.random.default_rng(7), sigma=0.05)
    res = gauss_newton(residual, jacobian, [0.1, 1.5, 5.0], max_iterations=2)
    assert not res.converged
    assert res.iterations == 2
    # Statistics belong to the returned estimate.
    np.testing.assert_allclose(res.residuals, residual(res.x))


def test_gauss_newton_singular_raises_degenerate():
    t = np.linspace(0, 1, 10)

    def residual(x):
        return (x[0] + x[1]) * t - t  # only the sum is determined

    def jacobian(x):
        return np.column_stack([t, t])

    with pytest.raises(DegenerateGeometry, match="condition number"):
        gauss_newton(residual, jacobian, [0.0, 0.0])


def test_gauss_newton_inconsistent_jacobian_raises_convergence_error():
    t = np.linspace(0, 1, 10)

    def residual(x):
        return x[0] ** 2 * t + 1.0

    def jacobian(x):
        return -np.column_stack([2 * x[0] * t + 1.0])  # wrong sign and value

    with pytest.raises(ConvergenceError):
        gauss_newton(residual, jacobian, [1.0])


def test_gauss_newton_non_finite_start_and_bad_shapes():
    with pytest.raises(ConvergenceError, match="not finite"):
        gauss_newton(lambda x: np.full(3, np.nan), lambda x: np.ones((3, 1)), [0.0])
    with pytest.raises(InputError, match="jacobian_fn"):
        gauss_newton(lambda x: np.ones(3) * x[0], lambda x: np.ones((3, 2)), [1.0])
    with pytest.raises(DegenerateGeometry, match="cannot determine"):
        gauss_newton(lambda x: x[:1], lambda x: np.ones((1, 2)), [1.0, 2.0])


def test_gauss_newton_weighted_equals_scaled_problem():
    residual, jacobian, _ = _exp_model(np.random.default_rng(8), sigma=0.05)
    p = np.linspace(0.5, 2.0, 25)
    res = gauss_newton(residual, jacobian, [1.0, -0.2, 0.0], weights=p)
    s = np.sqrt(p)
    scaled = gauss_newton(
        lambda x: s * residual(x), lambda x: s[:, None] * jacobian(x), [1.0, -0.2, 0.0]
    )
    np.testing.assert_allclose(res.x, scaled.x, rtol=1e-10)
    assert res.sigma0 == pytest.approx(scaled.sigma0)
    np.testing.assert_allclose(res.residuals, residual(res.x))


def test_reported_std_covers_true_error_at_nominal_rate():
    """Monte Carlo: |x̂ − x| < σ̂ about 68 % of the time (t-distributed ratio, loose bounds)."""
    rng = np.random.default_rng(9)
    inside = []
    for _ in range(200):
        residual, jacobian, truth = _exp_model(rng, sigma=0.02)
        res = gauss_newton(residual, jacobian, truth * 1.05)
        inside.append(np.abs(res.x - truth) < res.std)
    rate = np.mean(inside, axis=0)
    expected = 2 * stats.t.cdf(1.0, 22) - 1
    assert np.all(np.abs(rate - expected) < 0.08), rate


def test_singular_normals_carry_the_condition_number():
    from spg.geometry.lsq import SingularNormals

    A = np.column_stack([np.ones(10), np.arange(10.0), np.arange(10.0) + 1e-9 * np.arange(10.0)])
    with pytest.raises(SingularNormals) as info:
        linear_lsq(A, np.zeros(10))
    assert info.value.condition > 1e12
    assert isinstance(info.value, DegenerateGeometry)


def test_callers_arrays_stay_writable():
    A, l, _ = _line_fit(np.random.default_rng(13))
    linear_lsq(A, l)
    A[0, 0] = 5.0  # would raise if the result had frozen the caller's array
    buf = np.zeros(3)

    def residual(x):
        buf[:] = x - 1.0
        return buf

    res = gauss_newton(residual, lambda x: np.eye(3), np.zeros(3))
    np.testing.assert_allclose(res.x, 1.0)
    buf[:] = 7.0
    assert np.all(res.residuals == 0.0)
