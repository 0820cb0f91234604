"""DICOM RT import: real plans and structure sets, their geometry, and every bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.dicom_import import import_plan
from spg.formats.dicom_rt import read_rt_plan, read_structure_set
from spg.formats.plan import read_plan
from spg.geometry.iec61217 import PatientPosition
from tests.formats.dicom_files import (
    ION_PLAN,
    MARKERS,
    PHOTON_PLAN,
    PHOTON_SS,
    edited,
    needs_shared,
    on_contour,
    pydicom_file,
    sitting_ion_plan,
    with_markers,
)


def test_pydicom_rtplan():
    plan = read_rt_plan(pydicom_file("rtplan.dcm"))
    assert plan.sop_class == "RT Plan Storage"
    assert plan.patient_id == "id00001"
    (beam,) = plan.beams
    assert beam.number == 1 and beam.radiation_type == "PHOTON"
    np.testing.assert_allclose(
        beam.isocentre_mm, [235.711172833292, 244.135437110782, -724.97815409918]
    )
    assert beam.patient_position is PatientPosition.HFS
    np.testing.assert_allclose(beam.source_direction, [0, -1, 0], atol=1e-12)  # gantry 0: AP


def test_pydicom_rtstruct_needs_force_and_has_isocentre_points():
    ss = read_structure_set(pydicom_file("rtstruct.dcm"))
    assert [p.type for p in ss.points] == ["ISOCENTER", "ISOCENTER"]
    assert ss.external_name == "patient" and len(ss.external) == 3
    assert ss.markers() == ()


def test_truncated_plan_is_refused():
    with pytest.raises(InputError, match=r"rtplan_truncated\.dcm: .*truncated"):
        read_rt_plan(pydicom_file("rtplan_truncated.dcm"))


def test_ct_image_is_not_a_plan():
    with pytest.raises(InputError, match=r"CT_small\.dcm: is a DICOM CT Image Storage object"):
        read_rt_plan(pydicom_file("CT_small.dcm"))


def test_not_dicom_at_all(tmp_path):
    p = tmp_path / "plan.dcm"
    p.write_text("patient P\n")
    with pytest.raises(InputError, match=r"plan\.dcm"):
        read_rt_plan(p)
    with pytest.raises(InputError, match="no such file"):
        read_rt_plan(tmp_path / "missing.dcm")


def test_plan_and_structure_set_of_other_patients():
    with pytest.raises(InputError, match="the plan is for patient 'id00001'"):
        import_plan(pydicom_file("rtplan.dcm"), pydicom_file("rtstruct.dcm"))


@needs_shared
def test_photon_plan_beam_names_agree_with_the_source_directions():
    # "3 RAO" gantry 327°, "4 AP" 0°, "5 LAO" 56°, "6 LPO" 150°, HFS: the names a planner gave
    # are an independent check of the IEC 61217 → DICOM patient conversion.
    plan = read_rt_plan(PHOTON_PLAN)
    by_name = {b.name: b.source_direction for b in plan.beams}
    right, left, anterior, posterior = (-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0)
    for name, side, front in (
        ("3 RAO", right, anterior),
        ("5 LAO", left, anterior),
        ("6 LPO", left, posterior),
    ):
        u = by_name[name]
        assert u @ side > 0.3 and u @ front > 0.3, name
    np.testing.assert_allclose(by_name["4 AP"], anterior, atol=1e-9)
    g = math.radians(327)
    np.testing.assert_allclose(by_name["3 RAO"], [math.sin(g), -math.cos(g), 0], atol=1e-9)


@needs_shared
def test_entry_points_lie_on_the_body_contour():
    result = import_plan(PHOTON_PLAN, PHOTON_SS)
    ss = result.structures
    assert ss is not None and ss.external_name == "BODY"
    for b in result.plan.beams:
        e = result.entries_mm[b.number]
        assert e is not None
        assert on_contour(e, ss.external) < 1e-6, b.name
        d = e - b.isocentre_mm
        np.testing.assert_allclose(d / np.linalg.norm(d), b.source_direction, atol=1e-9)
        assert 30.0 < np.linalg.norm(d) < 200.0


@needs_shared
def test_spg_plan_with_markers_and_uids(tmp_path):
    ss_path = with_markers(tmp_path)
    result = import_plan(PHOTON_PLAN, ss_path, beam_number=3, build_plan=True)
    plan = result.spg_plan
    assert plan is not None
    assert plan.reference_ids == tuple(MARKERS)
    np.testing.assert_allclose(plan.references_scan, list(MARKERS.values()))
    np.testing.assert_allclose(plan.tumour_scan, result.beam.isocentre_mm)
    assert list(plan.entries_scan) == ["E3"]
    assert plan.dicom["beam-number"] == "3"
    assert plan.dicom["plan-uid"] == read_rt_plan(PHOTON_PLAN).sop_instance_uid
    assert plan.dicom["frame-of-reference-uid"] == "2.16.840.1.113662.2.12.0.3057.1241703565.36"
    points = {p.id: p.type for p in result.structures.points}  # type: ignore[union-attr]
    assert points["REG_1"] == "REGISTRATION"


@needs_shared
def test_frames_of_reference_must_agree(tmp_path):
    def edit(ds):
        ds.ReferencedFrameOfReferenceSequence[0].FrameOfReferenceUID = "1.2.3.4"
        for roi in ds.StructureSetROISequence:
            roi.ReferencedFrameOfReferenceUID = "1.2.3.4"

    other = edited(PHOTON_SS, tmp_path, "other_for.dcm", edit)
    with pytest.raises(InputError, match=r"frame of reference 1\.2\.3\.4 is not the plan's"):
        import_plan(PHOTON_PLAN, other)


@needs_shared
def test_missing_beam_and_missing_isocentre(tmp_path):
    with pytest.raises(InputError, match=r"--beam: the plan has no beam 9 \(beams: 1, 2, 3, 4\)"):
        import_plan(PHOTON_PLAN, PHOTON_SS, beam_number=9)

    def edit(ds):
        del ds.BeamSequence[1].ControlPointSequence[0].IsocenterPosition

    no_iso = edited(PHOTON_PLAN, tmp_path, "noiso.dcm", edit)
    with pytest.raises(InputError, match="beam 2 has no isocentre"):
        read_rt_plan(no_iso)


@needs_shared
def test_beam_count_must_match_the_fraction_group(tmp_path):
    def edit(ds):
        del ds.BeamSequence[3]

    fewer = edited(PHOTON_PLAN, tmp_path, "fewer.dcm", edit)
    with pytest.raises(InputError, match="refers to beam 4, which the plan lacks"):
        read_rt_plan(fewer)


@needs_shared
def test_no_markers_when_references_are_needed():
    with pytest.raises(InputError, match=r"at least 3 reference targets .* has 0"):
        import_plan(PHOTON_PLAN, PHOTON_SS, build_plan=True)


@needs_shared
def test_ion_plan_needs_an_entry_distance_without_a_structure_set():
    with pytest.raises(InputError, match="--entry-distance: without a structure set"):
        import_plan(ION_PLAN)
    result = import_plan(ION_PLAN, entry_distance_mm=100.0)
    assert result.plan.sop_class == "RT Ion Plan Storage"
    (b,) = result.plan.beams
    assert b.radiation_type == "PROTON"
    np.testing.assert_allclose(result.entries_mm[1], [0, -180, 0])
    with pytest.raises(InputError, match="positive distance"):
        import_plan(ION_PLAN, entry_distance_mm=-5.0)


@needs_shared
def test_sitting_patient_on_a_chair(tmp_path):
    plan = read_rt_plan(sitting_ion_plan(tmp_path, gantry=90.0, support=30.0))
    (b,) = plan.beams
    assert b.patient_position is PatientPosition.SITTING
    # facing the source at support 0; turned 30° counter-clockwise the source is towards the
    # patient's right-front
    a = math.radians(30)
    np.testing.assert_allclose(b.source_direction, [-math.sin(a), -math.cos(a), 0], atol=1e-12)


@needs_shared
def test_chair_with_a_lying_position_is_refused(tmp_path):
    def edit(ds):
        ds.PatientSetupSequence[0].PatientSupportType = "CHAIR"

    bad = edited(ION_PLAN, tmp_path, "chair_hfs.dcm", edit)
    with pytest.raises(InputError, match="CHAIR with patient position HFS"):
        read_rt_plan(bad)


@needs_shared
def test_unsupported_patient_position(tmp_path):
    def edit(ds):
        ds.PatientSetupSequence[0].PatientPosition = "LFP"  # left first: a veterinary position

    bad = edited(ION_PLAN, tmp_path, "lfp.dcm", edit)
    with pytest.raises(InputError, match="patient position 'LFP' is not supported"):
        read_rt_plan(bad)


@needs_shared
@pytest.mark.parametrize(("position", "source"), [("HFDR", [1, 0, 0]), ("FFDL", [-1, 0, 0])])
def test_decubitus_positions_are_read(tmp_path, position, source):
    def edit(ds):
        ds.PatientSetupSequence[0].PatientPosition = position
        for beam in ds.IonBeamSequence:
            cp = beam.IonControlPointSequence[0]
            cp.GantryAngle = 0.0
            cp.PatientSupportAngle = 0.0

    beam = read_rt_plan(edited(ION_PLAN, tmp_path, f"{position}.dcm", edit)).beams[0]
    assert beam.patient_position is PatientPosition(position)
    # gantry 0 (source above): lying on the right side the patient's left (+x) faces it
    np.testing.assert_allclose(beam.source_direction, source, atol=1e-9)


@needs_shared
def test_written_plan_reads_back_with_its_uids(tmp_path):
    from spg.formats.dicom_import import write_plan_atomically

    result = import_plan(PHOTON_PLAN, with_markers(tmp_path), build_plan=True)
    assert result.spg_plan is not None
    out = tmp_path / "plan.txt"
    write_plan_atomically(out, result.spg_plan)
    back = read_plan(out)
    assert back.dicom == result.spg_plan.dicom
    np.testing.assert_allclose(back.tumour_scan, result.spg_plan.tumour_scan, atol=1e-3)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".spg-plan")] == []
