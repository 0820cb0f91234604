"""Monitoring from the console (§8.5): the loop in its own process, its results read through a
pipe, "Stop", and the hold when every console connection is lost (docs/CONSOLE.md,
"Monitoring").

The console never sits on the monitoring loop's path.  :class:`Treatment` starts each run as a
:class:`~spg.workflow.monitoring.process.MonitoringProcess` (made by the server's ``launch``):
a separate operating-system process that owns the cameras, the permit relay and its own
record-store connection for the run and decides the permit by itself.  This process only sends
commands ("Stop", the simulation panel's actions, whether anyone watches the live view) and
reads what the child reports — the permit state, each decided frame, the latest downscaled
images and the run's end — into latest-value slots on the pipe's reader thread.

"Stop" asks the child to end the loop before its next grab; the child drops the permit itself
should the loop not have ended ``stop_grace_s`` later, and should the child not have ended
``kill_after_s`` after that, this process kills it: its relay heartbeat stops and the relay's
watchdog opens the permit.  A child that dies (killed, crashed) is shown HELD with the exit
code; its unfinished monitoring record is closed as ended abnormally by the record store's
recovery (:meth:`~spg.store.RecordStore.recover`), with the permit recorded off — and so is
the record of a run whose process ended ``failed`` (refused or an error) without a summary.
When the last console connection closes while the beam is on, the treatment is held the same
way after ``disconnect_grace_s`` (``on_disconnect = "hold"``, the default), because nobody
could press Stop any more; and when this process itself dies the child sees its pipe close,
drops the permit and ends.
"""

from __future__ import annotations

import contextlib
import enum
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from spg.console.live import LatestSlot
from spg.devices.igtl import MonitoringStream
from spg.devices.protocols import PermitState
from spg.errors import StageRefused, describe_exception
from spg.store import RecordStore
from spg.workflow.context import WorkflowContext
from spg.workflow.monitoring.process import MonitoringProcess
from spg.workflow.monitoring.run import MonitoringSettings, MonitoringSummary
from spg.workflow.positioning import PositioningResult
from spg.workflow.session import Stage

__all__ = ["BeamPermit", "DisconnectPolicy", "Launch", "Treatment"]

#: Starts a run's process: ``(positioned, settings, permit_reason, on_message, stream)``.
Launch = Callable[
    [PositioningResult, MonitoringSettings, str, Callable[[tuple[Any, ...]], None], bool],
    MonitoringProcess,
]


class BeamPermit(enum.Enum):
    """What the console's "Beam permit" status says."""

    ON = "ON"  #: the loop is running and the interlock's permit is on
    OFF = "OFF"  #: no beam: not started yet, or the dose was completed
    HELD = "HELD"  #: the beam was on and was dropped: movement, fault, Stop, lost console


class DisconnectPolicy(enum.Enum):
    """What losing every console connection while the beam is on does."""

    HOLD = "hold"
    CONTINUE = "continue"


@dataclass(frozen=True)
class Event:
    """A line of the console's event log."""

    at_s: float
    text: str


def _num(value: float) -> float | None:
    return round(value, 4) if math.isfinite(value) else None


