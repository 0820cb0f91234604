"""Verification of the records database: file structure, keyed chain, rows, anchor, triggers.

:func:`verify_connection` reads the whole file in one consistent snapshot and reports the
**first** problem it finds, in this order:

1. the file's structure (SQLite ``PRAGMA integrity_check``): a corrupt file never passes;
2. each entry in index order: its index, its link to the previous entry, its SHA-256, its
   HMAC under the records key (:mod:`spg.store.keys`), and the digests of the rows it names;
3. record rows that no entry covers, or that two entries claim;
4. the anchor file (:mod:`spg.store.anchor`): every anchored head must be in the chain, at its
   index, with its hash — this finds the newest entries removed together with their rows, a
   wiped database and an older copy put in place of the file;
5. the append-only triggers, which must all be present and abort.

A missing key or a missing anchor file is a failure too: the chain can then not be trusted.
"""

from __future__ import annotations

import dataclasses
import hmac
import itertools
import json
from collections.abc import Sequence
from typing import Any

import sqlalchemy.exc
from sqlalchemy import Connection, Text, cast, func, select, type_coerce

from spg.store.anchor import Anchor
from spg.store.audit import GENESIS, entry_hash, entry_mac, row_digest
from spg.store.keys import key_id

__all__ = ["UNKEYED_REVISIONS", "AuditReport", "Trust", "verify_connection"]

#: Schema revisions written before the audit entries were keyed: a chain migrated from one of
#: them starts its keyed part at the entry that records the migration.
UNKEYED_REVISIONS = frozenset({"0001", "0004_qa", "0005_console", "0006_clinic", "0003_dicom"})


@dataclasses.dataclass(frozen=True)
class AuditReport:
    """Outcome of :func:`verify`.

    Attributes
    ----------
    ok : bool
        The file is sound, the chain intact and authenticated, every record row covered by
        exactly one entry, every anchored head present, every trigger in place.
    entries : int
        Number of audit entries read.
    first_bad_index : int or None
        Index of the first entry that fails (``None`` when ok, or when the fault is not one
        entry's: an uncovered row, the anchor, a trigger, the file).
    reason : str or None
        What is wrong, naming the entry, table and row.
    head_hash : str or None
        Hash of the last entry read (``None`` for an empty log).
    head_index : int or None
        Index of the last entry read.
    anchored_index : int or None
        The newest index the anchor file vouches for.
    notes : tuple of str
        Checks not made on this database, each with the reason (PostgreSQL: no file check).
    """

    ok: bool
    entries: int
    first_bad_index: int | None
    reason: str | None
    head_hash: str | None = None
    head_index: int | None = None
    anchored_index: int | None = None
    notes: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class Trust:
    """What verification trusts beyond the file: the key and the anchored heads.

    Attributes
    ----------
    key : bytes or None
        The records key (``None``: missing, which fails verification).
    key_source : str
        Where the key was looked for, for messages.
    anchors : sequence of Anchor or None
        The authenticated lines of the anchor file (``None``: no anchor file).
    anchor_source : str
        Where the anchor file was looked for.
    anchor_problem : str or None
        What is wrong with the anchor file, if anything.
    """

    key: bytes | None
    key_source: str = "the records key"
    anchors: Sequence[Anchor] | None = None
    anchor_source: str = "the anchor file"
    anchor_problem: str | None = None


def _check_records(
    connection: Connection,
    index: int,
    payload: Any,
    covered: dict[str, list[tuple[int, int]]],
) -> str | None:
    """Check the rows an entry names; return what is wrong or ``None``."""
    from spg.store.db import RECORD_TABLES, Base

    records = payload.get("records", []) if isinstance(payload, dict) else None
    if not isinstance(records, list):
        return f"entry {index}: payload is not an object with a list of records"
    for rec in records:
        try:
            name = rec["table"]
            first, last, expected = int(rec["first_id"]), int(rec["last_id"]), rec["sha256"]
        except (KeyError, TypeError, ValueError):
            return f"entry {index}: malformed record reference {rec!r}"
        if name not in RECORD_TABLES:
            return f"entry {index}: names unknown table {name!r}"
        if last < first:
            return f"entry {index}: {name} rows {first}-{last}: empty range"
        try:
            count, digest = row_digest(connection, Base.metadata.tables[name], first, last)
        except (ValueError, TypeError) as exc:  # a JSON or time column no longer parses
            return f"entry {index}: {name} rows {first}-{last} cannot be read ({exc})"
        if count != last - first + 1:
            return (
                f"entry {index}: {name} rows {first}-{last}: "
                f"{last - first + 1 - count} row(s) missing (deleted)"
            )
        if digest != expected:
            return f"entry {index}: {name} rows {first}-{last} differ from what was recorded"
        covered.setdefault(name, []).append((first, last))
    return None


