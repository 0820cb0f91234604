"""``spg plan import`` end to end: JSON keys, the written plan, and one line for each bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spg.cli import main
from spg.formats.plan import read_plan
from tests.formats.dicom_files import (
    ION_PLAN,
    PHOTON_PLAN,
    PHOTON_SS,
    edited,
    needs_shared,
    pydicom_file,
    with_markers,
)

SOURCE_KEYS = {"file", "sop_class", "plan_label", "patient_id", "frame_of_reference_uid"}
BEAM_KEYS = {
    "number",
    "name",
    "radiation_type",
    "isocentre_mm",
    "gantry_deg",
    "patient_support_deg",
    "table_top_pitch_deg",
    "table_top_roll_deg",
    "source_direction",
    "entry_mm",
}


def _run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def markers_ss(tmp_path_factory: pytest.TempPathFactory):
    if not PHOTON_SS.exists():
        pytest.skip("../shared DICOM data not available")
    return with_markers(tmp_path_factory.mktemp("ss"))


@needs_shared
def test_json_and_written_plan(capsys, tmp_path, markers_ss):
    out = tmp_path / "plan.txt"
    argv = ["plan", "import", str(PHOTON_PLAN), "--structures", str(markers_ss), "--beam", "2"]
    code, stdout, err = _run(capsys, [*argv, "--out", str(out), "--json"])
    assert code == 0, err
    data = json.loads(stdout)
    assert set(data) == {"source", "patient_position", "beams", "references", "plan"}
    assert set(data["source"]) == SOURCE_KEYS
    assert data["source"]["sop_class"] == "RT Plan Storage"
    assert data["patient_position"] == "HFS"
    assert [b["name"] for b in data["beams"]] == ["3 RAO", "4 AP", "5 LAO", "6 LPO"]
    assert all(set(b) == BEAM_KEYS for b in data["beams"])
    ap = data["beams"][1]
    assert ap["source_direction"] == pytest.approx([0, -1, 0], abs=1e-9)
    assert {(r["id"], r["type"]) for r in data["references"]} >= {("M1", "MARKER")}
    assert set(data["references"][0]) == {"id", "type", "X", "Y", "Z"}
    assert data["plan"]["file"] == str(out)
    plan = read_plan(out)
    assert plan.dicom["beam-number"] == "2"
    np.testing.assert_allclose(plan.entries_scan["E2"], ap["entry_mm"], atol=1e-3)
    np.testing.assert_allclose(plan.tumour_scan, ap["isocentre_mm"], atol=1e-3)


@needs_shared
def test_report_without_json(capsys):
    code, stdout, err = _run(capsys, ["plan", "import", str(ION_PLAN), "--entry-distance", "120"])
    assert code == 0, err
    assert "RT Ion Plan Storage" in stdout and "PROTON" in stdout and "entry (0.0, -200.0" in stdout


@needs_shared
def test_json_without_plan_has_null_plan(capsys):
    code, stdout, err = _run(
        capsys, ["plan", "import", str(ION_PLAN), "--entry-distance", "100", "--json"]
    )
    assert code == 0, err
    data = json.loads(stdout)
    assert data["plan"] is None and data["references"] == []
    assert data["source"]["sop_class"] == "RT Ion Plan Storage"
    assert data["beams"][0]["entry_mm"] == pytest.approx([0, -180, 0])


def _bad_cases(tmp_path):
    def no_iso(ds):
        del ds.BeamSequence[0].ControlPointSequence[0].IsocenterPosition

    def other_for(ds):
        ds.ReferencedFrameOfReferenceSequence[0].FrameOfReferenceUID = "1.2.3.4"
        for roi in ds.StructureSetROISequence:
            roi.ReferencedFrameOfReferenceUID = "1.2.3.4"

    return [
        ([str(pydicom_file("rtplan_truncated.dcm")), "--entry-distance", "50"], "truncated"),
        ([str(pydicom_file("CT_small.dcm")), "--entry-distance", "50"], "CT Image Storage"),
        (
            [str(pydicom_file("rtplan.dcm")), "--structures", str(pydicom_file("rtstruct.dcm"))],
            "the plan is for patient 'id00001', the structure set for 'tPhantom30sep'",
        ),
        (
            [
                str(PHOTON_PLAN),
                "--structures",
                str(edited(PHOTON_SS, tmp_path, "f.dcm", other_for)),
            ],
            "frame of reference 1.2.3.4",
        ),
        ([str(PHOTON_PLAN), "--structures", str(PHOTON_SS), "--beam", "7"], "no beam 7"),
        (
            [str(edited(PHOTON_PLAN, tmp_path, "n.dcm", no_iso)), "--entry-distance", "50"],
            "beam 1 has no isocentre",
        ),
        ([str(PHOTON_PLAN), "--structures", str(PHOTON_SS)], "MARKER"),
        ([str(ION_PLAN)], "--entry-distance"),
    ]


@needs_shared
def test_bad_input_is_one_line_and_writes_nothing(capsys, tmp_path):
    out = tmp_path / "out" / "plan.txt"
    out.parent.mkdir()
    for argv, message in _bad_cases(tmp_path):
        code, stdout, err = _run(capsys, ["plan", "import", *argv, "--out", str(out)])
        assert code == 2, (argv, stdout, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("spg: error: "), err
        assert message in lines[0], (message, lines[0])
        assert "Traceback" not in err
        assert list(out.parent.iterdir()) == [], argv
