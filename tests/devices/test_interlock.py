"""The fail-safe beam permit (docs/INTERLOCK.md): deterministic tests on a fake clock with the
in-process simulated relay, plus one run of the real keeper thread."""

from __future__ import annotations

import time

import pytest

from spg.devices.interlock import HeartbeatInterlock, InterlockFault
from spg.devices.protocols import Interlock, PermitChange, PermitState
from spg.errors import DeviceFault, InputError, StageRefused
from spg.sim.relay import RelayModule, SimulatedRelay
from tests.conftest import FakeClock


def make(clock: FakeClock, watchdog_s: float = 0.1, **kwargs):
    module = RelayModule(watchdog_s, clock=clock)
    relay = SimulatedRelay(module)
    seen: list[PermitChange] = []
    interlock = HeartbeatInterlock(
        relay,
        clock=clock,
        wall_clock=lambda: 1.7e9 + clock.now,
        on_change=seen.append,
        start_keeper=False,
        **kwargs,
    )
    return interlock, module, seen


def raise_permit(interlock: HeartbeatInterlock) -> PermitChange:
    interlock.heartbeat()
    return interlock.request_permit("patient positioned")


def test_starts_off_with_the_relay_open(clock: FakeClock) -> None:
    """REQ-PERMIT-DEFAULT: nothing raises the permit by default."""
    interlock, module, seen = make(clock)
    assert isinstance(interlock, Interlock)
    assert interlock.state is PermitState.OFF
    assert module.read() is False
    assert [c.state for c in interlock.changes] == [PermitState.OFF]
    assert seen == list(interlock.changes)
    for _ in range(5):
        interlock.heartbeat()
        interlock.service()
        clock.advance(0.02)
    assert interlock.state is PermitState.OFF and module.read() is False


def test_request_needs_a_reason_and_a_fresh_heartbeat(clock: FakeClock) -> None:
    interlock, module, _ = make(clock)
    with pytest.raises(StageRefused, match="reason"):
        interlock.request_permit("  ")
    with pytest.raises(StageRefused, match=r"no heartbeat within 100 ms \(last never"):
        interlock.request_permit("go")
    interlock.heartbeat()
    clock.advance(0.15)
    with pytest.raises(StageRefused, match="last 150 ms ago"):
        interlock.request_permit("go")
    assert interlock.state is PermitState.OFF and module.read() is False


def test_request_raises_the_permit_and_records_it(clock: FakeClock) -> None:
    """REQ-PERMIT-RECORD: every change is time-stamped and returned to the caller."""
    interlock, module, seen = make(clock)
    change = raise_permit(interlock)
    assert change == PermitChange(
        1.7e9 + clock.now, PermitState.ON, "requested: patient positioned"
    )
    assert interlock.state is PermitState.ON and module.read() is True
    assert interlock.changes[-1] == change and seen[-1] == change
    with pytest.raises(StageRefused, match="already on"):
        interlock.request_permit("again")


def test_heartbeat_keeps_the_permit_and_the_module_watchdog_alive(clock: FakeClock) -> None:
    interlock, module, _ = make(clock)
    raise_permit(interlock)
    for _ in range(50):  # 1.5 s, far beyond the 100 ms module watchdog
        clock.advance(0.03)
        assert interlock.heartbeat() is PermitState.ON
        interlock.service()
    assert module.read() is True and module.trips == 0


def test_missed_heartbeat_drops_the_permit(clock: FakeClock) -> None:
    """REQ-PERMIT-HEARTBEAT: a heartbeat older than the timeout drops the permit."""
    interlock, module, seen = make(clock)
    raise_permit(interlock)
    clock.advance(0.09)
    interlock.service()
    assert interlock.state is PermitState.ON
    clock.advance(0.03)
    interlock.service()
    assert interlock.state is PermitState.FAULT
    assert module.read() is False
    assert seen[-1].state is PermitState.FAULT
    assert seen[-1].reason == "heartbeat missed: last 120 ms ago, limit 100 ms"
    assert interlock.heartbeat() is PermitState.FAULT