def _signal_name(code: int | None) -> str:
    if code is None:
        return "no exit code"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class Treatment:
    """Monitoring runs for the console (see the module notes).

    Parameters
    ----------
    ctx : WorkflowContext
    owner : threading.Lock
        The rig's owner lock, held by a run from start to end (the child owns the cameras).
    store : RecordStore
    launch : Launch
        Starts a run's process.
    on_disconnect : DisconnectPolicy
    disconnect_grace_s, stop_grace_s : float
    kill_after_s : float
        After Stop, how long the child has to end before it is killed, s.
    """

    def __init__(
        self,
        ctx: WorkflowContext,
        owner: threading.Lock,
        store: RecordStore,
        launch: Launch,
        *,
        on_disconnect: DisconnectPolicy = DisconnectPolicy.HOLD,
        disconnect_grace_s: float = 1.0,
        stop_grace_s: float = 0.25,
        kill_after_s: float = 3.0,
        reconcile: Callable[[], list[str]] | None = None,
    ) -> None:
        self.ctx = ctx
        # How the records are reconciled after a run that ended without its summary: the
        # console's (under the room's locks, so that a live ``spg`` session's run is never
        # closed); by default the store's recovery as it is (a console-less test).
        self._reconcile = reconcile or (lambda: list(store.recover().notes))
        self.owner = owner
        self.store = store
        self.launch = launch
        self.on_disconnect = on_disconnect
        self.disconnect_grace_s = disconnect_grace_s
        self.stop_grace_s = stop_grace_s
        self.kill_after_s = kill_after_s
        self.frames = LatestSlot()
        self.previews = LatestSlot()
        self.events: deque[Event] = deque(maxlen=200)
        self.summary: MonitoringSummary | None = None
        self.tolerance_mm = 2.0
        self.process: MonitoringProcess | None = None
        self._active = threading.Event()
        self._state = PermitState.OFF
        self._held = False
        self._was_on = False
        self._abnormal = False  # the run ended without its summary: recover at its close
        self._watching = False
        self._publisher: MonitoringStream | None = None
        self._connections = 0
        self._viewers = 0
        self._lock = threading.Lock()
        # A Stop pressed while a run's process is being launched (hand-over, fork) is kept
        # here and sent the moment the process exists.
        self._launch_lock = threading.Lock()
        self._stop_pending: str | None = None
        self._wakers: list[Callable[[], object]] = []
        self.on_preview: Callable[[], object] | None = None
        """Called (on the images' reader thread; it must return at once) at every new preview:
        the live view encodes it at once instead of at its next tick."""

    # ------------------------------------------------------------------ state
    @property
    def running(self) -> bool:
        """Whether a monitoring run is in progress (its process has not ended)."""
        return self._active.is_set()

    def permit(self) -> BeamPermit:
        """The beam-permit state to show (as the monitoring process reports it)."""
        if self.running and self._state is PermitState.ON:
            return BeamPermit.ON
        if self._held or (self.running and self._was_on):
            return BeamPermit.HELD
        return BeamPermit.OFF

    def log(self, text: str) -> None:
        """Add a line to the event log."""
        self.events.append(Event(time.time(), text))

    # ------------------------------------------------------------------ the child's messages
    def _message(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "frame":
            # (frame, captured, decided in the loop, sent by the reporter, received here): the
            # hops of the permit's way to the browsers, wall-clock s (docs/CONSOLE.md).
            frame = message[1]
            if frame.permit_on:
                self._was_on = True
            self.frames.put((frame, *message[2:5], time.time()))
            self._changed()
        elif kind == "permit":
            state = PermitState(message[1])
            if state is PermitState.ON:
                self._was_on = True
            self._state = state
            self._changed()
        elif kind == "preview":
            self.previews.put((message[1], message[2]))
            if self.on_preview is not None:
                self.on_preview()
        elif kind == "stream_start" and self._publisher is not None:
            self._publisher.start(message[1], message[2])
        elif kind == "stream" and self._publisher is not None:
            self._publisher.publish(message[1], message[2], message[3])
        elif kind == "log":
            self.log(str(message[1]))
        elif kind == "end":
            s: MonitoringSummary = message[1]
            self.summary = s
            self.ctx.session = message[2]
            self._held = s.end.value != "dose_complete" and (self._was_on or s.held)
            self.log(f"monitoring ended: {s.end.value} — {s.reason}")
        elif kind == "failed":
            self._held = self._was_on or message[1] != "refused"
            what = "could not run" if message[1] == "refused" else "failed"
            self.log(f"monitoring {what}: {message[2]}")
            # No summary came: the run's record may be left open with the permit recorded on.
            # Reconciled once the process has ended (at "closed"), as after a kill.
            self._abnormal = True
        elif kind == "died":
            self._died(message[1])
        elif kind == "closed":
            self._closed()
        if kind in ("end", "failed", "died", "closed"):
            self._changed()

    def _changed(self) -> None:
        """Tell every browser connection's sender that the permit or the frame changed."""
        for wake in list(self._wakers):
            with contextlib.suppress(Exception):  # a connection closing meanwhile
                wake()

    def on_change(self, wake: Callable[[], object]) -> Callable[[], None]:
        """Call ``wake`` (from the pipe's reader thread: it must return at once) at every
        change of the permit or of the decided frame; returns the function that stops it.
        """
        self._wakers.append(wake)
        return lambda: self._wakers.remove(wake)

    def _died(self, code: int | None) -> None:
        # The child ended without a result: its heartbeat stopped, the relay's watchdog opened.
        self._held = self._held or self._was_on
        self._state = PermitState.OFF
        self.log(
            f"the monitoring process ended without a result ({_signal_name(code)}): its relay "
            "heartbeat stopped and the relay's watchdog opened the beam permit"
        )
        self._abnormal = True

    def _recover(self) -> None:
        """Close the run's record as the next start after a kill would (``spg``'s stages run
        :meth:`~spg.store.RecordStore.recover` first): an unfinished monitoring run ends
        abnormally and a permit recorded on is recorded off.  Called once the process has
        ended, before the owner lock is released: no live run of this console owns the
        unfinished record, and the console's ``reconcile`` holds the room's locks, so that no
        live ``spg`` session's does either.
        """
        try:
            notes = self._reconcile()
        except Exception as exc:
            self.log(f"the records could not be reconciled: {describe_exception(exc)}")
            return
        for note in notes:
            self.log(note)

    def _closed(self) -> None:
        self._state = PermitState.OFF
        publisher, self._publisher = self._publisher, None
        try:
            if self._abnormal:  # "failed" or "died": no summary was recorded by the run
                self._abnormal = False
                self._recover()
            if publisher is not None:
                publisher.close()
        finally:
            self._active.clear()
            self.owner.release()

    # ------------------------------------------------------------------ start and stop
    def start(
        self,
        positioned: PositioningResult | None,
        settings: MonitoringSettings,
        by: str,
        *,
        stream: Callable[[PositioningResult], MonitoringStream | None] | None = None,
    ) -> None:
        """Start monitoring the patient ``positioned`` left aligned, in its own process.

        ``stream`` makes the run's OpenIGTLink publisher (``spg monitor --igtl``'s
        :class:`~spg.devices.igtl.MonitoringStream`), fed here from the child's frames and
        closed when the run ends.

        Raises
        ------
        StageRefused
            Without a positioning within tolerance in this console (the session's message), or
            while a run is in progress.
        """
        if self.running:
            raise StageRefused("monitoring is already running")
        if positioned is None:
            self.ctx.session.require(Stage.MONITORING)
            raise StageRefused("monitoring needs a positioning within tolerance in this console")
        self.ctx.session.require(Stage.MONITORING, str(positioned.plan_id))
        if not self.owner.acquire(timeout=5.0):
            raise StageRefused("the cameras are busy with another stage")
        try:
            # Running from here on: a Stop pressed from now (while the run is recorded, its
            # stream made and its process launched) is kept and sent the moment it exists.
            with self._launch_lock:
                self.process = None  # not the previous run's: a Stop now waits for this one
                self._stop_pending = None
                self._active.set()
            self._held = False
            self._was_on = False
            self._abnormal = False
            self._state = PermitState.OFF
            self.summary = None
            self.tolerance_mm = settings.tolerance_mm
            self.frames = LatestSlot()
            self.previews = LatestSlot()
            self.store.record_operator_action(
                operator=by,
                action="monitoring: beam enable requested",
                detail={"positioning_run": positioned.run_id, "plan_id": positioned.plan_id},
            )
            self.log(f"{by} started monitoring (positioning run {positioned.run_id})")
            reason = (
                f"console user {by}: positioning run {positioned.run_id} aligned, plan "
                f"{positioned.plan_id}, entry {positioned.entry_id}"
            )
            self._publisher = stream(positioned) if stream is not None else None
            process = self.launch(
                positioned, settings, reason, self._message, self._publisher is not None
            )
            with self._launch_lock:
                self.process = process
                pending, self._stop_pending = self._stop_pending, None
            if pending is not None:
                self._hold(process, pending)
        except BaseException:
            self._active.clear()
            if self._publisher is not None:
                self._publisher.close()
                self._publisher = None
            self.owner.release()
            raise
        if self._watching:
            process.watch(True)

    def stop(self, by: str, why: str = "Stop pressed") -> None:
        """Hold the beam now (§8.5): the loop stops before its next grab; the child drops the
        permit itself after ``stop_grace_s``, and is killed after ``kill_after_s`` more.
        Always allowed, audited.
        """
        with self._launch_lock:
            process = self.process
            running = self.running
            if running and process is None:
                self._stop_pending = why  # still launching: sent as soon as it exists
        if running and process is not None:
            process.stop(why)
        self.store.record_operator_action(
            operator=by, action="monitoring: stop pressed", detail={"why": why, "running": running}
        )
        self.log(f"{by}: {why}")
        if running and process is not None:
            self._kill_later(process)

    def _hold(self, process: MonitoringProcess, why: str) -> None:
        """Send a Stop that came while ``process`` was being launched."""
        process.stop(why)
        self._kill_later(process)

    def _kill_later(self, process: MonitoringProcess) -> None:
        """The beam shown held, and the process killed if it has not ended in time."""
        self._held = self._held or self._was_on
        timer = threading.Timer(
            self.stop_grace_s + self.kill_after_s, self._kill_if_running, args=(process,)
        )
        timer.daemon = True
        timer.start()

    def _kill_if_running(self, process: MonitoringProcess) -> None:
        if process.alive:
            self.log("the monitoring process did not end after Stop: killed")
            process.kill()

    def join(self, timeout: float | None = None) -> None:
        """Wait for the run to end (its process, its messages and the owner lock's release)."""
        process = self.process
        if process is not None:
            process.join(timeout)

    def command(self, name: str, args: dict[str, Any]) -> bool:
        """Send a simulation command to the running child; False when no run is in progress."""
        process = self.process
        if not self.running or process is None:
            return False
        process.command(name, args)
        return True

    def close(self) -> None:
        """Hold and end any run (the console is shutting down)."""
        if self.running:
            self.stop("spg console", "the console is shutting down")
            self.join(5.0)
        process = self.process
        if process is not None and process.alive:
            process.close()

    # ------------------------------------------------------------------ connections
    def watch(self, on: bool) -> None:
        """Whether a page shows camera images (the child then sends its images)."""
        if on != self._watching:
            self._watching = on
            process = self.process
            if self.running and process is not None:
                process.watch(on)

    def viewing(self, on: bool) -> None:
        """A page began (True) or ceased to show camera images (its screen and visibility): the
        live images are made, here and in the monitoring process, only while one does.
        """
        with self._lock:
            self._viewers = max(0, self._viewers + (1 if on else -1))
            watched = self._viewers > 0
        self.watch(watched)

    @property
    def viewers(self) -> int:
        """How many pages show camera images now."""
        return self._viewers

    def connected(self) -> None:
        """A console connection opened."""
        with self._lock:
            self._connections += 1

    def disconnected(self) -> None:
        """A console connection closed; the last one while the beam is on holds it."""
        with self._lock:
            self._connections -= 1
            last = self._connections <= 0
        if last and self.running and self.on_disconnect is DisconnectPolicy.HOLD:
            timer = threading.Timer(self.disconnect_grace_s, self._check_connections)
            timer.daemon = True
            timer.start()

    @property
    def connections(self) -> int:
        """Open console connections."""
        return self._connections

    def _check_connections(self) -> None:
        if self._connections <= 0 and self.running:
            self.stop("spg console", "every console connection was lost while the beam was on")

    # ------------------------------------------------------------------ view
    def view(self) -> dict[str, Any]:
        """The monitoring state for the browsers (sent at every change)."""
        _, latest = self.frames.get()
        out: dict[str, Any] = {
            "permit": self.permit().value,
            "running": self.running,
            "tolerance_mm": self.tolerance_mm,
            "frame": None,
            "events": [{"at_ms": e.at_s * 1e3, "text": e.text} for e in list(self.events)[-30:]],
            "summary": None if self.summary is None else self.summary_view(),
            "connections": self._connections,
        }
        if latest is not None:
            f, published, decided, sent, received = latest
            out["frame"] = {
                "index": f.frame,
                "processing_ms": round(f.processing_ms, 3),
                "max_mm": _num(f.max_mm),
                "tumour_mm": _num(f.tumour_mm),
                "entry_mm": _num(f.entry_mm),
                "targets": [
                    {"id": i, "d_mm": _num(float(d))}
                    for i, d in zip(f.target_ids, f.displacements_mm, strict=True)
                ],
                "permit_on": f.permit_on,
                "fault": None if f.fault is None else f.fault.value,
                "captured_at_ms": published * 1e3,
                "decided_at_ms": decided * 1e3,
                "sent_at_ms": sent * 1e3,
                "received_at_ms": received * 1e3,
            }
        return out

    def summary_view(self) -> dict[str, Any]:
        """The last run's figures."""
        assert self.summary is not None
        f = self.summary.figures()
        return {k: f[k] for k in ("monitoring_id", "end", "reason", "frames", "beam_on_frames")} | {
            "processing_ms_p99": f.get("processing_ms_p99")
        }
