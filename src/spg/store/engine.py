"""The SQLite engine of the record store: WAL journal, foreign keys, durable immediate writes.

Every connection is put in SQLite's write-ahead-log mode with ``synchronous=FULL`` (a committed
transaction survives a crash of the process and of the machine) and foreign keys on.  SQLAlchemy,
not the ``sqlite3`` driver, emits ``BEGIN``: write transactions start with ``BEGIN IMMEDIATE`` so
the write lock is taken before the audit chain's head is read (two writers can never append the
same audit index); read-only connections (execution option ``spg_read_only``) use a deferred
``BEGIN`` and never block a writer.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, Connection, make_url

from spg.errors import InputError
from spg.store.audit import canonical_json

__all__ = ["BUSY_TIMEOUT_S", "READ_ONLY", "database_url", "make_engine"]

#: How long a writer waits for another writer's lock before failing, seconds.
BUSY_TIMEOUT_S = 10.0

#: Execution options of a connection that only reads.
READ_ONLY = {"spg_read_only": True}


def database_url(target: str | os.PathLike[str]) -> URL:
    """Turn a path or an ``sqlite:///`` URL into a SQLAlchemy URL.

    Parameters
    ----------
    target : str or path-like
        A file path, or a URL whose dialect is ``sqlite``.

    Returns
    -------
    sqlalchemy.engine.URL

    Raises
    ------
    InputError
        For a URL of another database: the store relies on SQLite triggers and pragmas.
    """
    if isinstance(target, str) and "://" in target:
        try:
            url = make_url(target)
        except Exception as exc:  # sqlalchemy.exc.ArgumentError and friends
            raise InputError(f"not a database URL: {exc}", source=target) from exc
        if url.get_backend_name() != "sqlite":
            raise InputError(
                "the record store needs SQLite (sqlite:///PATH); "
                f"{url.get_backend_name()!r} is not supported",
                source=target,
            )
        return url
    return URL.create("sqlite", database=str(Path(target)))


def make_engine(url: URL) -> Engine:
    """Create the engine with the pragmas and transaction control described above.

    Parameters
    ----------
    url : sqlalchemy.engine.URL
        An SQLite URL (see :func:`database_url`).

    Returns
    -------
    sqlalchemy.Engine
    """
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
