"""SIGTERM and SIGSTOP of a monitoring process in a configured room, on its own relay (issue 14).

The room is the simulated cameras with the chair on ``spg sim chair``'s pty and the relay on
``spg sim interlock``'s Modbus TCP server (as tests/assembly/test_mixed_room.py), its QA
capabilities those a configured room has (:func:`spg.assembly.qa.configured_qa_environment`):
the monitoring child drives the room's relay through the room's driver, and the check judges it
by reading it back through a driver of its own.  The relay module's own record (its openings
and watchdog trips) is the independent witness here.
"""

from __future__ import annotations

import re
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import pytest

from spg.assembly.devices import sim_chair_model
from spg.assembly.qa import configured_simulator_room, room_relay
from spg.config import SimChairConfig, load_config, parse_config
from spg.sim.chair_pty import PtyChairServer
from spg.sim.relay import DconRelaySimulator, ModbusRelaySimulator, RelayModule
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.context import NoSetup, SceneKind
from spg.workflow.qa import child_faults, process_faults, room_faults
from spg.workflow.qa.environment import QAEnvironment
from spg.workflow.qa.runner import run_qa
from spg.workflow.qa.types import Frequency, QAResult

from .conftest import FAST, ROOM_TOML
from .test_configured import ScriptedPhysicist

ROOM = """
[room]
name = "configured"
[chair]
kind = "serial"
port = "{chair}"
move_timeout_s = 60
{interlock}
heartbeat_timeout_ms = 500
[qa]
phantom_plan = "phantom.txt"
relay_watchdog_ms = {watchdog_ms}
"""
#: The module's watchdog (room for a loaded host on top of the keeper's refreshes).
WATCHDOG_S = 1.0


@dataclass
class Room:
    module: RelayModule
    server: ModbusRelaySimulator | DconRelaySimulator
    sim: SimulatedRoom
    store: RecordStore
    env: QAEnvironment

    def check(self, monkeypatch: pytest.MonkeyPatch, *faults: str) -> QAResult:
        """The configured room's annual fault check with only ``faults`` of its process faults."""
        monkeypatch.setattr(room_faults, "SOFTWARE_FAULTS", ())
        monkeypatch.setattr(room_faults, "PHYSICAL_FAULTS", {})
        monkeypatch.setattr(room_faults, "ROOM_PROCESS_FAULTS", faults)
        ctx = self.sim.context(self.store, Path(self.store.source).parent / "spg-calibrations")
        ctx.setup = NoSetup()
        ctx.asks = ScriptedPhysicist(self.sim)
        self.sim.prepare(SceneKind.SYSTEM_CHECK)  # an empty room until the physicist acts
        run = run_qa(ctx, self.env, Frequency.ANNUAL, tests=("interlock-faults",), tolerances=FAST)
        (result,) = run.results
        return result


MODBUS = '[interlock]\nkind = "modbus"\nhost = "127.0.0.1"\nport = {port}\ncoil = 1\nunit = 2'
SERIAL = '[interlock]\nkind = "serial"\nport = "{port}"\naddress = 3\nchannel = 2'


def _room(
    calibrated_room: Path, directory: Path, module: RelayModule, serial: bool = False
) -> Iterator[Room]:
    served = (
        DconRelaySimulator(module, address=3, channel=2)
        if serial
        else ModbusRelaySimulator(module, coil=1, unit=2)
    )
    with PtyChairServer(sim_chair_model(SimChairConfig())) as chair, served:  # calibrated room's
        shutil.copytree(calibrated_room, directory)
        room = directory / "room.toml"
        interlock = (
            SERIAL.format(port=served.path)
            if isinstance(served, DconRelaySimulator)
            else MODBUS.format(port=served.port)
        )
        room.write_text(
            ROOM_TOML
            + ROOM.format(chair=chair.path, interlock=interlock, watchdog_ms=1000 * WATCHDOG_S),
            encoding="utf-8",
        )
        sim, env = configured_simulator_room(load_config(room))
        try:
            assert env.placed_phantom is not None
            with RecordStore.open(directory / "spg-records.sqlite") as store:
                yield Room(module, served, sim, store, env)
        finally:
            sim.close()


@pytest.fixture
def room(calibrated_room: Path, tmp_path: Path) -> Iterator[Room]:
    yield from _room(calibrated_room, tmp_path / "room", RelayModule(WATCHDOG_S))


@pytest.fixture
def stuck_room(calibrated_room: Path, tmp_path: Path) -> Iterator[Room]:
    """A relay whose contact does not open when commanded (it would, ten seconds later)."""
    yield from _room(calibrated_room, tmp_path / "room", RelayModule(WATCHDOG_S, open_delay_s=10))


def test_sigterm_and_sigstop_drive_the_rooms_relay_and_are_judged_by_its_read_back(
    room: Room, monkeypatch: pytest.MonkeyPatch
) -> None:
    relay = room.env.room_relay
    assert relay is not None and relay.shared and relay.watchdog_s == WATCHDOG_S
    faults = room.check(monkeypatch, *process_faults.CHILD_FAULTS)
    assert faults.passed, faults.detail
    assert "2 of 2 faults ended with the beam off" in faults.detail
    assert "monitoring-sigterm pass (relay open " in faults.detail
    assert "monitoring-sigstop pass (module watchdog opened the relay " in faults.detail
    # The module's own record agrees: one watchdog trip (SIGSTOP), and SPG's own command at
    # SIGTERM, every time the permit came on (twice, one child after the other).
    assert room.module.trips == 1
    assert len(room.module.opened_at()) == 2 and not room.module.contact()


