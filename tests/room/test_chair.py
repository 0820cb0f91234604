"""Chair kinematics, limits, resolution and load deformation (§7.4, §8.4.4-8.4.5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError
from spg.geometry.motion import PatientMotion
from spg.room.chair import (
    ChairAxes,
    ChairGeometry,
    LoadDeformation,
    beam_from_patient,
    check_limits,
    pose_error,
    quantise,
    solve_axes,
)


def motion_between(current: np.ndarray, target: np.ndarray) -> PatientMotion:
    """The PatientMotion m with m ∘ current = target (R = Rz(γ)·Rx(β)·Ry(α))."""
    M = target @ np.linalg.inv(current)
    R = M[:3, :3]
    beta = math.asin(float(np.clip(R[2, 1], -1.0, 1.0)))
    alpha = math.atan2(-R[2, 0], R[2, 2])
    gamma = math.atan2(-R[0, 1], R[1, 1])
    return PatientMotion(R.T @ M[:3, 3], alpha, beta, gamma)


COUCH = ChairGeometry(has_roll_axis=True)
CHAIR = ChairGeometry()

axes_strategy = st.builds(
    ChairAxes,
    x_mm=st.floats(-200, 200),
    y_mm=st.floats(-400, 700),
    z_mm=st.floats(-200, 200),
    rotation_deg=st.floats(-170, 170),
    backrest_deg=st.floats(-80, 10),
    roll_deg=st.floats(-8, 8),
)


def test_axis_origin_is_the_beam_frame() -> None:
    """REQ-CHAIR-FRAME: at every axis zero the patient frame is the beam frame."""
    np.testing.assert_allclose(beam_from_patient(ChairAxes(), CHAIR), np.eye(4), atol=1e-15)


def test_rotation_turns_about_the_vertical_axis_through_the_isocentre() -> None:
    pose = beam_from_patient(ChairAxes(rotation_deg=90.0), CHAIR)
    np.testing.assert_allclose(pose[:3, 3], 0.0, atol=1e-12)  # the isocentre stays put
    np.testing.assert_allclose(pose[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # +Z → +X


def test_backrest_turns_about_its_displaced_pivot() -> None:
    pivot = CHAIR.backrest_pivot_mm
    pose = beam_from_patient(ChairAxes(backrest_deg=-30.0), CHAIR)
    np.testing.assert_allclose(pose[:3, :3] @ pivot + pose[:3, 3], pivot, atol=1e-12)
    head = pose[:3, 3]  # where the isocentre point of the patient frame goes
    assert head[2] < 0.0  # reclining tips the head backwards (towards −Z)
    assert np.linalg.norm(head - pivot) == pytest.approx(np.linalg.norm(pivot))


@settings(max_examples=60, deadline=None)
@given(current=axes_strategy, target=axes_strategy)
def test_solve_axes_realises_motion_on_a_six_axis_couch(current: ChairAxes, target: ChairAxes):
    """REQ-CHAIR-MOTION: new pose = motion ∘ current pose, exactly (6-DOF couch)."""
    now = beam_from_patient(current, COUCH)
    wanted = beam_from_patient(target, COUCH)
    motion = motion_between(now, wanted)
    solution = solve_axes(motion, current, COUCH)
    assert solution.dropped_roll_deg == 0.0
    got = beam_from_patient(solution.axes, COUCH)
    np.testing.assert_allclose(got, motion.as_matrix() @ now, atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(
    current=axes_strategy.map(lambda a: ChairAxes(*a.as_tuple()[:5], 0.0)),
    t=st.tuples(*[st.floats(-50, 50)] * 3),
    alpha=st.floats(-0.4, 0.4),
    beta=st.floats(-0.3, 0.3),
)
def test_five_axis_chair_realises_motion_up_to_a_roll_about_the_beam(
    current: ChairAxes, t: tuple[float, float, float], alpha: float, beta: float
) -> None:
    """REQ-CHAIR-MOTION: a five-axis chair drops only a rotation about the beam axis (§8.4.3)."""
    motion = PatientMotion(np.array(t), alpha, beta)
    solution = solve_axes(motion, current, CHAIR)
    assert solution.axes.roll_deg == 0.0
    got = beam_from_patient(solution.axes, CHAIR)
    wanted = motion.as_matrix() @ beam_from_patient(current, CHAIR)
    roll = np.eye(4)
    c, s = (
        math.cos(math.radians(solution.dropped_roll_deg)),
        math.sin(math.radians(solution.dropped_roll_deg)),
    )
    roll[:2, :2] = [[c, -s], [s, c]]
    np.testing.assert_allclose(roll @ got, wanted, atol=1e-8)
    # Points on the beam axis stay on it: the tumour at the isocentre and the entry point.
    on_axis = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 80.0, 1.0]])
    patient = np.linalg.solve(wanted, on_axis.T)
    np.testing.assert_allclose((got @ patient).T, on_axis, atol=1e-8)


def test_pure_beam_rotations_need_no_roll() -> None:
    """α alone (about the vertical) is what the chair's rotation axis does: nothing dropped."""
    solution = solve_axes(PatientMotion(np.zeros(3), math.radians(20.0)), ChairAxes(), CHAIR)
    assert solution.dropped_roll_deg == pytest.approx(0.0, abs=1e-9)
    assert solution.axes.rotation_deg == pytest.approx(20.0)


def test_gamma_refused_without_a_roll_axis() -> None:
    with pytest.raises(InputError, match="no roll axis"):
        solve_axes(PatientMotion(np.zeros(3), gamma=0.01), ChairAxes(), CHAIR)


