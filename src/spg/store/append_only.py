"""Make a table append-only, on SQLite and on PostgreSQL: the helper every migration uses.

Records are never changed (``docs/RECORDS.md``): each record table gets triggers that abort
``UPDATE`` and ``DELETE`` (and, on PostgreSQL, ``TRUNCATE``, which bypasses row triggers).  A
migration that creates a table calls :func:`refuse_changes` for it; the statements are chosen by
the dialect of the migration's connection, so one Alembic revision serves both databases.
"""

from __future__ import annotations

from alembic import op

__all__ = ["MESSAGE", "drop_support", "refuse_changes"]

#: Why a change was refused (after the table's name).
MESSAGE = "is append-only: SPG records are never changed or deleted"

#: The PostgreSQL trigger function shared by every append-only table.
_PG_FUNCTION = "spg_refuse_change"


def _dialect() -> str:
    return str(op.get_bind().dialect.name)


def refuse_changes(table: str) -> None:
    """Create the triggers that abort any ``UPDATE`` or ``DELETE`` of ``table``.

    Parameters
    ----------
    table : str
        A table created by the calling migration.
    """
    if _dialect() == "postgresql":
        op.execute(
            f"CREATE OR REPLACE FUNCTION {_PG_FUNCTION}() RETURNS trigger LANGUAGE plpgsql AS "
            f"$$ BEGIN RAISE EXCEPTION '% {MESSAGE}', TG_TABLE_NAME; END $$"
        )
        op.execute(
            f"CREATE TRIGGER {table}_no_change BEFORE UPDATE OR DELETE ON {table} "
            f"FOR EACH ROW EXECUTE FUNCTION {_PG_FUNCTION}()"
        )
        op.execute(
            f"CREATE TRIGGER {table}_no_truncate BEFORE TRUNCATE ON {table} "
            f"FOR EACH STATEMENT EXECUTE FUNCTION {_PG_FUNCTION}()"
        )
        return
    for statement in ("UPDATE", "DELETE"):
        op.execute(
            f"CREATE TRIGGER {table}_no_{statement.lower()} BEFORE {statement} ON {table} "
            f"BEGIN SELECT RAISE(ABORT, '{table} {MESSAGE}'); END"
        )


def drop_support() -> None:
    """Drop what :func:`refuse_changes` shares between tables (after the last table is dropped)."""
    if _dialect() == "postgresql":
        op.execute(f"DROP FUNCTION IF EXISTS {_PG_FUNCTION}()")
