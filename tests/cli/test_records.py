"""``spg records list`` / ``spg records show`` and ``spg report session`` on recorded fractions."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from spg.cli import main
from spg.store import RecordStore
from tests.store.conftest import TickingClock, record_treatment, tamper


@pytest.fixture(scope="module")
def treated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("records") / "records.sqlite"
    with RecordStore.open(path, clock=TickingClock()) as store:
        record_treatment(store, n_frames=30, room="G1")
    return path


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_list_json(treated: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = ["--db", str(treated), "--json"]
    code, out, _ = run(capsys, "records", "list", "patients", *db)
    assert code == 0
    assert json.loads(out)["patients"][0]["plans"] == ["plan:1"]
    _, out, _ = run(capsys, "records", "list", "plans", "--patient", "P-0001", *db)
    (plan,) = json.loads(out)["plans"]
    assert plan["fields"] == ["E"] and plan["sessions"] == 1
    _, out, _ = run(capsys, "records", "list", "sessions", *db)
    (session,) = json.loads(out)["sessions"]
    assert (session["id"], session["fraction"], session["room"], session["operator"]) == (
        "session:1",
        1,
        "G1",
        "ana",
    )
    assert session["fields"] == [
        {
            "field": "E",
            "positioning": "positioning:1",
            "outcome": "aligned",
            "operator": "ana",
            "monitoring": ["monitoring:1"],
        }
    ]
    _, out, _ = run(capsys, "records", "list", "monitoring", *db)
    (monitoring,) = json.loads(out)["monitoring"]
    assert (monitoring["patient"], monitoring["field"], monitoring["session"]) == (
        "P-0001",
        "E",
        "session:1",
    )
    assert monitoring["end"] == "movement" and monitoring["frames"] == 30
    _, out, _ = run(capsys, "records", "list", "sessions", "--patient", "P-9", *db)
    assert json.loads(out) == {"sessions": []}


def test_list_text_is_one_line_per_record(
    treated: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(capsys, "records", "list", "sessions", "--db", str(treated))
    assert code == 0
    header, rule, row = out.splitlines()
    assert header.split()[:3] == ["id", "created", "at"] and set(rule) <= {"-", " "}
    assert "session:1" in row and "E: aligned by ana (positioning:1, monitoring:1)" in row


def test_show_names_patient_plan_field_fraction_and_operator(
    treated: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for record in ("positioning:1", "monitoring:1"):
        code, out, _ = run(capsys, "records", "show", record, "--db", str(treated))
        assert code == 0
        assert "patient  : P-0001" in out and "plan     : 1" in out and "field    : E" in out
        assert "fraction : 1 (session 1, room G1)" in out and "operator : ana" in out
    _, out, _ = run(capsys, "records", "show", "session:1", "--db", str(treated), "--json")
    assert json.loads(out)["fraction"] == 1
    _, out, _ = run(capsys, "records", "show", "patient:P-0001", "--db", str(treated))
    assert "plans: plan:1" in out and "session:1" in out
    _, out, _ = run(capsys, "records", "show", "plan:1", "--db", str(treated), "--json")
    assert json.loads(out)["patient"] == "P-0001"


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ("plan", "expected KIND:ID"),
        ("table:1", "expected KIND:ID"),
        ("plan:x", "plan ids are whole numbers"),
        ("plan:7", "no record 7 in plans"),
        ("session:7", "no record 7 in fractions"),
        ("patient:nobody", "no patient 'nobody'"),
    ],
)
def test_show_refuses_a_bad_id_in_one_line(
    treated: Path, capsys: pytest.CaptureFixture[str], record: str, message: str
) -> None:
    code, out, err = run(capsys, "records", "show", record, "--db", str(treated))
    assert code == 2 and out == ""
    assert err.startswith("spg: error: ") and message in err and len(err.splitlines()) == 1


def test_session_report_html(
    treated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    page = tmp_path / "out" / "session-1.html"
    code, out, _ = run(capsys, "report", "session", "1", "--db", str(treated), "--out", str(page))
    assert code == 0 and out.strip() == f"wrote {page}"
    html = page.read_text(encoding="utf-8")
    for expected in (
        "<dt>Patient</dt><dd>P-0001</dd>",
        "<dt>Room</dt><dd>G1</dd>",
        "<dt>Operator</dt><dd>ana</dd>",
        "Field E — positioning run 1",
        '<dd class="ok">aligned</dd>',
        "-4.00, +3.00, -2.00",  # the correction sent to the chair
        '<dd class="bad">movement</dd>',
        "beam off at frame 29",
        "data:image/png;base64,",
        'data-audit="verified"',
        "chain intact",
    ):
        assert expected in html, expected
    with RecordStore.open(treated, create=False, migrate=False) as store:
        head = store.audit_head()
    assert head is not None and head[1] in html
    code, _, err = run(capsys, "report", "session", "1", "--db", str(treated), "--out", "x.doc")
    assert code == 2 and "give a .pdf or .html file" in err


def pdf_text(data: bytes) -> str:
    """The text shown on the pages of an uncompressed matplotlib PDF (its TJ strings)."""
    assert data.startswith(b"%PDF-")
    shown = []
    for array in re.findall(rb"\[(.*?)\]\s*TJ", data, flags=re.S):
        chunks = re.findall(rb"\(((?:\\.|[^\\)])*)\)", array)
        shown.append(b"".join(re.sub(rb"\\(.)", rb"\1", c) for c in chunks).decode("cp1252"))
    return "\n".join(shown)


def test_session_report_pdf(
    treated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pdf = tmp_path / "session-1.pdf"
    code, out, _ = run(capsys, "report", "session", "1", "--db", str(treated), "--out", str(pdf))
    assert code == 0 and out.strip() == f"wrote {pdf}"
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF-") and data.rstrip().endswith(b"%%EOF")
    pages = int(re.search(rb"/Type /Pages[^>]*/Count (\d+)", data).group(1))  # type: ignore[union-attr]
    assert pages >= 2  # the text, then the monitoring trace
    text = pdf_text(data)
    for expected in (
        "patient : P-0001",
        "room : G1",
        "Field E - positioning run 1",
        "-4.00, +3.00, -2.00",  # the correction sent to the chair
        "beam off at frame 29",
        "audit : verified at",
        "chain intact",
    ):
        assert expected in " ".join(text.split()), expected
    with RecordStore.open(treated, create=False, migrate=False) as store:
        head = store.audit_head()
    assert head is not None and head[1] in text.replace("\n", "")


def test_the_treatment_report_of_a_tampered_store_says_so_and_shows_no_hash(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "records.sqlite"
    with RecordStore.open(path, clock=TickingClock()) as store:
        record_treatment(store, n_frames=5, room="G1")
        head = store.audit_head()
    assert head is not None
    tamper(path, "UPDATE calibrations SET sigma0_mm = 0.0001 WHERE id = 1")
    page, pdf = tmp_path / "session.html", tmp_path / "session.pdf"
    for out in (page, pdf):
        code, _, _ = run(capsys, "report", "session", "1", "--db", str(path), "--out", str(out))
        assert code == 0
    html = page.read_text(encoding="utf-8")
    text = pdf_text(pdf.read_bytes())
    assert 'data-audit="broken"' in html and "THESE RECORDS CANNOT BE TRUSTED" in html
    assert "audit : BROKEN" in " ".join(text.split())
    assert head[1] not in html and head[1] not in text.replace("\n", "")
    assert "verified" not in " ".join(text.split()).replace("spg audit verify", "")


def test_the_pdf_gives_a_recorded_move_in_iec_61217_terms() -> None:
    from spg.report.treatment import _iec

    move = {"lateral_mm": 1.0, "longitudinal_mm": -2.0, "vertical_mm": 0.5, "pitch_deg": 0.25,
            "roll_deg": 0.0, "rotation_deg": -1.5, "beam_line_gantry_deg": 90.0}  # fmt: skip
    assert _iec(move) == (
        "lat +1.00, lng -2.00, vrt +0.50 mm; pitch +0.250, roll +0.000, rot -1.500 deg (gantry 90)"
    )
