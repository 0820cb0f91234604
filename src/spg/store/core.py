"""The core of the record store: opening the database, transactions and the audit hook.

:class:`StoreCore` opens (creating or upgrading) the SQLite file, refuses one it must not touch,
and gives the write methods of :class:`~spg.store.recordstore.RecordStore` their one-transaction
pattern: validate the plain arguments, write the rows, append the audit entry naming them, commit
before returning.
"""

from __future__ import annotations

import datetime as dt
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Self, TypeVar

import sqlalchemy.exc
from sqlalchemy import Connection, Engine, inspect, select
from sqlalchemy.orm import InstrumentedAttribute, Session, sessionmaker

from spg.errors import InputError, SPGError
from spg.store import db, queries
from spg.store.audit import RowRange, append_entry
from spg.store.convert import aware, json_value
from spg.store.engine import READ_ONLY, database_url, describe, make_engine
from spg.store.migrate import current_revision, head_revision, known_revisions, upgrade

__all__ = ["StoreCore", "StoreError"]

Run = TypeVar("Run", db.MonitoringRun, db.PositioningRun)

SQLITE_MAGIC = b"SQLite format 3\x00"

_KIND = {"sqlite": "an SQLite", "postgresql": "a PostgreSQL"}


class StoreError(SPGError):
    """The records database failed (locked too long, disk full, I/O error)."""


def _utc_now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def _check_file(path: Path, source: str, create: bool) -> None:
    """Refuse a missing file (unless ``create``) or one that is not SQLite, before touching it."""
    if not path.exists():
        if not create:
            raise InputError("no records database here", source=source)
        if not path.parent.is_dir():
            raise InputError(f"directory {path.parent} does not exist", source=source)
        return
    if path.is_dir():
        raise InputError("is a directory, not a records database", source=source)
    with path.open("rb") as handle:
        header = handle.read(len(SQLITE_MAGIC))
    if header and header != SQLITE_MAGIC:
        raise InputError("is not an SQLite database (refusing to touch it)", source=source)


def _prepare(engine: Engine, source: str, migrate: bool, now: dt.datetime) -> None:
    """Check the schema revision and, if allowed, upgrade to head in one transaction."""
    with engine.begin() as connection:
        tables = set(inspect(connection).get_table_names())
        current = current_revision(connection) if "alembic_version" in tables else None
        if current is None and tables:
            raise InputError(
                f"is {_KIND[engine.dialect.name]} database but not an SPG record store "
                f"(tables {', '.join(sorted(tables))}; no schema revision)",
                source=source,
            )
        if current is not None and current not in known_revisions():
            raise InputError(
                f"has schema revision {current!r}, unknown to this version of SPG "
                "(written by a newer one?); not opened, nothing changed",
                source=source,
            )
        head = head_revision()
        if current == head:
            return
        if not migrate:
            raise InputError(
                f"has schema revision {current!r}; this SPG needs {head!r} "
                "(open it with migration to upgrade it)",
                source=source,
            )
        upgrade(connection)
        with Session(bind=connection) as session:
            append_entry(session, "store.migrated", {"from": current, "to": head}, now)