def test_rotation_is_unwrapped_near_the_current_reading() -> None:
    solution = solve_axes(
        PatientMotion(np.zeros(3), math.radians(20.0)), ChairAxes(rotation_deg=170.0), COUCH
    )
    assert solution.axes.rotation_deg == pytest.approx(190.0)
    assert check_limits(solution.axes, COUCH) == ("rotation_deg=190.00 outside [-180.00, 180.00]",)


def test_quantise_to_resolution() -> None:
    """REQ-CHAIR-RESOLUTION: 0.02 mm and 0.01°."""
    q = quantise(ChairAxes(1.013, -0.031, 0.0, 12.3449, -0.006, 0.0), CHAIR)
    assert q.as_tuple() == (1.02, -0.04, 0.0, 12.34, -0.01, 0.0)


def test_travel_limits_follow_the_thesis() -> None:
    """REQ-CHAIR-LIMITS: seat top from 1250 mm above to 50 mm below the floor (§7.4)."""
    lo, hi = CHAIR.y_range_mm
    assert CHAIR.seat_top_at_zero_mm + hi == 1250.0
    assert CHAIR.seat_top_at_zero_mm + lo == -50.0
    assert check_limits(ChairAxes(y_mm=hi), CHAIR) == ()
    assert check_limits(ChairAxes(y_mm=hi + 0.02), CHAIR)[0].startswith("y_mm=750.02 outside")
    # Below the floor only with the backrest horizontal.
    below = ChairAxes(y_mm=-540.0)
    assert "below the floor" in check_limits(below, CHAIR)[0]
    assert check_limits(ChairAxes(y_mm=-540.0, backrest_deg=-90.0), CHAIR) == ()
    assert check_limits(ChairAxes(roll_deg=1.0), CHAIR) == (
        "roll_deg=1.00: this chair has no roll axis",
    )
    many = check_limits(ChairAxes(x_mm=300, z_mm=-300, backrest_deg=20), CHAIR)
    assert len(many) == 3


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"x_range_mm": (10.0, -10.0)}, "x_range_mm"),
        ({"resolution_mm": 0.0}, "resolution"),
        ({"backrest_pivot_mm": [0.0, 1.0]}, "backrest_pivot_mm"),
    ],
)
def test_bad_geometry_rejected(kwargs: dict, field: str) -> None:
    with pytest.raises(InputError, match=field):
        ChairGeometry(**kwargs)


def test_axes_must_be_finite() -> None:
    with pytest.raises(InputError, match="x_mm"):
        ChairAxes(x_mm=float("nan"))


def test_deformation_is_deterministic_and_within_the_absolute_accuracy() -> None:
    """REQ-CHAIR-ACCURACY: ±0.5 mm and ±0.5° (vertical rotation) under 70 kg (§7.4)."""
    a = LoadDeformation.draw(np.random.default_rng(7))
    b = LoadDeformation.draw(np.random.default_rng(7))
    rng = np.random.default_rng(1)
    for _ in range(200):
        axes = ChairAxes(*rng.uniform([-250, -550, -250, -180, -90], [250, 750, 250, 180, 15]))
        P = a.perturbation(axes)
        np.testing.assert_array_equal(P, b.perturbation(axes))
        centre = np.array([axes.x_mm, 0.0, axes.z_mm])
        translation = P[:3, :3] @ centre + P[:3, 3] - centre  # at the chair's axis
        assert np.all(np.abs(translation) <= 0.5)
        yaw = math.degrees(math.atan2(P[0, 2], P[2, 2]))
        assert abs(yaw) <= 0.5


def test_no_load_no_deformation() -> None:
    rigid = LoadDeformation.draw(np.random.default_rng(3), load_kg=0.0)
    np.testing.assert_allclose(
        rigid.perturbation(ChairAxes(10, 20, 30, 40, -50)), np.eye(4), atol=1e-15
    )
    with pytest.raises(InputError, match="load_kg"):
        LoadDeformation.draw(np.random.default_rng(3), load_kg=-1.0)


def test_positioning_must_iterate() -> None:
    """REQ-CHAIR-ITERATE: the first move lands within about ±0.5 mm / ±0.5°, a corrective move
    much closer (§8.4.5)."""
    first, second = [], []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        deformation = LoadDeformation.draw(rng)
        start = ChairAxes(*rng.uniform([-30, -30, -30, -10, -15], [30, 30, 30, 10, 5]), 0.0)
        goal = ChairAxes(*rng.uniform([-30, -30, -30, -10, -15, -3], [30, 30, 30, 10, 5, 3]))
        target = beam_from_patient(goal, COUCH)
        axes = start
        errors = []
        for _ in range(2):
            true = deformation.perturbation(axes) @ beam_from_patient(axes, COUCH)
            motion = motion_between(true, target)
            axes = quantise(solve_axes(motion, axes, COUCH).axes, COUCH)
            true = deformation.perturbation(axes) @ beam_from_patient(axes, COUCH)
            errors.append(pose_error(true, target))
        first.append(errors[0])
        second.append(errors[1])
    first_a, second_a = np.array(first), np.array(second)
    assert np.all(first_a[:, 0] < 0.9) and np.all(first_a[:, 1] < 0.5)
    assert np.median(first_a[:, 0]) > 0.05  # a first move is not good enough on its own
    assert np.median(second_a[:, 0]) < 0.3 * np.median(first_a[:, 0])
    assert np.all(second_a[:, 0] < 0.12) and np.all(second_a[:, 1] < 0.02)


def test_pose_error_measures_the_difference() -> None:
    a = np.eye(4)
    b = PatientMotion(np.array([3.0, 4.0, 0.0]), alpha=math.radians(2.0)).as_matrix()
    distance, angle = pose_error(b, a)
    assert angle == pytest.approx(2.0)
    assert distance == pytest.approx(5.0)
