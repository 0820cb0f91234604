"""The append-only, hash-chained audit log of the record store, and its verification.

Entry ``i`` stores ``hash_i = sha256(canonical_json({"index": i, "timestamp": t_i, "kind": k_i,
"payload": p_i, "previous": hash_{i-1}}))`` with ``hash_0`` of the first entry's predecessor
being 64 zeros (:data:`GENESIS`).  Canonical JSON is UTF-8 with sorted keys, no whitespace and
no NaN, so the same entry always hashes the same.  Changing, deleting, inserting or reordering an
entry breaks the chain at that entry.

An entry that records rows names them in its payload: ``"records": [{"table", "first_id",
"last_id", "sha256"}]``, the digest being over the canonical JSON of those rows as stored.  So
:func:`verify` also finds a record row changed or deleted behind the store's back, and a row that
no entry covers (inserted behind its back).  Every write of the store appends its entry in the
same transaction as its rows.  Only removing the newest entries *together with* their rows leaves
a chain that verifies; keep the reported ``head_hash`` elsewhere (e.g. on the printed treatment
report) to detect that.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import hashlib
import itertools
import json
from collections.abc import Iterable, Mapping
from contextlib import AbstractContextManager
from typing import Any, Protocol

from sqlalchemy import Connection, Table, Text, cast, func, insert, select, type_coerce
from sqlalchemy.orm import Session

__all__ = [
    "GENESIS",
    "AuditReport",
    "RowRange",
    "append_entry",
    "canonical_json",
    "entry_hash",
    "row_digest",
    "verify",
    "verify_connection",
]

#: The ``previous`` hash of the first entry.
GENESIS = "0" * 64


def canonical_json(obj: Any) -> str:
    """Serialise JSON-ready ``obj`` canonically: sorted keys, no spaces, UTF-8, no NaN.

    Raises
    ------
    ValueError
        If ``obj`` holds a non-finite float (JSON has none; the store converts them before).
    """
    return json.dumps(
        obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    )


def entry_hash(index: int, timestamp: str, kind: str, payload: Any, previous: str) -> str:
    """SHA-256 (hex) of the canonical JSON of one audit entry and its predecessor's hash."""
    message = {
        "index": index,
        "timestamp": timestamp,
        "kind": kind,
        "payload": payload,
        "previous": previous,
    }
    return hashlib.sha256(canonical_json(message).encode("utf-8")).hexdigest()


def _plain(value: Any) -> Any:
    """A stored column value as a JSON-ready value (times as ISO text, enums by value)."""
    if isinstance(value, dt.datetime):
        return value.astimezone(dt.UTC).isoformat(timespec="microseconds")
    if isinstance(value, enum.Enum):
        return value.value
    return value


def row_digest(
    connection: Connection, table: Table, first_id: int, last_id: int
) -> tuple[int, str]:
    """Count and SHA-256 of the rows ``first_id <= id <= last_id`` of ``table``, as stored.

    Returns
    -------
    count : int
        Rows found in the range.
    digest : str
        Hex SHA-256 of the canonical JSON list of the rows (column name → value), by id.
    """
    rows = connection.execute(
        select(table).where(table.c.id >= first_id, table.c.id <= last_id).order_by(table.c.id)
    ).mappings()
    plain = [{name: _plain(value) for name, value in row.items()} for row in rows]
    digest = hashlib.sha256(canonical_json(plain).encode("utf-8")).hexdigest()
    return len(plain), digest


@dataclasses.dataclass(frozen=True)
class RowRange:
    """Rows ``first_id … last_id`` (inclusive, contiguous) written to one table."""

    table: str
    first_id: int
    last_id: int


