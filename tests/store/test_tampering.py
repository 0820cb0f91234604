"""Every way of tampering with the records that a hostile writer of the file can try, each found.

A careful forger drops the append-only triggers, edits, and puts the triggers back
(:func:`~tests.store.conftest.tamper`); he can recompute every SHA-256, but he has neither the
records key nor the ability to shorten the anchor file unseen.  Each case below must make
``verify`` fail, name the problem, and make ``spg audit verify`` exit non-zero.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import sqlite3
from collections.abc import Callable
from pathlib import Path

import pytest

from spg.cli import main
from spg.store import AuditReport, RecordStore
from spg.store.audit import GENESIS, canonical_json, entry_hash

from .conftest import TickingClock, copy_store, record_treatment, tamper


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("template") / "records.sqlite"
    with RecordStore.open(path, clock=TickingClock()) as store:
        record_treatment(store, n_frames=40)
    return path


@pytest.fixture
def treated(template: Path, tmp_path: Path) -> Path:
    return copy_store(template, tmp_path / "records.sqlite")


def reverify(path: Path) -> AuditReport:
    with RecordStore.open(path, create=False, migrate=False) as store:
        return store.verify()


def _entries(path: Path) -> list[tuple[int, str, str, dict[str, object], str, str, str | None]]:
    raw = sqlite3.connect(path)
    try:
        rows = raw.execute(
            'SELECT "index", timestamp, kind, payload, previous, hash, mac FROM audit_entries '
            'ORDER BY "index"'
        ).fetchall()
    finally:
        raw.close()
    return [(i, t, k, json.loads(p), prev, h, m) for i, t, k, p, prev, h, m in rows]


def _sql(value: object) -> str:
    return "NULL" if value is None else "'" + str(value).replace("'", "''") + "'"


def _rechain(path: Path, edit: Callable[[int, dict[str, object]], None], *extra: str) -> None:
    """Recompute every SHA-256 after ``edit`` changed payloads (what a forger without the key
    can do), keeping the old MACs."""
    statements = list(extra)
    previous = GENESIS
    for index, ts, kind, body, _prev, _hash, _mac in _entries(path):
        edit(index, body)
        digest = entry_hash(index, ts, kind, body, previous)
        statements.append(
            f"UPDATE audit_entries SET payload = {_sql(canonical_json(body))}, previous = "
            f"'{previous}', hash = '{digest}' WHERE \"index\" = {index}"
        )
        previous = digest
    tamper(path, *statements)


def _append_forged(path: Path, mac: str | None) -> None:
    *_, (index, _ts, _kind, _body, _prev, head, _mac) = _entries(path)
    body = {"operator": "mallory", "action": "beam on"}
    stamp = "2024-05-06T09:00:00.000000+00:00"
    digest = entry_hash(index + 1, stamp, "operator_action", body, head)
    tamper(
        path,
        'INSERT INTO audit_entries ("index", timestamp, kind, payload, previous, hash, mac) '
        f"VALUES ({index + 1}, '{stamp}', 'operator_action', {_sql(canonical_json(body))}, "
        f"'{head}', '{digest}', {_sql(mac)})",
    )


def _truncate(path: Path, count: int) -> None:
    """Remove the newest ``count`` entries together with every row they name."""
    entries = _entries(path)[-count:]
    statements = []
    for index, *_rest in entries:
        body = _rest[2]
        for rec in body.get("records", []):  # type: ignore[attr-defined]
            statements.append(
                f"DELETE FROM {rec['table']} WHERE id BETWEEN {rec['first_id']} AND "
                f"{rec['last_id']}"
            )
        statements.append(f'DELETE FROM audit_entries WHERE "index" = {index}')
    tamper(path, *statements)


def _wipe(path: Path) -> None:
    raw = sqlite3.connect(path)
    tables = [t for (t,) in raw.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
    raw.close()
    tamper(path, *(f"DELETE FROM {t}" for t in tables if t != "alembic_version"))


def _insert_middle(path: Path) -> None:
    """Shift entries 10… up by one and put a forged entry 10 in between, re-chained."""
    entries = _entries(path)
    statements = [
        'UPDATE audit_entries SET "index" = "index" + 1000 WHERE "index" >= 10',
        'UPDATE audit_entries SET "index" = "index" - 999 WHERE "index" >= 1000',
        'INSERT INTO audit_entries ("index", timestamp, kind, payload, previous, hash, mac) '
        f"VALUES (10, '{entries[9][1]}', 'operator_action', '{{}}', '', 'x', "
        f"'{entries[9][6]}')",
    ]
    tamper(path, *statements)
    _rechain(path, lambda _i, _b: None)


def _rollback(path: Path) -> None:
    """Put an older copy of the file in place (taken before the last writes)."""
    older = path.with_name("older.sqlite")
    shutil.copy2(path, older)
    _truncate(older, 6)
    os.replace(older, path)


def _swap_key(path: Path) -> None:
    key = path.with_name(path.name + ".key")
    key.write_text(secrets.token_hex(32) + "\n")
    key.chmod(0o600)


def _forge_anchor(path: Path) -> None:
    anchor = path.with_name(path.name + ".anchor")
    with anchor.open("a") as handle:
        handle.write(canonical_json({"at": "x", "hash": "0" * 64, "index": 99, "mac": "0" * 64}))
        handle.write("\n")


def _corrupt_page(path: Path) -> None:
    with path.open("r+b") as handle:
        handle.seek(4096 * 3 + 8)
        handle.write(secrets.token_bytes(1500))


def _no_op_trigger(path: Path) -> None:
    tamper(
        path,
        "DROP TRIGGER IF EXISTS permit_changes_no_update",
        restore_triggers=True,
    )
    raw = sqlite3.connect(path)
    raw.execute("DROP TRIGGER permit_changes_no_update")
    raw.execute(
        "CREATE TRIGGER permit_changes_no_update BEFORE UPDATE ON permit_changes "
        "BEGIN SELECT 1; END"
    )
    raw.commit()
    raw.close()


def _drop_triggers(path: Path) -> None:
    tamper(path, restore_triggers=False)


def _sets(field: str, value: str, index: int = 6) -> Callable[[Path], None]:
    statement = f'UPDATE audit_entries SET {field} = {value} WHERE "index" = {index}'
    return lambda p: tamper(p, statement)


def _rehash_one(path: Path) -> None:
    index, ts, kind, body, prev, _h, _m = _entries(path)[8]
    body["patient_id"] = "someone else"
    digest = entry_hash(index, ts, kind, body, prev)
    tamper(
        path,
        f"UPDATE audit_entries SET payload = {_sql(canonical_json(body))}, hash = '{digest}' "
        f'WHERE "index" = {index}',
    )


def _alter_and_rechain(path: Path) -> None:
    """Change a system check's figure and recompute its row digest and every hash after it."""
    raw = sqlite3.connect(path)
    raw.close()
    tamper(path, "UPDATE system_checks SET max_mm = 0.01 WHERE id = 1")
    from spg.store.audit import row_digest
    from spg.store.db import Base
    from spg.store.engine import database_url, make_engine

    engine = make_engine(database_url(path))
    with engine.connect() as connection:
        _count, digest = row_digest(connection, Base.metadata.tables["system_checks"], 1, 1)
    engine.dispose()

    def edit(_index: int, body: dict[str, object]) -> None:
        for rec in body.get("records", []):  # type: ignore[attr-defined]
            if rec["table"] == "system_checks":
                rec["sha256"] = digest

    _rechain(path, edit)


