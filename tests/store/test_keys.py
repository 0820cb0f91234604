"""The records key and the anchor file: created owner-only, required, and checked."""

from __future__ import annotations

import json
import sqlite3
import stat
from pathlib import Path

import pytest

from spg.cli import main
from spg.errors import InputError
from spg.store import RecordStore, verify_file
from spg.store.anchor import anchor_path_for
from spg.store.audit import GENESIS, canonical_json, entry_hash
from spg.store.engine import database_url, make_engine
from spg.store.keys import KEY_ENV, key_id, key_path_for, load_key
from spg.store.migrate import upgrade

from .conftest import T0, TickingClock, record_treatment


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_new_records_files_are_owner_only(db_path: Path) -> None:
    with RecordStore.open(db_path) as store:
        record_treatment(store, n_frames=4)
        wal = db_path.with_name(db_path.name + "-wal")
        assert wal.exists() and _mode(wal) == 0o600
    for path in (db_path, key_path_for(db_path), anchor_path_for(db_path)):
        assert _mode(path) == 0o600, path


def test_the_key_is_created_once_and_reused(db_path: Path) -> None:
    RecordStore.open(db_path).close()
    key = key_path_for(db_path).read_text()
    assert len(key.strip()) == 64
    RecordStore.open(db_path).close()
    assert key_path_for(db_path).read_text() == key
    assert verify_file(db_path).ok


def test_a_key_others_can_read_is_refused(db_path: Path) -> None:
    RecordStore.open(db_path).close()
    key_path_for(db_path).chmod(0o644)
    with pytest.raises(InputError, match=r"open to other users .*chmod 600"):
        RecordStore.open(db_path)


def test_a_malformed_key_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "k"
    path.write_text("not hex\n")
    path.chmod(0o600)
    with pytest.raises(InputError, match="64 hexadecimal digits"):
        load_key(path, create=False)
    assert load_key(tmp_path / "none", create=False) is None


def test_a_writer_refuses_a_keyed_store_without_its_key(db_path: Path) -> None:
    RecordStore.open(db_path).close()
    key_path_for(db_path).unlink()
    with pytest.raises(InputError, match=r"records key .* is missing"):
        RecordStore.open(db_path)
    assert not key_path_for(db_path).exists()  # no new key: the old chain would not verify
    with RecordStore.open(db_path, create=False, migrate=False) as reader:
        report = reader.verify()
        assert not report.ok and "is missing" in (report.reason or "")


def test_the_key_may_live_elsewhere(
    db_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    elsewhere = tmp_path / "secrets" / "spg.key"
    elsewhere.parent.mkdir()
    monkeypatch.setenv(KEY_ENV, str(elsewhere))
    with RecordStore.open(db_path) as store:
        store.record_operator_action(operator="op", action="login")
    assert elsewhere.exists() and not key_path_for(db_path, {}).exists()
    assert verify_file(db_path).ok
    monkeypatch.delenv(KEY_ENV)
    assert not verify_file(db_path).ok


def test_every_write_is_anchored(db_path: Path) -> None:
    with RecordStore.open(db_path, clock=TickingClock()) as store:
        record_treatment(store, n_frames=4)
        head = store.audit_head()
    lines = [json.loads(x) for x in anchor_path_for(db_path).read_text().splitlines()]
    assert [x["index"] for x in lines] == list(range(1, 21))
    assert head == (lines[-1]["index"], lines[-1]["hash"])
    assert verify_file(db_path).anchored_index == 20


def test_a_line_cut_short_by_a_crash_is_ignored(db_path: Path) -> None:
    with RecordStore.open(db_path) as store:
        store.record_operator_action(operator="op", action="login")
    with anchor_path_for(db_path).open("a") as handle:
        handle.write('{"at": "2024')
    assert verify_file(db_path).ok


def test_a_store_of_revision_0001_is_migrated_and_verifies(db_path: Path) -> None:
    """Entries written before the key carry no MAC; the keyed chain starts at the migration."""
    engine = make_engine(database_url(db_path))
    stamp = T0.isoformat(timespec="microseconds")
    payload = {"from": None, "to": "0001"}
    digest = entry_hash(1, stamp, "store.migrated", payload, GENESIS)
    with engine.begin() as connection:
        upgrade(connection, "0001")
        connection.exec_driver_sql(
            'INSERT INTO audit_entries ("index", timestamp, kind, payload, previous, hash) '
            "VALUES (1, ?, 'store.migrated', ?, ?, ?)",
            (stamp, canonical_json(payload), GENESIS, digest),
        )
    engine.dispose()
    with RecordStore.open(db_path) as store:
        record_treatment(store, n_frames=4)
        report = store.verify()
    assert report.ok, report.reason
    raw = sqlite3.connect(db_path)
    first, second = raw.execute('SELECT mac FROM audit_entries ORDER BY "index" LIMIT 2')
    payload = raw.execute('SELECT payload FROM audit_entries WHERE "index" = 2').fetchone()[0]
    raw.close()
    assert first[0] is None and second[0] is not None
    key = load_key(key_path_for(db_path), create=False)
    assert key is not None and json.loads(payload)["key_id"] == key_id(key)


def test_reports_print_the_head_and_verify_checks_it(
    db_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with RecordStore.open(db_path, clock=TickingClock()) as store:
        treatment = record_treatment(store, n_frames=4)
        index, digest = store.audit_head() or (0, "")
    assert main(["report", "system-check", "--db", str(db_path)]) == 0
    out = capsys.readouterr().out
    assert f"spg audit verify --head {index}:{digest}" in out and "chain intact" in out
    assert main(["audit", "verify", "--db", str(db_path), "--head", f"{index}:{digest}"]) == 0
    assert "anchored up to entry 20" in capsys.readouterr().out
    assert main(["audit", "verify", "--db", str(db_path), "--head", f"{index + 1}:{digest}"]) == 1
    assert "noted on a report, is not in the chain" in capsys.readouterr().out
    assert main(["audit", "verify", "--db", str(db_path), "--head", "x"]) == 2
    assert treatment.monitoring > 0
