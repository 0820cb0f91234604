"""The SQLite schema at head, migrated once per test session and replayed into each fresh store.

Creating a record store runs every Alembic revision (about 0.3 s of the suite's time per store:
loading the revision scripts, compiling some 30 tables with their triggers), and several hundred
tests open a fresh store.  Their business is the store at head, not the migration, so the test
session runs the real migration once, into an in-memory database, keeps the schema's exact SQL
(``sqlite_master``) and the rows the migration wrote (the ``alembic_version`` stamp), and the
suite's fixture replays them where an empty SQLite database is upgraded to head.  Everything else
of :meth:`spg.store.RecordStore.open` runs as it is: its transaction, the records key of each
store, the ``store.migrated`` audit entry at the store's own clock, the anchor file.

The replay is checked once per session against the real migration (the same SQL dump), and
``tests/store/test_migrate.py`` turns it off: the migration itself is that file's business, and
every real ``python -m spg`` process the suite starts migrates its stores for real.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from dataclasses import dataclass

from sqlalchemy import Connection, create_engine, event

__all__ = ["SchemaTemplate", "Upgrade", "replaying_upgrade"]

#: The order in which the captured objects are created: the tables (then their rows), then what
#: refers to them.
_ORDER = {"table": 0, "index": 1, "view": 2, "trigger": 3}

Upgrade = Callable[..., None]


@dataclass(frozen=True)
class SchemaTemplate:
    """The schema at head: ``CREATE`` statements and the rows the migration wrote."""

    tables: tuple[str, ...]
    rows: tuple[tuple[str, tuple[str, ...], tuple[tuple[object, ...], ...]], ...]
    others: tuple[str, ...]

    @classmethod
    def read(cls, connection: Connection) -> SchemaTemplate:
        objects = connection.exec_driver_sql(
            "SELECT type, name, sql FROM sqlite_master "
            "WHERE sql IS NOT NULL AND name NOT LIKE 'sqlite_%'"
        ).fetchall()
        objects = sorted(objects, key=lambda o: (_ORDER[o[0]], o[1]))
        tables = tuple(name for kind, name, _sql in objects if kind == "table")
        rows = []
        for name in (*tables, "sqlite_sequence"):
            if name == "sqlite_sequence" and not _has_table(connection, name):
                continue
            result = connection.exec_driver_sql(f'SELECT * FROM "{name}"')
            found = tuple(tuple(row) for row in result)
            if found:
                rows.append((name, tuple(result.keys()), found))
        return cls(
            tables=tuple(sql for kind, _name, sql in objects if kind == "table"),
            rows=tuple(rows),
            others=tuple(sql for kind, _name, sql in objects if kind != "table"),
        )

    def replay(self, connection: Connection) -> None:
        """Create the schema and its rows in the (empty) database of ``connection``."""
        for sql in self.tables:
            connection.exec_driver_sql(sql)
        for name, columns, found in self.rows:
            names = ", ".join(f'"{c}"' for c in columns)
            marks = ", ".join("?" for _ in columns)
            connection.exec_driver_sql(
                f'INSERT INTO "{name}" ({names}) VALUES ({marks})', list(found)
            )
        for sql in self.others:
            connection.exec_driver_sql(sql)


def _foreign_keys(dbapi_connection: sqlite3.Connection, _record: object) -> None:
    dbapi_connection.execute("PRAGMA foreign_keys=ON")  # as the store's own engine has it


def _has_table(connection: Connection, name: str) -> bool:
    found = connection.exec_driver_sql(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)
    ).first()
    return found is not None


def _empty(connection: Connection) -> bool:
    return connection.exec_driver_sql("SELECT count(*) FROM sqlite_master").scalar() == 0


def _dump(connection: Connection) -> list[str]:
    """Every statement that recreates the database, in a stable order."""
    raw = connection.connection.dbapi_connection
    assert isinstance(raw, sqlite3.Connection)
    return sorted(raw.iterdump())


def _checked(real: Upgrade) -> SchemaTemplate:
    """The template, after checking that its replay dumps as the real migration does."""
    dumps = []
    template = None
    for replay in (False, True):
        engine = create_engine("sqlite://")
        event.listen(engine, "connect", _foreign_keys)
        try:
            with engine.begin() as connection:
                if replay:
                    assert template is not None
                    template.replay(connection)
                else:
                    real(connection)
                    template = SchemaTemplate.read(connection)
                dumps.append(_dump(connection))
        finally:
            engine.dispose()
    if dumps[0] != dumps[1] or template is None:
        raise AssertionError("the replayed schema differs from the migrated one")
    return template


def replaying_upgrade(real: Upgrade) -> Upgrade:
    """``real`` (:func:`spg.store.migrate.upgrade`), with an empty SQLite database's upgrade to
    head replayed from the template; every other upgrade (PostgreSQL, an older revision, a
    named target) runs ``real``.  The template is captured, and checked, on first use."""
    template: list[SchemaTemplate] = []

    def upgrade(connection: Connection, revision: str = "head") -> None:
        if connection.dialect.name != "sqlite" or revision != "head" or not _empty(connection):
            real(connection, revision)
            return
        if not template:
            template.append(_checked(real))
        template[0].replay(connection)

    return upgrade
