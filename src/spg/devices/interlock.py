"""The fail-safe beam permit (§7.1: SPG talks to the interlock through a relay; §8.5: the beam is
switched off as soon as the patient moves).  Design notes: docs/INTERLOCK.md.

Two watchdogs keep the permit honest:

1. **In SPG** — :class:`HeartbeatInterlock` keeps the relay closed only while the monitoring loop
   calls :meth:`~HeartbeatInterlock.heartbeat` (a time stamp; no I/O) at least every
   ``heartbeat_timeout_s`` (100 ms by default).  A keeper thread checks the heartbeat every
   quarter of that time and, while it is fresh, refreshes the relay module and reads the relay
   back.  A stale heartbeat, a link error or a read-back mismatch drops the permit (state
   FAULT).
2. **In the relay module** — the module opens the relay by itself when it is not refreshed within
   its own watchdog time, so a crash of SPG, a hung interpreter or a broken cable also drops
   the permit, and a module that tripped does not close again on a refresh.

While the permit is OFF the keeper keeps reading the relay back.  A relay found CLOSED after SPG
commanded it open — someone else reached the relay module (Modbus has no authentication) — is an
**alarm**: recorded as a FAULT change (so the record and the operator see it), answered at once
with an open command, and latched: no permit is granted by this interlock afterwards.

The permit is raised only by :meth:`~HeartbeatInterlock.request_permit` — an explicit request
with a reason, accepted only with a fresh heartbeat and after the relay has been seen to open and
close on command.  Nothing in this module ever calls it: not the constructor, not the keeper,
not a retry.  Every change is time-stamped, kept in :attr:`~HeartbeatInterlock.changes`, passed
to ``on_change`` and returned to the caller for the record store.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable

from spg.devices.protocols import PermitChange, PermitState, Relay
from spg.errors import DeviceFault, InputError, StageRefused, describe_exception

__all__ = ["DEFAULT_HEARTBEAT_TIMEOUT_S", "HeartbeatInterlock", "InterlockFault"]

DEFAULT_HEARTBEAT_TIMEOUT_S = 0.1


class InterlockFault(DeviceFault):
    """The permit was dropped because of a fault; ``change`` is the recorded change."""

    def __init__(self, message: str, change: PermitChange) -> None:
        super().__init__(message)
        self.change = change


class HeartbeatInterlock:
    """The beam permit on a :class:`~spg.devices.protocols.Relay`, refreshed by a heartbeat.

    Parameters
    ----------
    relay : Relay
        The permit relay (module with its own watchdog).
    heartbeat_timeout_s : float
        The permit drops when :meth:`heartbeat` is older than this (default 0.1 s).
    refresh_period_s : float, optional
        How often the keeper thread checks the heartbeat and refreshes the relay; a quarter of
        the timeout by default.
    clock : callable, optional
        Monotonic seconds (for timeouts).
    wall_clock : callable, optional
        Seconds since the epoch (for the change records).
    on_change : callable, optional
        Called with every :class:`PermitChange`, from the calling or the keeper thread.
    start_keeper : bool
        Start the keeper thread (default).  Tests with a fake clock pass False and call
        :meth:`service` themselves.

    Notes
    -----
    At construction the relay is commanded open and read back; a relay that does not read open
    leaves the interlock in FAULT.  The keeper thread is a daemon: if the process dies the module
    watchdog opens the relay.
    """

    def __init__(
        self,
        relay: Relay,
        *,
        heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S,
        refresh_period_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        on_change: Callable[[PermitChange], None] | None = None,
        start_keeper: bool = True,
    ) -> None:
        if not 0.0 < heartbeat_timeout_s <= 10.0:
            raise InputError(
                f"must be within (0, 10] s, got {heartbeat_timeout_s}", field="heartbeat_timeout_s"
            )
        period = heartbeat_timeout_s / 4.0 if refresh_period_s is None else refresh_period_s
        if not 0.0 < period <= heartbeat_timeout_s:
            raise InputError(
                f"must be within (0, heartbeat_timeout_s], got {period}", field="refresh_period_s"
            )
        self.relay = relay
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.refresh_period_s = float(period)
        self._clock = clock
        self._wall_clock = wall_clock
        self._on_change = on_change
        self._state_lock = threading.Lock()
        self._relay_lock = threading.Lock()
        self._state = PermitState.OFF
        self._changes: list[PermitChange] = []
        self._last_beat: float | None = None
        self._closed = threading.Event()
        self._commanded_open = False  # the relay was commanded open and read back open
        self._alarm: str | None = None  # latched: the relay was closed by someone else
        self.alarms = 0
        self._record(PermitState.OFF, f"interlock opened on {relay.description}")
        with self._relay_lock:
            problem = self._open_and_verify()
        if problem is not None:
            self._record(PermitState.FAULT, problem)
        self._keeper = threading.Thread(target=self._keep, name="permit-keeper", daemon=True)
        if start_keeper:
            self._keeper.start()

    # -- records -------------------------------------------------------------------------------

    def _record(self, state: PermitState, reason: str, *, notify: bool = True) -> PermitChange:
        change = PermitChange(time_s=self._wall_clock(), state=state, reason=reason)
        with self._state_lock:
            self._state = state
            self._changes.append(change)
        if notify:
            self._notify(change)
        return change

    def _notify(self, change: PermitChange) -> None:
        # Never called with the relay lock held: a slow record store must not delay the
        # keeper's refresh (the module watchdog would trip).
        if self._on_change is not None:
            self._on_change(change)

    @property
    def state(self) -> PermitState:
        """OFF, ON or FAULT."""
        return self._state

    @property
    def changes(self) -> tuple[PermitChange, ...]:
        """Every change so far, oldest first."""
        with self._state_lock:
            return tuple(self._changes)

    # -- relay I/O (caller holds _relay_lock) -------------------------------------------------

    def _open_and_verify(self) -> str | None:
        """Command the relay open and read it back; a sentence describing a failure, or None."""
        self._commanded_open = False
        try:
            self.relay.set(False)
            closed = self.relay.read()
        except Exception as exc:  # a driver bug must not skip the open command's verdict
            return f"relay {self.relay.description} did not open on command: {_describe(exc)}"
        if closed:
            return (
                f"relay {self.relay.description} still reads CLOSED after the OFF command — "
                "open the interlock chain by hand"
            )
        self._commanded_open = True
        return None

    def _fault(self, reason: str) -> InterlockFault:
        """Drop to FAULT, open the relay and return the exception describing it.

        The state changes before the relay I/O (the keeper stops refreshing at once) and the
        changes are passed to ``on_change`` only after the relay was commanded open: beam off
        first, then the records, so a slow or failing record store cannot delay the beam-off.
        """
        changes = [self._record(PermitState.FAULT, reason, notify=False)]
        with self._relay_lock:
            problem = self._open_and_verify()
        if problem is not None:
            changes.append(self._record(PermitState.FAULT, problem, notify=False))
            reason = f"{reason}; {problem}"
        for change in changes:
            self._notify(change)
        return InterlockFault(f"beam permit dropped: {reason}", changes[-1])

    # -- the API used by the monitoring loop ---------------------------------------------------

    def read_back(self) -> bool:
        """Read the relay now (True = closed), serialised with the keeper's I/O.

        Raises
        ------
        DeviceFault
            The relay cannot be read.
        """
        with self._relay_lock:
            return self.relay.read()

    def heartbeat(self) -> PermitState:
        """Refresh the permit (a time stamp, no I/O); returns the present state."""
        self._last_beat = self._clock()
        return self._state

    def request_permit(self, reason: str) -> PermitChange:
        """Raise the permit: the only way it is ever raised.

        Parameters
        ----------
        reason : str
            Why, for the record (e.g. "patient positioned, operator Smith").

        Returns
        -------
        PermitChange
            The recorded change to ON.

        Raises
        ------
        StageRefused
            No reason given, already on, closed, or no fresh heartbeat (start the monitoring loop
            first).
        InterlockFault
            The relay did not open and close on command; the permit is in FAULT.
        """
        if not reason.strip():
            raise StageRefused("a permit request needs a reason for the record")
        if self._closed.is_set():
            raise StageRefused("the interlock is closed")
        if self._alarm is not None:
            raise StageRefused(
                f"no permit after a relay alarm ({self._alarm}): check who else reaches the "
                "relay module, then start SPG again"
            )
        with self._relay_lock:
            if self._state is PermitState.ON:
                raise StageRefused("the beam permit is already on")
            beat = self._last_beat
            age = None if beat is None else self._clock() - beat
            if age is None or age > self.heartbeat_timeout_s:
                seen = "never" if age is None else f"{age * 1000:.0f} ms ago"
                raise StageRefused(
                    f"no heartbeat within {self.heartbeat_timeout_s * 1000:.0f} ms (last {seen}): "
                    "the monitoring loop must be running before the permit is requested"
                )
            problem = self._open_and_verify()
            if problem is None:
                self._commanded_open = False
                try:
                    self.relay.set(True)
                    if not self.relay.read():
                        problem = (
                            f"read-back mismatch: relay {self.relay.description} commanded "
                            "CLOSED but reads OPEN"
                        )
                except Exception as exc:  # whatever the driver raises: open it again below
                    problem = (
                        f"relay {self.relay.description} did not close on command: {_describe(exc)}"
                    )
            if problem is None:
                change = self._record(PermitState.ON, f"requested: {reason}", notify=False)
        if problem is None:
            self._notify(change)
            return change
        raise self._fault(f"permit request refused: {problem}")

    def drop(self, reason: str) -> PermitChange:
        """Drop the permit now (always recorded, even when it was already off).

        Raises
        ------
        InterlockFault
            The relay does not read open afterwards (state FAULT); ``change`` is recorded.
        """
        state = PermitState.FAULT if self._state is PermitState.FAULT else PermitState.OFF
        change = self._record(state, f"dropped: {reason}", notify=False)
        with self._relay_lock:
            problem = self._open_and_verify()
        fault = None if problem is None else self._record(PermitState.FAULT, problem, notify=False)
        self._notify(change)  # beam off first, then the records (see _fault)
        if fault is not None:
            self._notify(fault)
            raise InterlockFault(f"beam permit drop: {problem}", fault)
        return change

    def close(self) -> None:
        """Drop the permit, stop the keeper and release the relay."""
        if self._closed.is_set():
            return
        try:
            if self._state is PermitState.ON:
                self.drop("interlock closed")
        finally:
            self._closed.set()
            if self._keeper.is_alive() and threading.current_thread() is not self._keeper:
                self._keeper.join(timeout=2.0)
            with self._relay_lock:
                self._open_and_verify()
                # The link is going away anyway; the module watchdog opens the relay.
                with contextlib.suppress(Exception):
                    self.relay.close()

    def __enter__(self) -> HeartbeatInterlock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the keeper thread ---------------------------------------------------------------------

    def _keep(self) -> None:
        while not self._closed.wait(self.refresh_period_s):
            self.service()

    def service(self) -> None:
        """One keeper step: check the heartbeat, refresh and read back the relay.

        The keeper thread calls it every ``refresh_period_s``; it never raises — whatever goes
        wrong drops the permit to FAULT.
        """
        try:
            self._service()
        except Exception as exc:  # the keeper must never die with the permit on
            self._fault(f"permit keeper failed: {describe_exception(exc)}")

    def _watch_off(self) -> None:
        """Permit OFF: read the relay back; one found CLOSED after SPG opened it is an alarm."""
        with self._relay_lock:
            if self._state is PermitState.ON or self._closed.is_set():
                return
            if not self._commanded_open:
                return  # between a drop's record and its open command: not someone else
            try:
                closed = self.relay.read()
            except Exception:  # a lost link while off is harmless: the module opens by itself
                return
            if not closed:
                return
            self.alarms += 1
            first = self._alarm is None
            self._alarm = (
                f"relay {self.relay.description} found CLOSED while SPG holds the permit OFF"
            )
            if not first:  # already recorded: answer with the open command again
                with contextlib.suppress(Exception):
                    self.relay.set(False)
                return
        self._fault(
            f"relay alarm: {self._alarm} — someone else closed it (the relay module must sit on "
            "an isolated link); commanded open"
        )

    def _service(self) -> None:
        if self._state is not PermitState.ON:
            self._watch_off()
            return
        problem: str | None = None
        with self._relay_lock:
            if self._state is not PermitState.ON:
                return
            beat = self._last_beat
            age = float("inf") if beat is None else self._clock() - beat
            if age > self.heartbeat_timeout_s:
                limit_ms = self.heartbeat_timeout_s * 1000
                problem = (
                    f"heartbeat missed by {age * 1000 - limit_ms:,.0f} ms (last beat "
                    f"{age * 1000:,.0f} ms ago, limit {limit_ms:,.0f} ms)"
                )
            else:
                try:
                    self.relay.refresh()
                    if not self.relay.read():
                        problem = (
                            f"read-back mismatch: relay {self.relay.description} reads OPEN "
                            "while the permit is on (module watchdog expired?)"
                        )
                except DeviceFault as exc:
                    problem = f"relay link failed: {exc}"
        if problem is not None:
            self._fault(problem)


def _describe(exc: BaseException) -> str:
    """A relay error for a reason: the message of a DeviceFault, ``Type: message`` otherwise."""
    if isinstance(exc, DeviceFault):
        return str(exc)
    return describe_exception(exc)
