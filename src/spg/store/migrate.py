"""Schema migrations of the record store, run programmatically with Alembic.

The migration scripts ship inside the package (``spg/store/migrations``), so an installed wheel
upgrades its databases without an ``alembic.ini``: the :class:`alembic.config.Config` is built
here and the store's own connection is handed to ``env.py``.
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection

__all__ = [
    "MIGRATIONS_DIR",
    "alembic_config",
    "current_revision",
    "head_revision",
    "known_revisions",
    "upgrade",
]

#: Where the migration environment lives, inside the installed package.
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"


def alembic_config(connection: Connection | None = None) -> Config:
    """An Alembic configuration pointing into the package, optionally bound to ``connection``.

    Parameters
    ----------
    connection : sqlalchemy.Connection, optional
        The connection (and transaction) ``env.py`` runs the migrations in.

    Returns
    -------
    alembic.config.Config
    """
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.set_main_option("path_separator", "os")
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def _scripts() -> ScriptDirectory:
    return ScriptDirectory.from_config(alembic_config())


def head_revision() -> str:
    """The newest schema revision this version of SPG knows."""
    head = _scripts().get_current_head()
    if head is None:  # pragma: no cover - the package always ships its initial revision
        raise RuntimeError(f"no migration revisions found in {MIGRATIONS_DIR}")
    return head


def known_revisions() -> frozenset[str]:
    """Every schema revision this version of SPG knows."""
    return frozenset(script.revision for script in _scripts().walk_revisions())


def current_revision(connection: Connection) -> str | None:
    """The revision stamped in the database, or ``None`` for a database never migrated."""
    return MigrationContext.configure(connection).get_current_revision()


def upgrade(connection: Connection, revision: str = "head") -> None:
    """Upgrade the database behind ``connection`` to ``revision``, in its current transaction."""
    command.upgrade(alembic_config(connection), revision)
