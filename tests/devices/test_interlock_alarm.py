"""The relay read back while the permit is OFF: a relay closed by someone else is an alarm."""

from __future__ import annotations

import time

import pytest

from spg.devices.interlock import HeartbeatInterlock
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.protocols import PermitChange, PermitState
from spg.errors import StageRefused
from spg.sim.relay import ModbusRelaySimulator, RelayModule, SimulatedRelay
from tests.conftest import FakeClock


def test_a_relay_closed_by_someone_else_is_an_alarm_answered_by_an_open(clock: FakeClock) -> None:
    module = RelayModule(10.0, clock=clock)  # a watchdog that does not interfere
    seen: list[PermitChange] = []
    interlock = HeartbeatInterlock(
        SimulatedRelay(module), clock=clock, on_change=seen.append, start_keeper=False
    )
    interlock.service()
    assert interlock.alarms == 0 and interlock.state is PermitState.OFF
    module.command(True)  # another writer closes the relay
    interlock.service()
    assert module.read() is False  # answered with an open command
    assert interlock.state is PermitState.FAULT and interlock.alarms == 1
    assert seen[-1].reason.startswith("relay alarm: relay simulated relay")
    assert "found CLOSED while SPG holds the permit OFF" in seen[-1].reason
    assert "isolated link" in seen[-1].reason
    for _ in range(3):  # held closed: every read answered, recorded once
        module.command(True)
        interlock.service()
        assert module.read() is False
    assert interlock.alarms == 4 and sum("relay alarm" in c.reason for c in seen) == 1
    interlock.heartbeat()
    with pytest.raises(StageRefused, match="no permit after a relay alarm"):
        interlock.request_permit("patient positioned")
    interlock.close()


def test_no_false_alarm_in_normal_use(clock: FakeClock) -> None:
    module = RelayModule(0.1, clock=clock)
    interlock = HeartbeatInterlock(SimulatedRelay(module), clock=clock, start_keeper=False)
    for _ in range(3):
        interlock.heartbeat()
        interlock.request_permit("go")
        for _ in range(4):
            interlock.heartbeat()
            interlock.service()
            clock.advance(0.02)
        interlock.drop("done")
        for _ in range(4):
            interlock.service()
            clock.advance(0.02)
    assert interlock.alarms == 0 and interlock.state is PermitState.OFF
    interlock.close()


def test_alarm_over_modbus_tcp_from_a_second_client() -> None:
    """A process that reaches the relay port and closes the coil is caught within a refresh."""
    with ModbusRelaySimulator(RelayModule(5.0), coil=1, unit=1) as sim:
        ours = ModbusRelay("127.0.0.1", sim.port, coil=1, unit=1, timeout_s=0.3)
        intruder = ModbusRelay("127.0.0.1", sim.port, coil=1, unit=1, timeout_s=0.3)
        interlock = HeartbeatInterlock(ours, heartbeat_timeout_s=0.1)
        try:
            intruder.set(True)
            deadline = time.monotonic() + 2.0
            while interlock.alarms == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert interlock.alarms >= 1
            time.sleep(0.1)
            assert sim.module.read() is False
            assert interlock.changes[-1].state is PermitState.FAULT
            assert "relay alarm" in " ".join(c.reason for c in interlock.changes)
        finally:
            intruder.close()
            interlock.close()