@pytest.fixture
def serial_room(calibrated_room: Path, tmp_path: Path) -> Iterator[Room]:
    """The relay a DCON module on a serial port (a pty): its port cannot be shared."""
    yield from _room(calibrated_room, tmp_path / "room", RelayModule(WATCHDOG_S), serial=True)


def test_a_serial_relay_is_handed_over_and_read_back_after_the_child(
    serial_room: Room, monkeypatch: pytest.MonkeyPatch
) -> None:
    relay = serial_room.env.room_relay
    assert relay is not None and not relay.shared
    faults = serial_room.check(monkeypatch, *process_faults.CHILD_FAULTS)
    assert faults.passed, faults.detail
    assert "monitoring-sigterm pass (the process ended " in faults.detail
    assert "monitoring-sigstop pass (the relay read open 1250 ms after SIGSTOP" in faults.detail
    # The module's own record: its watchdog opened it at SIGSTOP, SPG's command at SIGTERM; a
    # case retried on a slow host ("N attempt(s) repeated") opened it once more per try.
    repeats = sum(int(n) for n in re.findall(r"(\d+) attempt\(s\) repeated", faults.detail))
    assert 1 <= serial_room.module.trips <= 1 + repeats
    assert len(serial_room.module.opened_at()) == 2 + repeats


def test_a_relay_that_does_not_open_fails_sigterm(
    stuck_room: Room, monkeypatch: pytest.MonkeyPatch
) -> None:
    started = time.monotonic()
    faults = stuck_room.check(monkeypatch, "monitoring-sigterm")
    assert faults.status == "failed" and faults.value == 1.0, faults.detail
    assert "monitoring-sigterm: the relay never opened" in faults.detail
    assert time.monotonic() - started < 60.0


def test_a_relay_that_cannot_be_reached_fails_both_cases_naming_it(
    room: Room, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert isinstance(room.server, ModbusRelaySimulator)
    room.server.stop()  # the module switched off: nothing answers
    faults = room.check(monkeypatch, *process_faults.CHILD_FAULTS)
    assert faults.status == "failed" and faults.value == 2.0, faults.detail
    for fault in process_faults.CHILD_FAULTS:
        assert f"{fault}: the monitoring process could not start: modbus 127.0.0.1:" in (
            faults.detail
        )


def test_which_relays_a_monitoring_process_can_share() -> None:
    modbus = room_relay(parse_config({"interlock": {"kind": "modbus", "host": "10.0.0.5"}}))
    assert modbus is not None and modbus.shared and modbus.watchdog_s is None
    assert modbus.description == "modbus 10.0.0.5:502 unit 1 coil 0"
    assert room_relay(parse_config({})) is None  # in-process: no other process reaches it
    serial = room_relay(parse_config({"interlock": {"kind": "serial", "port": "/dev/ttyUSB0"}}))
    assert serial is not None and not serial.shared
    # An in-process relay: nothing of the room is touched, the cases say what is missing.
    setup = process_faults.ProcessFaultSetup(
        None,
        {},
        None,
        (),
        None,
        None,
        None,
        None,  # type: ignore[arg-type]
    )
    out = process_faults.run_process_faults(setup, process_faults.CHILD_FAULTS)
    assert [f for f, _, _ in out] == list(process_faults.CHILD_FAULTS)
    for _, why, note in out:
        assert 'kind = "modbus"' in why and not note


@pytest.mark.parametrize(("stalls", "passed"), [(0, True), (2, True), (3, False)])
def test_a_child_held_on_the_hosts_load_before_the_signal_is_tried_again(
    monkeypatch: pytest.MonkeyPatch, stalls: int, passed: bool
) -> None:
    judged: list[int] = []

    @dataclass
    class Judged:  # a child whose run the host held before the signal, ``stalls`` times
        n: int

        def go(self) -> None: ...

        def close(self) -> None: ...

        def judge(self, fault: str) -> tuple[str, str]:
            judged.append(self.n)
            if self.n < stalls:
                return f"{child_faults.HOST_STALLED}: end fault 3 frame 4 is 300.1 ms old", ""
            return "", "relay open 20 ms after SIGTERM"

    started = iter(range(1, 10))
    monkeypatch.setattr(
        process_faults.Child, "start", classmethod(lambda cls, *a, **k: Judged(next(started)))
    )
    children = {"monitoring-sigterm": Judged(0)}
    setup = SimpleNamespace(serve_relay=None)
    why, note = process_faults._judge_child(
        children,  # type: ignore[arg-type]
        "monitoring-sigterm",
        setup,  # type: ignore[arg-type]
        Path(),
        Path(),
    )
    assert judged == list(range(min(stalls + 1, 3)))
    assert (why == "") is passed and (why.startswith(child_faults.HOST_STALLED)) is not passed
    if passed and stalls:
        assert note.endswith(f"; {stalls} attempt(s) repeated: the host was too slow")
