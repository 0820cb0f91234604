"""Shared helpers: a fake clock for the device and simulator tests, a PostgreSQL server."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests._postgres import PostgresServer, find_binaries, running_server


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
def postgres_url(postgres: PostgresServer) -> str:
    """The URL of an empty database of its own on the session's PostgreSQL server."""
    return postgres.create_database()


@pytest.fixture
def postgres_store_url(postgres: PostgresServer) -> str:
    """The URL of a database of its own holding a record store freshly migrated to head."""
    return postgres.create_database(migrated=True)
