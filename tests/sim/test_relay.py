"""The simulated relay module's watchdog (docs/INTERLOCK.md)."""

from __future__ import annotations

import pytest

from spg.devices.protocols import Relay
from spg.errors import DeviceFault, InputError
from spg.sim.relay import DconRelaySimulator, RelayModule, SimulatedRelay
from tests.conftest import FakeClock


def test_watchdog_trips_and_latches(clock: FakeClock) -> None:
    module = RelayModule(0.1, clock=clock)
    module.command(True)
    clock.advance(0.06)
    module.refresh()
    clock.advance(0.06)
    assert module.read() is True  # refreshed in time
    clock.advance(0.11)
    assert module.read() is False and module.tripped and module.trips == 1
    module.command(True)
    module.refresh()
    assert module.read() is False  # a tripped module ignores ON
    module.command(False)
    assert not module.tripped
    module.command(True)
    assert module.read() is True


def test_refresh_never_closes_an_open_relay(clock: FakeClock) -> None:
    module = RelayModule(0.1, clock=clock)
    module.refresh()
    assert module.read() is False


def test_clear_trip_keeps_the_relay_open(clock: FakeClock) -> None:
    module = RelayModule(0.1, clock=clock)
    module.command(True)
    clock.advance(0.2)
    module.clear_trip()
    assert not module.tripped and module.read() is False


def test_stuck_contact(clock: FakeClock) -> None:
    module = RelayModule(0.1, clock=clock)
    module.stick(True)
    module.command(False)
    assert module.read() is True
    module.stick(None)
    assert module.read() is False


def test_in_process_relay_is_a_relay(clock: FakeClock) -> None:
    relay = SimulatedRelay(RelayModule(0.1, clock=clock))
    assert isinstance(relay, Relay)
    assert "in-process" in relay.description
    relay.set(True)
    assert relay.read() is True
    relay.close()
    with pytest.raises(DeviceFault, match="closed"):
        relay.read()


def test_bad_watchdog_rejected() -> None:
    with pytest.raises(InputError, match="watchdog_s"):
        RelayModule(0.0)


def test_dcon_answers(clock: FakeClock) -> None:
    """The DCON subset, command by command (no serial line needed)."""
    sim = DconRelaySimulator(RelayModule(0.5, clock=clock), address=0x1A, channel=3)
    assert sim.answer("~1A2") == "!1A105"
    assert sim.answer("#1A1301") == ">"
    assert sim.answer("$1A6") == "!080000"
    assert sim.answer("#1A1201") == "?1A"  # another channel
    assert sim.answer("#021301") is None  # another module
    assert sim.answer("XYZ") is None
    clock.advance(0.6)
    assert sim.answer("$1A6") == "!000000"
    assert sim.answer("#1A1301") == "!"  # safe mode
    assert sim.answer("~1A1") == "!1A"
    assert sim.answer("#1A1301") == ">"
    assert sim.answer("~**") is None
