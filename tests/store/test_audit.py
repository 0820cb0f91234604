"""The hash-chained audit log: canonical hashing, append-only triggers, tamper detection."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spg.store import AuditReport, RecordStore, verify
from spg.store.audit import GENESIS, canonical_json, entry_hash

from .conftest import TickingClock, copy_store, record_treatment, tamper


def reverify(path: Path) -> AuditReport:
    with RecordStore.open(path, create=False, migrate=False) as store:
        return verify(store)


@pytest.fixture
def treated(db_path: Path) -> Path:
    with RecordStore.open(db_path, clock=TickingClock()) as store:
        record_treatment(store)
    return db_path


def test_canonical_json_is_key_order_and_whitespace_free() -> None:
    assert canonical_json({"b": 1, "a": [1.5, None, "µ"]}) == '{"a":[1.5,null,"µ"],"b":1}'
    with pytest.raises(ValueError):
        canonical_json({"x": float("nan")})


def test_entry_hash_covers_every_field() -> None:
    base = entry_hash(3, "2024-05-06T08:30:00.000000+00:00", "plan", {"id": 1}, GENESIS)
    assert len(base) == 64
    assert base == entry_hash(3, "2024-05-06T08:30:00.000000+00:00", "plan", {"id": 1}, GENESIS)
    variants = [
        entry_hash(4, "2024-05-06T08:30:00.000000+00:00", "plan", {"id": 1}, GENESIS),
        entry_hash(3, "2024-05-06T08:30:00.000001+00:00", "plan", {"id": 1}, GENESIS),
        entry_hash(3, "2024-05-06T08:30:00.000000+00:00", "plans", {"id": 1}, GENESIS),
        entry_hash(3, "2024-05-06T08:30:00.000000+00:00", "plan", {"id": 2}, GENESIS),
        entry_hash(3, "2024-05-06T08:30:00.000000+00:00", "plan", {"id": 1}, "1" * 64),
    ]
    assert len(set(variants)) == len(variants) and base not in variants


def test_intact_log_verifies(treated: Path) -> None:
    report = reverify(treated)
    assert report.ok, report.reason
    assert report.first_bad_index is None and report.reason is None
    assert report.entries == 20
    raw = sqlite3.connect(treated)
    try:
        last = raw.execute('SELECT hash FROM audit_entries ORDER BY "index" DESC LIMIT 1')
        assert report.head_hash == last.fetchone()[0]
    finally:
        raw.close()


def test_empty_log_of_a_fresh_store_verifies(store: RecordStore) -> None:
    report = store.verify()
    assert report.ok and report.entries == 1  # the creation entry


def test_chain_links_each_entry_to_the_previous(treated: Path) -> None:
    raw = sqlite3.connect(treated)
    try:
        rows = raw.execute(
            'SELECT "index", timestamp, kind, payload, previous, hash FROM audit_entries '
            'ORDER BY "index"'
        ).fetchall()
    finally:
        raw.close()
    previous = GENESIS
    for index, timestamp, kind, payload, prev, digest in rows:
        assert prev == previous
        assert digest == entry_hash(index, timestamp, kind, json.loads(payload), prev)
        previous = digest


@pytest.mark.parametrize("table", ["audit_entries", "calibrations", "monitoring_frames"])
def test_triggers_refuse_update_and_delete(treated: Path, table: str) -> None:
    raw = sqlite3.connect(treated)
    try:
        key = '"index"' if table == "audit_entries" else "id"
        with pytest.raises(sqlite3.IntegrityError, match="append-only"):
            raw.execute(f"UPDATE {table} SET {key} = {key} WHERE {key} = 2")
        with pytest.raises(sqlite3.IntegrityError, match="append-only"):
            raw.execute(f"DELETE FROM {table} WHERE {key} = 2")
    finally:
        raw.close()
    assert reverify(treated).ok


def test_a_modified_entry_is_found(treated: Path) -> None:
    tamper(
        treated,
        """UPDATE audit_entries SET payload = json_set(payload, '$.passed', json('false'))
           WHERE "index" = 6""",
    )
    report = reverify(treated)
    assert not report.ok
    assert report.first_bad_index == 6
    assert "content does not match its hash" in (report.reason or "")


def test_a_rehashed_entry_breaks_the_next_link(treated: Path) -> None:
    raw = sqlite3.connect(treated)
    index, ts, kind, payload, prev = raw.execute(
        'SELECT "index", timestamp, kind, payload, previous FROM audit_entries WHERE "index" = 9'
    ).fetchone()
    raw.close()
    forged = json.loads(payload) | {"patient_id": "someone else"}
    digest = entry_hash(index, ts, kind, forged, prev)
    tamper(
        treated,
        f"""UPDATE audit_entries SET payload = '{canonical_json(forged)}', hash = '{digest}'
            WHERE "index" = 9""",
    )
    report = reverify(treated)
    assert not report.ok and report.first_bad_index == 9
    assert "not authenticated by the records key" in (report.reason or "")


def test_a_deleted_entry_is_found(treated: Path) -> None:
    tamper(treated, 'DELETE FROM audit_entries WHERE "index" = 12')
    report = reverify(treated)
    assert not report.ok and report.first_bad_index == 12
    assert "entry 12 is missing" in (report.reason or "")


def test_reordered_entries_are_found(treated: Path) -> None:
    # Swap the contents of entries 7 and 8, keeping their indices.
    tamper(
        treated,
        'UPDATE audit_entries SET "index" = -7 WHERE "index" = 7',
        'UPDATE audit_entries SET "index" = 7 WHERE "index" = 8',
        'UPDATE audit_entries SET "index" = 8 WHERE "index" = -7',
    )
    report = reverify(treated)
    assert not report.ok and report.first_bad_index == 7


def test_a_modified_record_row_is_found(treated: Path) -> None:
    tamper(treated, "UPDATE system_checks SET max_mm = 0.01 WHERE id = 1")
    report = reverify(treated)
    assert not report.ok
    assert "system_checks rows 1-1 differ" in (report.reason or "")
    assert report.first_bad_index is not None


def test_a_modified_frame_in_a_batch_is_found(treated: Path) -> None:
    tamper(treated, "UPDATE monitoring_frames SET permit = 'on' WHERE id = 120")
    report = reverify(treated)
    assert not report.ok and "monitoring_frames rows 61-120 differ" in (report.reason or "")


def test_a_deleted_record_row_is_found(treated: Path) -> None:
    tamper(treated, "DELETE FROM permit_changes WHERE id = 2")
    report = reverify(treated)
    assert not report.ok and "1 row(s) missing" in (report.reason or "")


def test_an_unaudited_row_is_found(treated: Path) -> None:
    tamper(
        treated,
        "INSERT INTO operator_actions (created_at, operator, action, detail) "
        "VALUES ('2024-05-06T09:00:00.000000+00:00', 'mallory', 'beam on', '{}')",
    )
    report = reverify(treated)
    assert not report.ok and report.first_bad_index is None
    assert "operator_actions row 2 is not covered" in (report.reason or "")


def test_truncating_the_last_entry_alone_is_found(treated: Path) -> None:
    tamper(
        treated,
        'DELETE FROM audit_entries WHERE "index" = (SELECT max("index") FROM audit_entries)',
    )
    report = reverify(treated)
    assert not report.ok and "operator_actions row 1 is not covered" in (report.reason or "")


def test_a_payload_that_is_not_json_is_found(treated: Path) -> None:
    tamper(treated, """UPDATE audit_entries SET payload = '{broken' WHERE "index" = 3""")
    report = reverify(treated)
    assert not report.ok and report.first_bad_index == 3 and "not JSON" in (report.reason or "")


def test_a_forged_records_reference_is_found(treated: Path) -> None:
    # A consistent-looking chain that claims an unknown table: rebuild every hash after entry 4.
    raw = sqlite3.connect(treated)
    rows = raw.execute(
        'SELECT "index", timestamp, kind, payload, previous FROM audit_entries ORDER BY "index"'
    ).fetchall()
    raw.close()
    statements = []
    previous = GENESIS
    for index, ts, kind, payload, _prev in rows:
        body = json.loads(payload)
        if index == 4:
            body["records"][0]["table"] = "secrets"
        digest = entry_hash(index, ts, kind, body, previous)
        statements.append(
            f"""UPDATE audit_entries SET payload = '{canonical_json(body)}', previous =
                '{previous}', hash = '{digest}' WHERE "index" = {index}"""
        )
        previous = digest
    tamper(treated, *statements)
    report = reverify(treated)
    assert not report.ok and report.first_bad_index == 4  # the rebuilt entries have no valid MAC
    assert "not authenticated" in (report.reason or "")


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("template") / "records.sqlite"
    with RecordStore.open(path, clock=TickingClock()) as store:
        record_treatment(store, n_frames=10)
    assert not path.with_name("records.sqlite-wal").exists()  # checkpointed on close
    return path


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    index=st.integers(min_value=1, max_value=20),
    field=st.sampled_from(["timestamp", "kind", "payload", "previous", "hash"]),
)
def test_any_changed_field_of_any_entry_is_found(
    template: Path, tmp_path_factory: pytest.TempPathFactory, index: int, field: str
) -> None:
    path = copy_store(template, tmp_path_factory.mktemp("audit") / "records.sqlite")
    value = {
        "timestamp": "'2030-01-01T00:00:00.000000+00:00'",
        "kind": "'forged'",
        "payload": "json_set(payload, '$.forged', 1)",
        "previous": "'" + "e" * 64 + "'",
        "hash": "'" + "f" * 64 + "'",
    }[field]
    tamper(path, f'UPDATE audit_entries SET {field} = {value} WHERE "index" = {index}')
    report = reverify(path)
    assert not report.ok
    assert report.first_bad_index == index
