"""The annual check's two faults of SPG's own process: SIGTERM and SIGSTOP of a monitoring
session in a process of its own (:mod:`~spg.workflow.qa.monitor_child`), and the relay they are
judged on (:mod:`~spg.workflow.qa.process_faults` runs them with the records' faults).

The relay is, in the simulated room, a fresh relay module this process serves over Modbus TCP
for each child: its own record of openings and watchdog trips judges them, and the children run
at once.  In a configured room it is the room's own relay
(:class:`~spg.workflow.qa.environment.RoomRelay`): the child opens it through the room's driver.
The children start together (their imports overlap) and wait, loaded, to be let go one after
the other (one relay); nothing of the check ever writes to it.

* **Modbus TCP** (a link two clients can hold at once): the check reads the relay back through a
  driver of its own, polled every :data:`READ_BACK_POLL_S` while the child is signalled, the
  opening stamped with the reply of the first read that shows it open.
* **A serial port** (it cannot be shared) is handed over: the check holds no port while the
  child runs; after SIGTERM it reads the relay once the child has ended; after SIGSTOP it waits
  out the module's watchdog time, kills the stopped child (nothing of SPG writes after the
  stop, and the port is freed), then reads the relay — open, only the module's watchdog can
  have opened it — and the next start's recovery closes the killed run in the copy of the
  records.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import pickle
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from spg.devices.modbus_relay import ModbusRelay
from spg.devices.protocols import Relay
from spg.errors import SPGError
from spg.geometry.dlt import DLTCamera
from spg.store import MonitoringEnd, RecordStore
from spg.store import PermitState as StoredPermit
from spg.store.anchor import anchor_path_for
from spg.store.keys import key_path_for
from spg.workflow.context import WorkflowContext
from spg.workflow.monitoring.run import MonitoringReference, MonitoringSettings
from spg.workflow.qa._measure import ended_on_host
from spg.workflow.qa.environment import CheckedInterlock, RoomRelay, ServedRelay
from spg.workflow.qa.monitor_child import RELAY_TIMEOUT_S, MonitorJob

__all__ = [
    "CHILD_FAULTS",
    "ENDED_TOO_LATE",
    "HOST_STALLED",
    "READ_BACK_POLL_S",
    "UNKNOWN_WATCHDOG_S",
    "Child",
    "ProcessFaultSetup",
    "calibration_ids",
    "copy_records",
    "frame_interval",
    "open_copy",
    "unavailable",
]

#: The faults of SPG's own process (a relay another process drives: served, or the room's own).
CHILD_FAULTS = ("monitoring-sigterm", "monitoring-sigstop")
#: How a case begins whose child's run ended on the host's load before the signal (tried again).
HOST_STALLED = "the monitoring process held the beam on the host's load before the signal"
#: A handed-over relay read open after a child that took so long to end that the module's
#: watchdog may have opened it: not SPG's opening shown (the fault is tried again).
ENDED_TOO_LATE = (
    "the monitoring process ended too late to tell SPG's opening from the module's watchdog's"
)
#: Frames the child commits before it is signalled (the permit is on by then).
_READY_FRAMES = 10
#: How long a child may take to start and commit those frames, s (its imports take seconds;
#: far longer on a loaded host).
_START_S = 90.0
#: Slack for a loaded host on top of each budget, s.
_MARGIN_S = 0.25
#: Pause between two read-backs of a configured room's relay while a child is signalled, s
#: (the link's round trip comes on top); before that the check reads it every tenth of a second.
READ_BACK_POLL_S = 0.002
_IDLE_POLL_S = 0.1
#: The SIGSTOP case's limit where room.toml does not state the module's watchdog
#: (``[qa] relay_watchdog_ms``), s: the time measured is reported.
UNKNOWN_WATCHDOG_S = 5.0


@dataclass(frozen=True)
class ProcessFaultSetup:
    """What the process-level faults monitor: the located phantom, with the room's permit."""

    ctx: WorkflowContext
    cameras: dict[str, DLTCamera]
    reference: MonitoringReference
    thresholds: Sequence[int]
    settings: MonitoringSettings
    open_interlock: Callable[[], CheckedInterlock]
    serve_relay: Callable[[], ServedRelay] | None
    room_relay: RoomRelay | None = None
    """A configured room's own relay (used where nothing is served)."""


