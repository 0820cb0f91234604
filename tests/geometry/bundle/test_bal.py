"""The BAL camera model (analytic derivatives) and its Levenberg-Marquardt adjustment."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.bundle.bal import BALProblem, project, rodrigues
from spg.geometry.bundle.bal_adjust import BALOptions, adjust_bal, bal_cost
from spg.geometry.bundle.normals import NormalBlocks, reduction_plan, solve_reduced
from spg.geometry.bundle.synthesis import synthetic_bal
from spg.geometry.rotation import matrix_from_axis_angle
from spg.geometry.similarity import umeyama


def _cameras(rng, n):
    return np.column_stack(
        [
            rng.normal(0.0, 0.8, (n, 3)),
            rng.normal(0.0, 1.0, (n, 2)),
            rng.uniform(-12.0, -8.0, (n, 1)),
            rng.uniform(400.0, 900.0, (n, 1)),
            rng.normal(0.0, 0.1, (n, 1)),
            rng.normal(0.0, 0.02, (n, 1)),
        ]
    )


@pytest.mark.parametrize("angle", [1.3, 1e-3, 1e-6, 0.0])
def test_analytic_derivatives_match_finite_differences(angle):
    rng = np.random.default_rng(5)
    cams = _cameras(rng, 4)
    cams[0, :3] *= angle / np.linalg.norm(cams[0, :3])  # from a large angle to none at all
    pts = rng.normal(0.0, 1.0, (6, 3))
    ci, pi = np.repeat(np.arange(4), 6), np.tile(np.arange(6), 4)
    pr = project(cams, pts, ci, pi)
    h = 1e-6
    for k in range(9):
        up, down = cams.copy(), cams.copy()
        up[:, k] += h
        down[:, k] -= h
        fd = (project(up, pts, ci, pi).pixel - project(down, pts, ci, pi).pixel) / (2 * h)
        scale = max(1.0, float(np.abs(fd).max()))
        assert np.abs(fd - pr.d_camera[:, :, k]).max() <= 1e-6 * scale, k
    for k in range(3):
        up, down = pts.copy(), pts.copy()
        up[:, k] += h
        down[:, k] -= h
        fd = (project(cams, up, ci, pi).pixel - project(cams, down, ci, pi).pixel) / (2 * h)
        assert np.abs(fd - pr.d_point[:, :, k]).max() <= 1e-6 * float(np.abs(fd).max()), k


def test_the_projection_is_the_published_model():
    rng = np.random.default_rng(2)
    cams, X = _cameras(rng, 1), rng.normal(0.0, 1.0, (1, 3))
    R = matrix_from_axis_angle(cams[0, :3])
    P = R @ X[0] + cams[0, 3:6]
    p = -P[:2] / P[2]
    n = p @ p
    f, k1, k2 = cams[0, 6:]
    expected = f * (1 + k1 * n + k2 * n * n) * p
    got = project(cams, X, np.array([0]), np.array([0]), jacobian=False).pixel[0]
    np.testing.assert_allclose(got, expected, rtol=1e-13)
    np.testing.assert_allclose(rodrigues(cams[:, :3])[0][0], R, atol=1e-15)


def test_the_pair_reduction_equals_the_dense_one():
    """Σ Y·Yᵀ from observation pairs is the dense chunks' result (sparse/dense choice)."""
    rng = np.random.default_rng(9)
    n_img, n_pt, k = 7, 40, 6
    seen = rng.random((n_img, n_pt)) < 0.5
    seen[:2, :] = True
    img, pt = np.nonzero(seen.T)[1], np.nonzero(seen.T)[0]  # sorted by point
    G = k * img[:, None] + np.arange(k)[None, :]
    G[img == 3, 2] = k * n_img  # a fixed parameter of image 4
    C = k * n_img
    counts = np.bincount(pt, minlength=n_pt)
    ptr = np.concatenate([[0], np.cumsum(counts)])
    plan = reduction_plan(ptr, G, img, C)
    if plan.dense:  # tiny problems would choose dense: build the pair plan regardless
        from spg.geometry.bundle import normals

        penalty = normals._PAIR_PENALTY
        normals._PAIR_PENALTY = 0.0
        try:
            plan = reduction_plan(ptr, G, img, C)
        finally:
            normals._PAIR_PENALTY = penalty
    assert not plan.dense
    A = rng.normal(size=(len(img), 2, k))
    B = rng.normal(size=(len(img), 2, 3))
    U = np.zeros((C + 1, C + 1))
    np.add.at(U, (G[:, :, None], G[:, None, :]), np.einsum("nra,nrb->nab", A, A))
    U = U[:C, :C] + np.eye(C)
    V = np.add.reduceat(np.einsum("nri,nrj->nij", B, B), ptr[:-1], axis=0) + np.eye(3)
    W = np.einsum("nrk,nri->nki", A, B)
    bp, bc = rng.normal(size=(n_pt, 3)), rng.normal(size=C)
    dense = solve_reduced(NormalBlocks(V, bp, U, bc, W, G, ptr, pt), 1e-3)
    pairs = solve_reduced(NormalBlocks(V, bp, U, bc, W, G, ptr, pt, plan), 1e-3)
    np.testing.assert_allclose(pairs.S, dense.S, rtol=0, atol=1e-12 * np.abs(dense.S).max())
    np.testing.assert_allclose(pairs.dc, dense.dc, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pairs.dp, dense.dp, rtol=1e-9, atol=1e-12)


