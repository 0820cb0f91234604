"""Newton's inversion of an image correction, point by point."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import ConvergenceError
from spg.geometry.newton import invert_corrections


def _radial(ideal: np.ndarray, k1: float):
    def f(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r2 = np.sum(xy * xy, axis=1)
        J = (1.0 + k1 * r2)[:, None, None] * np.eye(2) + 2.0 * k1 * xy[:, :, None] * xy[:, None, :]
        return xy * (1.0 + k1 * r2)[:, None] - ideal, J

    return f


def test_inverts_a_radial_correction() -> None:
    rng = np.random.default_rng(4)
    ideal = rng.uniform(-3.0, 3.0, (20, 2))
    xy = invert_corrections(ideal.copy(), _radial(ideal, 2e-3), tol=1e-13, max_iter=30, failure="x")
    r2 = np.sum(xy * xy, axis=1)
    np.testing.assert_allclose(xy * (1.0 + 2e-3 * r2)[:, None], ideal, atol=1e-12)


def test_a_fold_or_too_few_steps_is_a_convergence_error() -> None:
    ideal = np.array([[1.0, 0.0]])

    def singular(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return xy - ideal, np.zeros((1, 2, 2))

    with pytest.raises(ConvergenceError, match="folded"):
        invert_corrections(ideal * 0, singular, tol=1e-12, max_iter=5, failure="folded")
    with pytest.raises(ConvergenceError, match="slow"):
        invert_corrections(10.0 * ideal, _radial(ideal, 0.5), tol=1e-15, max_iter=1, failure="slow")
