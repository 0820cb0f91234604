"""The engines of the record store: SQLite for one room, PostgreSQL for many rooms.

**SQLite.**  Every connection is put in SQLite's write-ahead-log mode with ``synchronous=FULL``
(a committed transaction survives a crash of the process and of the machine) and foreign keys on.
SQLAlchemy, not the ``sqlite3`` driver, emits ``BEGIN``: write transactions start with
``BEGIN IMMEDIATE`` so the write lock is taken before the audit chain's head is read (two writers
can never append the same audit index); read-only connections (execution option
``spg_read_only``) use a deferred ``BEGIN`` and never block a writer.

**PostgreSQL** (``postgresql://…``, driver psycopg 3).  Several rooms, each its own process,
write to one database.  The audit chain is *global*: one chain per database, covering every room
(``docs/RECORDS.md``).  A write transaction therefore starts by taking one transaction-scoped
advisory lock (:data:`WRITE_LOCK`), the equivalent of ``BEGIN IMMEDIATE``: the chain's head and
the ids a transaction writes cannot move under it, writers queue in arrival order, and as every
writer takes the same single lock first, two writers can never deadlock.  Read-only transactions
run ``REPEATABLE READ, READ ONLY``: one consistent snapshot (``spg audit verify`` while rooms keep
writing), never blocking a writer.  Commits are durable (``synchronous_commit=on``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, Connection, make_url

from spg.errors import InputError
from spg.store.audit import canonical_json

__all__ = [
    "BUSY_TIMEOUT_S",
    "READ_ONLY",
    "WRITE_LOCK",
    "database_url",
    "describe",
    "is_url",
    "make_engine",
]

#: How long a writer waits for another writer's lock before failing, seconds.
BUSY_TIMEOUT_S = 10.0

#: Execution options of a connection that only reads.
READ_ONLY = {"spg_read_only": True}

#: Key of the PostgreSQL advisory lock every write transaction takes first ("SPG1" in ASCII).
WRITE_LOCK = 0x53504731

#: The backends the store runs on, by SQLAlchemy backend name.
BACKENDS = ("sqlite", "postgresql")


def is_url(target: str | os.PathLike[str]) -> bool:
    """Whether ``target`` is a database URL (``scheme://…``) rather than a file path."""
    return isinstance(target, str) and "://" in target


def database_url(target: str | os.PathLike[str]) -> URL:
    """Turn a path, an ``sqlite:///`` or a ``postgresql://`` URL into a SQLAlchemy URL.

    Parameters
    ----------
    target : str or path-like
        A file path (SQLite), or a URL whose dialect is ``sqlite`` or ``postgresql``.  A
        PostgreSQL URL without a driver (``postgresql://user@host:port/db``) uses psycopg 3.

    Returns
    -------
    sqlalchemy.engine.URL

    Raises
    ------
    InputError
        For a URL that does not parse, or of another database.
    """
    if is_url(target):
        assert isinstance(target, str)
        try:
            url = make_url(target)
        except Exception as exc:  # sqlalchemy.exc.ArgumentError and friends
            raise InputError(f"not a database URL: {exc}", source=target) from exc
        backend = url.get_backend_name()
        if backend not in BACKENDS:
            raise InputError(
                "the record store needs SQLite (sqlite:///PATH) or PostgreSQL "
                f"(postgresql://USER@HOST:PORT/DATABASE); {backend!r} is not supported",
                source=target,
            )
        if backend == "postgresql":
            if url.get_driver_name() not in ("psycopg", "psycopg2") or "+" not in url.drivername:
                url = url.set(drivername="postgresql+psycopg")
            if not url.database:
                raise InputError("a PostgreSQL URL must name the database", source=target)
        return url
    return URL.create("sqlite", database=str(Path(target)))


def describe(url: URL) -> str:
    """How the store names its database in messages: the file, or the URL without password."""
    if url.get_backend_name() == "sqlite":
        return url.database or ":memory:"
    return url.set(drivername=url.get_backend_name()).render_as_string(hide_password=True)


def make_engine(url: URL) -> Engine:
    """Create the engine with the settings and transaction control described above.

    Parameters
    ----------
    url : sqlalchemy.engine.URL
        An SQLite or PostgreSQL URL (see :func:`database_url`).

    Returns
    -------
    sqlalchemy.Engine
    """
    if url.get_backend_name() == "postgresql":
        return _postgresql_engine(url)
    return _sqlite_engine(url)


def _sqlite_engine(url: URL) -> Engine:
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": BUSY_TIMEOUT_S},
        json_serializer=canonical_json,
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # SQLAlchemy emits BEGIN itself (below); the driver must not.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA synchronous=FULL")
            cursor.execute("PRAGMA foreign_keys=ON")
        finally:
            cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        if connection.get_execution_options().get("spg_read_only"):
            connection.exec_driver_sql("BEGIN DEFERRED")
        else:
            connection.exec_driver_sql("BEGIN IMMEDIATE")

    return engine


def _postgresql_engine(url: URL) -> Engine:
    timeout_ms = int(BUSY_TIMEOUT_S * 1000)
    engine = create_engine(
        url,
        json_serializer=canonical_json,
        pool_pre_ping=True,
        connect_args={
            "connect_timeout": int(BUSY_TIMEOUT_S),
            "application_name": "spg",
            # A writer waits at most BUSY_TIMEOUT_S for the write lock, as with SQLite.
            "options": f"-c lock_timeout={timeout_ms} -c synchronous_commit=on -c TimeZone=UTC",
        },
    )

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        # psycopg begins the transaction implicitly at the first statement: this one.
        if connection.get_execution_options().get("spg_read_only"):
            connection.exec_driver_sql("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
        else:
            connection.exec_driver_sql(f"SELECT pg_advisory_xact_lock({WRITE_LOCK})")

    return engine
