"""The DCON serial relay driver against the simulated module on a pseudo-terminal."""

from __future__ import annotations

import os
import time
import tty
from collections.abc import Iterator

import pytest

from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import PermitState, Relay
from spg.devices.serial_relay import DconRelay
from spg.errors import DeviceFault, InputError
from spg.sim.relay import DconRelaySimulator, RelayModule


@pytest.fixture
def module_sim() -> Iterator[DconRelaySimulator]:
    with DconRelaySimulator(RelayModule(0.2), address=2, channel=1) as sim:
        yield sim


def test_exact_bytes(module_sim: DconRelaySimulator) -> None:
    """REQ-RELAY-WIRE: the commands the driver sends."""
    relay = DconRelay.open(module_sim.path, address=2, channel=1)
    assert isinstance(relay, Relay)
    assert relay.watchdog_s == pytest.approx(0.2)
    relay.set(True)
    assert relay.read() is True
    relay.refresh()
    relay.set(False)
    assert relay.read() is False
    relay.close()
    time.sleep(0.05)
    assert module_sim.received == [
        b"~022\r",
        b"#021101\r",
        b"$026\r",
        b"~**\r",
        b"~021\r",
        b"#021100\r",
        b"$026\r",
    ]


def test_host_watchdog_safe_mode(module_sim: DconRelaySimulator) -> None:
    relay = DconRelay.open(module_sim.path, address=2, channel=1)
    relay.set(True)
    time.sleep(0.3)
    assert relay.read() is False
    with pytest.raises(DeviceFault, match="safe mode"):
        relay.set(True)
    relay.set(False)  # resets the module status first
    relay.set(True)
    assert relay.read() is True
    relay.close()


def test_module_without_watchdog_is_refused() -> None:
    with DconRelaySimulator(watchdog_enabled=False) as sim:
        with pytest.raises(DeviceFault, match="host watchdog is disabled"):
            DconRelay.open(sim.path)


def test_silent_module() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        with pytest.raises(DeviceFault, match="no reply to '~012' within 50 ms"):
            DconRelay.open(os.ttyname(slave), timeout_s=0.05)
    finally:
        os.close(master)
        os.close(slave)


def test_bad_parameters() -> None:
    with pytest.raises(DeviceFault, match="cannot open relay port"):
        DconRelay.open("/nonexistent/tty")
    with DconRelaySimulator() as sim:
        with pytest.raises(InputError, match="channel"):
            DconRelay.open(sim.path, channel=9)


def test_permit_over_dcon(module_sim: DconRelaySimulator) -> None:
    relay = DconRelay.open(module_sim.path, address=2, channel=1)
    with HeartbeatInterlock(relay, heartbeat_timeout_s=0.1) as interlock:
        interlock.heartbeat()
        interlock.request_permit("dcon")
        for _ in range(25):
            interlock.heartbeat()
            time.sleep(0.02)
        assert interlock.state is PermitState.ON and module_sim.module.read() is True
        deadline = time.monotonic() + 2.0
        while interlock.state is PermitState.ON and time.monotonic() < deadline:
            time.sleep(0.01)
        assert interlock.state is PermitState.FAULT
        while module_sim.module.read() and time.monotonic() < deadline:
            time.sleep(0.01)  # the relay opens just after the state changes
        assert module_sim.module.read() is False