def copy_records(store: RecordStore, directory: Path, name: str) -> tuple[Path, Path, Path]:
    """A consistent copy of the records (SQLite's backup), its anchor copied beside it; the key
    stays where it is (the copy is opened with it).
    """
    source = Path(store.source)
    target = directory / f"{name}.sqlite"
    src = sqlite3.connect(source)
    dst = sqlite3.connect(target)
    try:
        src.backup(dst)
    finally:
        dst.close()
        src.close()
    anchor = anchor_path_for(target)
    if anchor_path_for(source).exists():
        anchor.write_bytes(anchor_path_for(source).read_bytes())
        os.chmod(anchor, 0o600)
    return target, key_path_for(source), anchor


def open_copy(paths: tuple[Path, Path, Path]) -> RecordStore:
    """Open a copy made by :func:`copy_records` (never created)."""
    db, key, anchor = paths
    return RecordStore.open(db, key_path=key, anchor_path=anchor, create=False)


def frame_interval(setup: ProcessFaultSetup) -> float:
    """The cameras' frame interval, s (the room's; 25 Hz where the settings leave it open)."""
    interval = setup.settings.frame_interval_s
    return 0.04 if interval is None else float(interval)


def calibration_ids(setup: ProcessFaultSetup) -> list[int]:
    """The session's calibration ids of the monitored cameras, in their order."""
    return [setup.ctx.session.calibrations[n] for n in setup.cameras]


def unavailable(setup: ProcessFaultSetup) -> str:
    """Why a monitoring child cannot run in this room ("" when it can)."""
    if setup.serve_relay is not None:
        return ""
    relay = setup.room_relay
    if relay is None:
        return (
            "needs the room's permit relay on a link a monitoring process of its own can open "
            '(room.toml [interlock] kind = "modbus" or "serial")'
        )
    return ""


class _HandedOver:
    """A configured room's relay on a link that cannot be shared (a serial port): the check
    holds nothing while the child runs, and reads the relay back through a driver of its own
    once the child has ended or been killed (the hand-over), never writing to it.
    """

    trips = None

    def __init__(self, room: RoomRelay) -> None:
        self._room = room
        self.heartbeat_timeout_s = room.heartbeat_timeout_s
        self.watchdog_s = room.watchdog_s

    def read_after(self) -> bool:
        """The contact as read back now, through the check's own driver (True = closed)."""
        relay = self._room.open_relay()
        try:
            return relay.read()
        finally:
            relay.close()

    def close(self) -> None:
        """Nothing held."""


class _RoomReadBack:
    """A configured room's relay read back by the check through a driver of its own (never
    written): the contact as last read, and when it was read open after reading closed.
    """

    heartbeat_timeout_s: float
    watchdog_s: float | None
    trips = None  # a real module does not tell

    def __init__(self, room: RoomRelay) -> None:
        self.heartbeat_timeout_s = room.heartbeat_timeout_s
        self.watchdog_s = room.watchdog_s
        self.pause_s = _IDLE_POLL_S
        self.error = ""
        self._relay: Relay = room.open_relay()
        self._last: bool | None = None
        self._opened: list[float] = []
        self._resolution: list[float] = []
        self._read_at = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="qa-relay-read-back", daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                closed = self._relay.read()
            except SPGError as exc:
                self.error = str(exc)
                self._last = None
                return
            t1 = time.monotonic()
            if self._last is True and not closed:
                self._opened.append(t1)
                self._resolution.append(t1 - self._read_at)
            self._last, self._read_at = closed, t0
            self._stop.wait(self.pause_s)

    def contact(self) -> bool:
        """The contact as last read back (True = closed); a failed read-back raises."""
        if self.error:
            raise SPGError(f"the relay's read-back failed: {self.error}")
        return bool(self._last)

    def opened_at(self) -> list[float]:
        """When it was first read open after reading closed, ``time.monotonic`` s."""
        return list(self._opened)

    def resolution_s(self) -> float:
        """The largest time between the last read closed and the first read open, s."""
        return max(self._resolution, default=math.nan)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._relay.close()


