"""Alembic environment of the SPG record store.

The store runs migrations programmatically (:mod:`spg.store.migrate`) and hands its own
connection, inside its own transaction, through ``config.attributes["connection"]``; the whole
upgrade is then one transaction.  Without one (the ``alembic`` command line, for a developer
writing a new revision) an engine is built from ``sqlalchemy.url`` with the store's pragmas.
"""

from __future__ import annotations

from alembic import context

from spg.store.db import Base

config = context.config
target_metadata = Base.metadata


def run_offline() -> None:
    context.configure(
        url=config.get_main_option("sqlalchemy.url"),
        target_metadata=target_metadata,
        literal_binds=True,
        render_as_batch=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        context.configure(
            connection=connection, target_metadata=target_metadata, render_as_batch=True
        )
        with context.begin_transaction():
            context.run_migrations()
        return

    from spg.store.engine import database_url, make_engine

    url = config.get_main_option("sqlalchemy.url")
    if not url:
        raise RuntimeError("set sqlalchemy.url, or pass a connection in config.attributes")
    engine = make_engine(database_url(url))
    try:
        with engine.begin() as own:
            context.configure(connection=own, target_metadata=target_metadata, render_as_batch=True)
            with context.begin_transaction():
                context.run_migrations()
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_offline()
else:
    run_online()