def test_fault_is_never_cleared_by_a_heartbeat_or_retry(clock: FakeClock) -> None:
    """REQ-PERMIT-LATCH: only an explicit, recorded request raises the permit again."""
    interlock, module, _ = make(clock)
    raise_permit(interlock)
    clock.advance(0.2)
    interlock.service()
    for _ in range(10):
        interlock.heartbeat()
        interlock.service()
        clock.advance(0.02)
    assert interlock.state is PermitState.FAULT and module.read() is False
    change = raise_permit(interlock)
    assert change.state is PermitState.ON and module.read() is True


def test_read_back_mismatch_is_a_fault(clock: FakeClock) -> None:
    """REQ-PERMIT-READBACK: commanded closed, reads open → FAULT."""
    interlock, module, _ = make(clock)
    raise_permit(interlock)
    module.stick(False)
    interlock.heartbeat()
    interlock.service()
    assert interlock.state is PermitState.FAULT
    assert "read-back mismatch" in interlock.changes[-1].reason
    with pytest.raises(InterlockFault, match="commanded CLOSED but reads OPEN") as info:
        raise_permit(interlock)
    assert info.value.change.state is PermitState.FAULT


def test_welded_relay_is_reported_loudly(clock: FakeClock) -> None:
    interlock, module, _ = make(clock)
    raise_permit(interlock)
    module.stick(True)
    with pytest.raises(
        InterlockFault, match=r"still reads CLOSED .* open the interlock chain by hand"
    ):
        interlock.drop("treatment complete")
    assert interlock.state is PermitState.FAULT
    reasons = [c.reason for c in interlock.changes[-2:]]
    assert reasons[0] == "dropped: treatment complete" and "still reads CLOSED" in reasons[1]


def test_a_relay_that_reads_closed_at_start_leaves_a_fault(clock: FakeClock) -> None:
    module = RelayModule(0.1, clock=clock)
    module.stick(True)
    interlock = HeartbeatInterlock(SimulatedRelay(module), clock=clock, start_keeper=False)
    assert interlock.state is PermitState.FAULT
    assert "still reads CLOSED" in interlock.changes[-1].reason


class BrokenRelay(SimulatedRelay):
    """A relay whose link fails on demand, or whose driver has a bug."""

    fail: type[Exception] | None = None

    def refresh(self) -> None:
        if self.fail is not None:
            raise self.fail("link down")
        super().refresh()


@pytest.mark.parametrize(
    ("error", "reason"),
    [(DeviceFault, "relay link failed: link down"), (RuntimeError, "permit keeper failed")],
)
def test_link_failure_or_driver_bug_drops_the_permit(clock, error, reason) -> None:
    relay = BrokenRelay(RelayModule(0.1, clock=clock))
    interlock = HeartbeatInterlock(relay, clock=clock, start_keeper=False)
    raise_permit(interlock)
    relay.fail = error
    interlock.heartbeat()
    interlock.service()
    assert interlock.state is PermitState.FAULT
    assert reason in interlock.changes[-1].reason
    assert relay.module.read() is False


def test_drop_is_always_recorded(clock: FakeClock) -> None:
    interlock, module, _ = make(clock)
    raise_permit(interlock)
    change = interlock.drop("patient moved 2.3 mm")
    assert change.state is PermitState.OFF and change.reason == "dropped: patient moved 2.3 mm"
    assert module.read() is False
    again = interlock.drop("operator stop")
    assert again.state is PermitState.OFF and interlock.changes[-1] == again


def test_close_drops_and_refuses_later_requests(clock: FakeClock) -> None:
    interlock, module, _ = make(clock)
    raise_permit(interlock)
    interlock.close()
    assert interlock.state is PermitState.OFF and module.read() is False
    assert interlock.changes[-1].reason == "dropped: interlock closed"
    with pytest.raises(StageRefused, match="closed"):
        raise_permit(interlock)
    interlock.close()  # idempotent