def _uncovered(connection: Connection, covered: dict[str, list[tuple[int, int]]]) -> str | None:
    """Find a record row claimed by two entries or by none; return what is wrong or ``None``."""
    from spg.store.db import RECORD_TABLES, Base

    for name in RECORD_TABLES:
        table = Base.metadata.tables[name]
        ranges = sorted(covered.get(name, []))
        for (_a0, a1), (b0, _b1) in itertools.pairwise(ranges):
            if b0 <= a1:
                return f"{name} row {b0} is claimed by two audit entries"
        total = connection.execute(select(func.count()).select_from(table)).scalar_one()
        claimed = sum(b - a + 1 for a, b in ranges)
        if total != claimed:
            ids = connection.execute(select(table.c.id).order_by(table.c.id)).scalars()
            spans = iter(ranges)
            span = next(spans, None)
            for row_id in ids:
                while span is not None and row_id > span[1]:
                    span = next(spans, None)
                if span is None or row_id < span[0]:
                    return f"{name} row {row_id} is not covered by any audit entry"
    return None


def _structure(connection: Connection) -> str | None:
    """SQLite's own integrity check of the file; what is wrong or ``None``.

    PostgreSQL has no file-level check to run over a connection: its pages carry checksums
    (when the cluster has them) that the server checks on every read, and a read that fails
    is reported as "the database cannot be read".  The report says so (:func:`_skipped`).
    """
    if connection.dialect.name != "sqlite":
        return None
    problems = [row[0] for row in connection.exec_driver_sql("PRAGMA integrity_check(5)")]
    if problems != ["ok"]:
        return "the database file is corrupt (SQLite integrity_check: " + "; ".join(problems) + ")"
    return None


#: What is not checked on a server database, stated in the report.
POSTGRESQL_SKIPPED = (
    "file structure not checked on PostgreSQL (no integrity_check; the server checks its "
    "pages itself)"
)


def _trigger_sources(connection: Connection) -> dict[str, str]:
    """Name → definition of every trigger in the database (SQLite or PostgreSQL).

    On PostgreSQL the definition is that of the trigger's function; a disabled trigger
    (``ALTER TABLE … DISABLE TRIGGER``) is given as ``DISABLED``, so it fails as not aborting.
    """
    if connection.dialect.name == "postgresql":
        rows = connection.exec_driver_sql(
            "SELECT t.tgname, CASE WHEN t.tgenabled = 'D' THEN 'DISABLED' "
            "ELSE pg_get_functiondef(t.tgfoid) END FROM pg_trigger t "
            "JOIN pg_class c ON c.oid = t.tgrelid "
            "WHERE NOT t.tgisinternal AND c.relnamespace = to_regnamespace(current_schema())"
        )
    else:
        rows = connection.exec_driver_sql(
            "SELECT name, sql FROM sqlite_master WHERE type = 'trigger'"
        )
    return {str(name): str(sql or "") for name, sql in rows}