def append_entry(
    session: Session,
    kind: str,
    payload: Mapping[str, Any],
    timestamp: dt.datetime,
    rows: Iterable[RowRange] = (),
) -> tuple[int, str]:
    """Append one entry in the session's (write) transaction and return its index and hash.

    Parameters
    ----------
    session : sqlalchemy.orm.Session
        A session inside a write transaction (``BEGIN IMMEDIATE``: the chain's head cannot move).
    kind : str
        What was recorded, e.g. ``"calibration"``.
    payload : mapping
        JSON-ready summary of the record; ``"records"`` is added from ``rows``.
    timestamp : datetime
        Timezone-aware time of recording.
    rows : iterable of RowRange
        The rows written in this transaction; their digests go into the payload.

    Returns
    -------
    index : int
    hash : str
    """
    from spg.store.db import AuditEntry, Base

    session.flush()
    connection = session.connection()
    full = dict(payload)
    records = []
    for rr in rows:
        _count, digest = row_digest(
            connection, Base.metadata.tables[rr.table], rr.first_id, rr.last_id
        )
        records.append(
            {"table": rr.table, "first_id": rr.first_id, "last_id": rr.last_id, "sha256": digest}
        )
    if records:
        full["records"] = records
    head = connection.execute(
        select(AuditEntry.index, AuditEntry.hash).order_by(AuditEntry.index.desc()).limit(1)
    ).first()
    index, previous = (1, GENESIS) if head is None else (head[0] + 1, head[1])
    stamp = timestamp.astimezone(dt.UTC).isoformat(timespec="microseconds")
    digest = entry_hash(index, stamp, kind, full, previous)
    connection.execute(
        insert(AuditEntry),
        {
            "index": index,
            "timestamp": stamp,
            "kind": kind,
            "payload": full,
            "previous": previous,
            "hash": digest,
        },
    )
    return index, digest


@dataclasses.dataclass(frozen=True)
class AuditReport:
    """Outcome of :func:`verify`.

    Attributes
    ----------
    ok : bool
        The chain is intact and every record row is covered by exactly one intact entry.
    entries : int
        Number of audit entries read.
    first_bad_index : int or None
        Index of the first entry that fails (``None`` when ok, or when the fault is a row that no
        entry covers).
    reason : str or None
        What is wrong, naming the entry, table and row.
    head_hash : str or None
        Hash of the last entry read (``None`` for an empty log): note it elsewhere to detect a
        later truncation of the log together with its rows.
    """

    ok: bool
    entries: int
    first_bad_index: int | None
    reason: str | None
    head_hash: str | None = None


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
        count, digest = row_digest(connection, Base.metadata.tables[name], first, last)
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


def verify_connection(connection: Connection) -> AuditReport:
    """Verify the audit chain and the record rows it covers, over one connection.

    See :func:`verify`.
    """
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
        ).order_by(table.c.index)
    )
    covered: dict[str, list[tuple[int, int]]] = {}
    previous = GENESIS
    expected = 1
    entries = 0
    head: str | None = None
    for index, timestamp, kind, payload_text, prev, stored in rows:
        entries += 1
        if index != expected:
            what = "missing (deleted)" if index > expected else "out of order"
            return AuditReport(False, entries, expected, f"entry {expected} is {what}", head)
        try:
            payload = json.loads(payload_text)
        except (TypeError, ValueError):
            return AuditReport(False, entries, index, f"entry {index}: payload is not JSON", head)
        if prev != previous:
            return AuditReport(
                False,
                entries,
                index,
                f"entry {index}: previous hash does not match entry {index - 1} "
                "(entries reordered, replaced or deleted)",
                head,
            )
        if entry_hash(index, timestamp, kind, payload, prev) != stored:
            return AuditReport(
                False, entries, index, f"entry {index}: content does not match its hash", head
            )
        problem = _check_records(connection, index, payload, covered)
        if problem is not None:
            return AuditReport(False, entries, index, problem, head)
        previous = head = stored
        expected += 1
    problem = _uncovered(connection, covered)
    if problem is not None:
        return AuditReport(False, entries, None, problem, head)
    return AuditReport(True, entries, None, None, head)


class ReadableStore(Protocol):
    """What :func:`verify` needs of a store (a :class:`~spg.store.recordstore.RecordStore`)."""

    def read_connection(self) -> AbstractContextManager[Connection]:
        """A read-only connection in one deferred transaction."""
        ...


def verify(store: ReadableStore) -> AuditReport:
    """Verify the audit log of ``store`` and the record rows its entries cover.

    Detects an entry that was modified, deleted, inserted or reordered, a record row that was
    modified or deleted, and a record row that no entry covers.  Reads in one (deferred)
    transaction, so it sees one consistent state while the store keeps writing.

    Parameters
    ----------
    store : RecordStore (any object with ``read_connection``)

    Returns
    -------
    AuditReport
    """
    with store.read_connection() as connection:
        return verify_connection(connection)
