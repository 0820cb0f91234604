"""DICOM Spatial Registration: write, read back, apply; bad files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError
from spg.formats.dicom_registration import (
    read_spatial_registration,
    room_frame_of_reference_uid,
    write_spatial_registration,
)
from spg.geometry.iec61217 import table_top_correction
from spg.geometry.motion import PatientMotion
from spg.geometry.rotation import matrix_from_axis_angle
from tests.formats.dicom_files import pydicom_file


def _rigid(axis, angle, t, scale=1.0):
    M = np.eye(4)
    a = np.asarray(axis, dtype=float)
    M[:3, :3] = scale * matrix_from_axis_angle(angle * a / np.linalg.norm(a))
    M[:3, 3] = t
    return M


@settings(max_examples=12, deadline=None)
@given(
    axis=st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda a: np.linalg.norm(a) > 0.1),
    angle=st.floats(-3.1, 3.1),
    t=st.tuples(*[st.floats(-500, 500)] * 3),
)
def test_round_trip_maps_plan_points_as_the_matrix_does(tmp_path_factory, axis, angle, t):
    path = tmp_path_factory.mktemp("reg") / "reg.dcm"
    M = _rigid(axis, angle, t)
    couch = table_top_correction(PatientMotion(np.array(t) / 10, angle / 4, angle / 8))
    uid = write_spatial_registration(
        path,
        patient_id="P-1",
        plan_frame_of_reference_uid="1.2.826.0.1.3680043.8.498.1",
        room_from_plan=M,
        couch_correction=couch,
        referenced_plan_uid="1.2.826.0.1.3680043.8.498.2",
    )
    back = read_spatial_registration(path)
    assert back.sop_instance_uid == uid and back.patient_id == "P-1"
    assert back.plan_frame_of_reference_uid == "1.2.826.0.1.3680043.8.498.1"
    assert back.room_frame_of_reference_uid == room_frame_of_reference_uid()
    assert back.matrix_type == "RIGID"
    p = np.random.default_rng(3).normal(0, 100, (6, 3))
    expected = p @ M[:3, :3].T + M[:3, 3]
    np.testing.assert_allclose(back.apply(p), expected, atol=1e-6)
    assert back.couch_correction_deg == pytest.approx(couch.degrees(), rel=1e-8, abs=1e-8)
    assert back.beam_line_gantry_deg == 90.0


def test_scaled_transform_is_rigid_scale(tmp_path):
    path = tmp_path / "reg.dcm"
    write_spatial_registration(
        path,
        patient_id="P",
        plan_frame_of_reference_uid="1.2.3",
        room_from_plan=_rigid((0, 1, 0), 0.2, (1, 2, 3), scale=1.002),
    )
    back = read_spatial_registration(path)
    assert back.matrix_type == "RIGID_SCALE" and back.couch_correction_deg is None


def test_a_non_rigid_matrix_is_refused(tmp_path):
    M = np.eye(4)
    M[0, 1] = 0.3
    with pytest.raises(InputError, match="room_from_plan: is not a rotation times a scale"):
        write_spatial_registration(
            tmp_path / "r.dcm", patient_id="P", plan_frame_of_reference_uid="1.2", room_from_plan=M
        )
    assert not (tmp_path / "r.dcm").exists()


def test_reading_other_objects_is_refused():
    with pytest.raises(InputError, match="is not a Spatial Registration object"):
        read_spatial_registration(pydicom_file("CT_small.dcm"))


def test_room_frame_uid_is_stable_per_room():
    assert room_frame_of_reference_uid("A") == room_frame_of_reference_uid("A")
    assert room_frame_of_reference_uid("A") != room_frame_of_reference_uid("B")
