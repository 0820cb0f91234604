"""``spg monitor`` across separate invocations: refused without a positioning, and with
``--plan --yes`` a re-determination, then monitoring until the beam is held."""

from __future__ import annotations

import json
import socket
import sqlite3
import threading
import time
from pathlib import Path

import numpy as np
import pyigtl
import pytest

from spg.cli import main
from spg.formats.plan import write_plan
from spg.room.head import make_plan, standard_head
from spg.store import RecordStore

CAMERA = """
[[cameras]]
name = "cam{i}"
station = {i}
channel = {c}
model = "thesis"
seed = {i}
"""


@pytest.fixture(scope="module")
def room(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("monitor-cli")
    config = tmp / "room.toml"
    # A heartbeat allowance for a busy 2-core machine: with the default 100 ms, a loaded machine
    # ends the run as an interlock fault (safely) before the movement this test is about.
    config.write_text(
        '[room]\nname = "test room"\n'
        "[interlock]\nheartbeat_timeout_ms = 400\nwatchdog_ms = 1000\n"
        + "".join(CAMERA.format(i=i, c=i - 1) for i in (1, 2, 3)),
        encoding="utf-8",
    )
    plan = tmp / "plan.txt"
    write_plan(plan, make_plan(standard_head(), np.random.default_rng(0), ct_noise_mm=0.1))
    paths = {"config": config, "db": tmp / "records.sqlite", "plan": plan, "dir": tmp}
    assert _run(paths, "calibrate-room")[0] == 0
    return paths


def _igtl_messages(data: bytes) -> list[tuple[str, str, bytes]]:
    """(type, device, body) of each OpenIGTLink message in a byte stream, checked with pyigtl's
    header parser."""
    out = []
    while len(data) >= 58:
        header = pyigtl.MessageBase.parse_header(data[:58])
        size = header["body_size"]
        out.append((header["message_type"], header["device_name"], data[58 : 58 + size]))
        data = data[58 + size :]
    assert data == b""
    return out


def _run(room, *args: str, capsys=None) -> tuple[int, str, str]:
    code = main([*args, "--config", str(room["config"]), "--db", str(room["db"])])
    if capsys is None:
        return code, "", ""
    out = capsys.readouterr()
    return code, out.out, out.err


def test_monitor_is_refused_until_positioned(room, capsys):
    code, _, err = _run(room, "monitor", capsys=capsys)
    assert code == 2
    assert "monitoring needs a passed system check" in err
    assert _run(room, "system-check")[0] == 0
    capsys.readouterr()
    code, _, err = _run(room, "monitor", capsys=capsys)
    assert code == 2
    assert "monitoring needs a positioning within tolerance" in err
    assert "--plan FILE --yes" in err
    code, _, err = _run(room, "monitor", "--plan", str(room["plan"]), capsys=capsys)
    assert code == 1 and "not confirmed" in err


def test_monitor_holds_the_beam_on_movement(room, capsys):
    png = room["dir"] / "trace.png"
    with socket.socket() as s:  # a free port for the OpenIGTLink stream
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    received: list[bytes] = []

    def listen() -> None:  # as 3D Slicer would: connect once the server listens, read it all
        for _ in range(6000):
            try:
                conn = socket.create_connection(("127.0.0.1", port), timeout=0.1)
            except OSError:
                time.sleep(0.01)
                continue
            with conn:
                conn.settimeout(30)
                while chunk := conn.recv(65536):
                    received.append(chunk)
            return

    reader = threading.Thread(target=listen, daemon=True)
    reader.start()
    code, out, err = _run(
        room,
        "monitor",
        "--plan",
        str(room["plan"]),
        "--yes",
        "--beam-on",
        "4",
        "--sim-movement-after",
        "1.0",
        "--plot",
        str(png),
        "--operator",
        "Ana Ruiz",
        "--json",
        "--igtl-port",
        str(port),
        capsys=capsys,
    )
    reader.join(timeout=30)
    messages = _igtl_messages(b"".join(received))
    permits = [body[4:].decode() for kind, name, body in messages if name == "PermitState"]
    poses = [body for kind, name, body in messages if name == "PatientToBeam"]
    assert permits and permits[-1] == "OFF"  # the hold reached 3D Slicer
    assert "ON" in permits and poses and all(len(p) == 48 for p in poses)
    assert code == 1, err
    assert "spg: beam held: " in err
    data = json.loads(out)
    assert data["positioning"]["outcome"] == "aligned"
    m = data["monitoring"]
    assert data["igtl"]["port"] == port and data["igtl"]["sent"] > 0
    assert m["end"] == "movement" and m["false_holds"] == 0, m
    assert m["beam_off_frame"] - m["movement_frame"] <= 1
    assert data["audit"]["status"] == "verified" and data["audit"]["head_hash"]
    assert png.stat().st_size > 1000
    with RecordStore.open(room["db"], create=False) as store:
        rec = store.monitoring(m["monitoring_id"])
        assert rec.summary is not None and rec.summary.beam_off_frame == m["beam_off_frame"]
        assert len(store.frames(m["monitoring_id"]).frame) == m["frames"]
        assert [p.state.value for p in store.permit_changes(monitoring_id=rec.id)] == ["on", "off"]
        # The monitoring belongs to a field of today's fraction, by the operator named.
        where = store.provenance(rec.positioning_run_id)
        assert (where.field, where.fraction_number, where.room) == ("E1", 1, "test room")
        assert where.operator == "Ana Ruiz"


def test_stage_refuses_a_positioning_that_did_not_align():
    from types import SimpleNamespace

    from spg.errors import StageRefused
    from spg.store import PositioningOutcome
    from spg.workflow.monitoring.stage import reference_from_positioning, room_frame_interval_s

    failed = SimpleNamespace(
        aligned=False,
        last=None,
        run_id=4,
        outcome=PositioningOutcome.MAX_ITERATIONS,
        reason="tumour 0.8 mm from the isocentre after 5 moves",
    )
    with pytest.raises(StageRefused, match=r"run 4 ended max_iterations: tumour 0\.8 mm"):
        reference_from_positioning(failed)  # type: ignore[arg-type]
    assert room_frame_interval_s(object()) is None


def test_sigterm_ends_monitoring_like_ctrl_c(room, capsys, monkeypatch):
    """SIGTERM (a service manager, ``kill``) is the operator's stop: permit off, run closed."""
    import signal
    import threading

    from spg.cli import monitor as monitor_cli

    handlers: dict[int, object] = {}
    real_signal = signal.signal

    def spy(signum, handler):
        handlers[signum] = handler
        return real_signal(signum, handler)

    monkeypatch.setattr(monitor_cli.signal, "signal", spy)
    # A permit heartbeat with room for a busy test machine: the run must last until the signal.
    patient = dict(room)
    patient["config"] = room["dir"] / "room-slow-heartbeat.toml"
    slow = "[interlock]\nheartbeat_timeout_ms = 3000\nwatchdog_ms = 3000\n"
    base = room["config"].read_text()
    assert "[interlock]\nheartbeat_timeout_ms = 400\nwatchdog_ms = 1000\n" in base
    patient["config"].write_text(
        base.replace("[interlock]\nheartbeat_timeout_ms = 400\nwatchdog_ms = 1000\n", slow),
        encoding="utf-8",
    )
    assert _run(patient, "system-check")[0] == 0
    capsys.readouterr()

    runs_before = _count(room["db"], "SELECT coalesce(max(id), 0) FROM monitoring_runs")
    ended = threading.Event()

    def terminate():
        # Once the new run has committed frames (monitoring under way, not still positioning),
        # rather than after a fixed wait that a loaded machine may spend positioning.
        deadline = time.monotonic() + 120
        while not ended.is_set() and time.monotonic() < deadline:
            frames = _count(
                room["db"],
                "SELECT count(*) FROM monitoring_frames WHERE monitoring_id > ?",
                runs_before,
            )
            if frames > 0:
                break
            time.sleep(0.05)
        handler = handlers.get(signal.SIGTERM)
        assert callable(handler)
        handler(signal.SIGTERM, None)  # as the kernel would deliver it

    timer = threading.Thread(target=terminate, daemon=True)
    timer.start()
    try:
        code, out, err = _run(
            patient,
            "monitor",
            "--plan",
            str(room["plan"]),
            "--yes",
            "--beam-on",
            "60",
            "--json",
            capsys=capsys,
        )
    finally:
        ended.set()
        timer.join(timeout=30)
    assert code == 0, err
    m = json.loads(out)["monitoring"]
    assert m["end"] == "operator_stop"
    with RecordStore.open(room["db"], create=False) as store:
        rec = store.monitoring(m["monitoring_id"])
        assert rec.summary is not None and rec.summary.end.value == "operator_stop"
        assert rec.summary.frames > 0  # stopped while monitoring, not before it began
        assert store.permit_changes(monitoring_id=rec.id)[-1].state.value == "off"
        assert store.verify().ok


def _count(db: Path, query: str, *args: object) -> int:
    """One count from the records database, read-only beside the writer (WAL)."""
    raw = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5.0)
    try:
        return int(raw.execute(query, args).fetchone()[0])
    finally:
        raw.close()
