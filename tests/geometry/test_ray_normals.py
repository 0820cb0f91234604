"""The shared normal equations of the intersection: the batch's linearisation and the monitoring
path's step operator give the same Gauss-Newton step (Eq. 2.24-2.25)."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import DegenerateGeometry
from spg.geometry.ray_normals import (
    condition_numbers,
    image_residuals,
    linear_solution,
    linearise,
    normal_matrices,
    solve_normals,
    step_operator,
)
from spg.geometry.windows import observation_jacobian
from tests.workflow.test_monitoring_scene import TARGETS, make_cameras

CAMERAS = make_cameras(None)
P = np.stack([c.projection_matrix for c in CAMERAS])
SEEN = np.ones((len(CAMERAS), len(TARGETS), 1))


def _ideal(points: np.ndarray) -> np.ndarray:
    return np.stack([c.project(points) for c in CAMERAS])


def test_the_linear_solution_of_exact_rays_is_the_point() -> None:
    np.testing.assert_allclose(linear_solution(P, _ideal(TARGETS), SEEN), TARGETS, atol=1e-8)
    assert np.abs(image_residuals(P, TARGETS, _ideal(TARGETS), SEEN)).max() < 1e-12


def test_the_step_operator_is_the_gauss_newton_step_of_the_batch() -> None:
    rng = np.random.default_rng(7)
    moved = TARGETS + rng.normal(scale=1.0, size=TARGETS.shape)
    ideal = _ideal(moved)
    v, N, g = linearise(P, TARGETS, ideal, SEEN)
    batch_step = -solve_normals(N, g)  # X ← X − N⁻¹Jᵀv
    for k in range(len(TARGETS)):
        # the monitoring path's J: the derivative of the observed projection at X₀
        J = np.stack([observation_jacobian(c, TARGETS[k])[1] for c in CAMERAS])
        M = step_operator(J, 1e8, f"target {k}")
        residual = -v[:, k].reshape(-1)  # observed − predicted
        np.testing.assert_allclose(M @ residual, batch_step[k], atol=1e-6)
        np.testing.assert_allclose(normal_matrices(J[:, None])[0], N[k], rtol=1e-6, atol=1e-12)


def test_parallel_rays_have_no_step_operator() -> None:
    J = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]] * 2)  # the same ray twice: Z unfixed
    assert condition_numbers(normal_matrices(J[:, None]))[0] == np.inf
    with pytest.raises(DegenerateGeometry, match="rays of target 4 do not fix its position"):
        step_operator(J, 1e8, "target 4")


def test_a_singular_system_gives_nan_rows_only() -> None:
    N = np.stack([np.eye(3), np.zeros((3, 3))])
    x = solve_normals(N, np.ones((2, 3)))
    np.testing.assert_array_equal(x[0], np.ones(3))
    assert np.isnan(x[1]).all()


def test_the_batch_intersections_kernel_equations_are_these() -> None:
    # intersect() lays the same equations out component-major with the targets last
    # (intersection_kernel.Kernel): linear solution, residuals, normals and Jᵀv agree to
    # rounding, also with an unseen ray; the closed-form solve and condition numbers are LAPACK's.
    from spg.geometry import intersection_kernel as kern

    rng = np.random.default_rng(8)
    moved = TARGETS + rng.normal(scale=1.0, size=TARGETS.shape)
    ideal = _ideal(moved) + rng.normal(scale=1e-3, size=(len(CAMERAS), len(TARGETS), 2))
    seen = SEEN.copy()
    seen[0, 1] = 0.0
    ideal[0, 1] = 0.0
    kernel = kern.Kernel(P, ideal.transpose(0, 2, 1).copy(), seen.transpose(0, 2, 1).copy())
    np.testing.assert_allclose(kernel.linear().T, linear_solution(P, ideal, seen), rtol=1e-12)
    v, N, g = linearise(P, TARGETS, ideal, seen)
    M = kernel.linearise(TARGETS.T.copy())
    N_k = M.reshape(4, 4, -1)[:3, :3].transpose(2, 0, 1)
    np.testing.assert_allclose(N_k, N, rtol=1e-12, atol=1e-12 * float(np.abs(N).max()))
    np.testing.assert_allclose(M.reshape(4, 4, -1)[:3, 3].T, g, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(M[15], np.einsum("cka,cka->k", v, v), rtol=1e-12, atol=1e-30)
    np.testing.assert_allclose(
        kernel.residuals(moved.T.copy()).transpose(0, 2, 1), image_residuals(P, moved, ideal, seen),
        rtol=1e-12, atol=1e-15,
    )  # fmt: skip
    adj, det = kern.adjugate(M)
    np.testing.assert_allclose((adj / det).transpose(2, 0, 1), np.linalg.inv(N), rtol=1e-10, atol=0)
    np.testing.assert_allclose(
        kern.solve3(adj, det, M.reshape(4, 4, -1)[:3, 3]).T, solve_normals(N, g), rtol=1e-10
    )
    alive = np.ones(len(TARGETS), dtype=bool)
    np.testing.assert_allclose(kern.condition_numbers(M, alive), condition_numbers(N), rtol=1e-12)
