"""Schema, migrations and opening of the records database (files that must be refused)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect

from spg.errors import InputError, SPGError
from spg.store import RecordStore
from spg.store.db import RECORD_TABLES, Base
from spg.store.migrate import MIGRATIONS_DIR, head_revision, known_revisions, upgrade

from .conftest import record_treatment


@pytest.fixture(autouse=True)
def _replayed_store_schema() -> None:
    """Every store of this file is migrated by Alembic itself (the suite's other tests get the
    schema replayed from a session template, tests/_store_template.py)."""


def test_migrated_schema_matches_the_orm_metadata(store: RecordStore) -> None:
    with store.engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        diff = compare_metadata(context, Base.metadata)
    assert diff == []


def test_every_table_of_the_metadata_exists(store: RecordStore) -> None:
    with store.engine.connect() as connection:
        names = set(inspect(connection).get_table_names())
    assert names == set(Base.metadata.tables) | {"alembic_version"}
    assert set(RECORD_TABLES) | {"audit_entries"} == set(Base.metadata.tables)


def test_database_is_wal_with_foreign_keys(store: RecordStore, db_path: Path) -> None:
    with store.engine.connect() as connection:
        assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert connection.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
    raw = sqlite3.connect(db_path)
    try:
        assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"  # persistent in the file
    finally:
        raw.close()


def test_stamped_at_head_and_creation_is_audited(store: RecordStore, db_path: Path) -> None:
    raw = sqlite3.connect(db_path)
    try:
        (revision,) = raw.execute("SELECT version_num FROM alembic_version").fetchone()
        kinds = [k for (k,) in raw.execute('SELECT kind FROM audit_entries ORDER BY "index"')]
    finally:
        raw.close()
    assert revision == head_revision()
    assert kinds == ["store.migrated"]


def test_reopening_changes_nothing(db_path: Path) -> None:
    with RecordStore.open(db_path) as store:
        record_treatment(store)
        head = store.audit_head()
    with RecordStore.open(db_path) as store:
        assert store.audit_head() == head
        assert store.verify().ok


def test_migrations_ship_inside_the_package() -> None:
    package = Path(__import__("spg").__file__).resolve().parent
    assert MIGRATIONS_DIR.is_relative_to(package)
    assert (MIGRATIONS_DIR / "env.py").is_file()
    assert (MIGRATIONS_DIR / "script.py.mako").is_file()
    assert list((MIGRATIONS_DIR / "versions").glob("*.py"))
    assert head_revision() in known_revisions()


def test_downgrade_to_base_and_upgrade_again(db_path: Path) -> None:
    RecordStore.open(db_path).close()
    from alembic import command

    from spg.store.engine import database_url, make_engine
    from spg.store.migrate import alembic_config

    engine = make_engine(database_url(db_path))
    try:
        with engine.begin() as connection:
            command.downgrade(alembic_config(connection), "base")
        with engine.connect() as connection:
            assert set(inspect(connection).get_table_names()) <= {"alembic_version"}
        with engine.begin() as connection:
            upgrade(connection)
        with engine.connect() as connection:
            assert "audit_entries" in inspect(connection).get_table_names()
    finally:
        engine.dispose()


def test_missing_file_is_created_only_when_asked(tmp_path: Path) -> None:
    path = tmp_path / "absent.sqlite"
    with pytest.raises(InputError, match=r"absent\.sqlite: no records database here"):
        RecordStore.open(path, create=False)
    assert not path.exists()
    with pytest.raises(InputError, match="does not exist"):
        RecordStore.open(tmp_path / "no" / "such" / "dir.sqlite")


def test_a_file_that_is_not_sqlite_is_refused_and_left_alone(tmp_path: Path) -> None:
    path = tmp_path / "notes.sqlite"
    content = b"id X Y Z\n1 0.0 0.0 0.0\n" * 40
    path.write_bytes(content)
    with pytest.raises(InputError, match=r"notes\.sqlite: is not an SQLite database"):
        RecordStore.open(path)
    assert path.read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.sqlite"]


def test_a_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="is a directory"):
        RecordStore.open(tmp_path)


def test_a_corrupt_sqlite_file_gives_an_spg_error(tmp_path: Path) -> None:
    path = tmp_path / "torn.sqlite"
    path.write_bytes(b"SQLite format 3\x00" + b"\xff" * 200)
    with pytest.raises(SPGError, match=r"torn\.sqlite"):
        RecordStore.open(path)


def test_another_programs_database_is_refused_and_left_alone(tmp_path: Path) -> None:
    path = tmp_path / "other.sqlite"
    raw = sqlite3.connect(path)
    raw.execute("CREATE TABLE patients (id INTEGER PRIMARY KEY, name TEXT)")
    raw.execute("INSERT INTO patients (name) VALUES ('x')")
    raw.commit()
    raw.close()
    before = path.read_bytes()
    with pytest.raises(InputError, match=r"other\.sqlite: is an SQLite database but not an SPG"):
        RecordStore.open(path)
    raw = sqlite3.connect(path)
    try:
        assert [t for (t,) in raw.execute("SELECT name FROM sqlite_master WHERE type='table'")] == [
            "patients"
        ]
    finally:
        raw.close()
    assert path.read_bytes()[100:] == before[100:]  # page content untouched (header may note WAL)


def test_a_newer_schema_revision_is_refused_and_left_alone(db_path: Path) -> None:
    with RecordStore.open(db_path) as store:
        record_treatment(store)
        head = store.audit_head()
    raw = sqlite3.connect(db_path)
    raw.execute("UPDATE alembic_version SET version_num = 'ffff_from_the_future'")
    raw.commit()
    raw.close()
    with pytest.raises(InputError, match=r"records\.sqlite: has schema revision 'ffff_from_the"):
        RecordStore.open(db_path)
    raw = sqlite3.connect(db_path)
    try:
        assert raw.execute("SELECT version_num FROM alembic_version").fetchone()[0] == (
            "ffff_from_the_future"
        )
        assert raw.execute('SELECT max("index") FROM audit_entries').fetchone()[0] == head[0]
    finally:
        raw.close()


def test_no_migration_when_not_allowed(tmp_path: Path) -> None:
    path = tmp_path / "fresh.sqlite"
    with pytest.raises(InputError, match=f"needs '{head_revision()}'"):
        RecordStore.open(path, migrate=False)
    raw = sqlite3.connect(path)
    try:
        assert raw.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] == 0
    finally:
        raw.close()


def test_other_database_urls_are_refused() -> None:
    with pytest.raises(InputError, match=r"needs SQLite .* or PostgreSQL .*'mysql' is not"):
        RecordStore.open("mysql://localhost/spg")
    with pytest.raises(InputError, match="must name the database"):
        RecordStore.open("postgresql://localhost")
    with pytest.raises(InputError, match="not a database URL"):
        RecordStore.open("sql ite://x")


def test_sqlite_url_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "by-url.sqlite"
    with RecordStore.open(f"sqlite:///{path}") as store:
        assert store.source == str(path)
        assert store.verify().ok
    assert path.exists()


def test_every_table_refuses_update_and_delete(store: RecordStore, db_path: Path) -> None:
    raw = sqlite3.connect(db_path)
    try:
        triggers = {
            (table, name)
            for name, table in raw.execute(
                "SELECT name, tbl_name FROM sqlite_master WHERE type = 'trigger'"
            )
        }
    finally:
        raw.close()
    expected = {
        (table, f"{table}_no_{op}") for table in Base.metadata.tables for op in ("update", "delete")
    }
    assert triggers == expected
