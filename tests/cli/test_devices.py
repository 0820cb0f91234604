"""``spg devices check`` and the simulators as separate processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from spg.cli import main
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.serial_chair import SerialChair
from spg.room.chair import ChairAxes
from spg.sim.chair import ChairModel
from spg.sim.chair_pty import PtyChairServer
from spg.sim.relay import ModbusRelaySimulator, RelayModule

ONE_CAMERA = """
[[cameras]]
name = "cam1"
station = 1
channel = 0
model = "thesis"
"""


def run_check(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict]:
    status = main(["devices", "check", "--json", *args])
    return status, json.loads(capsys.readouterr().out)


def by_name(report: dict) -> dict[str, dict]:
    return {d["name"]: d for d in report["devices"]}


def test_default_room(capsys: pytest.CaptureFixture[str]) -> None:
    """REQ-DEVICES-CHECK: the fully simulated room; JSON devices list of name/kind/passed/detail."""
    status, report = run_check(capsys)
    devices = by_name(report)
    assert set(devices) == {"chair", "interlock", "cam1", "cam2", "cam3"}
    for entry in report["devices"]:
        assert set(entry) == {"name", "kind", "passed", "detail"}
    assert devices["chair"]["passed"] and devices["chair"]["kind"] == "sim"
    assert devices["interlock"]["passed"], devices["interlock"]["detail"]
    assert "dropped" in devices["interlock"]["detail"]
    assert report["passed"] == all(d["passed"] for d in report["devices"])
    assert status == (0 if report["passed"] else 1)


@pytest.fixture
def real_transports() -> Iterator[tuple[str, int]]:
    with (
        PtyChairServer(ChairModel(start=ChairAxes(x_mm=12.0))) as chair,
        ModbusRelaySimulator(RelayModule(0.2), coil=1, unit=2) as relay,
    ):
        yield chair.path, relay.port


def test_real_transports(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, real_transports: tuple[str, int]
) -> None:
    """The check over the serial chair driver (pty) and the Modbus relay (TCP 127.0.0.1)."""
    chair_path, port = real_transports
    config = tmp_path / "room.toml"
    config.write_text(
        f"""
        [chair]
        kind = "serial"
        port = "{chair_path}"
        [interlock]
        kind = "modbus"
        host = "127.0.0.1"
        port = {port}
        coil = 1
        unit = 2
        {ONE_CAMERA}
        """
    )
    _, report = run_check(capsys, "--config", str(config))
    devices = by_name(report)
    assert devices["chair"]["passed"] and "x +12.00" in devices["chair"]["detail"]
    assert devices["chair"]["kind"] == "serial"
    assert devices["interlock"]["passed"], devices["interlock"]["detail"]
    assert f"modbus 127.0.0.1:{port} unit 2 coil 1" in devices["interlock"]["detail"]


def test_unreachable_devices_fail_with_a_reason(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    config = tmp_path / "room.toml"
    config.write_text(
        f"""
        [chair]
        kind = "serial"
        port = "{tmp_path / "no-such-tty"}"
        [interlock]
        kind = "serial"
        port = "{tmp_path / "no-such-relay"}"
        {ONE_CAMERA}
        """
    )
    status, report = run_check(capsys, "--config", str(config))
    devices = by_name(report)
    assert status == 1 and not report["passed"]
    assert not devices["chair"]["passed"]
    assert "cannot open chair port" in devices["chair"]["detail"]
    assert "cannot open relay port" in devices["interlock"]["detail"]


def test_human_readable_report(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    config = tmp_path / "room.toml"
    config.write_text(ONE_CAMERA)
    main(["devices", "check", "--config", str(config)])
    out = capsys.readouterr().out
    assert "chair" in out and "interlock" in out and "pass" in out


def test_bad_config_is_one_line_exit_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    config = tmp_path / "room.toml"
    config.write_text("[chair]\nprot = 1\n")
    assert main(["devices", "check", "--config", str(config)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f'spg: error: {config}: chair.prot: unknown key for kind = "sim"'


def spawn(*args: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "spg", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def test_sim_chair_process() -> None:
    """REQ-SIM-CHAIR: `spg sim chair` prints the device path and speaks the protocol there."""
    process = spawn("sim", "chair", "--speed-mm-s", "1000")
    try:
        assert process.stdout is not None
        path = process.stdout.readline().strip()
        assert path.startswith("/dev/")
        chair = SerialChair.open(path)
        assert chair.position() == ChairAxes()
        chair.close()
    finally:
        process.terminate()
        process.communicate(timeout=10)


def test_sim_interlock_process() -> None:
    """REQ-SIM-INTERLOCK: `spg sim interlock` serves Modbus TCP on 127.0.0.1 with a watchdog."""
    process = spawn("sim", "interlock", "--port", "0", "--watchdog-ms", "5000")
    try:
        assert process.stdout is not None
        host, port = process.stdout.readline().strip().rsplit(":", 1)
        assert host == "127.0.0.1"
        relay = ModbusRelay(host, int(port), timeout_s=5.0)  # a loaded CI machine answers late
        relay.set(True)
        assert relay.read() is True
        relay.set(False)
        assert relay.read() is False
        relay.close()
    finally:
        process.terminate()
        process.communicate(timeout=10)


def test_a_camera_config_error_is_blamed_on_that_camera_only(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """A glob of cam2 that matches nothing fails cam2; cam1 and cam3 were not tried."""
    (tmp_path / "a.png").write_bytes(b"")
    config = tmp_path / "room.toml"
    config.write_text(
        "".join(
            f"""
            [[cameras]]
            name = "cam{i}"
            station = {i}
            channel = {i - 1}
            kind = "files"
            paths = ["{pattern}"]
            """
            for i, pattern in ((1, "a.png"), (2, "missing-*.png"), (3, "a.png"))
        )
    )
    status, report = run_check(capsys, "--config", str(config))
    devices = by_name(report)
    assert status == 1
    assert "no file matches" in devices["cam2"]["detail"]
    for name in ("cam1", "cam3"):
        assert not devices[name]["passed"]
        assert devices[name]["detail"] == "not tried: the rig did not open (cam2)"