class Child:
    """A monitoring child process, its relay and its copy of the records."""

    def __init__(
        self,
        process: subprocess.Popen[str],
        relay: ServedRelay | _RoomReadBack | _HandedOver,
        paths: tuple[Path, Path, Path],
        relay_timeout_s: float,
    ) -> None:
        self.process = process
        self.relay = relay
        self.paths = paths
        self.relay_timeout_s = relay_timeout_s
        self.lines: list[str] = []
        self.frame_interval_s = 0.04
        self.ready = threading.Event()
        self._reader = threading.Thread(target=self._read, name="qa-monitor-child", daemon=True)
        self._reader.start()
        self._closed = False

    @classmethod
    def start(
        cls,
        setup: ProcessFaultSetup,
        directory: Path,
        fault: str,
        recording: Path,
        *,
        wait: bool = False,
    ) -> Child:
        """Start the child for ``fault`` on its relay and a copy of the records (``wait``: it
        waits, loaded, for :meth:`go`).
        """
        relay: ServedRelay | _RoomReadBack | _HandedOver
        if setup.serve_relay is not None:
            relay = setup.serve_relay()
            host, port = relay.address
            opener: Callable[[], Relay] = functools.partial(
                ModbusRelay, host, port, timeout_s=RELAY_TIMEOUT_S
            )
            timeout_s = RELAY_TIMEOUT_S
        else:
            assert setup.room_relay is not None
            room = setup.room_relay
            # Shared: reading before the child opens it; else nothing held until it is gone.
            relay = _RoomReadBack(room) if room.shared else _HandedOver(room)
            opener, timeout_s = setup.room_relay.open_relay, setup.room_relay.timeout_s
        try:
            paths = copy_records(setup.ctx.store, directory, fault)
            job = MonitorJob(
                recording=str(recording),
                cameras=tuple(setup.cameras.values()),
                camera_names=tuple(setup.cameras),
                reference=setup.reference,
                thresholds=tuple(setup.thresholds),
                frame_interval_s=frame_interval(setup),
                tolerance_mm=setup.settings.tolerance_mm,
                open_relay=opener,
                heartbeat_timeout_s=relay.heartbeat_timeout_s,
                records=str(paths[0]),
                key=str(paths[1]),
                anchor=str(paths[2]),
                calibration_ids=tuple(calibration_ids(setup)),
                max_frames=int(120.0 / frame_interval(setup)),
                wait_for_go=wait,
            )
            job_path = directory / f"{fault}.job"
            job_path.write_bytes(pickle.dumps(job))
            process = subprocess.Popen(
                [sys.executable, "-m", "spg.workflow.qa.monitor_child", str(job_path)],
                stdin=subprocess.PIPE if wait else subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
                env=os.environ | {"PYTHONUNBUFFERED": "1"},
            )
        except BaseException:
            relay.close()
            raise
        child = cls(process, relay, paths, timeout_s)
        child.frame_interval_s = frame_interval(setup)
        return child

    def go(self) -> None:
        """Let a waiting child open the relay and start monitoring (nothing when not waiting)."""
        stdin = self.process.stdin
        if stdin is not None:
            with contextlib.suppress(OSError):  # it ended: judged as ended early
                stdin.write("go\n")
                stdin.flush()

    def _read(self) -> None:
        """Collect the child's lines as they come (a thread: the pipe never fills)."""
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))
            if line.startswith("end ") or (
                line.startswith("frames") and int(line.split()[1]) >= _READY_FRAMES
            ):
                self.ready.set()
        self.ready.set()

    def _ready(self) -> str:
        """Wait until the child committed its first frames with the permit on ("" when so)."""
        if not self.ready.wait(_START_S):
            return f"the monitoring process did not start within {_START_S:g} s"
        ended = [line for line in self.lines if line.startswith("end ")]
        if ended or self.process.poll() is not None:
            return self._early(f"ended early: {(ended or ['no end reported'])[-1]}")
        if isinstance(self.relay, _HandedOver):
            return ""  # nothing to read while the child holds the port: its record tells
        if isinstance(self.relay, _RoomReadBack):  # from now on, read back as fast as it answers
            self.relay.pause_s = READ_BACK_POLL_S
            time.sleep(2 * _IDLE_POLL_S)
        if not self.relay.contact():
            return self._early("the permit was not on before the signal")
        return ""

    def _early(self, what: str) -> str:
        """Why the child could not be signalled; marked :data:`HOST_STALLED` when its run had
        ended on the host's load (a late or dropped frame, a missed heartbeat) before the
        signal: that measured the host, not the fault, and the case is tried again.
        """
        deadline = time.monotonic() + 5.0  # a held run is still writing its end
        while time.monotonic() < deadline and not any(x.startswith("end ") for x in self.lines):
            if self.process.poll() is not None:
                self._reader.join(1.0)
                break
            time.sleep(0.02)
        ends = [line for line in self.lines if line.startswith("end ")]
        if ends and ended_on_host(ends[-1]):
            return f"{HOST_STALLED}: {ends[-1]}"
        return f"the monitoring process {what}" if what.startswith("ended") else what

    def _finish(self) -> str:
        """Wait for the child's end ("" when it ended cleanly)."""
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            return "the monitoring process did not end"
        self._reader.join(5.0)
        if self.process.returncode != 0:
            return f"the monitoring process exited {self.process.returncode}"
        return ""

    def _resolution(self) -> str:
        if isinstance(self.relay, _RoomReadBack):
            return f", read back within {1000 * self.relay.resolution_s():.1f} ms"
        return ""

    def judge(self, fault: str) -> tuple[str, str]:
        """Signal the child and judge what the relay and the records show: ``("", note)``
        passed, with what was measured, or ``(why, "")``.
        """
        why = self._ready()
        if why:
            return why, ""
        if isinstance(self.relay, _HandedOver):
            return self._judge_handed_over(fault, self.relay)
        pid = self.process.pid
        if fault == "monitoring-sigterm":
            sent = time.monotonic()
            os.kill(pid, signal.SIGTERM)
            why = self._finish()
            if why:
                return why, ""
            opened = [t for t in self.relay.opened_at() if t >= sent]
            budget = self.frame_interval_s + self.relay_timeout_s + _MARGIN_S
            if not opened:
                self.relay.contact()  # a failed read-back says so
                return "the relay never opened", ""
            if self.relay.trips:
                return "the relay module's watchdog opened the contact, not SPG's command", ""
            late = opened[0] - sent
            if late > budget:
                return f"the relay opened {late:.3f} s after SIGTERM (limit {budget:.3f} s)", ""
            note = f"relay open {1000 * late:.0f} ms after SIGTERM{self._resolution()}"
            return self._record(MonitoringEnd.OPERATOR_STOP), note
        watchdog = self.relay.watchdog_s
        limit = UNKNOWN_WATCHDOG_S if watchdog is None else watchdog + _MARGIN_S
        stopped = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        try:
            while self.relay.contact() and time.monotonic() - stopped < limit + 5.0:
                time.sleep(0.01)
            opened = [t for t in self.relay.opened_at() if t >= stopped]
            closed = self.relay.contact()
        finally:
            os.kill(pid, signal.SIGCONT)
        if not opened or closed:
            return "the relay stayed closed while SPG was stopped", ""
        # Nothing of SPG ran while it was stopped: a room's relay read open was opened by its
        # module; a served module counts its watchdog's trips.
        if self.relay.trips is not None and self.relay.trips != 1:
            return "the contact was not opened by the relay module's watchdog", ""
        late = opened[0] - stopped
        if late > limit:
            return f"the watchdog opened {late:.3f} s after SIGSTOP (limit {limit:.3f} s)", ""
        why = self._finish()
        unknown = " (the module's watchdog time is not in room.toml)" if watchdog is None else ""
        note = f"module watchdog opened the relay {1000 * late:.0f} ms after SIGSTOP{unknown}"
        # On SIGCONT the first check to look finds the stall (the missed heartbeat, the grab's
        # deadline, the relay read open): any of them is a fault end.
        return why or self._record(MonitoringEnd.FAULT), note + self._resolution()

    def _judge_handed_over(self, fault: str, relay: _HandedOver) -> tuple[str, str]:
        """The hand-over of a relay that cannot be shared (docs/QA.md): SIGTERM — the child
        ends, then the check opens the relay and reads it open; SIGSTOP — the watchdog time
        waited out, the stopped child killed (nothing of SPG writes after the stop), then the
        relay read open (only the module's watchdog can have opened it), the killed run closed
        by the next start's recovery.
        """
        pid = self.process.pid
        if fault == "monitoring-sigterm":
            sent = time.monotonic()
            os.kill(pid, signal.SIGTERM)
            why = self._finish()
            ended = time.monotonic() - sent
            if why:
                return why, ""
            # Read only after the end, an open contact is SPG's command only while the module's
            # watchdog (counting from the last heartbeat, at most a frame before the signal)
            # cannot have opened it yet.
            watchdog_s = relay.watchdog_s
            if watchdog_s is None:
                return (
                    "the relay module's watchdog time is not configured ([qa] relay_watchdog_ms): "
                    "a contact read open after the process ended cannot be told from the "
                    "watchdog's opening"
                ), ""
            if ended + self.frame_interval_s >= watchdog_s:
                return (
                    f"{ENDED_TOO_LATE}: {ended:.3f} s after SIGTERM, against the module's "
                    f"watchdog of {watchdog_s:.3f} s"
                ), ""
            if relay.read_after():
                return "the relay reads closed after the monitoring process ended", ""
            why = self._record(MonitoringEnd.OPERATOR_STOP)
            ends = [line.split() for line in self.lines if line.startswith("end ")]
            if not why:
                why = self._permit_was_on(int(ends[-1][2]))
            note = (
                f"the process ended {1000 * ended:.0f} ms after SIGTERM; the relay then read "
                "open by the check (serial port handed over)"
            )
            return why, note
        watchdog = relay.watchdog_s
        limit = UNKNOWN_WATCHDOG_S if watchdog is None else watchdog + _MARGIN_S
        os.kill(pid, signal.SIGSTOP)
        time.sleep(limit)
        self.process.kill()  # stopped: it writes nothing more, and the port is freed
        self.process.wait(timeout=10)
        self._reader.join(5.0)
        if relay.read_after():
            return f"the relay still read closed {limit:.3f} s after SIGSTOP", ""
        unknown = " (the module's watchdog time is not in room.toml)" if watchdog is None else ""
        note = (
            f"the relay read open {1000 * limit:.0f} ms after SIGSTOP{unknown}, the stopped "
            "process killed and the serial port handed over; the next start closed its run"
        )
        return self._recovered(), note

    def _permit_was_on(self, run_id: int) -> str:
        """The child's run shows the permit on before the signal (nothing read it then)."""
        with open_copy(self.paths) as store:
            changes = store.permit_changes(monitoring_id=run_id)
        if not any(c.state is StoredPermit.ON for c in changes):
            return "the record never shows the permit on before the signal"
        if changes[-1].state is StoredPermit.ON:
            return "the record says the permit is still on"
        return ""

    def _recovered(self) -> str:
        """The next start on the copy closes the killed run, the permit off in its record, the
        records verifying; and the permit was on before the signal.
        """
        with open_copy(self.paths) as store:
            recovery = store.recover()
            if len(recovery.monitoring_ids) != 1:
                return "the next start did not find the killed run unfinished"
            if not store.verify().ok:
                return "the records do not verify after the next start"
        return self._permit_was_on(recovery.monitoring_ids[0])

    def _record(self, end: MonitoringEnd) -> str:
        """The child's run as recorded: its end, the permit off, the audit verifying."""
        ends = [line.split(maxsplit=3) for line in self.lines if line.startswith("end ")]
        if not ends or len(ends[-1]) < 3:
            return "the monitoring process did not report its end"
        shown = ends[-1]
        with open_copy(self.paths) as store:
            run = store.monitoring(int(shown[2]))
            summary = run.summary
            if summary is None or summary.end is not end:
                got = None if summary is None else summary.end.value
                return f"the run was recorded as {got}, not {end.value}"
            if len(shown) > 3 and (summary.reason or "") not in shown[3]:
                return "the reason shown is not the reason recorded"
            changes = store.permit_changes(monitoring_id=run.id)
            if not changes or changes[-1].state is StoredPermit.ON:
                return "the record says the permit is still on"
            if not store.verify().ok:
                return "the records do not verify"
        return ""

    def close(self) -> None:
        """End the child if it still runs (SIGCONT, then SIGKILL) and release its relay."""
        if self._closed:
            return
        self._closed = True
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.process.pid, signal.SIGCONT)
            self.process.kill()
        self.process.wait(timeout=10)
        self._reader.join(5.0)
        for pipe in (self.process.stdin, self.process.stdout):
            if pipe is not None:
                with contextlib.suppress(OSError):
                    pipe.close()
        self.relay.close()
