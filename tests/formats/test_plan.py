import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.plan import format_plan, parse_plan, read_plan

GOOD = """# a plan
patient P-7
reference R1 -60 40 12
reference R2 58 42 10
reference, R3, 0, 95, 30
reference R4 0 -20 70
tumour T 3 10 -20
second-tumour T2 3 30 -20
entry E1 80 15 -10
entry E2 -80 15 -10
"""


def test_parse_good_plan_round_trip():
    plan = parse_plan(GOOD, "p.txt")
    assert plan.patient == "P-7"
    assert plan.reference_ids == ("R1", "R2", "R3", "R4")
    assert plan.references_scan.shape == (4, 3)
    assert plan.entry() == ("E1", pytest.approx(np.array([80.0, 15.0, -10.0])))
    again = parse_plan(format_plan(plan))
    assert again.reference_ids == plan.reference_ids
    np.testing.assert_allclose(again.references_scan, plan.references_scan)
    np.testing.assert_allclose(again.second_tumour_scan, plan.second_tumour_scan)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (GOOD.replace("patient P-7\n", ""), "names no patient"),
        (GOOD.replace("tumour T 3 10 -20\n", ""), "no 'tumour' item"),
        (GOOD.replace("entry E1 80 15 -10\nentry E2 -80 15 -10\n", ""), "at least one entry"),
        (
            GOOD.replace("reference R4 0 -20 70\n", "").replace("reference R2 58 42 10\n", ""),
            "at least 3",
        ),
        (GOOD + "isocentre I 0 0 0\n", r"line 11: unknown item 'isocentre'"),
        (GOOD + "entry R1 1 2 3\n", r"line 11: duplicate id 'R1' \(first on line 3\)"),
        (GOOD + "entry E3 1 x 3\n", r"line 11: field 4 \('x'\) is not a number"),
        (GOOD + "entry E3 1 nan 3\n", r"line 11: field 4 \('nan'\) is not finite"),
        (GOOD + "entry E3 1 2\n", r"line 11: expected 'entry ID X Y Z'"),
        (GOOD + "tumour T9 1 2 3\n", "line 11: a second 'tumour'"),
    ],
)
def test_bad_plans_name_file_and_line(text, message):
    with pytest.raises(InputError, match=message) as info:
        parse_plan(text, "plan.txt")
    assert str(info.value).startswith("plan.txt")


def test_collinear_references_rejected():
    text = (
        "patient P\nreference A 0 0 0\nreference B 1 0 0\nreference C 2 0 0\n"
        "tumour T 0 0 0\nentry E 1 1 1\n"
    )
    with pytest.raises(InputError, match="collinear"):
        parse_plan(text)


def test_unknown_entry_and_missing_file(tmp_path):
    plan = parse_plan(GOOD)
    with pytest.raises(InputError, match="no entry point 'E9'"):
        plan.entry("E9")
    with pytest.raises(InputError, match="no such file"):
        read_plan(tmp_path / "absent.txt")


def test_dicom_provenance_lines_round_trip_and_errors():
    text = GOOD + "dicom plan-uid 1.2.3\ndicom beam-number 2\n"
    plan = parse_plan(text, "p.txt")
    assert plan.dicom == {"plan-uid": "1.2.3", "beam-number": "2"}
    assert parse_plan(format_plan(plan)).dicom == plan.dicom
    with pytest.raises(InputError, match=r"line 11: expected 'dicom KEY VALUE'"):
        parse_plan(GOOD + "dicom colour red\n", "p.txt")
    with pytest.raises(InputError, match="line 12: dicom plan-uid is given twice"):
        parse_plan(GOOD + "dicom plan-uid 1\ndicom plan-uid 2\n", "p.txt")