def test_a_synthetic_bal_problem_is_recovered():
    net = synthetic_bal(np.random.default_rng(15), n_cameras=6, n_points=80)
    start = bal_cost(net.problem)
    result = adjust_bal(net.problem, BALOptions(function_tolerance=1e-12))
    assert result.converged, result.reason
    assert result.initial_cost == pytest.approx(start)
    assert result.final_cost < 1e-12 * start
    assert result.rms < 1e-6
    # Intrinsics are invariant under the free gauge; the points agree up to a similarity.
    np.testing.assert_allclose(result.problem.cameras[:, 6:], net.cameras[:, 6:], rtol=1e-6,
                               atol=1e-7)  # fmt: skip
    got, true = result.problem.points, net.points
    g0, t0 = got - got.mean(axis=0), true - true.mean(axis=0)
    s, R = umeyama(g0, t0, None)
    assert np.abs(s * g0 @ R.T - t0).max() < 1e-6


def test_noise_gives_the_expected_rms():
    net = synthetic_bal(np.random.default_rng(4), n_cameras=8, n_points=150, noise=0.5)
    result = adjust_bal(net.problem)
    assert result.converged, result.reason
    assert 0.35 < result.rms < 0.5  # below σ = 0.5 px by the redundancy
    true = net.problem.with_parameters(net.cameras, net.points)
    assert result.final_cost <= bal_cost(true)  # at least as good as the truth
    assert result.cost_history[0] == result.initial_cost
    assert list(result.cost_history) == sorted(result.cost_history, reverse=True)


def test_an_unobserved_camera_or_point_is_refused():
    net = synthetic_bal(np.random.default_rng(1), n_cameras=4, n_points=20)
    p = net.problem
    extra = BALProblem(
        p.camera_index, p.point_index, p.observations,
        np.vstack([p.cameras, p.cameras[:1]]), p.points,
    )  # fmt: skip
    with pytest.raises(DegenerateGeometry, match=r"camera 4 .* no observations"):
        adjust_bal(extra)


def test_bad_problems_and_options_are_refused():
    net = synthetic_bal(np.random.default_rng(1), n_cameras=3, n_points=10)
    p = net.problem
    with pytest.raises(InputError, match="camera that does not exist"):
        BALProblem(p.camera_index + 5, p.point_index, p.observations, p.cameras, p.points)
    with pytest.raises(InputError, match="9 parameters"):
        BALProblem(p.camera_index, p.point_index, p.observations, p.cameras[:, :8], p.points)
    with pytest.raises(InputError, match="function_tolerance"):
        BALOptions(function_tolerance=0.0)
    with pytest.raises(InputError, match="min_damping"):
        BALOptions(min_damping=0.0)