def _triggers(connection: Connection) -> str | None:
    """Every append-only trigger present and aborting; what is wrong or ``None``.

    The triggers are those :func:`spg.store.append_only.refuse_changes` creates: on SQLite
    ``<table>_no_update`` and ``<table>_no_delete`` (``RAISE(ABORT``), on PostgreSQL
    ``<table>_no_change`` and ``<table>_no_truncate`` (``RAISE EXCEPTION``).
    """
    from spg.store.db import RECORD_TABLES

    postgresql = connection.dialect.name == "postgresql"
    names = ("change", "truncate") if postgresql else ("update", "delete")
    marker = "RAISEEXCEPTION" if postgresql else "RAISE(ABORT"
    found = _trigger_sources(connection)
    for table in ("audit_entries", *RECORD_TABLES):
        for statement in names:
            name = f"{table}_no_{statement}"
            sql = found.get(name)
            if sql is None:
                return f"trigger {name} is missing: {table} can be changed (triggers dropped)"
            if marker not in sql.upper().replace(" ", ""):
                return f"trigger {name} no longer aborts {statement.upper()} on {table}"
    return None


def _anchors(trust: Trust, hashes: dict[int, str], entries: int) -> tuple[str | None, int | None]:
    """Every anchored head present in the chain; (what is wrong or ``None``, newest index)."""
    if trust.anchor_problem is not None:
        return trust.anchor_problem, None
    if trust.anchors is None:
        return (
            f"no anchor file ({trust.anchor_source}): the newest entries could have been removed "
            "with their rows; compare the head with a printed report",
            None,
        )
    newest: int | None = None
    for anchor in trust.anchors:
        newest = anchor.index if newest is None else max(newest, anchor.index)
        stored = hashes.get(anchor.index)
        if stored is None:
            return (
                f"entry {anchor.index}, anchored at {anchor.at} ({trust.anchor_source}, line "
                f"{anchor.line}), is not in the database, which ends at entry {entries}: "
                "the log was truncated, wiped or replaced by an older copy",
                newest,
            )
        if stored != anchor.hash:
            return (
                f"entry {anchor.index} differs from the one anchored at {anchor.at} "
                f"({trust.anchor_source}, line {anchor.line}): the chain was rewritten",
                newest,
            )
    return None, newest


def _bad(
    entries: int, index: int | None, reason: str, head: str | None, head_index: int | None
) -> AuditReport:
    return AuditReport(False, entries, index, reason, head, head_index)


def _chain(
    connection: Connection, trust: Trust, hashes: dict[int, str]
) -> tuple[AuditReport | None, int, str | None, dict[str, list[tuple[int, int]]]]:
    """Walk the entries; the failure report (or ``None``), entries read, head, covered rows."""
    from spg.store.db import AuditEntry

    table = AuditEntry.__table__
    # The payload as stored text: PostgreSQL's driver would otherwise parse json itself.
    payload_text = (
        cast(table.c.payload, Text)
        if connection.dialect.name == "postgresql"
        else type_coerce(table.c.payload, Text)
    )
    rows = connection.execute(
        select(
            table.c.index,
            table.c.timestamp,
            table.c.kind,
            payload_text,
            table.c.previous,
            table.c.hash,
            table.c.mac,
        ).order_by(table.c.index)
    )
    covered: dict[str, list[tuple[int, int]]] = {}
    previous = GENESIS
    expected = 1
    entries = 0
    head: str | None = None
    keyed_from: int | None = None
    for index, timestamp, kind, payload_text, prev, stored, tag in rows:
        entries += 1
        last = expected - 1 if expected > 1 else None
        if index != expected:
            what = "missing (deleted)" if index > expected else "out of order"
            return _bad(entries, expected, f"entry {expected} is {what}", head, last), 0, None, {}
        try:
            payload = json.loads(payload_text)
        except (TypeError, ValueError):
            reason = f"entry {index}: payload is not JSON"
            return _bad(entries, index, reason, head, last), 0, None, {}
        if prev != previous:
            reason = (
                f"entry {index}: previous hash does not match entry {index - 1} "
                "(entries reordered, replaced or deleted)"
            )
            return _bad(entries, index, reason, head, last), 0, None, {}
        if entry_hash(index, timestamp, kind, payload, prev) != stored:
            reason = f"entry {index}: content does not match its hash"
            return _bad(entries, index, reason, head, last), 0, None, {}
        problem = _authenticate(trust, index, timestamp, kind, payload, prev, tag, keyed_from)
        if problem is not None:
            return _bad(entries, index, problem, head, last), 0, None, {}
        if tag is not None and keyed_from is None:
            keyed_from = index
        problem = _check_records(connection, index, payload, covered)
        if problem is not None:
            return _bad(entries, index, problem, head, last), 0, None, {}
        previous = head = stored
        hashes[index] = stored
        expected += 1
    if entries == 0:
        reason = "the audit log is empty (a record store always holds its creation entry): wiped"
        return _bad(0, None, reason, None, None), 0, None, {}
    if keyed_from is None and trust.key is not None:
        reason = "no entry is authenticated by the records key (the chain was rebuilt)"
        return _bad(entries, 1, reason, head, entries), entries, head, covered
    return None, entries, head, covered


