"""Rotations: Eq. 2.2-2.6, Thompson's Rodrigues form, quaternions and axis-angle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import DegenerateGeometry, ShapeError
from spg.geometry.rotation import (
    angles_from_matrix,
    axis_angle_from_matrix,
    matrix_from_angles,
    matrix_from_axis_angle,
    matrix_from_quaternion,
    matrix_from_rodrigues,
    proper_rotation,
    proper_rotation_floats,
    quaternion_from_matrix,
    rodrigues_from_matrix,
    rot_x,
    rot_y,
    rot_z,
    skew,
)

finite = {"allow_nan": False, "allow_infinity": False}
angle = st.floats(-math.pi, math.pi, **finite)
# κ strictly inside (−π/2, π/2): at ±π/2 only ω ± φ is defined (tested separately).
kappa_inner = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, **finite)
component = st.floats(-1.0, 1.0, **finite)


@st.composite
def unit_quaternions(draw: st.DrawFn, max_angle: float = math.pi) -> np.ndarray:
    """A unit quaternion (w ≥ 0) whose rotation angle is at most ``max_angle``."""
    v = np.array([draw(component) for _ in range(3)])
    n = np.linalg.norm(v)
    if n < 1e-6:
        v, n = np.array([1.0, 0.0, 0.0]), 1.0
    theta = draw(st.floats(0.0, max_angle, **finite))
    return np.concatenate([[math.cos(theta / 2)], math.sin(theta / 2) * v / n])


def assert_rotation(R: np.ndarray) -> None:
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def thompson_literal(a: float, b: float, c: float) -> np.ndarray:
    """R = (I − S)⁻¹ (I + S) with S written out exactly as in Thompson (1969)."""
    S = 0.5 * np.array([[0.0, -c, b], [c, 0.0, -a], [-b, a, 0.0]])
    return np.linalg.inv(np.eye(3) - S) @ (np.eye(3) + S)


# --- Eq. 2.2-2.6 ---------------------------------------------------------------------------


def test_elementary_matrices_match_eq_2_2_to_2_4() -> None:
    t = 0.3
    c, s = math.cos(t), math.sin(t)
    np.testing.assert_allclose(rot_x(t), [[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(rot_y(t), [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_allclose(rot_z(t), [[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_positive_angles_turn_counter_clockwise() -> None:
    # Seen from the positive end of each axis a positive angle turns the next axis onto the one
    # after it (right-hand rule): x→y about Z, y→z about X, z→x about Y.
    q = math.pi / 2
    np.testing.assert_allclose(rot_z(q) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot_x(q) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot_y(q) @ [0, 0, 1], [1, 0, 0], atol=1e-15)


@given(angle, angle, angle)
def test_matrix_from_angles_is_the_product_and_eq_2_6(
    omega: float, kappa: float, phi: float
) -> None:
    R = matrix_from_angles(omega, kappa, phi)
    np.testing.assert_allclose(R, rot_x(omega) @ rot_y(kappa) @ rot_z(phi), atol=1e-14)
    assert R[0, 2] == pytest.approx(math.sin(kappa), abs=1e-15)  # r13 = sin κ
    assert R[1, 2] == pytest.approx(-math.sin(omega) * math.cos(kappa), abs=1e-15)  # r23
    assert R[2, 2] == pytest.approx(math.cos(omega) * math.cos(kappa), abs=1e-15)  # r33
    assert_rotation(R)


@given(angle, kappa_inner, angle)
def test_angles_round_trip(omega: float, kappa: float, phi: float) -> None:
    got = angles_from_matrix(matrix_from_angles(omega, kappa, phi))
    np.testing.assert_allclose(got, (omega, kappa, phi), atol=1e-9)


@given(unit_quaternions())
def test_matrix_to_angles_to_matrix(q: np.ndarray) -> None:
    R = matrix_from_quaternion(q)
    omega, kappa, phi = angles_from_matrix(R)
    assert -math.pi / 2 <= kappa <= math.pi / 2
    np.testing.assert_allclose(matrix_from_angles(omega, kappa, phi), R, atol=1e-9)


@pytest.mark.parametrize("kappa", [math.pi / 2, -math.pi / 2])
def test_gimbal_lock_keeps_the_matrix(kappa: float) -> None:
    R = matrix_from_angles(0.4, kappa, -0.7)
    omega, got_kappa, phi = angles_from_matrix(R)
    assert omega == 0.0
    assert got_kappa == pytest.approx(kappa)
    np.testing.assert_allclose(matrix_from_angles(omega, got_kappa, phi), R, atol=1e-12)


# --- Thompson's Rodrigues parameters -------------------------------------------------------


@given(component, component, component)
def test_thompson_formula_literally(a: float, b: float, c: float) -> None:
    abc = 3.0 * np.array([a, b, c])  # up to |abc| ≈ 5.2, a rotation of about 138°
    np.testing.assert_allclose(matrix_from_rodrigues(abc), thompson_literal(*abc), atol=1e-12)
    assert_rotation(matrix_from_rodrigues(abc))


def test_rodrigues_are_two_tan_half_angle_times_axis() -> None:
    axis = np.array([1.0, -2.0, 2.0]) / 3.0
    theta = 1.1
    abc = rodrigues_from_matrix(matrix_from_axis_angle(theta * axis))
    np.testing.assert_allclose(abc, 2.0 * math.tan(theta / 2) * axis, rtol=1e-12)
    # S = ½·[abc]× in Thompson's layout: S[0, 1] = −c/2, S[0, 2] = b/2, S[1, 2] = −a/2.
    S = 0.5 * skew(abc)
    assert S[0, 1] == pytest.approx(-abc[2] / 2)
    assert S[0, 2] == pytest.approx(abc[1] / 2)
    assert S[1, 2] == pytest.approx(-abc[0] / 2)


@given(unit_quaternions(max_angle=math.radians(170)))
def test_matrix_rodrigues_round_trip(q: np.ndarray) -> None:
    R = matrix_from_quaternion(q)
    abc = rodrigues_from_matrix(R)
    np.testing.assert_allclose(matrix_from_rodrigues(abc), R, atol=1e-10)
    np.testing.assert_allclose(thompson_literal(*abc), R, atol=1e-10)


@given(component, component, component)
def test_rodrigues_matrix_round_trip(a: float, b: float, c: float) -> None:
    abc = 2.0 * np.array([a, b, c])
    np.testing.assert_allclose(rodrigues_from_matrix(matrix_from_rodrigues(abc)), abc, atol=1e-11)


def test_rodrigues_undefined_at_180_degrees() -> None:
    with pytest.raises(DegenerateGeometry, match="180"):
        rodrigues_from_matrix(rot_y(math.pi))


# --- quaternions and axis-angle -------------------------------------------------------------


@given(unit_quaternions())
def test_quaternion_round_trip(q: np.ndarray) -> None:
    got = quaternion_from_matrix(matrix_from_quaternion(q))
    assert got[0] >= 0.0
    assert np.linalg.norm(got) == pytest.approx(1.0)
    # q and −q are the same rotation; the canonical one has w ≥ 0.
    want = q if q[0] >= 0 else -q
    if want[0] < 1e-9:  # w = 0: both signs are canonical
        assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-9
    else:
        np.testing.assert_allclose(got, want, atol=1e-9)


@given(unit_quaternions())
def test_matrix_quaternion_matrix(q: np.ndarray) -> None:
    R = matrix_from_quaternion(q)
    assert_rotation(R)
    np.testing.assert_allclose(matrix_from_quaternion(quaternion_from_matrix(R)), R, atol=1e-12)


def test_quaternion_is_normalised_and_scalar_first() -> None:
    np.testing.assert_allclose(matrix_from_quaternion([2.0, 0.0, 0.0, 0.0]), np.eye(3))
    # (cos 45°, 0, 0, sin 45°) is +90° about Z.
    h = math.sqrt(0.5)
    np.testing.assert_allclose(matrix_from_quaternion([h, 0, 0, h]), rot_z(math.pi / 2), atol=1e-15)


def test_zero_quaternion_rejected() -> None:
    with pytest.raises(DegenerateGeometry):
        matrix_from_quaternion(np.zeros(4))


@given(unit_quaternions(max_angle=math.pi - 1e-6))
def test_axis_angle_round_trip(q: np.ndarray) -> None:
    R = matrix_from_quaternion(q)
    rotvec = axis_angle_from_matrix(R)
    assert np.linalg.norm(rotvec) <= math.pi + 1e-12
    np.testing.assert_allclose(matrix_from_axis_angle(rotvec), R, atol=1e-10)
    np.testing.assert_allclose(
        axis_angle_from_matrix(matrix_from_axis_angle(rotvec)), rotvec, atol=1e-9
    )


@settings(max_examples=50)
@given(st.floats(1e-12, 1e-6, **finite), st.floats(-1.0, 1.0, **finite))
def test_axis_angle_small_angles_keep_relative_precision(theta: float, t: float) -> None:
    # The series branch of matrix_from_axis_angle and the quaternion route back keep full
    # relative precision for tiny rotations (no 1 − cos θ cancellation).
    rotvec = theta * np.array([math.cos(t), math.sin(t), 0.0])
    R = matrix_from_axis_angle(rotvec)
    assert_rotation(R)
    np.testing.assert_allclose(axis_angle_from_matrix(R), rotvec, rtol=1e-9, atol=1e-22)


def test_identity_everywhere() -> None:
    I = np.eye(3)
    np.testing.assert_allclose(matrix_from_angles(0, 0, 0), I)
    np.testing.assert_allclose(matrix_from_rodrigues(np.zeros(3)), I)
    np.testing.assert_allclose(quaternion_from_matrix(I), [1, 0, 0, 0])
    np.testing.assert_allclose(axis_angle_from_matrix(I), np.zeros(3))
    np.testing.assert_allclose(rodrigues_from_matrix(I), np.zeros(3))


def test_all_conversions_agree_on_one_rotation() -> None:
    # 40° about (0.6, 0, 0.8): the four representations describe one matrix.
    axis = np.array([0.6, 0.0, 0.8])
    theta = math.radians(40)
    R = matrix_from_axis_angle(theta * axis)
    np.testing.assert_allclose(
        quaternion_from_matrix(R),
        np.concatenate([[math.cos(theta / 2)], math.sin(theta / 2) * axis]),
        atol=1e-15,
    )
    np.testing.assert_allclose(matrix_from_rodrigues(2 * math.tan(theta / 2) * axis), R, atol=1e-15)
    np.testing.assert_allclose(matrix_from_angles(*angles_from_matrix(R)), R, atol=1e-15)


def test_skew_is_the_cross_product() -> None:
    v, w = np.array([1.0, 2.0, 3.0]), np.array([-0.5, 4.0, 0.25])
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w))


@pytest.mark.parametrize(
    ("fn", "arg"),
    [
        (angles_from_matrix, np.eye(2)),
        (matrix_from_rodrigues, np.zeros(2)),
        (rodrigues_from_matrix, np.zeros((3, 4))),
        (matrix_from_quaternion, np.zeros(3)),
        (quaternion_from_matrix, np.zeros(9)),
        (matrix_from_axis_angle, np.zeros(4)),
        (axis_angle_from_matrix, np.zeros((2, 2))),
        (skew, np.zeros(2)),
        (matrix_from_rodrigues, np.array([np.nan, 0.0, 0.0])),
    ],
)
def test_bad_shapes_and_values_rejected(fn, arg) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ShapeError):
        fn(arg)


# ------------------------------------------------------------------------------ nearest rotation


@settings(max_examples=80, deadline=None)
@given(
    rotvec_deg=st.tuples(*[st.floats(-60.0, 60.0)] * 3),
    spread=st.tuples(*[st.floats(0.2, 1.0)] * 3),
    seed=st.integers(0, 2**16),
)
def test_quaternion_form_is_the_svd_rotation(rotvec_deg, spread, seed) -> None:
    rng = np.random.default_rng(seed)
    old = rng.normal(0.0, 60.0, (int(rng.integers(3, 12)), 3)) * np.asarray(spread)
    R = matrix_from_axis_angle(np.radians(rotvec_deg))
    new = old @ R.T + rng.normal(0.0, 0.5, old.shape)
    cross = (new - new.mean(axis=0)).T @ (old - old.mean(axis=0))
    got = proper_rotation_floats(*cross.reshape(-1).tolist())
    sv = np.linalg.svd(cross, compute_uv=False)
    if got is None:  # declined only where the points lie nearly on a line
        assert (sv[1] + sv[2]) / sv.sum() < 0.1  # p′(λ) < λ³/4 needs this (p′ ≥ 2.67·ratio·λ³)
        return
    want = proper_rotation(cross)[0]
    np.testing.assert_allclose(np.array(got).reshape(3, 3), want, rtol=0, atol=1e-13)
    # From the tight bound tr H₀ + 2·‖ΔH‖ (H₀ the unrotated cross-covariance) the same.
    H0 = (old - old.mean(axis=0)).T @ (old - old.mean(axis=0))
    bound = float(np.trace(H0) + 2.0 * np.linalg.norm(cross - H0))
    tight = proper_rotation_floats(*cross.reshape(-1).tolist(), bound=bound)
    assert tight is not None  # the same separation test, from a tighter start
    np.testing.assert_allclose(np.array(tight).reshape(3, 3), want, rtol=0, atol=1e-13)


def test_quaternion_form_declines_what_it_cannot_do_exactly() -> None:
    rng = np.random.default_rng(4)
    old = rng.normal(0.0, 50.0, (8, 3))
    turned = old @ matrix_from_axis_angle(np.radians([0.0, 0.0, 150.0])).T  # beyond 120°
    line = np.outer(np.arange(8.0), [1.0, 2.0, 0.5]) + rng.normal(0.0, 1e-3, (8, 3))
    for new, ref in ((turned, old), (line, line)):
        cross = (new - new.mean(axis=0)).T @ (ref - ref.mean(axis=0))
        assert proper_rotation_floats(*cross.reshape(-1).tolist()) is None
    assert proper_rotation_floats(*[math.nan] * 9) is None
    # A reflection is not a rotation: the proper one flips the weakest direction.
    got = proper_rotation_floats(3.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, -1.0)
    assert got is not None
    np.testing.assert_allclose(np.array(got).reshape(3, 3), np.eye(3), atol=1e-15)