def _rechain_without_macs(path: Path) -> None:
    tamper(path, "UPDATE audit_entries SET mac = NULL")
    _rechain(path, lambda i, b: b.update(forged=True) if i == 7 else None)


def _swap(path: Path) -> None:
    tamper(
        path,
        'UPDATE audit_entries SET "index" = -7 WHERE "index" = 7',
        'UPDATE audit_entries SET "index" = 7 WHERE "index" = 8',
        'UPDATE audit_entries SET "index" = 8 WHERE "index" = -7',
    )


def _remove(name: str) -> Callable[[Path], None]:
    return lambda p: p.with_name(p.name + name).unlink()


CASES: dict[str, tuple[Callable[[Path], None], str]] = {
    "entry payload changed": (
        _sets("payload", "json_set(payload, '$.passed', json('false'))"),
        "entry 6: content does not match its hash",
    ),
    "entry timestamp changed": (
        _sets("timestamp", "'2030-01-01T00:00:00.000000+00:00'"),
        "entry 6: content does not match",
    ),
    "entry kind changed": (_sets("kind", "'forged'"), "entry 6: content does not match"),
    "entry previous changed": (_sets("previous", "'" + "e" * 64 + "'"), "entry 6: previous hash"),
    "entry hash changed": (_sets("hash", "'" + "f" * 64 + "'"), "entry 6: content does not"),
    "entry MAC changed": (_sets("mac", "'" + "a" * 64 + "'"), "entry 6: not authenticated"),
    "entry MAC removed": (_sets("mac", "NULL"), "entry 6: carries no MAC after keyed entry 1"),
    "payload not JSON": (_sets("payload", "'{broken'", 3), "entry 3: payload is not JSON"),
    "one entry re-hashed": (_rehash_one, "entry 9: not authenticated"),
    "record altered and chain re-hashed": (_alter_and_rechain, "entry 6: not authenticated"),
    "chain re-hashed without MACs": (_rechain_without_macs, "no entry is authenticated"),
    "entry deleted": (
        lambda p: tamper(p, 'DELETE FROM audit_entries WHERE "index" = 12'),
        "entry 12 is missing",
    ),
    "entries reordered": (_swap, "entry 7:"),
    "entry inserted in the middle": (_insert_middle, "entry 10: not authenticated"),
    "forged entry appended without MAC": (
        lambda p: _append_forged(p, None),
        "entry 21: carries no MAC",
    ),
    "forged entry appended with a made-up MAC": (
        lambda p: _append_forged(p, "b" * 64),
        "entry 21: not authenticated",
    ),
    "newest entry deleted alone": (
        lambda p: tamper(p, 'DELETE FROM audit_entries WHERE "index" = 20'),
        "operator_actions row 1 is not covered",
    ),
    "newest entry truncated with its rows": (
        lambda p: _truncate(p, 1),
        "entry 20, anchored at",
    ),
    "newest 4 entries truncated with their rows": (
        lambda p: _truncate(p, 4),
        "which ends at entry 16: the log was truncated",
    ),
    "newest 10 entries truncated with their rows": (
        lambda p: _truncate(p, 10),
        "which ends at entry 10: the log was truncated",
    ),
    "every table wiped": (_wipe, "the audit log is empty"),
    "older copy put in place": (_rollback, "which ends at entry 14"),
    "record row changed": (
        lambda p: tamper(p, "UPDATE system_checks SET max_mm = 0.01 WHERE id = 1"),
        "system_checks rows 1-1 differ",
    ),
    "frame in a batch changed": (
        lambda p: tamper(p, "UPDATE monitoring_frames SET permit = 'on' WHERE id = 40"),
        "monitoring_frames rows 21-40 differ",
    ),
    "frame's JSON-free column made unreadable": (
        lambda p: tamper(p, "UPDATE calibrations SET parameters = '{oops' WHERE id = 2"),
        "entry 3: calibrations rows 2-2 cannot be read",
    ),
    "record row deleted": (
        lambda p: tamper(p, "DELETE FROM permit_changes WHERE id = 2"),
        "1 row(s) missing",
    ),
    "row inserted without an entry": (
        lambda p: tamper(
            p,
            "INSERT INTO operator_actions (created_at, operator, action, detail) "
            "VALUES ('2024-05-06T09:00:00.000000+00:00', 'mallory', 'beam on', '{}')",
        ),
        "operator_actions row 2 is not covered",
    ),
    "triggers dropped": (_drop_triggers, "trigger audit_entries_no_update is missing"),
    "trigger made a no-op": (_no_op_trigger, "trigger permit_changes_no_update no longer aborts"),
    "another key put in place": (_swap_key, "entry 1: keyed with key"),
    "key removed": (_remove(".key"), "records.sqlite.key is missing"),
    "anchor file removed": (_remove(".anchor"), "no anchor file"),
    "anchor line forged": (_forge_anchor, "not authenticated by the records key"),
    "a page of the file overwritten": (_corrupt_page, "corrupt"),
}


