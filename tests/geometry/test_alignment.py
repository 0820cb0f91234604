"""Alignment with the beam (Eq. 8.3-8.8, §8.4.5): every sign convention proved by moving points."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import spg.geometry.alignment as alignment_module
from spg.errors import DegenerateGeometry, ShapeError
from spg.geometry.alignment import Alignment, align
from spg.geometry.rotation import rot_z

finite = {"allow_nan": False, "allow_infinity": False}
coordinate = st.floats(-400.0, 400.0, **finite)
point = st.tuples(coordinate, coordinate, coordinate).map(np.array)


def moved(motion_points: Alignment, *points: np.ndarray, six_dof: bool = False) -> np.ndarray:
    m = motion_points.six_dof if six_dof else motion_points.motion
    return m.apply(np.vstack(points))


@given(point, point)
def test_tumour_to_isocentre_and_entry_onto_plus_z(tumour: np.ndarray, entry: np.ndarray) -> None:
    d = float(np.linalg.norm(entry - tumour))
    assume(d > 1.0)
    a = align(tumour, entry)
    t_after, e_after = moved(a, tumour, entry)
    np.testing.assert_allclose(t_after, 0.0, atol=1e-9)  # Eq. 8.3-8.5
    np.testing.assert_allclose(e_after, [0.0, 0.0, d], atol=1e-9)  # on +Z at distance d
    np.testing.assert_allclose(a.entry_after, e_after, atol=1e-12)
    assert a.distance == pytest.approx(d)  # Eq. 8.8
    np.testing.assert_array_equal(a.translation, -tumour)
    ex, ey, ez = entry - tumour
    # Eq. 8.7 exactly, β in [−90°, 90°]; Eq. 8.6 in magnitude, sign by the right-hand rule.
    assert math.sin(a.beta) == pytest.approx(ey / d, abs=1e-12)
    assert -math.pi / 2 <= a.beta <= math.pi / 2
    if abs(ez) > 1e-6 * d:
        assert abs(math.tan(a.alpha)) == pytest.approx(abs(ex / ez), rel=1e-9, abs=1e-12)
    if ez > 0 and abs(ex) > 1e-9:
        assert a.alpha * ex < 0  # opposite sign to the quotient of Eq. 8.6
    assert a.six_dof.gamma == 0.0
    assert a.collimator is None and a.collimator_deg is None


@given(point, point, point)
def test_collimator_angle_and_six_dof(
    tumour: np.ndarray, entry: np.ndarray, second: np.ndarray
) -> None:
    assume(np.linalg.norm(entry - tumour) > 1.0)
    assume(np.linalg.norm(second - tumour) > 1.0)
    a0 = align(tumour, entry)
    axis = a0.motion.apply(second[None])[0]
    assume(math.hypot(axis[0], axis[1]) > 1e-3 * np.linalg.norm(axis))
    a = align(tumour, entry, second)
    # The chair's motion does not depend on the second point.
    assert (a.alpha, a.beta) == (a0.alpha, a0.beta)
    t_after, _, s_after = moved(a, tumour, entry, second)
    np.testing.assert_allclose(a.second_after, s_after, atol=1e-12)
    # λ: Rz(λ)·(0, 1, 0) points along the tumour axis as seen along the beam.
    mark = rot_z(a.collimator) @ np.array([0.0, 1.0, 0.0])  # type: ignore[arg-type]
    u = s_after[:2] - t_after[:2]
    assert mark[0] * u[1] - mark[1] * u[0] == pytest.approx(0.0, abs=1e-9 * np.linalg.norm(u))
    assert mark[:2] @ u > 0
    assert -math.pi < a.collimator <= math.pi  # type: ignore[operator]
    assert -math.pi < a.alpha <= math.pi
    # Six degrees of freedom: entry still on +Z at d, tumour at the origin, axis vertical (λ = 0).
    t6, e6, s6 = moved(a, tumour, entry, second, six_dof=True)
    np.testing.assert_allclose(t6, 0.0, atol=1e-9)
    np.testing.assert_allclose(e6, [0.0, 0.0, a.distance], atol=1e-9)
    assert abs(s6[0]) <= 1e-9 * max(1.0, np.linalg.norm(s6))
    assert s6[1] > 0
    after = align(t6, e6, s6)
    assert after.collimator == pytest.approx(0.0, abs=1e-9)
    assert after.alpha == pytest.approx(0.0, abs=1e-9)
    assert after.beta == pytest.approx(0.0, abs=1e-9)
    assert a.six_dof.gamma == pytest.approx(-a.collimator)  # type: ignore[operator]
    assert a.gamma_deg == pytest.approx(-a.collimator_deg)  # type: ignore[operator]


@pytest.mark.parametrize(
    ("entry", "alpha_deg", "beta_deg"),
    [
        ((0.0, 0.0, 80.0), 0.0, 0.0),  # already on the beam line
        ((80.0, 0.0, 0.0), -90.0, 0.0),  # +X: clockwise seen from above
        ((-80.0, 0.0, 0.0), 90.0, 0.0),
        ((0.0, 0.0, -80.0), 180.0, 0.0),  # behind the tumour: half a turn
        ((0.0, 80.0, 0.0), 0.0, 90.0),  # straight above: Rx(90°) turns +Y onto +Z
        ((0.0, -80.0, 0.0), 0.0, -90.0),
        ((0.0, 50.0, 50.0), 0.0, 45.0),
        ((50.0, 0.0, 50.0), -45.0, 0.0),
    ],
)
def test_worked_examples(
    entry: tuple[float, float, float], alpha_deg: float, beta_deg: float
) -> None:
    tumour = np.array([5.0, -3.0, 2.0])
    a = align(tumour, tumour + np.array(entry))
    assert a.alpha_deg == pytest.approx(alpha_deg, abs=1e-9)
    assert a.beta_deg == pytest.approx(beta_deg, abs=1e-9)
    assert a.distance == pytest.approx(np.linalg.norm(entry))


def test_collimator_sign_in_the_beams_eye_view() -> None:
    # Entry straight along +Z: no rotation.  Seen from the beam delivery system (+X right,
    # +Y up) an axis pointing to the right is 90° clockwise from vertical: λ = −90°.
    tumour = np.zeros(3)
    entry = np.array([0.0, 0.0, 100.0])
    assert align(tumour, entry, [10.0, 0.0, 0.0]).collimator_deg == pytest.approx(-90.0)
    assert align(tumour, entry, [-10.0, 0.0, 0.0]).collimator_deg == pytest.approx(90.0)
    assert align(tumour, entry, [0.0, 10.0, 5.0]).collimator_deg == pytest.approx(0.0)
    assert align(tumour, entry, [0.0, -10.0, 0.0]).collimator_deg == pytest.approx(180.0)
    assert align(tumour, entry, [-10.0, 10.0, 0.0]).collimator_deg == pytest.approx(45.0)


def test_entry_equal_to_tumour_is_an_error() -> None:
    with pytest.raises(DegenerateGeometry, match="entry point coincides"):
        align([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])


def test_second_point_equal_to_tumour_is_an_error() -> None:
    with pytest.raises(DegenerateGeometry, match="no tumour axis"):
        align([1.0, 2.0, 3.0], [1.0, 2.0, 90.0], [1.0, 2.0, 3.0])


def test_tumour_axis_along_the_beam_is_an_error() -> None:
    with pytest.raises(DegenerateGeometry, match="along the beam"):
        align([0.0, 0.0, 0.0], [0.0, 0.0, 90.0], [0.0, 0.0, -20.0])


@pytest.mark.parametrize(
    "args",
    [
        ([0.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.0, 0.0, 0.0], [0.0, np.nan, 1.0]),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [np.inf, 0.0, 0.0]),
    ],
)
def test_bad_vectors(args: tuple[object, ...]) -> None:
    with pytest.raises(ShapeError):
        align(*args)  # type: ignore[arg-type]


def test_result_is_frozen() -> None:
    a = align([0.0, 0.0, 0.0], [10.0, 20.0, 30.0], [1.0, 0.0, 0.0])
    with pytest.raises(AttributeError):
        a.distance = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        a.entry_after[0] = 1.0
    with pytest.raises(ValueError):
        a.second_after[0] = 1.0  # type: ignore[index]


def test_docstring_examples() -> None:
    assert doctest.testmod(alignment_module).failed == 0
