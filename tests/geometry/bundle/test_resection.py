"""Space resection from ≥ 4 points: Grunert's three-point solution and refinement."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import DegenerateGeometry
from spg.geometry.bundle.resection import grunert_p3p, resect
from spg.geometry.camera import Camera, Exterior, Interior


def _pose(rng):
    centre = rng.uniform(-3000, 3000, 3)
    centre[2] = abs(centre[2]) + 1500
    return Exterior.look_at(centre, rng.uniform(-100, 100, 3), up=rng.normal(size=3))


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("n", [4, 9])
def test_resection_recovers_the_pose(planar, n):
    rng = np.random.default_rng(n + 10 * planar)
    for _ in range(20):
        X = rng.uniform(-500, 500, (n, 3))
        if planar:
            X[:, 2] = 0.0
        ext = _pose(rng)
        xy = Camera(Interior(c=-20.0), ext).project(X)
        got = resect(X, xy, -20.0)
        np.testing.assert_allclose(got.centre, ext.centre, atol=1e-6)
        np.testing.assert_allclose(got.rotation, ext.rotation, atol=1e-10)


def test_p3p_returns_the_true_pose_among_its_solutions():
    rng = np.random.default_rng(1)
    X = rng.uniform(-500, 500, (3, 3))
    ext = _pose(rng)
    q = (X - ext.centre) @ ext.rotation.T
    rays = q / np.linalg.norm(q, axis=1, keepdims=True)
    sols = grunert_p3p(X, rays)
    assert 1 <= len(sols) <= 4
    assert min(np.abs(C - ext.centre).max() for _, C in sols) < 1e-6
    for R, C in sols:  # every solution maps the points onto the rays
        p = (X - C) @ R.T
        np.testing.assert_allclose(p / np.linalg.norm(p, axis=1, keepdims=True), rays, atol=1e-8)


def test_degenerate_input_is_refused():
    X = np.zeros((3, 3))
    with pytest.raises(DegenerateGeometry, match="at least 4"):
        resect(X, np.zeros((3, 2)), -20.0)
    line = np.column_stack([np.linspace(0, 100, 5), np.zeros(5), np.zeros(5)])
    with pytest.raises(DegenerateGeometry):
        resect(line, np.column_stack([np.linspace(-1, 1, 5), np.zeros(5)]), -20.0)
    assert grunert_p3p(np.zeros((3, 3)), np.eye(3)) == []
