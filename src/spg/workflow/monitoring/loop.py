"""One monitoring run, frame by frame (§8.5): the hot path, the permit actions and the per-frame
records.  :func:`spg.workflow.monitoring.run.run_monitoring` is the entry point and holds the notes.
"""

from __future__ import annotations

import contextlib
import gc
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from spg.devices.protocols import CameraRig, Interlock, PermitState
from spg.errors import DeviceFault, InputError, describe_exception
from spg.imaging.window_mass import WindowMass
from spg.store import StoreError
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.log import FrameLog, MonitoringRecorder
from spg.workflow.monitoring.messages import (
    beyond,
    inconsistency,
    mass_change,
    moved,
    stamp_not_after,
    window_fault,
)
from spg.workflow.monitoring.publish import FramePublisher
from spg.workflow.monitoring.setup import PreparedMonitoring
from spg.workflow.monitoring.summary import summary_of
from spg.workflow.monitoring.types import (
    Fault,
    FramePublication,
    MonitoringEvent,
    MonitoringSettings,
    MonitoringSummary,
    Publisher,
    TruthSource,
)

__all__ = ["MonitoringLoop", "beyond"]

_largest = np.maximum.reduce


class MonitoringLoop:
    """One monitoring run (see :mod:`spg.workflow.monitoring.run` for the notes).

    :meth:`run` is the loop; :meth:`shutdown` must follow it on every way out (it drops the
    permit if it is still on and writes every record); :meth:`summary` gives the result.
    """

    def __init__(
        self,
        rig: CameraRig,
        interlock: Interlock,
        prepared: PreparedMonitoring,
        settings: MonitoringSettings,
        permit_reason: str,
        stop: Callable[[], bool] | None,
        truth: TruthSource | None,
        recorder: MonitoringRecorder,
        frame_clock: Callable[[], float] | None,
        progress: Callable[[int], None] | None,
        publisher: FramePublisher | None = None,
        publish: Publisher | None = None,
    ) -> None:
        self.rig = rig
        self.publish = publish
        self.interlock = interlock
        self.prepared = prepared
        self.settings = settings
        self.permit_reason = permit_reason
        self.stop = stop
        self.truth = truth
        self.recorder = recorder
        self.frame_clock = frame_clock
        self.progress = progress
        self.publisher = publisher
        capacity = None if settings.max_frames is None else settings.max_frames + 2
        self.log = FrameLog(capacity)
        self.events: list[MonitoringEvent] = []
        # Frame-check state.
        self._camera_names = prepared.camera_names
        self._n_cameras = len(self._camera_names)
        self._images: list[Any] = [None] * self._n_cameras
        self._last_frame_number: int | None = None
        self._last_timestamp_s: float | None = None
        self._late_after_s = (
            None
            if settings.frame_interval_s is None
            else settings.late_factor * settings.frame_interval_s
        )
        self._max_age_s = settings.max_frame_age_s
        if self._max_age_s is not None and frame_clock is None:
            raise InputError("max_frame_age_s needs a frame_clock", field="max_frame_age_s")
        # Per-frame results (floats; no allocation).
        self._displacements_mm = prepared.targets.displacement  # (K, 3), written by solve
        self._within = np.zeros(len(prepared.targets), dtype=bool)
        self._tolerance_mm = float(settings.tolerance_mm)
        self._tolerance_sq_mm2 = self._tolerance_mm * self._tolerance_mm
        self._frame_number = -1
        self._timestamp_s = 0.0
        self._max_mm = math.nan
        self._tumour_mm = math.nan
        self._entry_mm = math.nan
        self._failed_target = -1
        self._failed_ray = -1
        self._detail = ""
        # Each window's mass against the baseline of the ray-consistency check (same frames).
        self._mass = WindowMass(
            np.isin(np.arange(len(prepared.centring.rays)), prepared.targets.ray_slots),
            settings.consistency_baseline_frames,
            settings.consistency_gate_sigma,
            settings.consistency_mass_floor,
        )
        self._by_mass = False
        # The frame path's objects and views, looked up once (their buffers never move).
        self._centring = prepared.centring
        self._targets = prepared.targets
        self._transfer = prepared.transfer
        self._consistency = prepared.consistency
        self._s0 = prepared.centring.sums[:, 0]
        # Outcome.
        self.end: MonitoringEnd | None = None
        self.reason = ""
        self.fault: Fault | None = None
        self.beam_off_frame: int | None = None
        self.armed = False
        self.beam_on_frames = 0
        self.permit_on_s = 0.0
        self.frames = 0
        self.movement_frame: int | None = None
        self.hold_true_mm: float | None = None
        self.realtime: dict[str, Any] = {}
        """How the loop ran (scheduling granted, refusals), for the summary."""

    # ------------------------------------------------------------------ the hot path
    def _process(self, frames: Sequence[Any]) -> Fault | None:
        """Decide one frame: None for fully healthy, else the fault (details in attributes)."""
        n_cameras = self._n_cameras
        if len(frames) != n_cameras:
            self._detail = f"the rig delivered {len(frames)} frames for {n_cameras} cameras"
            return Fault.FRAME_FAULT
        images = self._images
        names = self._camera_names
        for c in range(n_cameras):
            frame = frames[c]
            if frame.camera != names[c]:
                self._detail = f"frame {c} is from camera {frame.camera!r}, {names[c]!r} expected"
                return Fault.FRAME_FAULT
            images[c] = frame.image
        first = frames[0]
        number = first.frame_number
        stamp = first.timestamp_s
        self._frame_number = number
        self._timestamp_s = stamp
        last = self._last_frame_number
        if last is not None and number <= last:
            self._detail = f"frame {number} is not newer than frame {last}"
            return Fault.FRAME_FAULT
        # The frame's own time first (valid, then on the frame clock), then against the previous
        # frame's: each fault is held in the frame that carries it, with its own reason (a stamp
        # set back would otherwise pass, and the next, honest frame be "late" after it).
        if not math.isfinite(stamp):
            self._detail = f"frame {number} has no valid capture time ({stamp!r})"
            return Fault.FRAME_FAULT
        max_age_s = self._max_age_s
        if max_age_s is not None and self.frame_clock is not None:
            age = self.frame_clock() - stamp
            # Both bounds: a frame clock that stopped makes every frame younger than the last,
            # and "from the future" by more than the limit is as suspect as old.
            if not -max_age_s <= age <= max_age_s:
                self._detail = (
                    f"frame {number} is {1e3 * age:.1f} ms old (limit {1e3 * max_age_s:.1f} ms)"
                    if age > 0.0
                    else f"frame {number} was captured {-1e3 * age:.1f} ms after the frame "
                    f"clock's present (limit {1e3 * max_age_s:.1f} ms): the frame clock stopped "
                    "or is not the clock of the capture times"
                )
                return Fault.LATE_FRAME
        previous = self._last_timestamp_s
        if previous is not None:
            if not previous < stamp:
                self._detail = stamp_not_after(number, last, stamp, previous)
                return Fault.FRAME_FAULT
            late_after_s = self._late_after_s
            if late_after_s is not None and stamp - previous > late_after_s:
                self._detail = (
                    f"frame {number} came {1e3 * (stamp - previous):.1f} ms after the "
                    f"previous one (limit {1e3 * late_after_s:.1f} ms)"
                )
                return Fault.LATE_FRAME
        self._last_frame_number = number
        self._last_timestamp_s = stamp

        centring = self._centring
        centring.compute(images)  # every window of every camera at once
        targets = self._targets
        targets.solve(centring.uv)  # every target's displacement and ray residuals
        # One test of every target: the largest squared displacement; a NaN (an absent or edge
        # ray) propagates through the maximum and is not ≤ (a hold).
        largest_sq = float(_largest(targets.distance_sq))
        if not largest_sq <= self._tolerance_sq_mm2:
            fault = self._first_failure()
            return self._or_disturbed(fault) if fault is Fault.TARGET_MOVED else fault
        self._max_mm = math.sqrt(largest_sq)
        tumour, entry = self._transfer.update(targets.displacement)
        self._tumour_mm = tumour
        self._entry_mm = entry
        if not tumour <= self._tolerance_mm:  # NaN is a movement (see the targets' test)
            return self._or_disturbed(Fault.TUMOUR_MOVED)
        if not entry <= self._tolerance_mm:
            return self._or_disturbed(Fault.ENTRY_MOVED)
        consistency = self._consistency
        s0 = self._s0
        if consistency.ready:
            # The mass first: it names the disturbed camera where two rays cannot tell which.
            if not self._mass.consistent(s0):
                self._by_mass = True
                return Fault.RAY_INCONSISTENT
            if not consistency.consistent(targets.residual):
                return Fault.RAY_INCONSISTENT
        else:
            consistency.add(targets.residual)
            self._mass.add(s0)
        return None

    def _or_disturbed(self, fault: Fault) -> Fault:
        """A displacement beyond the tolerance while a window's mass changed beyond its gate is
        a reflection or an occlusion pulling a centroid, not the patient: RAY_INCONSISTENT,
        naming the window (off the common path; before the baseline, the movement stands).
        """
        mass = self._mass
        if mass.ready and not mass.consistent(self._s0):
            self._by_mass = True
            return Fault.RAY_INCONSISTENT
        return fault

    def _first_failure(self) -> Fault:
        """The first target in processing order that fails, as §8.5 (iii)-(iv) take them.

        Off the common path (a frame that holds): its rays in order — an empty window is
        ABSENT, weight on the border AT_EDGE — else its displacement is beyond the tolerance.
        ``_max_mm`` is the largest displacement of the targets before it (and its own when it
        moved), as a loop over the targets that stops at the first failure would give.
        """
        prepared = self.prepared
        targets = prepared.targets
        sums = prepared.centring.sums
        distance_sq = targets.distance_sq
        np.less_equal(distance_sq, self._tolerance_sq_mm2, out=self._within)  # NaN: False
        failing = int(np.argmin(self._within))  # the first False
        largest_sq = float(distance_sq[:failing].max()) if failing else 0.0
        self._failed_target = failing
        for ray in targets.rays_of(failing):
            if sums[ray, 0] == 0.0 or sums[ray, 3] > 0.0:  # §8.5 (iv): no further calculation
                self._failed_ray = ray
                self._max_mm = math.sqrt(largest_sq) if failing else math.nan
                if sums[ray, 0] == 0.0:
                    return Fault.TARGET_ABSENT
                return Fault.TARGET_AT_EDGE
        own = float(distance_sq[failing])
        self._max_mm = math.sqrt(largest_sq) if own <= largest_sq else math.sqrt(own)
        return Fault.TARGET_MOVED

    # ------------------------------------------------------------------ messages
    def _describe(self, fault: Fault) -> str:
        """The sentence for a fault found by :meth:`_process` (built off the timed path)."""
        prepared = self.prepared
        if fault in (Fault.TARGET_ABSENT, Fault.TARGET_AT_EDGE):
            ray = prepared.centring.rays[self._failed_ray]
            return window_fault(
                fault, prepared.monitored_ids[self._failed_target], self._camera_names[ray.camera]
            )
        if fault is Fault.RAY_INCONSISTENT and self._by_mass:
            return mass_change(prepared, self._camera_names, self._mass)
        if fault is Fault.RAY_INCONSISTENT:
            return inconsistency(prepared, self._camera_names, self.settings.consistency_floor_px)
        values = {
            Fault.TARGET_MOVED: self._max_mm,
            Fault.TUMOUR_MOVED: self._tumour_mm,
            Fault.ENTRY_MOVED: self._entry_mm,
        }
        if fault in values:
            target = prepared.monitored_ids[self._failed_target] if self._failed_target >= 0 else ""
            return moved(fault, target, values[fault], self._tolerance_mm)
        return self._detail

    def _interlock_cause(self, state: PermitState) -> str:
        """Why the interlock dropped the permit, in its own words (e.g. the heartbeat missed)."""
        changes = self.interlock.changes
        last = changes[-1] if changes else None
        if last is None or last.state is PermitState.ON:
            return f"the interlock dropped the permit (state {state.value})"
        return f"the interlock dropped the permit: {last.reason}"

    # ------------------------------------------------------------------ permit actions
    def _drop(self, reason: str) -> str:
        """Drop the permit now; returns a note when the interlock reported a problem."""
        try:
            self.interlock.drop(reason)
        except Exception as exc:  # the permit is FAULT (off) or the relay's watchdog opens it
            return f"; the interlock reported: {exc}"
        return ""

    def _arm(self, index: int) -> Fault | None:
        """The explicit permit request after the first healthy frame."""
        try:
            self.interlock.request_permit(self.permit_reason)
        except Exception as exc:
            self._detail = f"the permit was refused: {exc}"
            return Fault.INTERLOCK
        if self.interlock.state is not PermitState.ON:
            self._detail = f"the permit request left the interlock {self.interlock.state.value}"
            return Fault.INTERLOCK
        self.armed = True
        self.permit_on_s = self._timestamp_s
        self.recorder.permit_changes(index)
        self._event(index, "permit_on", f"beam permit on: {self.permit_reason}", {})
        return None

    def record_realtime_refusal(self, notes: str) -> None:
        """Record (before the first frame) what the operating system did not grant the loop."""
        self._event(
            None,
            "realtime",
            f"the monitoring loop runs without all it asked for: {notes}",
            {"realtime": self.realtime},
        )

    def _event(self, index: int | None, kind: str, message: str, detail: dict[str, Any]) -> None:
        self.events.append(MonitoringEvent(index, kind, message))
        self.recorder.event(index, kind, {"message": message, **detail})

    # ------------------------------------------------------------------ the loop
    def run(self) -> None:
        """Grab, decide, act, log — until the dose, a stop, a movement or a fault."""
        perf = time.perf_counter
        log = self.log
        interlock = self.interlock
        settings = self.settings
        batch = settings.batch_frames
        index = 0
        while True:
            try:
                if self.stop is not None and self.stop():
                    self._finish_normally(index, MonitoringEnd.OPERATOR_STOP, "operator stop")
                    return
                frames = self.rig.grab()
            except DeviceFault as exc:
                self._hold(index, Fault.FRAME_FAULT, f"camera rig: {exc}", frame_row=False)
                return
            except Exception as exc:
                self._hold(index, Fault.EXCEPTION, describe_exception(exc), frame_row=False)
                return
            t0 = perf()  # frame arrival
            try:
                fault = self._process(frames)
            except Exception as exc:
                fault = Fault.EXCEPTION
                self._detail = describe_exception(exc)
            t1 = perf()  # decision
            if fault is None:
                state = interlock.heartbeat()
                if not self.armed:
                    fault = self._arm(index)
                elif state is not PermitState.ON:
                    fault = Fault.INTERLOCK
                    self._detail = self._interlock_cause(state)
            if fault is not None:
                message = self._describe(fault)
                note = self._drop(f"{fault.value}: {message}")  # beam off first …
                self._publish(None, permit_on=False)
                self._row(index, (t1 - t0) * 1e3, fault)
                self._hold(index, fault, message + note, frame_row=True)  # … then the records
                if fault.is_movement:
                    self._follow_truth(index)
                return
            self.beam_on_frames += 1
            self._publish(self._displacements_mm, permit_on=True)
            self._row(index, (t1 - t0) * 1e3, None)
            if self._dose_complete():
                self._finish_normally(index, MonitoringEnd.DOSE_COMPLETE, "dose complete")
                return
            if self.recorder.pending(log) >= batch:
                self.recorder.flush(log)
                gc.collect(1)  # between frames, never inside one (see run_monitoring)
                if self.progress is not None:
                    self.progress(log.n)
            index += 1

    def _publish(self, displacements: Any, *, permit_on: bool) -> None:
        """Hand the frame to the live stream, if any: a copy and a queue append, never a wait."""
        publisher = self.publisher
        if publisher is None:
            return
        try:
            publisher.publish(self._timestamp_s, displacements, permit_on)
        except Exception:  # a broken stream costs its own messages, never the loop or the permit
            self.publisher = None

    def _follow_truth(self, index: int) -> None:
        """After a movement hold that came before the truth crossed the tolerance, keep asking
        the simulator (beam already off, nothing processed or recorded) for up to
        ``truth_followup_frames`` grabs, so that ``movement_frame`` is known.
        """
        if self.truth is None or self.movement_frame is not None:
            return
        for k in range(1, self.settings.truth_followup_frames + 1):
            try:
                frames = self.rig.grab()
                values = np.asarray(self.truth(frames[0].frame_number), dtype=np.float64)
            except Exception:
                return
            if float(values[self.prepared.truth_rows].max()) > self._tolerance_mm:
                self.movement_frame = index + k
                return

    def _dose_complete(self) -> bool:
        settings = self.settings
        if settings.max_frames is not None and self.beam_on_frames >= settings.max_frames:
            return True
        return (
            settings.beam_on_s is not None
            and self._timestamp_s - self.permit_on_s >= settings.beam_on_s
        )

    def _row(self, index: int, processing_ms: float, fault: Fault | None) -> None:
        """Log one processed frame (after the decision) and ask the truth about it."""
        log = self.log
        row = log.reserve()
        log.frame[row] = index
        log.camera_frame[row] = self._frame_number
        log.timestamp_s[row] = self._timestamp_s
        log.processing_ms[row] = processing_ms
        log.max_mm[row] = self._max_mm
        ok = fault is None or fault in (Fault.TUMOUR_MOVED, Fault.ENTRY_MOVED, Fault.INTERLOCK)
        log.tumour_mm[row] = self._tumour_mm if ok else math.nan
        log.entry_mm[row] = self._entry_mm if ok else math.nan
        log.permit_on[row] = fault is None and self.interlock.state is PermitState.ON
        log.fault[row] = -1 if fault is None else fault.code
        self.frames = log.n
        if self.publish is not None:  # after the decision and the permit action
            d = self._displacements_mm
            self.publish(
                FramePublication(
                    index,
                    self._frame_number,
                    self._timestamp_s,
                    processing_ms,
                    self._max_mm,
                    float(log.tumour_mm[row]),
                    float(log.entry_mm[row]),
                    np.sqrt((d * d).sum(axis=1)),
                    self.prepared.monitored_ids,
                    bool(log.permit_on[row]),
                    fault,
                )
            )
        self._max_mm = self._tumour_mm = self._entry_mm = math.nan
        if self.truth is not None:
            values = np.asarray(self.truth(self._frame_number), dtype=np.float64)
            n_points = self.prepared.n_points
            if values.shape != (n_points,):
                raise InputError(
                    f"the truth source gave shape {values.shape}, ({n_points},) expected",
                    field="truth",
                )
            true_mm = float(values[self.prepared.truth_rows].max())
            log.truth_mm[row] = true_mm
            if self.movement_frame is None and true_mm > self._tolerance_mm:
                self.movement_frame = index
            if fault is not None:
                self.hold_true_mm = true_mm

    def _hold(self, index: int, fault: Fault, message: str, *, frame_row: bool) -> None:
        """The permit is off (or was never on); record why and end the run."""
        if not frame_row:
            message += self._drop(f"{fault.value}: {message}")
        self.fault = fault
        self.beam_off_frame = index
        self.end = MonitoringEnd.MOVEMENT if fault.is_movement else MonitoringEnd.FAULT
        self.reason = message
        self.recorder.permit_changes(index)
        self._event(index, fault.value, message, {"armed": self.armed})

    def _finish_normally(self, index: int, end: MonitoringEnd, reason: str) -> None:
        note = self._drop(reason)
        self.end = end
        self.reason = reason + note
        self.recorder.permit_changes(index)
        self._event(index, end.value, self.reason, {})

    def shutdown(self, error: BaseException | None) -> None:
        """Every way out: permit off first, then every record written."""
        self._publish(None, permit_on=False)
        problems = []
        if self.interlock.state is PermitState.ON:
            why = (
                "monitoring ended"
                if error is None
                else f"monitoring aborted: {describe_exception(error)}"
            )
            problems.append(self._drop(why))
        if self.end is None:
            self.end = MonitoringEnd.FAULT
            self.fault = Fault.EXCEPTION
            self.beam_off_frame = self.log.n
            self.reason = (
                "monitoring aborted"
                if error is None
                else f"monitoring aborted: {describe_exception(error)}"
            ) + "".join(problems)
            self.events.append(MonitoringEvent(self.log.n, Fault.EXCEPTION.value, self.reason))
        with contextlib.suppress(StoreError):  # the recorder journals from here; finish raises
            self.recorder.flush(self.log)
        self.recorder.permit_changes(self.beam_off_frame)
        if self.end is not None:
            self.recorder.finish(self.end, self.reason, self.beam_off_frame, self.details())

    def details(self) -> dict[str, Any]:
        """The summary's figures for the record."""
        pmax = self.log.processing_percentiles()[2]
        return {
            "fault": None if self.fault is None else self.fault.value,
            "beam_on_frames": self.beam_on_frames,
            "movement_frame": self.movement_frame,
            "false_holds": self.false_holds(),
            "processing_ms_max": pmax,
            "monitored": list(self.prepared.monitored_ids),
        }

    def false_holds(self) -> int:
        """Movement holds without a true movement (tolerance − noise allowance)."""
        if self.fault is None or not self.fault.is_movement or self.hold_true_mm is None:
            return 0
        limit = self._tolerance_mm - self.settings.noise_allowance_mm
        return int(self.hold_true_mm < limit)

    def summary(self) -> MonitoringSummary:
        """The run's frozen result (after :meth:`shutdown`)."""
        return summary_of(self)
