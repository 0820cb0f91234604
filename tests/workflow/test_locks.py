"""One session per room, one writer per device: the stage locks (issue 13)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import pytest

from spg.cli import main
from spg.config import ModbusInterlockConfig, RoomConfig, SerialChairConfig
from spg.workflow.locks import LOCK_DIR_ENV, SessionBusy, room_lock_names, stage_locks, stale_note

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def locks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    where = tmp_path / "locks"
    monkeypatch.setenv(LOCK_DIR_ENV, str(where))
    return where


def real_room() -> RoomConfig:
    return replace(
        RoomConfig(),
        chair=SerialChairConfig(port="/dev/ttyS7"),
        interlock=ModbusInterlockConfig(host="10.0.0.9"),
    )


def test_a_second_session_on_the_room_is_refused_naming_the_holder(
    locks: Path, tmp_path: Path
) -> None:
    database = tmp_path / "spg-records.sqlite"
    with stage_locks(RoomConfig(), database, command="spg monitor"):
        with pytest.raises(SessionBusy) as refused:
            with stage_locks(RoomConfig(), database):
                pass
    message = str(refused.value)
    assert f"pid {os.getpid()} (user " in message and "spg monitor" in message
    assert "since 20" in message and "is in use by another SPG session" in message
    with stage_locks(RoomConfig(), database) as held:  # released at the end of the stage
        assert stale_note(held) == []


def test_the_real_chair_and_relay_are_locked_across_databases(locks: Path, tmp_path: Path) -> None:
    names = room_lock_names(real_room(), tmp_path / "a.sqlite")
    assert sorted(n.split("-")[0] for n in names) == ["chair", "relay", "room"]
    with stage_locks(real_room(), tmp_path / "a.sqlite"):
        with pytest.raises(SessionBusy, match="the chair on /dev/ttyS7 is in use"):
            with stage_locks(real_room(), tmp_path / "b.sqlite"):
                pass
        only_relay = replace(RoomConfig(), interlock=ModbusInterlockConfig(host="10.0.0.9"))
        with pytest.raises(SessionBusy, match=r"permit relay at 10\.0\.0\.9:502"):
            with stage_locks(only_relay, tmp_path / "c.sqlite"):
                pass
        with stage_locks(RoomConfig(), tmp_path / "d.sqlite"):  # the simulated room elsewhere
            pass


def test_rooms_sharing_a_server_database_each_hold_their_own_room(locks: Path) -> None:
    url = "postgresql://spg:secret@db-host:5432/records"
    room_a, room_b = replace(RoomConfig(), name="A"), replace(RoomConfig(), name="B")
    (what,) = room_lock_names(room_a, url).values()
    assert what == "the room of records A on postgresql://db-host:5432/records"  # no password
    with stage_locks(room_a, url):
        with stage_locks(room_b, url):  # another room on the same database
            pass
        with pytest.raises(SessionBusy, match="the room of records A on postgresql"):
            with stage_locks(room_a, url):
                pass


def test_the_lock_of_a_killed_session_is_recognised_as_stale(locks: Path, tmp_path: Path) -> None:
    database = tmp_path / "spg-records.sqlite"
    script = textwrap.dedent(
        f"""
        import time
        from pathlib import Path
        from spg.config import RoomConfig
        from spg.workflow.locks import stage_locks
        with stage_locks(RoomConfig(), Path({str(database)!r}), command="spg position --yes"):
            print("held", flush=True)
            time.sleep(60)
        """
    )
    env = os.environ | {LOCK_DIR_ENV: str(locks)}
    with subprocess.Popen(
        [sys.executable, "-c", script], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True
    ) as holder:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(SessionBusy, match=f"pid {holder.pid} .*spg position --yes"):
            with stage_locks(RoomConfig(), database):
                pass
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(timeout=30)
    with stage_locks(RoomConfig(), database) as held:
        notes = stale_note(held)
    assert len(notes) == 1 and f"pid {holder.pid}" in notes[0] and "stale lock" in notes[0]


def test_a_stage_command_is_refused_while_the_room_is_held(
    locks: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    database = tmp_path / "spg-records.sqlite"
    with stage_locks(RoomConfig(), database, command="spg monitor --plan p.txt"):
        assert main(["system-check", "--db", str(database)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("spg: error: the room of records ")
    assert "in use by another SPG session: pid" in err and "spg monitor --plan p.txt" in err
    assert not database.exists()  # refused before anything was opened