def _authenticate(
    trust: Trust,
    index: int,
    timestamp: str,
    kind: str,
    payload: Any,
    previous: str,
    tag: str | None,
    keyed_from: int | None,
) -> str | None:
    """The entry's HMAC; what is wrong or ``None``.

    Entries written before revision ``0002_reliability`` carry no MAC; the keyed part of the
    chain starts with the entry that records the migration to it, and every later entry is keyed.
    """
    if tag is None:
        if keyed_from is not None:
            return f"entry {index}: carries no MAC after keyed entry {keyed_from} (forged)"
        return None
    if (
        keyed_from is None
        and index > 1
        and not (
            kind == "store.migrated"
            and isinstance(payload, dict)
            and payload.get("from") in UNKEYED_REVISIONS
        )
    ):
        return f"entry {index}: the keyed chain starts here, not at a migration (forged)"
    if trust.key is None:
        return None  # reported after the chain is read: the key is missing
    expected = entry_mac(trust.key, index, timestamp, kind, payload, previous)
    if not hmac.compare_digest(expected, str(tag)):
        recorded = payload.get("key_id") if isinstance(payload, dict) else None
        if recorded and recorded != key_id(trust.key) and keyed_from is None:
            return (
                f"entry {index}: keyed with key {recorded}, but {trust.key_source} is key "
                f"{key_id(trust.key)} (the wrong key, or the chain was rebuilt)"
            )
        return (
            f"entry {index}: not authenticated by {trust.key_source} "
            "(forged, re-hashed, or written with another key)"
        )
    return None


def verify_connection(connection: Connection, trust: Trust) -> AuditReport:
    """Verify the file, the keyed chain, the rows it covers, the anchor and the triggers.

    Parameters
    ----------
    connection : sqlalchemy.Connection
        A connection in one read transaction (a consistent snapshot).
    trust : Trust
        The records key and the anchored heads.

    Returns
    -------
    AuditReport
        Never raises for a damaged file: what cannot be read is reported as not ok.
    """
    try:
        problem = _structure(connection)
        if problem is not None:
            return AuditReport(False, 0, None, problem)
        hashes: dict[int, str] = {}
        failed, entries, head, covered = _chain(connection, trust, hashes)
        if failed is not None:
            return failed
        problem = _uncovered(connection, covered)
        if problem is not None:
            return AuditReport(False, entries, None, problem, head, entries)
        if trust.key is None:
            reason = (
                f"{trust.key_source} is missing: the chain cannot be authenticated "
                "(anyone who can write the file can re-hash it)"
            )
            return AuditReport(False, entries, None, reason, head, entries)
        problem, anchored = _anchors(trust, hashes, entries)
        if problem is not None:
            return AuditReport(False, entries, None, problem, head, entries, anchored)
        problem = _triggers(connection)
        if problem is not None:
            return AuditReport(False, entries, None, problem, head, entries, anchored)
        notes = (POSTGRESQL_SKIPPED,) if connection.dialect.name == "postgresql" else ()
        return AuditReport(True, entries, None, None, head, entries, anchored, notes)
    except (sqlalchemy.exc.DBAPIError, ValueError, TypeError) as exc:
        what = exc.orig if isinstance(exc, sqlalchemy.exc.DBAPIError) else exc
        return AuditReport(False, 0, None, f"the database cannot be read: {what}")