class StoreCore:
    """Opening, closing and the transaction helpers shared by the record store's methods."""

    def __init__(self, engine: Engine, source: str, clock: Callable[[], dt.datetime]) -> None:
        self._engine = engine
        self._source = source
        self._clock = clock
        self._sessions = sessionmaker(engine, expire_on_commit=False)
        self._reads = sessionmaker(engine.execution_options(**READ_ONLY), expire_on_commit=False)
        self._closed = False

    # ----------------------------------------------------------------------------------- opening

    @classmethod
    def open(
        cls,
        target: str | os.PathLike[str],
        *,
        create: bool = True,
        migrate: bool = True,
        clock: Callable[[], dt.datetime] | None = None,
    ) -> Self:
        """Open (creating or upgrading to the current schema) the records database ``target``.

        Parameters
        ----------
        target : str or path-like
            A file path, an ``sqlite:///PATH`` URL or a ``postgresql://USER@HOST:PORT/DB`` URL
            (the PostgreSQL database must exist; its tables are created on first use).
        create : bool
            Create the SQLite file if it does not exist (else: InputError).
        migrate : bool
            Upgrade an older schema to this version's (else: InputError).
        clock : callable returning an aware datetime, optional
            Source of record and audit times (injected for deterministic tests).

        Returns
        -------
        RecordStore

        Raises
        ------
        InputError
            Naming the file: not an SQLite database, not an SPG record store, a schema revision
            unknown to this SPG (a newer one), a missing file with ``create=False``.  Nothing in
            the file is changed.
        """
        url = database_url(target)
        source = describe(url)
        database = url.database
        if (
            url.get_backend_name() == "sqlite"
            and database
            and database != ":memory:"
            and not database.startswith("file:")
        ):
            _check_file(Path(database), source, create)
        clock = clock or _utc_now
        engine = make_engine(url)
        try:
            _prepare(engine, source, migrate, aware(clock(), "clock"))
        except sqlalchemy.exc.DBAPIError as exc:
            engine.dispose()
            raise InputError(f"cannot open records database: {exc.orig}", source=source) from exc
        except BaseException:
            engine.dispose()
            raise
        return cls(engine, source, clock)

    @property
    def source(self) -> str:
        """The database file (or URL) this store writes to."""
        return self._source

    @property
    def engine(self) -> Engine:
        """The SQLAlchemy engine (for tests and tools; records are written through the methods)."""
        return self._engine

    def close(self) -> None:
        """Close every connection; the store cannot be used afterwards."""
        if not self._closed:
            self._closed = True
            self._engine.dispose()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"RecordStore({self._source!r})"

    # ----------------------------------------------------------------------------- transactions

    def _check_open(self) -> None:
        if self._closed:
            raise StoreError(f"{self._source}: the record store is closed")

    def _now(self, at: dt.datetime | None = None, field: str = "at") -> dt.datetime:
        return aware(self._clock() if at is None else at, field)

    @contextmanager
    def _write(self, what: str) -> Iterator[Session]:
        """One write transaction (``BEGIN IMMEDIATE``), committed on leaving the block."""
        self._check_open()
        try:
            with self._sessions.begin() as session:
                yield session
        except SPGError:
            raise
        except sqlalchemy.exc.IntegrityError as exc:
            raise InputError(f"cannot record {what}: {exc.orig}", source=self._source) from exc
        except sqlalchemy.exc.DBAPIError as exc:
            raise StoreError(f"{self._source}: cannot record {what}: {exc.orig}") from exc

    @contextmanager
    def _read(self) -> Iterator[Session]:
        self._check_open()
        try:
            with self._reads.begin() as session:
                yield session
        except sqlalchemy.exc.DBAPIError as exc:
            raise StoreError(f"{self._source}: cannot read records: {exc.orig}") from exc

    @contextmanager
    def read_connection(self) -> Iterator[Connection]:
        """A connection in one read-only (deferred) transaction: a consistent snapshot."""
        self._check_open()
        with self._engine.connect().execution_options(**READ_ONLY) as connection:
            with connection.begin():
                yield connection

    @staticmethod
    def _span(table: str, ids: Sequence[int]) -> RowRange:
        """The ids written to ``table`` in one transaction, which are contiguous."""
        first = ids[0]
        if list(ids) != list(range(first, first + len(ids))):
            raise StoreError(f"{table}: ids written in one transaction are not contiguous")
        return RowRange(table, first, first + len(ids) - 1)

    def _add(self, session: Session, *rows: db.Base) -> RowRange:
        session.add_all(rows)
        session.flush()
        ids = [int(getattr(row, "id")) for row in rows]  # noqa: B009  (every record table has one)
        return self._span(rows[0].__tablename__, ids)

    def _unfinished(
        self,
        session: Session,
        model: type[Run],
        row_id: int,
        field: str,
        ended_by: InstrumentedAttribute[int],
    ) -> Run:
        """The run ``row_id`` of ``model``; InputError when a row refers to it by ``ended_by``
        (the foreign key of its end: a summary, a result).
        """
        run = queries.require(session, model, row_id, field)
        if session.scalar(select(ended_by).where(ended_by == run.id)) is not None:
            what = model.__tablename__.removesuffix("s").replace("_", " ")
            raise InputError(f"{what} {run.id} is already finished", field=field)
        return run

    def _insert(
        self,
        session: Session,
        row: db.Base,
        kind: str,
        payload: Mapping[str, Any],
        written: Sequence[RowRange] = (),
    ) -> int:
        """Add ``row`` and the audit entry ``kind`` naming it (after ``written``); its id.

        The entry's payload is ``{"id": <the new id>, **payload}``.
        """
        rows = [*written, self._add(session, row)]
        row_id = int(getattr(row, "id"))  # noqa: B009  (every record table has one)
        self._audit(session, kind, {"id": row_id, **payload}, rows)
        return row_id

    def _audit(
        self, session: Session, kind: str, payload: Mapping[str, Any], rows: Sequence[RowRange]
    ) -> None:
        append_entry(session, kind, json_value(payload, "payload"), self._now(), rows)

    def _named(
        self,
        session: Session,
        model: type[db.StationRow] | type[db.CameraRow],
        name: str,
        now: dt.datetime,
        rows: list[RowRange],
    ) -> int:
        """Id of the station/camera called ``name``, created (and audited) on first use."""
        found = session.scalar(select(model.id).where(model.name == name))
        if found is not None:
            return found
        row = model(name=name, created_at=now)
        rows.append(self._add(session, row))
        return row.id

    def _calibration_ids(self, session: Session, ids: Sequence[int]) -> list[int]:
        if isinstance(ids, str) or not hasattr(ids, "__iter__") or len(ids) == 0:
            raise InputError("expected one or more calibration ids", field="calibration_ids")
        out = [queries.require(session, db.Calibration, i, "calibration_ids").id for i in ids]
        if len(set(out)) != len(out):
            raise InputError("a calibration id appears twice", field="calibration_ids")
        return out
