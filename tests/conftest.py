"""Shared helpers for the tests (a fake clock, a PostgreSQL server), and the Hypothesis profile
of the suite."""

from __future__ import annotations

import functools
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from tests._postgres import PostgresServer, find_binaries, running_server
from tests._store_template import Upgrade, replaying_upgrade

# Hypothesis' default 200 ms deadline per example measures the machine, not the code: on a shared
# 2-core machine a correct property test failed on it.  Timing belongs in the benchmarks.
settings.register_profile("spg", deadline=None)
settings.load_profile("spg")


@functools.cache
def _replaying() -> Upgrade:
    from spg.store.migrate import upgrade

    return replaying_upgrade(upgrade)


@pytest.fixture(autouse=True)
def _replayed_store_schema(monkeypatch: pytest.MonkeyPatch) -> None:
    """A fresh SQLite store gets the schema at head replayed, not migrated again (see
    tests/_store_template.py; a test module about the migration overrides this fixture)."""
    import spg.store.core

    monkeypatch.setattr(spg.store.core, "upgrade", _replaying())


class FakeClock:
    """A monotonic clock that only moves when told to."""

    def __init__(self, start: float = 1000.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresServer]:
    """A PostgreSQL server of this test session (skipped only where no server binaries exist)."""
    if find_binaries() is None:
        pytest.skip("no PostgreSQL server binaries (initdb, pg_ctl) on this machine")
    with running_server() as server:
        yield server


@pytest.fixture
def postgres_url(postgres: PostgresServer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """The URL of an empty database of its own on the session's PostgreSQL server.

    The test runs in ``tmp_path``, where the store keeps the database's key, anchor and journal.
    """
    monkeypatch.chdir(tmp_path)
    return postgres.create_database()


@pytest.fixture
def postgres_store_url(
    postgres: PostgresServer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> str:
    """The URL of a database of its own holding a record store freshly migrated to head.

    The test runs in ``tmp_path``, which holds the store's key and anchor file.
    """
    monkeypatch.chdir(tmp_path)
    return postgres.create_database(migrated=True)
