"""IEC 61217: SPG's beam frame among the IEC systems, source directions, table-top corrections."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError
from spg.geometry.alignment import align
from spg.geometry.iec61217 import (
    PatientPosition,
    TableTopCorrection,
    fixed_from_beam,
    fixed_from_gantry,
    gantry_from_bld,
    motion_from_table_top,
    source_direction_patient,
    table_top_correction,
    table_top_from_patient,
)
from spg.geometry.motion import PatientMotion
from spg.room.head import PATIENT_FROM_SCAN

D = math.radians


def test_spg_beam_frame_is_the_bld_system_at_gantry_and_collimator_90():
    F = fixed_from_gantry(D(90)) @ gantry_from_bld(D(90))
    # +X_spg → +Yf (towards the gantry stand), +Y_spg → +Zf (up), +Z_spg → +Xf (the source)
    np.testing.assert_allclose(F[:, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(F[:, 1], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(F[:, 2], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(fixed_from_beam(), F)
    # the source of a gantry at 90° lies on +Z_spg, the beam travels along −Z_spg
    source_fixed = fixed_from_gantry(D(90)) @ [0, 0, 1]
    np.testing.assert_allclose(F.T @ source_fixed, [0, 0, 1], atol=1e-15)
    # the beam frame's Y is the room's vertical for either side of the room
    for g in (90, 270):
        np.testing.assert_allclose(fixed_from_beam(D(g))[:, 1], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(fixed_from_beam(D(270))[:, 2], [-1, 0, 0], atol=1e-15)


def test_other_gantry_angles_are_not_a_horizontal_fixed_beam():
    with pytest.raises(InputError, match="gantry 90° or 270°"):
        fixed_from_beam(D(0))


@pytest.mark.parametrize("position", list(PatientPosition))
def test_table_top_from_patient_is_a_proper_rotation(position):
    R = table_top_from_patient(position)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_hfs_is_a_minus_90_degree_turn_about_x_as_in_slicerrt():
    c, s = math.cos(D(-90)), math.sin(D(-90))
    np.testing.assert_allclose(
        table_top_from_patient(PatientPosition.HFS), [[1, 0, 0], [0, c, -s], [0, s, c]], atol=1e-15
    )


@pytest.mark.parametrize(
    ("position", "gantry", "expected"),
    [
        # clinical facts: supine head first, gantry 0 is anterior, 90° the patient's left
        (PatientPosition.HFS, 0, [0, -1, 0]),
        (PatientPosition.HFS, 90, [1, 0, 0]),
        (PatientPosition.HFS, 270, [-1, 0, 0]),
        (PatientPosition.HFP, 0, [0, 1, 0]),  # prone: the source above is posterior
        (PatientPosition.HFP, 90, [-1, 0, 0]),
        (PatientPosition.FFS, 90, [-1, 0, 0]),  # feet first: left and right swap
        (PatientPosition.FFP, 90, [1, 0, 0]),
        (PatientPosition.SITTING, 90, [0, -1, 0]),  # the seated patient faces the source
        # decubitus: lying on the right side the source above is at the patient's left
        (PatientPosition.HFDR, 0, [1, 0, 0]),
        (PatientPosition.HFDL, 0, [-1, 0, 0]),
        (PatientPosition.HFDR, 90, [0, 1, 0]),  # gantry 90 (+Xf): the patient's back
        (PatientPosition.HFDL, 90, [0, -1, 0]),  # lying on the left side, facing +Xf
        (PatientPosition.FFDR, 0, [1, 0, 0]),
        (PatientPosition.FFDL, 0, [-1, 0, 0]),
        (PatientPosition.FFDR, 90, [0, -1, 0]),  # feet first on the right side: facing +Xf
    ],
)
def test_source_directions(position, gantry, expected):
    u = source_direction_patient(D(gantry), 0.0, 0.0, 0.0, position)
    np.testing.assert_allclose(u, expected, atol=1e-12)


def test_couch_rotation_turns_the_source_about_the_patients_long_axis_correctly():
    # HFS, gantry 90 (left lateral), couch 90 (counter-clockwise seen from above): the gantry
    # now stands at the patient's right, the source of a lateral beam lies towards the feet.
    u = source_direction_patient(D(90), D(90), 0.0, 0.0, PatientPosition.HFS)
    np.testing.assert_allclose(u, [0, 0, -1], atol=1e-12)


def test_sitting_source_is_plus_z_of_spgs_seated_patient():
    u = source_direction_patient(D(90), 0.0, 0.0, 0.0, PatientPosition.SITTING)
    np.testing.assert_allclose(PATIENT_FROM_SCAN.rotation @ u, [0, 0, 1], atol=1e-12)


@pytest.mark.parametrize("support_deg", [-40.0, -5.0, 0.0, 12.5, 75.0])
def test_spg_alignment_of_a_sitting_plan_is_the_plans_support_angle(support_deg):
    # A seated patient at chair zero, planned at support angle θs: SPG's α must be θs.
    u = source_direction_patient(D(90), D(support_deg), 0.0, 0.0, PatientPosition.SITTING)
    tumour_scan = np.array([3.0, -10.0, 120.0])
    entry_scan = tumour_scan + 85.0 * u
    R = PATIENT_FROM_SCAN.rotation
    t = PATIENT_FROM_SCAN.translation
    a = align(R @ tumour_scan + t, R @ entry_scan + t)
    assert a.alpha_deg == pytest.approx(support_deg, abs=1e-9)
    assert a.beta_deg == pytest.approx(0.0, abs=1e-9)
    iec = table_top_correction(a.motion)
    assert math.degrees(iec.rotation) == pytest.approx(support_deg, abs=1e-9)
    assert iec.pitch == pytest.approx(0.0, abs=1e-12)
    assert iec.roll == pytest.approx(0.0, abs=1e-12)


def test_pure_translation_in_table_top_axes():
    c = table_top_correction(PatientMotion(np.array([1.0, 2.0, 3.0])))
    # X_spg is longitudinal (towards the gantry stand), Y_spg vertical, Z_spg lateral
    assert (c.lateral_mm, c.longitudinal_mm, c.vertical_mm) == pytest.approx((3.0, 1.0, 2.0))
    assert c.degrees()["rotation_deg"] == pytest.approx(0.0, abs=1e-12)


def test_beta_is_roll_and_gamma_is_pitch_for_the_90_degree_room():
    c = table_top_correction(PatientMotion(np.zeros(3), beta=D(4.0)))
    assert math.degrees(c.roll) == pytest.approx(4.0)
    assert c.pitch == pytest.approx(0.0) and c.rotation == pytest.approx(0.0)
    c = table_top_correction(PatientMotion(np.zeros(3), gamma=D(-3.0)))
    assert math.degrees(c.pitch) == pytest.approx(-3.0)


_angle = st.floats(min_value=-1.2, max_value=1.2)
_mm = st.floats(min_value=-200.0, max_value=200.0)


@settings(max_examples=60, deadline=None)
@given(
    t=st.tuples(_mm, _mm, _mm),
    alpha=st.floats(min_value=-3.0, max_value=3.0),
    beta=_angle,
    gamma=_angle,
    gantry=st.sampled_from([90.0, 270.0]),
)
def test_round_trip_motion_table_top_motion(t, alpha, beta, gamma, gantry):
    motion = PatientMotion(np.array(t), alpha=alpha, beta=beta, gamma=gamma)
    c = table_top_correction(motion, D(gantry))
    np.testing.assert_allclose(motion_from_table_top(c, D(gantry)), motion.as_matrix(), atol=1e-9)


def test_table_top_correction_moves_points_as_the_chair_does():
    rng = np.random.default_rng(12)
    motion = PatientMotion(rng.normal(0, 30, 3), alpha=0.3, beta=-0.1)
    c = table_top_correction(motion)
    p = rng.normal(0, 100, (5, 3))
    M = motion_from_table_top(c)
    np.testing.assert_allclose(p @ M[:3, :3].T + M[:3, 3], motion.apply(p), atol=1e-9)
    assert isinstance(c, TableTopCorrection)