def test_there_are_at_least_26_cases() -> None:
    assert len(CASES) >= 26


def test_the_untouched_copy_verifies(treated: Path) -> None:
    report = reverify(treated)
    assert report.ok, report.reason
    assert report.entries == 20 and report.anchored_index == 20


@pytest.mark.parametrize("case", sorted(CASES))
def test_tampering_is_found(treated: Path, case: str) -> None:
    change, expected = CASES[case]
    change(treated)
    try:
        report = reverify(treated)
    except Exception as exc:  # only an SPG error naming the file is acceptable
        from spg.errors import SPGError

        assert isinstance(exc, SPGError), repr(exc)
        assert expected in str(exc)
    else:
        assert not report.ok
        assert expected in (report.reason or ""), report.reason


@pytest.mark.parametrize(
    ("case", "status"),
    [
        ("newest 4 entries truncated with their rows", 1),
        ("key removed", 1),
        ("a page of the file overwritten", 2),
    ],
)
def test_the_command_reports_tampering_without_a_traceback(
    treated: Path, case: str, status: int, capsys: pytest.CaptureFixture[str]
) -> None:
    CASES[case][0](treated)
    assert main(["audit", "verify", "--db", str(treated)]) == status
    captured = capsys.readouterr()
    assert CASES[case][1] in captured.out + captured.err
    assert "Traceback" not in captured.out + captured.err
