"""Monitoring from the console (§8.5): the loop on its own thread, its results read from a slot,
"Stop", and the hold when every console connection is lost (docs/CONSOLE.md, "Monitoring").

The console never sits on the monitoring loop's path.  :class:`Treatment` starts
:func:`~spg.workflow.monitoring.stage.monitor_positioned` on a thread with two hooks only: the
loop's ``stop`` (an :class:`threading.Event`, read before each grab) and its ``publish``, which
stores each decided frame in a :class:`~spg.console.live.LatestSlot` — one assignment, after the
frame's permit action.  The permit itself is decided by the loop alone.

"Stop" sets the event, so the loop ends with an operator stop at its next frame and drops the
permit; should the loop not have ended within ``stop_grace_s``, the console drops the permit
through the interlock itself.  When the last console connection closes while the beam is on,
the treatment is held the same way after ``disconnect_grace_s`` (``on_disconnect = "hold"``,
the default), because nobody could press Stop any more.
"""

from __future__ import annotations

import enum
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from spg.console.live import LatestSlot
from spg.devices.igtl import MonitoringStream
from spg.devices.protocols import Interlock, PermitState
from spg.errors import SPGError, StageRefused
from spg.store import RecordStore
from spg.workflow.context import WorkflowContext
from spg.workflow.monitoring.run import MonitoringSettings, MonitoringSummary
from spg.workflow.monitoring.stage import monitor_positioned
from spg.workflow.monitoring.types import FramePublication
from spg.workflow.positioning import PositioningResult
from spg.workflow.session import Stage

__all__ = ["BeamPermit", "DisconnectPolicy", "Treatment"]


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


class Treatment:
    """Monitoring runs for the console (see the module notes).

    Parameters
    ----------
    ctx : WorkflowContext
    interlock : Interlock
        The room's beam permit, kept for the console's lifetime.
    owner : threading.Lock
        The rig's owner lock, held by a run from start to end.
    store : RecordStore
    on_disconnect : DisconnectPolicy
    disconnect_grace_s, stop_grace_s : float
    prepare : callable, optional
        Called before and after each run with True/False (the simulated patient's breathing).
    arrival : callable
        The wall-clock arrival time of the rig's latest grab, s (the frame a publication is
        about, for the browser's latency figure).
    """

    def __init__(
        self,
        ctx: WorkflowContext,
        interlock: Interlock,
        owner: threading.Lock,
        store: RecordStore,
        *,
        on_disconnect: DisconnectPolicy = DisconnectPolicy.HOLD,
        disconnect_grace_s: float = 1.0,
        stop_grace_s: float = 0.25,
        prepare: Callable[[bool], None] | None = None,
        arrival: Callable[[], float] = time.time,
    ) -> None:
        self.ctx = ctx
        self.interlock = interlock
        self.owner = owner
        self.store = store
        self.on_disconnect = on_disconnect
        self.disconnect_grace_s = disconnect_grace_s
        self.stop_grace_s = stop_grace_s
        self.prepare = prepare
        self.arrival = arrival
        self.frames = LatestSlot()
        self.events: deque[Event] = deque(maxlen=200)
        self.summary: MonitoringSummary | None = None
        self.tolerance_mm = 2.0
        self.permit_since_ms: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._held = False
        self._was_on = False
        self._connections = 0
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ state
    @property
    def running(self) -> bool:
        """Whether a monitoring run is in progress."""
        t = self._thread
        return t is not None and t.is_alive()

    def permit(self) -> BeamPermit:
        """The beam-permit state to show."""
        state = self.interlock.state
        if self.running and state is PermitState.ON:
            return BeamPermit.ON
        if self._held or (self.running and self._was_on):
            return BeamPermit.HELD
        return BeamPermit.OFF

    def log(self, text: str) -> None:
        """Add a line to the event log."""
        self.events.append(Event(time.time(), text))

    def _publish(self, frame: FramePublication) -> None:
        # Called by the loop after each decided frame: store it, nothing else.
        if frame.permit_on and not self._was_on:
            self._was_on = True
        self.frames.put((frame, self.arrival()))

    # ------------------------------------------------------------------ start and stop
    def start(
        self,
        positioned: PositioningResult | None,
        settings: MonitoringSettings,
        by: str,
        *,
        stream: Callable[[PositioningResult], MonitoringStream | None] | None = None,
    ) -> None:
        """Start monitoring the patient ``positioned`` left aligned.

        ``stream`` makes the run's OpenIGTLink publisher (``spg monitor --igtl``'s
        :class:`~spg.devices.igtl.MonitoringStream`), closed when the run ends.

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
        self._stop.clear()
        self._held = False
        self._was_on = False
        self.summary = None
        self.tolerance_mm = settings.tolerance_mm
        self.frames = LatestSlot()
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

        publisher = stream(positioned) if stream is not None else None

        def run() -> None:
            try:
                if self.prepare is not None:
                    self.prepare(True)
                self.summary = monitor_positioned(
                    self.ctx,
                    positioned,
                    self.interlock,
                    settings=settings,
                    permit_reason=reason,
                    stop=self._stop.is_set,
                    publish=self._publish,
                    publisher=publisher,
                )
                s = self.summary
                self._held = s.end.value != "dose_complete" and (self._was_on or s.held)
                self.log(f"monitoring ended: {s.end.value} — {s.reason}")
            except SPGError as exc:
                self._held = self._was_on
                self.log(f"monitoring could not run: {exc}")
            except Exception as exc:  # the loop dropped the permit; say why
                self._held = True
                self.log(f"monitoring failed: {type(exc).__name__}: {exc}")
            finally:
                try:
                    if self.prepare is not None:
                        self.prepare(False)
                    if publisher is not None:
                        publisher.close()
                finally:
                    self.owner.release()

        self._thread = threading.Thread(target=run, name="spg-console-monitoring", daemon=True)
        self._thread.start()

    def stop(self, by: str, why: str = "Stop pressed") -> None:
        """Hold the beam now (§8.5): the loop stops at its next frame, else the console drops
        the permit itself after ``stop_grace_s``.  Always allowed, audited.
        """
        self._stop.set()
        running = self.running
        self.store.record_operator_action(
            operator=by, action="monitoring: stop pressed", detail={"why": why, "running": running}
        )
        self.log(f"{by}: {why}")
        if running:
            self._held = self._held or self._was_on
            timer = threading.Timer(self.stop_grace_s, self._drop_if_running, args=(why,))
            timer.daemon = True
            timer.start()

    def _drop_if_running(self, why: str) -> None:
        if self.running and self.interlock.state is PermitState.ON:
            self.interlock.drop(f"console: {why}")

    def join(self, timeout: float | None = None) -> None:
        """Wait for the run to end."""
        t = self._thread
        if t is not None:
            t.join(timeout)

    # ------------------------------------------------------------------ connections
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
            f, published = latest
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
            }
        return out

    def summary_view(self) -> dict[str, Any]:
        """The last run's figures."""
        assert self.summary is not None
        f = self.summary.figures()
        return {k: f[k] for k in ("monitoring_id", "end", "reason", "frames", "beam_on_frames")} | {
            "processing_ms_p99": f.get("processing_ms_p99")
        }
