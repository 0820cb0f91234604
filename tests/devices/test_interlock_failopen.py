"""Fail-open paths of the beam permit (safety review): the relay is opened before anyone is
told, whatever the record callback or the relay driver raises."""

from __future__ import annotations

import pytest

from spg.devices.interlock import HeartbeatInterlock, InterlockFault
from spg.devices.protocols import PermitChange, PermitState
from spg.sim.relay import RelayModule, SimulatedRelay
from tests.conftest import FakeClock


def _raised(clock: FakeClock, relay: SimulatedRelay, on_change=None) -> HeartbeatInterlock:
    interlock = HeartbeatInterlock(relay, clock=clock, start_keeper=False, on_change=on_change)
    interlock.heartbeat()
    interlock.request_permit("patient positioned")
    assert relay.module.read() is True
    return interlock


@pytest.mark.parametrize("how", ["drop", "missed heartbeat"])
def test_the_relay_is_open_before_the_record_callback_hears_of_the_drop(clock, how) -> None:
    """Beam off first, then the records: a slow record store must not delay the beam-off."""
    module = RelayModule(0.5, clock=clock)  # still closed when the heartbeat is missed
    seen: list[tuple[PermitState, bool]] = []

    def on_change(change: PermitChange) -> None:
        seen.append((change.state, module.read()))

    interlock = _raised(clock, SimulatedRelay(module), on_change)
    seen.clear()
    if how == "drop":
        interlock.drop("done")
    else:
        clock.advance(0.15)
        interlock.service()
    assert seen and all(state is not PermitState.ON and not closed for state, closed in seen)


@pytest.mark.parametrize("how", ["drop", "missed heartbeat"])
def test_a_failing_record_callback_does_not_keep_the_relay_closed(clock, how) -> None:
    module = RelayModule(0.5, clock=clock)
    armed: list[bool] = []

    def on_change(change: PermitChange) -> None:
        if armed:
            raise RuntimeError("record store down")

    interlock = _raised(clock, SimulatedRelay(module), on_change)
    armed.append(True)
    with pytest.raises(RuntimeError, match="record store down"):
        if how == "drop":
            interlock.drop("done")
        else:
            clock.advance(0.15)
            interlock._service()
    assert interlock.state is not PermitState.ON
    assert module.read() is False  # opened by SPG, not left to the module watchdog


class _BrokenRelay(SimulatedRelay):
    """A driver that raises something other than DeviceFault (a bug, an unwrapped library
    error) once ``broken`` is set."""

    broken = False

    def read(self) -> bool:
        if self.broken:
            raise RuntimeError("driver bug")
        return super().read()


def test_a_relay_raising_an_unexpected_exception_still_gets_the_open_command(clock) -> None:
    relay = _BrokenRelay(RelayModule(0.1, clock=clock))
    interlock = _raised(clock, relay)
    relay.broken = True
    interlock.service()  # never raises: the keeper must survive
    assert interlock.state is PermitState.FAULT
    assert relay.module.read() is False
    assert "RuntimeError: driver bug" in interlock.changes[-1].reason


def test_drop_with_an_unexpected_relay_exception_is_an_interlock_fault(clock) -> None:
    relay = _BrokenRelay(RelayModule(0.1, clock=clock))
    interlock = _raised(clock, relay)
    relay.broken = True
    with pytest.raises(InterlockFault, match="driver bug"):
        interlock.drop("done")
    assert interlock.state is PermitState.FAULT
    assert relay.module.read() is False


def test_close_releases_the_link_even_when_the_relay_misbehaves(clock) -> None:
    relay = _BrokenRelay(RelayModule(0.1, clock=clock))
    interlock = _raised(clock, relay)
    relay.broken = True
    with pytest.raises(InterlockFault):
        interlock.close()
    assert relay._closed and relay.module.read() is False