def test_module_watchdog_opens_the_relay_when_spg_dies(clock: FakeClock) -> None:
    """REQ-PERMIT-CRASH: no keeper, no refresh → the module opens the relay by itself and a
    later refresh cannot close it again."""
    interlock, module, _ = make(clock)
    raise_permit(interlock)
    # SPG "crashes": nothing calls service() any more.
    clock.advance(0.11)
    assert module.read() is False and module.tripped
    interlock.relay.refresh()
    assert module.read() is False
    interlock.relay.set(True)  # a stray close command is ignored until an OFF clears the trip
    assert module.read() is False


def test_bad_settings_rejected(clock: FakeClock) -> None:
    with pytest.raises(InputError, match="heartbeat_timeout_s"):
        make(clock, heartbeat_timeout_s=0.0)
    with pytest.raises(InputError, match="refresh_period_s"):
        make(clock, refresh_period_s=0.5)


def test_keeper_thread_drops_the_permit_when_the_loop_stops() -> None:
    """REQ-PERMIT-HEARTBEAT with the real keeper thread and clock."""
    relay = SimulatedRelay(RelayModule(0.5))
    with HeartbeatInterlock(relay, heartbeat_timeout_s=0.1) as interlock:
        interlock.heartbeat()
        interlock.request_permit("thread test")
        for _ in range(10):
            interlock.heartbeat()
            time.sleep(0.02)
        assert interlock.state is PermitState.ON and relay.read() is True
        deadline = time.monotonic() + 2.0
        while interlock.state is PermitState.ON and time.monotonic() < deadline:
            time.sleep(0.01)
        assert interlock.state is PermitState.FAULT
        assert relay.read() is False
        assert interlock.changes[-1].reason.startswith("heartbeat missed")


def test_records_are_passed_on_outside_the_relay_lock(clock: FakeClock) -> None:
    """A slow record store must not hold up the keeper's refresh (the module would trip)."""
    locked: list[bool] = []
    holder: list[HeartbeatInterlock] = []

    def on_change(change: PermitChange) -> None:
        if holder:
            locked.append(holder[0]._relay_lock.locked())

    interlock = HeartbeatInterlock(
        SimulatedRelay(RelayModule(0.1, clock=clock)),
        clock=clock,
        start_keeper=False,
        on_change=on_change,
    )
    holder.append(interlock)
    raise_permit(interlock)
    interlock.drop("done")
    assert locked and not any(locked)


class _LateInterlock:
    """A stand-in interlock whose permit drops ``drop_s`` after the last heartbeat once the
    check has read the relay back (i.e. stopped the heartbeat)."""

    heartbeat_timeout_s = 0.2
    refresh_period_s = 0.05

    def __init__(self, drop_s: float) -> None:
        import time as _time

        from spg.devices.protocols import PermitState as _State

        self._time, self._state_on, self._off = _time, _State.ON, _State.OFF
        self.drop_s, self.last, self.on, self.released = drop_s, 0.0, False, False
        self.relay = type("R", (), {"description": "fake relay"})()

    @property
    def state(self):  # type: ignore[no-untyped-def]
        if self.on and self.released and self._time.monotonic() - self.last >= self.drop_s:
            self.on = False
        return self._state_on if self.on else self._off

    def heartbeat(self):  # type: ignore[no-untyped-def]
        self.last = self._time.monotonic()
        return self.state

    def request_permit(self, _reason: str) -> None:
        self.on = True

    def read_back(self) -> bool:
        on = self.state is self._state_on
        self.released = True
        return on

    def close(self) -> None:
        pass


@pytest.mark.parametrize(("drop_s", "passed"), [(0.0, True), (0.6, False)])
def test_devices_check_holds_the_drop_to_timeout_plus_keeper_period(
    drop_s: float, passed: bool
) -> None:
    """A permit that drops later than timeout + keeper period is a failure, not a pass."""
    from spg.config import default_config
    from spg.devices.check import _check_interlock

    fake = _LateInterlock(drop_s)
    result = _check_interlock(default_config(), lambda _cfg: fake)  # type: ignore[arg-type,return-value]
    assert result.passed is passed, result.detail
    assert "limit 250.0 ms: timeout 200.0 ms + keeper period 50.0 ms" in result.detail
    if not passed:
        assert result.detail.endswith("too late")
