"""The store's engines: URLs, and PostgreSQL for many rooms (a real server, started here).

The PostgreSQL tests run against a server the test session starts itself
(``tests/_postgres.py``); they are skipped only where no PostgreSQL binaries exist.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import psycopg
import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect
from sqlalchemy.engine import make_url

from spg.cli import main
from spg.errors import InputError
from spg.store import RecordStore, default_database
from spg.store.db import RECORD_TABLES, Base
from spg.store.engine import database_url, describe
from spg.store.migrate import head_revision, upgrade

from .conftest import TickingClock, record_treatment


def raw(url: str) -> psycopg.Connection[tuple[object, ...]]:
    """A plain psycopg connection (autocommit) to the database behind ``url``."""
    parsed = make_url(url)
    return psycopg.connect(
        host=parsed.host,
        port=parsed.port,
        user=parsed.username,
        dbname=parsed.database,
        autocommit=True,
    )


# ------------------------------------------------------------------------------------- URLs


def test_urls_and_paths() -> None:
    assert database_url("day1.sqlite").get_backend_name() == "sqlite"
    url = database_url("postgresql://spg:secret@db.example:5433/records")
    assert url.drivername == "postgresql+psycopg"
    assert (url.host, url.port, url.database) == ("db.example", 5433, "records")
    assert describe(url) == "postgresql://spg:***@db.example:5433/records"
    assert database_url("postgresql+psycopg://h/x").drivername == "postgresql+psycopg"
    with pytest.raises(InputError, match="must name the database"):
        database_url("postgresql://spg@db.example")


def test_default_database_keeps_a_url_whole() -> None:
    url = "postgresql://spg@127.0.0.1:5432/records"
    assert default_database({"SPG_DB": url}) == url
    assert default_database({"SPG_DB": "a/b.sqlite"}) == Path("a/b.sqlite")


def test_an_unreachable_server_is_one_clear_error() -> None:
    with pytest.raises(InputError, match=r"127\.0\.0\.1:9/none: cannot open records database"):
        RecordStore.open("postgresql://spg@127.0.0.1:9/none")


# ------------------------------------------------------------------------------- PostgreSQL


def test_schema_matches_the_models_and_every_table_is_append_only(postgres_url: str) -> None:
    with RecordStore.open(postgres_url) as store:
        assert store.source == postgres_url
        with store.engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            assert compare_metadata(context, Base.metadata) == []
            assert set(inspect(connection).get_table_names()) == set(Base.metadata.tables) | {
                "alembic_version"
            }
    with raw(postgres_url) as connection:
        names = {
            (table, name)
            for name, table in connection.execute(
                "SELECT tgname, tgrelid::regclass::text FROM pg_trigger WHERE NOT tgisinternal"
            )
        }
        assert names == {
            (t, f"{t}_no_{what}") for t in Base.metadata.tables for what in ("change", "truncate")
        }
        (revision,) = connection.execute("SELECT version_num FROM alembic_version").fetchone()
        assert revision == head_revision()


@pytest.mark.parametrize(
    "statement",
    [
        "UPDATE operator_actions SET operator = 'x'",
        "DELETE FROM operator_actions",
        "TRUNCATE operator_actions",
        "UPDATE audit_entries SET kind = 'x'",
        "DELETE FROM audit_entries",
    ],
)
def test_records_cannot_be_changed(postgres_store_url: str, statement: str) -> None:
    with RecordStore.open(postgres_store_url) as store:
        store.record_operator_action(operator="op", action="a")
    with raw(postgres_store_url) as connection:
        with pytest.raises(psycopg.errors.RaiseException, match="is append-only"):
            connection.execute(statement)
    with RecordStore.open(postgres_store_url) as store:
        assert store.verify().ok and len(store.operator_actions()) == 1


def test_the_same_records_give_the_same_chain_on_both_databases(
    postgres_url: str, tmp_path: Path
) -> None:
    heads = []
    for target in (tmp_path / "records.sqlite", postgres_url):
        with RecordStore.open(target, clock=TickingClock()) as store:
            record_treatment(store, seed=3, n_frames=40)
            report = store.verify()
            assert report.ok, report.reason
            heads.append((report.entries, report.head_hash))
    assert heads[0] == heads[1]


def test_tampering_is_found(postgres_store_url: str) -> None:
    with RecordStore.open(postgres_store_url, clock=TickingClock()) as store:
        treatment = record_treatment(store, n_frames=10)
    with raw(postgres_store_url) as connection:
        connection.execute("ALTER TABLE monitoring_frames DISABLE TRIGGER USER")
        connection.execute(
            "UPDATE monitoring_frames SET max_displacement_mm = 0 WHERE id = %s",
            (treatment.frames[3],),
        )
    with RecordStore.open(postgres_store_url) as store:
        report = store.verify()
    assert not report.ok
    assert report.reason is not None and "monitoring_frames rows" in report.reason


def test_another_programs_database_is_refused_and_left_alone(postgres_url: str) -> None:
    with raw(postgres_url) as connection:
        connection.execute("CREATE TABLE patients (id integer)")
    with pytest.raises(InputError, match="is a PostgreSQL database but not an SPG record store"):
        RecordStore.open(postgres_url)
    with raw(postgres_url) as connection:
        tables = connection.execute(
            "SELECT tablename FROM pg_tables WHERE schemaname = 'public'"
        ).fetchall()
    assert tables == [("patients",)]


def test_downgrade_to_base_and_upgrade_again(postgres_store_url: str) -> None:
    with RecordStore.open(postgres_store_url) as store:
        with store.engine.begin() as connection:
            from alembic import command

            from spg.store.migrate import alembic_config

            command.downgrade(alembic_config(connection), "base")
            assert set(inspect(connection).get_table_names()) == {"alembic_version"}
            upgrade(connection)
            assert set(inspect(connection).get_table_names()) >= set(RECORD_TABLES)


WRITER = textwrap.dedent(
    """
    import sys
    from spg.store import FrameFigures, PermitState, RecordStore

    url, room, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
    with RecordStore.open(url) as store:
        cal = store.record_calibration(
            camera=f"{room}-cam0", station=f"{room}-3", point_ids=["1"], image_mm=[[0.0, 0.0]],
            residuals_mm=[[0.0, 0.0]], parameters={"b11": 1.0}, std_devs={}, sigma0_mm=0.004,
            dof=1, iterations=1, accepted=True,
        )
        print("calibrations", cal, cal, flush=True)
        mid = store.start_monitoring(calibration_ids=[cal], targets=["1"], tolerance_mm=2.0)
        print("monitoring_runs", mid, mid, flush=True)
        for step in range(steps):
            batch = [
                FrameFigures(25 * step + i, step + i / 25, 0.2, PermitState.ON, 0.1, 0.05, 0.05)
                for i in range(25)
            ]
            rows = store.record_frames(mid, batch)
            print("monitoring_frames", rows.start, rows.stop - 1, flush=True)
            aid = store.record_operator_action(operator=room, action=f"step {step}")
            print("operator_actions", aid, aid, flush=True)
    """
)


def test_four_rooms_writing_at_once_lose_nothing(postgres_store_url: str) -> None:
    steps = 15
    rooms = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, postgres_store_url, f"room{k}", str(steps)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=os.environ | {"PYTHONUNBUFFERED": "1"},
        )
        for k in range(4)
    ]
    outputs = [room.communicate(timeout=120) for room in rooms]
    for room, (_out, err) in zip(rooms, outputs, strict=True):
        assert room.returncode == 0, err
    reports = [line.split() for out, _err in outputs for line in out.splitlines()]
    assert len(reports) == 4 * (2 + 2 * steps)
    with raw(postgres_store_url) as connection:
        for table, first, last in reports:
            (found,) = connection.execute(
                f"SELECT count(*) FROM {table} WHERE id BETWEEN %s AND %s", (first, last)
            ).fetchone()
            assert found == int(last) - int(first) + 1, f"{table} {first}-{last} lost"
    with RecordStore.open(postgres_store_url) as store:
        report = store.verify()
        assert report.ok, report.reason
        assert report.entries == 1 + len(reports)
        operators = [a.operator for a in store.operator_actions()]
        assert sorted(set(operators)) == [f"room{k}" for k in range(4)]
        assert all(operators.count(f"room{k}") == steps for k in range(4))


def test_spg_audit_verify_takes_a_url(
    postgres_store_url: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    with RecordStore.open(postgres_store_url, clock=TickingClock()) as store:
        record_treatment(store, n_frames=10)
    assert main(["audit", "verify", "--db", postgres_store_url, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is True and report["entries"] == 20
    monkeypatch.setenv("SPG_DB", postgres_store_url)
    assert main(["audit", "verify"]) == 0
    assert f"{postgres_store_url}: audit log ok, 20 entries" in capsys.readouterr().out
