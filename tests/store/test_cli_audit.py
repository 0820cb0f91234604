"""``spg audit verify`` through the command line entry point."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from spg.cli import main
from spg.store import RecordStore, default_database

from .conftest import TickingClock, record_treatment, tamper


@pytest.fixture
def treated(tmp_path: Path) -> Path:
    path = tmp_path / "records.sqlite"
    with RecordStore.open(path, clock=TickingClock()) as store:
        record_treatment(store, n_frames=10)
    return path


def test_verify_ok(treated: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["audit", "verify", "--db", str(treated)]) == 0
    out = capsys.readouterr().out
    assert "audit log ok, 20 entries, head " in out and str(treated) in out


def test_verify_json(treated: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["audit", "verify", "--db", str(treated), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is True and report["entries"] == 20
    assert report["first_bad_index"] is None and report["reason"] is None
    assert len(report["head_hash"]) == 64


def test_verify_broken_exits_1(treated: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tamper(treated, 'DELETE FROM audit_entries WHERE "index" = 5')
    assert main(["audit", "verify", "--db", str(treated)]) == 1
    assert "audit log BROKEN at entry 5: entry 5 is missing" in capsys.readouterr().out
    assert main(["audit", "verify", "--db", str(treated), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is False and report["first_bad_index"] == 5
    assert report["reason"].startswith("entry 5 is missing")


def test_default_database_from_environment_or_cwd(
    treated: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("SPG_DB", str(treated))
    assert main(["audit", "verify"]) == 0
    assert str(treated) in capsys.readouterr().out
    monkeypatch.delenv("SPG_DB")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert default_database() == Path("spg-records.sqlite")
    assert default_database({"SPG_DB": "/x/y.sqlite"}) == Path("/x/y.sqlite")
    assert main(["audit", "verify"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "spg: error: spg-records.sqlite: no records database here"
    assert not (elsewhere / "spg-records.sqlite").exists()  # verify never creates one


def test_verify_refuses_a_file_that_is_not_a_record_store(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "plan.txt"
    path.write_text("1 0 0 0\n")
    assert main(["audit", "verify", "--db", str(path)]) == 2
    assert "plan.txt: is not an SQLite database" in capsys.readouterr().err
    assert path.read_text() == "1 0 0 0\n"


def test_verify_changes_nothing(treated: Path) -> None:
    def snapshot() -> list[tuple[object, ...]]:
        raw = sqlite3.connect(treated)
        try:
            return raw.execute('SELECT * FROM audit_entries ORDER BY "index"').fetchall()
        finally:
            raw.close()

    before = snapshot()
    assert main(["audit", "verify", "--db", str(treated)]) == 0
    assert snapshot() == before
