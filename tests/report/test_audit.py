"""The audit status on every report (issue 13): the head hash only from a chain that verified,
"BROKEN" and no hash from a tampered store, "not verified" when it was not checked — one helper,
in every format of the calibration, check, positioning, monitoring and QA reports."""

from __future__ import annotations

import json
import re
import shutil
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from spg.cli import main
from spg.report.audit import (
    AuditState,
    AuditStatus,
    audit_html,
    audit_json,
    audit_line,
    audit_status,
)
from spg.report.monitoring import monitoring_report
from spg.report.qa import qa_text_report
from spg.store import RecordStore
from tests.cli.test_records import pdf_text
from tests.report.conftest import Records
from tests.store.conftest import tamper

HASH = re.compile(r"\b[0-9a-f]{64}\b")


@dataclass(frozen=True)
class Copy:
    """A copy of the report tests' records (with its key and anchor), and a QA run per
    frequency recorded in it."""

    path: Path
    qa_runs: dict[str, int]
    head: tuple[int, str]


def _copy(records: Records, directory: Path) -> Path:
    """A consistent copy of the records database with the files that go with it."""
    directory.mkdir(parents=True, exist_ok=True)
    target = directory / records.path.name
    for name in ("key", "anchor"):
        shutil.copy2(records.path.with_name(f"{records.path.name}.{name}"), directory)
    source = sqlite3.connect(records.path)
    copy = sqlite3.connect(target)
    try:
        source.backup(copy)
    finally:
        source.close()
        copy.close()
    return target


def _with_qa(path: Path) -> Copy:
    runs = {}
    with RecordStore.open(path) as store:
        for frequency in ("daily", "monthly", "annual"):
            runs[frequency] = store.record_qa_run(
                frequency=frequency,
                room="G1",
                operator="qa",
                simulated=True,
                results=[
                    {"name": "interlock", "passed": True, "value": 3.2, "tolerance": 100.0,
                     "unit": "ms", "detail": "read back open after 3.2 ms"},
                ],
            )  # fmt: skip
        head = store.audit_head()
    assert head is not None
    return Copy(path, runs, head)


@pytest.fixture(scope="module")
def intact(records: Records, tmp_path_factory: pytest.TempPathFactory) -> Copy:
    return _with_qa(_copy(records, tmp_path_factory.mktemp("intact")))


@pytest.fixture(scope="module")
def tampered(intact: Copy, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Copy]:
    """The intact copy with one calibration's σ̂0 altered behind the store's back (triggers
    dropped and put back, as a careful forger would)."""
    directory = tmp_path_factory.mktemp("tampered")
    for path in intact.path.parent.iterdir():
        if path.name.startswith(intact.path.name) and not path.name.endswith(("-wal", "-shm")):
            shutil.copy2(path, directory)
    path = directory / intact.path.name
    tamper(path, "UPDATE calibrations SET sigma0_mm = 0.0001 WHERE id = 1")
    yield Copy(path, intact.qa_runs, intact.head)


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    code = main(list(args))
    out = capsys.readouterr()
    assert not out.err or code != 0, out.err
    return code, out.out


def _reports(path: Path, ids: Records, capsys: pytest.CaptureFixture[str]) -> dict[str, str]:
    """Every ``spg report`` text and ``spg records show`` report of the copy."""
    db = ("--db", str(path))
    commands = {
        "calibration": ("report", "calibration", str(ids.calibrations[0])),
        "calibration-check": ("report", "calibration-check", str(ids.check)),
        "system-check": ("report", "system-check", str(ids.system_check)),
        "positioning": ("report", "positioning", str(ids.positioning)),
        "monitoring": ("report", "monitoring", str(ids.monitoring)),
        "records show monitoring": ("records", "show", f"monitoring:{ids.monitoring}"),
        "records show positioning": ("records", "show", f"positioning:{ids.positioning}"),
    }
    out = {}
    for kind, args in commands.items():
        code, text = _run(capsys, *args, *db)
        assert code == 0, (kind, text)
        out[kind] = text
    return out


def test_the_text_reports_end_with_the_verified_head(records, intact, capsys):
    index, digest = intact.head
    for kind, text in _reports(intact.path, records, capsys).items():
        audit = " ".join(text[text.index("\nAudit\n") :].split())
        assert "audit : verified at " in audit and "chain intact" in audit, kind
        assert f"head entry : {index}" in audit and f"head hash : {digest}" in audit, kind
        assert f"spg audit verify --head {index}:{digest}" in audit, kind


