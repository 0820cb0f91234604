"""Patient motions in the beam frame: p' = Rz(γ)·Rx(β)·Ry(α)·(p + t)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from spg.errors import ShapeError
from spg.geometry.motion import PatientMotion
from spg.geometry.rotation import rot_x, rot_y, rot_z

finite = {"allow_nan": False, "allow_infinity": False}
angles = st.floats(-math.pi, math.pi, **finite)
mm = st.floats(-500.0, 500.0, **finite)


def test_identity_moves_nothing() -> None:
    p = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(PatientMotion.identity().apply(p), p)
    np.testing.assert_array_equal(PatientMotion.identity().as_matrix(), np.eye(4))


def test_translation_is_applied_before_the_rotations() -> None:
    # α = 90° about +Y turns +Z into +X; the translation moves the point first.
    m = PatientMotion(np.array([0.0, 0.0, -10.0]), alpha=math.pi / 2)
    np.testing.assert_allclose(m.apply([[0.0, 0.0, 10.0]]), [[0.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(m.apply([[0.0, 0.0, 20.0]]), [[10.0, 0.0, 0.0]], atol=1e-12)


def test_order_alpha_then_beta_then_gamma() -> None:
    # Start at +Z.  α = 90° about +Y → +X; β = 90° about +X leaves +X; γ = 90° about +Z → +Y.
    m = PatientMotion(np.zeros(3), alpha=math.pi / 2, beta=math.pi / 2, gamma=math.pi / 2)
    np.testing.assert_allclose(m.apply([[0.0, 0.0, 1.0]]), [[0.0, 1.0, 0.0]], atol=1e-12)
    # The other order (β first) would have sent +Z to −Y and then to +X.
    wrong = rot_y(math.pi / 2) @ rot_x(math.pi / 2) @ np.array([0.0, 0.0, 1.0])
    assert not np.allclose(m.apply([[0.0, 0.0, 1.0]])[0], wrong)


def test_positive_angles_are_right_handed() -> None:
    q = math.pi / 2
    z, y, x = [[0.0, 0.0, 1.0]], [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]]
    np.testing.assert_allclose(PatientMotion(np.zeros(3), alpha=q).apply(z), x, atol=1e-15)
    np.testing.assert_allclose(PatientMotion(np.zeros(3), beta=q).apply(y), z, atol=1e-15)
    np.testing.assert_allclose(PatientMotion(np.zeros(3), gamma=q).apply(x), y, atol=1e-15)


@given(mm, mm, mm, angles, angles, angles)
def test_apply_and_matrix_agree(
    tx: float, ty: float, tz: float, alpha: float, beta: float, gamma: float
) -> None:
    m = PatientMotion(np.array([tx, ty, tz]), alpha, beta, gamma)
    R = rot_z(gamma) @ rot_x(beta) @ rot_y(alpha)
    np.testing.assert_allclose(m.rotation, R, atol=1e-15)
    p = np.array([[10.0, -20.0, 30.0], [0.0, 0.0, 0.0]])
    want = (p + np.array([tx, ty, tz])) @ R.T
    np.testing.assert_allclose(m.apply(p), want, atol=1e-9)
    h = np.column_stack([p, np.ones(2)]) @ m.as_matrix().T
    np.testing.assert_allclose(h[:, :3], want, atol=1e-9)
    np.testing.assert_allclose(h[:, 3], 1.0)


@given(mm, mm, mm, angles, angles, angles)
def test_motion_is_rigid(
    tx: float, ty: float, tz: float, alpha: float, beta: float, gamma: float
) -> None:
    m = PatientMotion(np.array([tx, ty, tz]), alpha, beta, gamma)
    p = np.array([[10.0, -20.0, 30.0], [100.0, 5.0, -7.0], [-3.0, 0.0, 44.0]])
    q = m.apply(p)
    for i in range(3):
        for j in range(i):
            assert np.linalg.norm(q[i] - q[j]) == pytest.approx(np.linalg.norm(p[i] - p[j]))


def test_translation_is_copied_and_read_only() -> None:
    t = np.array([1.0, 2.0, 3.0])
    m = PatientMotion(t)
    t[0] = 99.0
    assert m.translation[0] == 1.0
    with pytest.raises(ValueError):
        m.translation[0] = 5.0
    with pytest.raises(ValueError):
        m.rotation[0, 0] = 5.0
    with pytest.raises(AttributeError):
        m.alpha = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"translation": np.zeros(2)},
        {"translation": np.array([0.0, np.nan, 0.0])},
        {"translation": np.zeros(3), "alpha": math.inf},
        {"translation": np.zeros(3), "beta": math.nan},
    ],
)
def test_bad_motion_rejected(kwargs: dict[str, object]) -> None:
    with pytest.raises(ShapeError):
        PatientMotion(**kwargs)  # type: ignore[arg-type]


def test_bad_points_rejected() -> None:
    with pytest.raises(ShapeError):
        PatientMotion.identity().apply(np.zeros((2, 2)))
