"""The append-only, hash-chained audit log of the record store, and its verification.

Entry ``i`` stores ``hash_i = sha256(canonical_json({"index": i, "timestamp": t_i, "kind": k_i,
"payload": p_i, "previous": hash_{i-1}}))`` with ``hash_0`` of the first entry's predecessor
being 64 zeros (:data:`GENESIS`).  Canonical JSON is UTF-8 with sorted keys, no whitespace and
no NaN, so the same entry always hashes the same.  Changing, deleting, inserting or reordering an
entry breaks the chain at that entry.  Each entry also stores ``mac_i``, the HMAC-SHA256 of the
same canonical JSON under the records key (:mod:`spg.store.keys`): without the key nobody can
re-hash the chain or append an entry that verifies.

An entry that records rows names them in its payload: ``"records": [{"table", "first_id",
"last_id", "sha256"}]``, the digest being over the canonical JSON of those rows as stored.  So
:func:`verify` also finds a record row changed or deleted behind the store's back, and a row that
no entry covers (inserted behind its back).  Every write of the store appends its entry in the
same transaction as its rows.  Removing the newest entries *together with* their rows is found
through the anchor file (:mod:`spg.store.anchor`), which holds the head outside the database.
Verification lives in :mod:`spg.store.verification`.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import hashlib
import json
from collections.abc import Iterable, Mapping
from typing import Any

from sqlalchemy import Connection, Table, insert, select
from sqlalchemy.orm import Session

from spg.store.keys import mac

__all__ = [
    "GENESIS",
    "RowRange",
    "append_entry",
    "canonical_json",
    "entry_hash",
    "entry_mac",
    "row_digest",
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


def _entry_message(index: int, timestamp: str, kind: str, payload: Any, previous: str) -> str:
    message = {
        "index": index,
        "timestamp": timestamp,
        "kind": kind,
        "payload": payload,
        "previous": previous,
    }
    return canonical_json(message)


def entry_hash(index: int, timestamp: str, kind: str, payload: Any, previous: str) -> str:
    """SHA-256 (hex) of the canonical JSON of one audit entry and its predecessor's hash."""
    message = _entry_message(index, timestamp, kind, payload, previous)
    return hashlib.sha256(message.encode("utf-8")).hexdigest()


def entry_mac(
    key: bytes, index: int, timestamp: str, kind: str, payload: Any, previous: str
) -> str:
    """HMAC-SHA256 (hex) under ``key`` of the same canonical JSON :func:`entry_hash` hashes."""
    return mac(key, _entry_message(index, timestamp, kind, payload, previous))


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
    *,
    key: bytes,
) -> tuple[int, str, str]:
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
    key : bytes
        The records key that authenticates the entry (its ``mac``).

    Returns
    -------
    index : int
    hash : str
    timestamp : str
        The entry's time as stored (ISO-8601 UTC).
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
            "mac": entry_mac(key, index, stamp, kind, full, previous),
        },
    )
    return index, digest, stamp
