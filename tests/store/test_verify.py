"""Verification and the keyed chain on PostgreSQL: the same checks as on SQLite, through the
server's catalogue (pg_trigger, information_schema) instead of SQLite's, and the files that go
with a database given by URL (key, anchor, journal) kept in the current directory."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from alembic import command
from sqlalchemy import select

from spg.cli import main
from spg.errors import InputError
from spg.store import RecordStore
from spg.store.db import AuditEntry
from spg.store.engine import local_base
from spg.store.migrate import alembic_config
from spg.store.verification import POSTGRESQL_SKIPPED, UNKEYED_REVISIONS

from .conftest import TickingClock, record_treatment
from .test_engine import raw


def test_a_url_keeps_its_files_in_the_current_directory(postgres_store_url: str) -> None:
    base = local_base(postgres_store_url)
    assert base is not None and base.parent == Path.cwd()
    assert "/" not in base.name and base.name.startswith("127.0.0.1_")
    with RecordStore.open(postgres_store_url, clock=TickingClock()) as store:
        assert store.key_path == base.with_name(base.name + ".key")
        assert store.anchor_path == base.with_name(base.name + ".anchor")
        assert store.journal_path == base.with_name(base.name + ".journal")
        record_treatment(store, n_frames=5)
        report = store.verify()
    assert report.ok, report.reason
    assert report.notes == (POSTGRESQL_SKIPPED,)
    assert report.anchored_index == report.entries  # every write anchored


def test_a_keyed_database_is_not_written_without_its_key(postgres_store_url: str) -> None:
    with RecordStore.open(postgres_store_url) as store:
        assert store.key_path is not None
        store.key_path.unlink()
    with pytest.raises(InputError, match=r"records key .* is missing"):
        RecordStore.open(postgres_store_url)


@pytest.mark.parametrize("trigger", ["audit_entries_no_change", "monitoring_frames_no_truncate"])
def test_a_dropped_trigger_fails_verification(postgres_store_url: str, trigger: str) -> None:
    table = trigger.rsplit("_no_", 1)[0]
    with raw(postgres_store_url) as connection:
        connection.execute(f"DROP TRIGGER {trigger} ON {table}")
    with RecordStore.open(postgres_store_url, migrate=False) as store:
        report = store.verify()
    assert not report.ok
    assert report.reason == (
        f"trigger {trigger} is missing: {table} can be changed (triggers dropped)"
    )


def test_a_disabled_trigger_fails_verification(postgres_store_url: str) -> None:
    with raw(postgres_store_url) as connection:
        connection.execute("ALTER TABLE calibrations DISABLE TRIGGER calibrations_no_change")
    with RecordStore.open(postgres_store_url, migrate=False) as store:
        report = store.verify()
    assert not report.ok
    assert report.reason == "trigger calibrations_no_change no longer aborts CHANGE on calibrations"


def test_audit_verify_states_what_it_did_not_check(
    postgres_store_url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["audit", "verify", "--db", postgres_store_url]) == 0
    out = capsys.readouterr().out
    assert f"{postgres_store_url}: {POSTGRESQL_SKIPPED}" in out
    assert main(["audit", "verify", "--db", postgres_store_url, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["notes"] == [POSTGRESQL_SKIPPED]


def test_sqlite_reports_no_skipped_check(tmp_path: Path) -> None:
    with RecordStore.open(tmp_path / "records.sqlite") as store:
        report = store.verify()
    assert report.ok and report.notes == ()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_a_chain_migrated_from_the_previous_head_is_keyed_from_the_migration(
    backend: str, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """A database written before 0002_reliability (its parent is 0003_dicom) gains keyed
    entries from the migration on, and the unkeyed entries before it still verify."""
    assert {"0005_console", "0006_clinic", "0003_dicom"} <= UNKEYED_REVISIONS
    target: str | Path = (
        tmp_path / "records.sqlite"
        if backend == "sqlite"
        else request.getfixturevalue("postgres_store_url")
    )
    with RecordStore.open(target, clock=TickingClock()) as store:
        record_treatment(store, n_frames=5)
        entries = store.verify().entries
        with store.engine.begin() as connection:
            command.downgrade(alembic_config(connection), "0003_dicom")
    with RecordStore.open(target, clock=TickingClock()) as store:  # migrates to head again
        report = store.verify()
        assert report.ok, report.reason
        assert report.entries == entries + 1
        with store.read_connection() as connection:
            rows = connection.execute(
                select(AuditEntry.kind, AuditEntry.mac).order_by(AuditEntry.index)
            ).all()
    assert [mac is None for _kind, mac in rows] == [True] * entries + [False]
    assert rows[-1].kind == "store.migrated"
