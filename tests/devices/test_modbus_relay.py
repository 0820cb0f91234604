"""The Modbus TCP relay driver against the simulated module on 127.0.0.1 (a real pymodbus
server on an ephemeral port); fault tests end in FAULT with the relay open."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from spg.devices.interlock import HeartbeatInterlock, InterlockFault
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.protocols import PermitState, Relay
from spg.errors import DeviceFault, InputError
from spg.sim.relay import ModbusRelaySimulator, RelayModule


@pytest.fixture
def module_sim() -> Iterator[ModbusRelaySimulator]:
    with ModbusRelaySimulator(RelayModule(0.15), coil=3, unit=7) as sim:
        yield sim


def connect(sim: ModbusRelaySimulator) -> ModbusRelay:
    return ModbusRelay("127.0.0.1", sim.port, coil=sim.coil, unit=sim.unit, timeout_s=0.3)


def test_coil_drives_the_relay(module_sim: ModbusRelaySimulator) -> None:
    relay = connect(module_sim)
    assert isinstance(relay, Relay)
    assert relay.description == f"modbus 127.0.0.1:{module_sim.port} unit 7 coil 3"
    assert relay.read() is False
    relay.set(True)
    assert relay.read() is True and module_sim.module.read() is True
    relay.refresh()
    relay.set(False)
    assert relay.read() is False
    relay.close()


def test_module_watchdog_over_tcp(module_sim: ModbusRelaySimulator) -> None:
    """REQ-PERMIT-WATCHDOG: the module opens the relay when the coil is not rewritten."""
    relay = connect(module_sim)
    relay.set(True)
    time.sleep(0.25)
    assert relay.read() is False
    with pytest.raises(DeviceFault, match="reads OPEN while the permit is on"):
        relay.refresh()
    relay.set(True)
    assert relay.read() is False  # latched until an OFF
    relay.set(False)
    relay.set(True)
    assert relay.read() is True
    relay.close()


def test_wrong_coil_is_refused(module_sim: ModbusRelaySimulator) -> None:
    relay = ModbusRelay("127.0.0.1", module_sim.port, coil=4, unit=7, timeout_s=0.3)
    with pytest.raises(DeviceFault, match="refused"):
        relay.set(True)
    with pytest.raises(DeviceFault, match="refused"):
        relay.read()
    relay.close()


def test_no_module_listening() -> None:
    sim = ModbusRelaySimulator()
    sim.start()
    port = sim.port
    sim.stop()
    with pytest.raises(DeviceFault, match="cannot connect"):
        ModbusRelay("127.0.0.1", port, timeout_s=0.2)


def test_bad_parameters() -> None:
    with pytest.raises(InputError, match="coil"):
        ModbusRelay("127.0.0.1", coil=70000)
    with pytest.raises(InputError, match="unit"):
        ModbusRelay("127.0.0.1", unit=0)
    with pytest.raises(InputError, match="timeout_s"):
        ModbusRelay("127.0.0.1", timeout_s=0)
    with pytest.raises(InputError, match="unit"):
        ModbusRelaySimulator(unit=300)


def wait_for(predicate, seconds: float = 2.0) -> bool:
    deadline = time.monotonic() + seconds
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


def test_permit_cycle_over_tcp(module_sim: ModbusRelaySimulator) -> None:
    """Heartbeat keeps the permit (and the 150 ms module watchdog) alive for 0.6 s."""
    with HeartbeatInterlock(connect(module_sim), heartbeat_timeout_s=0.1) as interlock:
        interlock.heartbeat()
        interlock.request_permit("over tcp")
        for _ in range(30):
            interlock.heartbeat()
            time.sleep(0.02)
        assert interlock.state is PermitState.ON and module_sim.module.read() is True
        assert module_sim.module.trips == 0
        interlock.drop("done")
        assert module_sim.module.read() is False


def test_watchdog_expiry_over_tcp(module_sim: ModbusRelaySimulator) -> None:
    """REQ-PERMIT-FAULT-WATCHDOG: the loop stops → FAULT, relay open, clear reason."""
    with HeartbeatInterlock(connect(module_sim), heartbeat_timeout_s=0.1) as interlock:
        interlock.heartbeat()
        interlock.request_permit("over tcp")
        assert wait_for(lambda: interlock.state is PermitState.FAULT)
        assert interlock.changes[-1].reason.startswith("heartbeat missed")
        assert wait_for(lambda: module_sim.module.read() is False)


def test_read_back_mismatch_over_tcp(module_sim: ModbusRelaySimulator) -> None:
    """REQ-PERMIT-FAULT-READBACK"""
    module_sim.module.stick(False)
    with HeartbeatInterlock(connect(module_sim), heartbeat_timeout_s=0.1) as interlock:
        interlock.heartbeat()
        with pytest.raises(InterlockFault, match="read-back mismatch"):
            interlock.request_permit("over tcp")
        assert interlock.state is PermitState.FAULT


def test_broken_link_while_the_permit_is_on(module_sim: ModbusRelaySimulator) -> None:
    """REQ-PERMIT-FAULT-LINK: the module goes away → FAULT; its own watchdog opens the relay."""
    interlock = HeartbeatInterlock(connect(module_sim), heartbeat_timeout_s=0.1)
    interlock.heartbeat()
    interlock.request_permit("over tcp")
    module_sim.stop()

    def beating_until_fault() -> bool:
        interlock.heartbeat()
        return interlock.state is PermitState.FAULT

    assert wait_for(beating_until_fault)
    assert "relay link failed" in interlock.changes[-2].reason or "relay link failed" in (
        interlock.changes[-1].reason
    )
    assert wait_for(lambda: module_sim.module.read() is False)
    interlock.close()