def test_a_tampered_store_says_so_on_every_text_report_and_shows_no_hash(records, tampered, capsys):
    for kind, text in _reports(tampered.path, records, capsys).items():
        audit = " ".join(text[text.index("\nAudit\n") :].split())
        assert "audit : BROKEN" in audit and "calibrations" in audit, kind
        assert "none to keep: the audit chain does not verify" in audit, kind
        assert "THESE RECORDS CANNOT BE TRUSTED" in audit, kind
        assert not HASH.search(audit), kind  # no hash shown as if it could be kept
        assert "verified" not in audit.replace("spg audit verify", ""), kind


def _qa_report(copy: Copy, frequency: str, suffix: str, directory: Path, capsys) -> str:
    """``spg qa report`` of the copy's run of ``frequency`` as ``suffix``: the text shown."""
    out = directory / f"{copy.path.parent.name}-{frequency}.{suffix}"
    run = str(copy.qa_runs[frequency])
    code, _ = _run(capsys, "qa", "report", run, "--out", str(out), "--db", str(copy.path))
    assert code == 0
    data = out.read_bytes()
    return pdf_text(data) if suffix == "pdf" else data.decode("utf-8")


def test_the_qa_reports_in_every_format(intact, tampered, capsys, tmp_path):
    index, digest = intact.head
    good = {s: _qa_report(intact, "daily", s, tmp_path, capsys) for s in ("txt", "html", "pdf")}
    assert "SPG daily QA, run 1" in good["txt"]
    assert f"head hash : {digest}" in " ".join(good["txt"].split())
    assert "audit : verified" in " ".join(good["pdf"].split())
    # The command to run later stays whole on a line of the printed page.
    command = f"spg audit verify --head {index}:{digest}"
    assert any(line.strip() == command for line in good["pdf"].splitlines())
    assert 'data-audit="verified"' in good["html"] and f"--head {index}:{digest}" in good["html"]
    bad = {s: _qa_report(tampered, "daily", s, tmp_path, capsys) for s in ("txt", "html", "pdf")}
    for suffix, text in bad.items():
        assert "BROKEN" in text and not HASH.search(text), suffix
    assert 'data-audit="broken"' in bad["html"] and "audit : BROKEN" in " ".join(bad["pdf"].split())


@pytest.mark.parametrize("frequency", ["monthly", "annual"])
def test_the_monthly_and_annual_reports_too(intact, tampered, frequency, capsys, tmp_path):
    good = _qa_report(intact, frequency, "txt", tmp_path, capsys)
    assert f"SPG {frequency} QA" in good and intact.head[1] in good
    bad = _qa_report(tampered, frequency, "txt", tmp_path, capsys)
    assert "audit : BROKEN" in " ".join(bad.split()) and not HASH.search(bad)


def test_the_helper_never_says_verified_unless_it_was():
    unchecked = AuditStatus.not_verified("made without its store", "db.sqlite")
    assert unchecked.state is AuditState.NOT_VERIFIED and not unchecked.verified
    assert audit_json(unchecked)["head_hash"] is None and audit_json(unchecked)["verified"] is False
    assert "NOT VERIFIED: made without its store" in audit_line(unchecked)
    page = audit_html(AuditStatus.not_verified("<script>", "db"))
    assert "&lt;script&gt;" in page and "<script>" not in page


def test_a_report_made_without_its_store_says_not_verified(records):
    record = records.store.monitoring(records.monitoring)
    text = monitoring_report(record, records.store.frames(record.id))
    audit = text[text.index("\nAudit\n") :]
    assert "NOT VERIFIED: the report was made from records without their store" in audit
    assert not HASH.search(audit)
    qa = records.store  # a QA record of another store: the default status is the same
    assert qa is not None
    from spg.store.write_qa import QARunRecord

    assert "NOT VERIFIED" in qa_text_report(QARunRecord(1, record.created_at, "daily", "G1",
                                                        "qa", True, True, ()))  # fmt: skip


def test_the_status_and_its_json(intact, tampered):
    with RecordStore.open(intact.path, create=False, migrate=False) as store:
        good = audit_status(store)
    with RecordStore.open(tampered.path, create=False, migrate=False) as store:
        bad = audit_status(store)
    assert good.verified and (good.head_index, good.head_hash) == intact.head
    assert not bad.verified and bad.state is AuditState.BROKEN and bad.head_hash is None
    document = json.loads(json.dumps(audit_json(bad)))
    assert document["status"] == "broken" and document["head_hash"] is None
    assert "calibrations" in document["reason"]
    assert audit_json(good)["head_hash"] == intact.head[1]
