"""Monitoring the patient with the beam on (thesis §8.5, §9.4): SPG's safety-critical hot path.

The loop
--------
:func:`run_monitoring` grabs a frame from every camera, processes it and then either refreshes
the beam permit (a fully healthy frame) or drops it at once, and repeats until the dose is
complete, the operator stops, or the patient moves.  Processing one frame (§8.5 (i)-(iv)):

1. **Frame checks.**  The rig's frame guard already refused dropped, duplicated, frozen and
   out-of-sync frames (:mod:`spg.devices.frame_guard`; they arrive here as a
   :class:`~spg.errors.DeviceFault`); the loop checks that every camera delivered, in order,
   a newer frame than before, not later than ``late_factor`` frame intervals after the previous
   one and not older than ``max_frame_age_s``.
2. **Centring** in fixed windows around each reference target's expected image position — no
   thresholding dialogue, no identification, no search (§8.5 (i)-(ii)); the window size follows
   Fig. 8.5 from the target's image size and the tolerance
   (:mod:`spg.workflow.monitoring_windows`).  All windows are centred together in one
   vectorised pass (a few microseconds; cheaper than a single window handled alone in Python).
3. **Targets one by one** in processing order (§8.5 (iii)): for each target, its windows' sums
   — zero means the target left its window and the beam goes off "without any further
   calculations" (§8.5 (iv)); weight on a window's border means it is leaving — then its
   intersection, compared with its desired position (the position at the end of positioning).
   The first target beyond the tolerance ends the frame.
4. **Tumour and entry point** by the non-iterative least-squares transform of the targets'
   displacements (:class:`~spg.workflow.monitoring_geometry.PointTransfer`), each checked
   against the tolerance.

Any exception while processing — in centring, intersection, the transform or the checks — is a
fault like any other: the permit is dropped.  The permit is raised exactly once, by an explicit
:meth:`~spg.devices.protocols.Interlock.request_permit` after the first fully healthy frame
(the interlock needs a fresh heartbeat), and never again after a drop: a hold ends the run.
Whatever happens, the permit is off when :func:`run_monitoring` returns or raises
(``try``/``finally``).

Timing: processing time runs from the frame's arrival (``grab`` returned) to the decision; the
heartbeat or drop, the records and the truth are outside it.  The hot path allocates nothing
but a few small Python objects: buffers are prepared once, per-target arithmetic is on floats.
Figures go into preallocated columns and reach the record store in batches between frames.
Python's automatic garbage collection is suspended while the loop runs (a collection pause can
take milliseconds) and the young generations are collected between frames after each batch.

Public API
----------
``run_monitoring(rig, interlock, cameras, reference, thresholds, *, permit_reason,
settings=None, camera_names=None, stop=None, truth=None, records=None, frame_clock=None,
progress=None) -> MonitoringSummary`` and :func:`monitor_session`, which adds the session
check (§8 order: monitoring needs a positioning within tolerance) and returns the session
after the run (:meth:`~spg.workflow.session.Session.held` after a hold).
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from spg.devices.protocols import CameraRig, Interlock, PermitState
from spg.errors import DeviceFault, InputError, StageRefused
from spg.geometry.camera import ProjectiveCamera
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring_geometry import LinearisedIntersections, PointTransfer
from spg.workflow.monitoring_log import FrameLog, MonitoringRecorder, MonitoringRecords
from spg.workflow.monitoring_types import (
    Fault,
    MonitoringEvent,
    MonitoringReference,
    MonitoringSettings,
    MonitoringSummary,
    ids_of,
)
from spg.workflow.monitoring_windows import (
    CentringStatus,
    WindowCentring,
    WindowLayout,
    plan_windows,
    ray_status,
)
from spg.workflow.session import Session, Stage

__all__ = [
    "Fault",
    "MonitoringEnd",
    "MonitoringEvent",
    "MonitoringRecords",
    "MonitoringReference",
    "MonitoringSettings",
    "MonitoringSummary",
    "TruthSource",
    "monitor_session",
    "prepare_monitoring",
    "run_monitoring",
]

#: The simulator's truth: the rig's frame number → the *true* displacement (mm) of every point of
#: the reference from where it was at the end of positioning, ``(K + 2,)`` in the order of
#: :attr:`MonitoringReference.points_beam_mm` (targets, tumour, entry).  The loop takes the
#: largest over the points it monitors.
TruthSource = Callable[[int], ArrayLike]


class _Prepared:
    """Everything computed once before the first frame (windows, solvers, buffers)."""

    def __init__(
        self,
        cameras: Sequence[ProjectiveCamera],
        camera_names: Sequence[str],
        reference: MonitoringReference,
        thresholds: Sequence[int],
        settings: MonitoringSettings,
    ) -> None:
        C = len(cameras)
        if C < 2:
            raise InputError(f"monitoring needs at least 2 cameras, got {C}", field="cameras")
        if reference.seen is not None and reference.seen.shape[0] != C:
            raise InputError(
                f"reference.seen has {reference.seen.shape[0]} rows for {C} cameras", field="seen"
            )
        self.camera_names = tuple(camera_names)
        self.layout: WindowLayout = plan_windows(
            cameras,
            self.camera_names,
            reference.targets_beam_mm,
            np.asarray(reference.diameters_mm),
            settings.tolerance_mm,
            seen=reference.seen,
            target_names=reference.target_ids,
            neighbours_mm=reference.neighbours_beam_mm,
            settings=settings.windows,
        )
        monitored = self.layout.monitored
        if len(monitored) < 3:
            excluded = "; ".join(
                f"{reference.target_ids[k]}: {why}" for k, why in self.layout.excluded
            )
            raise InputError(
                f"monitoring needs at least 3 reference targets with trusted windows in 2 "
                f"cameras, found {len(monitored)} ({excluded})",
                field="reference",
            )
        self.centring = WindowCentring(self.layout, thresholds, settings.polarity)
        self.targets = LinearisedIntersections(
            cameras, reference.targets_beam_mm, self.centring.rays, monitored
        )
        self.transfer = PointTransfer(
            reference.targets_beam_mm[list(monitored)],
            np.vstack([reference.tumour_beam_mm, reference.entry_beam_mm]),
        )
        self.monitored_ids = ids_of(reference, monitored)
        K = len(reference.target_ids)
        # Rows of a truth vector (targets, tumour, entry) that this run monitors.
        self.truth_rows = np.array([*monitored, K, K + 1], dtype=np.intp)
        self.n_points = K + 2
        self.excluded = tuple((reference.target_ids[k], why) for k, why in self.layout.excluded)
        self.thresholds = tuple(int(t) for t in thresholds)

    def windows_px(self) -> dict[str, list[int]]:
        """Largest window per camera, ``[width, height]`` pixels."""
        out: dict[str, list[int]] = {}
        for ray in self.centring.rays:
            name = self.camera_names[ray.camera]
            w, h = (2 * int(v) + 1 for v in ray.half_px)
            old = out.get(name, [0, 0])
            out[name] = [max(old[0], w), max(old[1], h)]
        return out

    def record_settings(self, settings: MonitoringSettings) -> dict[str, Any]:
        """The run's settings for the record (JSON-ready)."""
        return {
            "tolerance_mm": settings.tolerance_mm,
            "windows_px": self.windows_px(),
            "flooding_px": settings.windows.flooding_px,
            "margin_px": settings.windows.margin_px,
            "thresholds": dict(zip(self.camera_names, self.thresholds, strict=True)),
            "excluded": {k: why for k, why in self.excluded},
            "frame_interval_s": settings.frame_interval_s,
            "beam_on_s": settings.beam_on_s,
            "max_frames": settings.max_frames,
        }


def prepare_monitoring(
    cameras: Sequence[ProjectiveCamera],
    camera_names: Sequence[str],
    reference: MonitoringReference,
    thresholds: Sequence[int],
    settings: MonitoringSettings | None = None,
) -> WindowLayout:
    """The window layout monitoring would use (for a report, or to check before the beam).

    Raises the same errors as :func:`run_monitoring`'s set-up.
    """
    return _Prepared(
        cameras, camera_names, reference, thresholds, settings or MonitoringSettings()
    ).layout


class _Loop:
    """One monitoring run (see the module notes)."""

    def __init__(
        self,
        rig: CameraRig,
        interlock: Interlock,
        prepared: _Prepared,
        settings: MonitoringSettings,
        permit_reason: str,
        stop: Callable[[], bool] | None,
        truth: TruthSource | None,
        recorder: MonitoringRecorder,
        frame_clock: Callable[[], float] | None,
        progress: Callable[[int], None] | None,
    ) -> None:
        self.rig = rig
        self.interlock = interlock
        self.p = prepared
        self.settings = settings
        self.permit_reason = permit_reason
        self.stop = stop
        self.truth = truth
        self.rec = recorder
        self.frame_clock = frame_clock
        self.progress = progress
        capacity = None if settings.max_frames is None else settings.max_frames + 2
        self.log = FrameLog(capacity)
        self.events: list[MonitoringEvent] = []
        # Frame-check state.
        self._names = prepared.camera_names
        self._C = len(self._names)
        self._images: list[Any] = [None] * self._C
        self._last_number: int | None = None
        self._last_stamp: float | None = None
        self._late_after = (
            None
            if settings.frame_interval_s is None
            else settings.late_factor * settings.frame_interval_s
        )
        self._max_age = settings.max_frame_age_s
        if self._max_age is not None and frame_clock is None:
            raise InputError("max_frame_age_s needs a frame_clock", field="max_frame_age_s")
        # Per-frame results (floats; no allocation).
        T = len(prepared.targets)
        self._D = np.zeros((T, 3))
        self._tol = float(settings.tolerance_mm)
        self._tol2 = self._tol * self._tol
        self._number = -1
        self._stamp = 0.0
        self._max = math.nan
        self._tumour = math.nan
        self._entry = math.nan
        self._fail_target = -1
        self._fail_ray = -1
        self._detail = ""
        # Outcome.
        self.end: MonitoringEnd | None = None
        self.reason = ""
        self.fault: Fault | None = None
        self.beam_off_frame: int | None = None
        self.armed = False
        self.beam_frames = 0
        self.on_stamp = 0.0
        self.frames = 0
        self.movement_frame: int | None = None
        self.hold_truth: float | None = None

    # ------------------------------------------------------------------ the hot path
    def _process(self, frames: Sequence[Any]) -> Fault | None:
        """Decide one frame: None for fully healthy, else the fault (details in attributes)."""
        C = self._C
        if len(frames) != C:
            self._detail = f"the rig delivered {len(frames)} frames for {C} cameras"
            return Fault.FRAME_FAULT
        images = self._images
        names = self._names
        for c in range(C):
            f = frames[c]
            if f.camera != names[c]:
                self._detail = f"frame {c} is from camera {f.camera!r}, {names[c]!r} expected"
                return Fault.FRAME_FAULT
            images[c] = f.image
        first = frames[0]
        number = first.frame_number
        stamp = first.timestamp_s
        self._number = number
        self._stamp = stamp
        last = self._last_number
        if last is not None and number <= last:
            self._detail = f"frame {number} is not newer than frame {last}"
            return Fault.FRAME_FAULT
        late = self._late_after
        if late is not None and self._last_stamp is not None and stamp - self._last_stamp > late:
            self._detail = (
                f"frame {number} came {1e3 * (stamp - self._last_stamp):.1f} ms after the "
                f"previous one (limit {1e3 * late:.1f} ms)"
            )
            return Fault.LATE_FRAME
        if self._max_age is not None and self.frame_clock is not None:
            age = self.frame_clock() - stamp
            if age > self._max_age:
                self._detail = (
                    f"frame {number} is {1e3 * age:.1f} ms old (limit {1e3 * self._max_age:.1f} ms)"
                )
                return Fault.LATE_FRAME
        self._last_number = number
        self._last_stamp = stamp

        moments = self.p.centring.measure(images)
        targets = self.p.targets
        D = self._D
        tol2 = self._tol2
        biggest = 0.0
        sx = sy = sz = 0.0
        n_targets = len(targets)
        for n in range(n_targets):
            ray = targets.locate(n, moments)
            if ray >= 0:
                self._fail_target = n
                self._fail_ray = ray
                self._max = math.sqrt(biggest) if n else math.nan
                if ray_status(moments[ray]) is CentringStatus.ABSENT:
                    return Fault.TARGET_ABSENT
                return Fault.TARGET_AT_EDGE
            dx = targets.dx
            dy = targets.dy
            dz = targets.dz
            d2 = dx * dx + dy * dy + dz * dz
            if d2 > biggest:
                biggest = d2
            if d2 > tol2:
                self._fail_target = n
                self._max = math.sqrt(biggest)
                return Fault.TARGET_MOVED
            D[n, 0] = dx
            D[n, 1] = dy
            D[n, 2] = dz
            sx += dx
            sy += dy
            sz += dz
        self._max = math.sqrt(biggest)
        tumour, entry = self.p.transfer.update(D, sx / n_targets, sy / n_targets, sz / n_targets)
        self._tumour = tumour
        self._entry = entry
        if tumour > self._tol:
            return Fault.TUMOUR_MOVED
        if entry > self._tol:
            return Fault.ENTRY_MOVED
        return None

    # ------------------------------------------------------------------ messages
    def _describe(self, fault: Fault) -> str:
        """The sentence for a fault found by :meth:`_process` (built off the timed path)."""
        ids = self.p.monitored_ids
        if fault in (Fault.TARGET_ABSENT, Fault.TARGET_AT_EDGE):
            ray = self.p.centring.rays[self._fail_ray]
            where = f"target {ids[self._fail_target]} in camera {self._names[ray.camera]}"
            if fault is Fault.TARGET_ABSENT:
                return f"{where}: no target in its window (moved beyond the tolerance, or no light)"
            return f"{where}: the target reaches its window's border (it is leaving the window)"
        if fault is Fault.TARGET_MOVED:
            return (
                f"target {ids[self._fail_target]} moved {self._max:.2f} mm from its desired "
                f"position (tolerance {self._tol:g} mm)"
            )
        if fault is Fault.TUMOUR_MOVED:
            return f"the tumour point moved {self._tumour:.2f} mm (tolerance {self._tol:g} mm)"
        if fault is Fault.ENTRY_MOVED:
            return f"the entry point moved {self._entry:.2f} mm (tolerance {self._tol:g} mm)"
        return self._detail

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
        self.on_stamp = self._stamp
        self.rec.permit_changes(index)
        self._event(index, "permit_on", f"beam permit on: {self.permit_reason}", {})
        return None

    def _event(self, index: int | None, kind: str, message: str, detail: dict[str, Any]) -> None:
        self.events.append(MonitoringEvent(index, kind, message))
        self.rec.event(index, kind, {"message": message, **detail})

    # ------------------------------------------------------------------ the loop
    def run(self) -> None:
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
                self._hold(index, Fault.EXCEPTION, _exception(exc), frame_row=False)
                return
            t0 = perf()  # frame arrival
            try:
                fault = self._process(frames)
            except Exception as exc:
                fault = Fault.EXCEPTION
                self._detail = _exception(exc)
            t1 = perf()  # decision
            if fault is None:
                state = interlock.heartbeat()
                if not self.armed:
                    fault = self._arm(index)
                elif state is not PermitState.ON:
                    fault = Fault.INTERLOCK
                    self._detail = f"the interlock dropped the permit (state {state.value})"
            if fault is not None:
                message = self._describe(fault)
                note = self._drop(f"{fault.value}: {message}")  # beam off first …
                self._row(index, (t1 - t0) * 1e3, fault)
                self._hold(index, fault, message + note, frame_row=True)  # … then the records
                if fault.is_movement:
                    self._follow_truth(index)
                return
            self.beam_frames += 1
            self._row(index, (t1 - t0) * 1e3, None)
            if self._dose_complete():
                self._finish_normally(index, MonitoringEnd.DOSE_COMPLETE, "dose complete")
                return
            if self.rec.pending(log) >= batch:
                self.rec.flush(log)
                gc.collect(1)  # between frames, never inside one (see run_monitoring)
                if self.progress is not None:
                    self.progress(log.n)
            index += 1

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
            if float(values[self.p.truth_rows].max()) > self._tol:
                self.movement_frame = index + k
                return

    def _dose_complete(self) -> bool:
        s = self.settings
        if s.max_frames is not None and self.beam_frames >= s.max_frames:
            return True
        return s.beam_on_s is not None and self._stamp - self.on_stamp >= s.beam_on_s

    def _row(self, index: int, processing_ms: float, fault: Fault | None) -> None:
        """Log one processed frame (after the decision) and ask the truth about it."""
        log = self.log
        r = log.reserve()
        log.frame[r] = index
        log.camera_frame[r] = self._number
        log.timestamp_s[r] = self._stamp
        log.processing_ms[r] = processing_ms
        log.max_mm[r] = self._max
        ok = fault is None or fault in (Fault.TUMOUR_MOVED, Fault.ENTRY_MOVED, Fault.INTERLOCK)
        log.tumour_mm[r] = self._tumour if ok else math.nan
        log.entry_mm[r] = self._entry if ok else math.nan
        log.permit_on[r] = fault is None and self.interlock.state is PermitState.ON
        log.fault[r] = -1 if fault is None else fault.code
        self.frames = log.n
        self._max = self._tumour = self._entry = math.nan
        if self.truth is not None:
            values = np.asarray(self.truth(self._number), dtype=np.float64)
            if values.shape != (self.p.n_points,):
                raise InputError(
                    f"the truth source gave shape {values.shape}, ({self.p.n_points},) expected",
                    field="truth",
                )
            true_mm = float(values[self.p.truth_rows].max())
            log.truth_mm[r] = true_mm
            if self.movement_frame is None and true_mm > self._tol:
                self.movement_frame = index
            if fault is not None:
                self.hold_truth = true_mm

    def _hold(self, index: int, fault: Fault, message: str, *, frame_row: bool) -> None:
        """The permit is off (or was never on); record why and end the run."""
        if not frame_row:
            message += self._drop(f"{fault.value}: {message}")
        self.fault = fault
        self.beam_off_frame = index
        self.end = MonitoringEnd.MOVEMENT if fault.is_movement else MonitoringEnd.FAULT
        self.reason = message
        self.rec.permit_changes(index)
        self._event(index, fault.value, message, {"armed": self.armed})

    def _finish_normally(self, index: int, end: MonitoringEnd, reason: str) -> None:
        note = self._drop(reason)
        self.end = end
        self.reason = reason + note
        self.rec.permit_changes(index)
        self._event(index, end.value, self.reason, {})

    def shutdown(self, error: BaseException | None) -> None:
        """Every way out: permit off first, then every record written."""
        problems = []
        if self.interlock.state is PermitState.ON:
            why = (
                "monitoring ended" if error is None else f"monitoring aborted: {_exception(error)}"
            )
            problems.append(self._drop(why))
        if self.end is None:
            self.end = MonitoringEnd.FAULT
            self.fault = Fault.EXCEPTION
            self.beam_off_frame = self.log.n
            self.reason = (
                "monitoring aborted"
                if error is None
                else f"monitoring aborted: {_exception(error)}"
            ) + "".join(problems)
            self.events.append(MonitoringEvent(self.log.n, Fault.EXCEPTION.value, self.reason))
        self.rec.flush(self.log)
        self.rec.permit_changes(self.beam_off_frame)
        if self.end is not None:
            self.rec.finish(self.end, self.reason, self.beam_off_frame, self.details())

    def details(self) -> dict[str, Any]:
        """The summary's figures for the record."""
        pmax = self.log.processing_percentiles()[2]
        return {
            "fault": None if self.fault is None else self.fault.value,
            "beam_on_frames": self.beam_frames,
            "movement_frame": self.movement_frame,
            "false_holds": self.false_holds(),
            "processing_ms_max": pmax,
            "monitored": list(self.p.monitored_ids),
        }

    def false_holds(self) -> int:
        """Movement holds without a true movement (tolerance − noise allowance)."""
        if self.fault is None or not self.fault.is_movement or self.hold_truth is None:
            return 0
        limit = self._tol - self.settings.noise_allowance_mm
        return int(self.hold_truth < limit)

    def summary(self) -> MonitoringSummary:
        log = self.log
        n = log.n
        p50, p99, pmax = log.processing_percentiles()
        measured = np.fmax(np.fmax(log.max_mm[:n], log.tumour_mm[:n]), log.entry_mm[:n])
        finite = np.isfinite(measured)
        truth = log.truth_mm[:n]
        # Measured against true only where the frame was evaluated in full (a hold frame stops
        # at the first failing target, so its figures cover only the points before it).
        complete = np.isfinite(log.tumour_mm[:n]) & np.isfinite(log.entry_mm[:n])
        both = complete & np.isfinite(truth)
        assert self.end is not None
        return MonitoringSummary(
            end=self.end,
            reason=self.reason,
            fault=self.fault,
            frames=n,
            beam_on_frames=self.beam_frames,
            processing_ms_p50=p50,
            processing_ms_p99=p99,
            processing_ms_max=pmax,
            movement_frame=self.movement_frame,
            beam_off_frame=self.beam_off_frame,
            false_holds=self.false_holds(),
            max_displacement_mm=float(measured[finite].max()) if finite.any() else None,
            max_true_error_mm=(
                float(np.abs(measured[both] - truth[both]).max()) if both.any() else None
            ),
            monitored=self.p.monitored_ids,
            excluded=self.p.excluded,
            windows_px=self.p.windows_px(),
            events=tuple(self.events),
            permit_changes=self.rec.permit_changes(self.beam_off_frame),
            monitoring_id=self.rec.monitoring_id,
            trace=log.trace(),
        )


def _exception(exc: BaseException) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_monitoring(
    rig: CameraRig,
    interlock: Interlock,
    cameras: Sequence[ProjectiveCamera],
    reference: MonitoringReference,
    thresholds: Sequence[int],
    *,
    permit_reason: str,
    settings: MonitoringSettings | None = None,
    camera_names: Sequence[str] | None = None,
    stop: Callable[[], bool] | None = None,
    truth: TruthSource | None = None,
    records: MonitoringRecords | None = None,
    frame_clock: Callable[[], float] | None = None,
    progress: Callable[[int], None] | None = None,
) -> MonitoringSummary:
    """Monitor the patient with the beam on until dose, stop or movement (§8.5).

    Parameters
    ----------
    rig : CameraRig
        Grabs one frame per camera (rig order); faulty frames raise
        :class:`~spg.errors.DeviceFault` (a :class:`~spg.devices.cameras.GuardedRig`).
    interlock : Interlock
        The fail-safe permit; it must be off.  The loop heartbeats it after every fully healthy
        frame and requests the permit once, after the first.
    cameras : sequence of ProjectiveCamera
        The calibrated cameras (e.g. :class:`~spg.geometry.dlt.DLTCamera`) with their pixel
        rasters (``.pixel``), rig order.
    reference : MonitoringReference
        The targets' desired positions and the tumour and entry points at the end of
        positioning.
    thresholds : sequence of int
        Threshold per camera, as kept from positioning (§8.5 (i)).
    permit_reason : str
        The explicit reason for the permit request, for the record (e.g. the operator's
        confirmation).
    settings : MonitoringSettings, optional
        Tolerance (2 mm), windows, late-frame limits and the dose.
    camera_names : sequence of str, optional
        Camera names in rig order; default ``rig.cameras``.
    stop : callable, optional
        Returns True when the operator stops the treatment; called from the loop's thread before
        every grab (``threading.Event().is_set`` is thread-safe).
    truth : callable, optional
        :data:`TruthSource` for simulations; the loop never needs it.
    records : MonitoringRecords, optional
        Where to record the run (start, every frame, events, permit changes, summary).
    frame_clock : callable, optional
        The clock of the frames' time stamps, for ``max_frame_age_s``.
    progress : callable, optional
        Called with the number of frames done, between frames, after each recorded batch.

    Returns
    -------
    MonitoringSummary

    Raises
    ------
    InputError
        Before anything is grabbed: a set-up that cannot be monitored (fewer than three
        targets with trusted windows, wrong shapes, missing rasters, no reason).
    StageRefused
        The permit was already on when monitoring was asked to start (it is dropped).
    """
    cfg = settings if settings is not None else MonitoringSettings()
    if not isinstance(permit_reason, str) or not permit_reason.strip():
        raise InputError("a permit request needs a reason for the record", field="permit_reason")
    names = camera_names if camera_names is not None else getattr(rig, "cameras", None)
    if names is None:
        raise InputError("the camera names are needed (the rig does not say)", field="camera_names")
    if len(names) != len(cameras):
        raise InputError(f"{len(names)} camera names for {len(cameras)} cameras", field="cameras")
    if interlock.state is PermitState.ON:
        interlock.drop("monitoring asked to start while the permit was on")
        raise StageRefused(
            "the beam permit was on before monitoring started; it has been dropped — only the "
            "monitoring loop may raise it"
        )
    prepared = _Prepared(cameras, names, reference, thresholds, cfg)
    recorder = MonitoringRecorder(records, interlock)
    loop = _Loop(
        rig, interlock, prepared, cfg, permit_reason, stop, truth, recorder, frame_clock, progress
    )
    recorder.start(prepared.monitored_ids, cfg.tolerance_mm, prepared.record_settings(cfg))
    error: BaseException | None = None
    # A collection pause of Python's garbage collector costs up to milliseconds; with automatic
    # collection suspended none can fall between a frame's arrival and its decision.  The loop
    # creates no reference cycles; the young generations are collected between frames after
    # each recorded batch, and the collector's state is restored on the way out.
    collecting = gc.isenabled()
    gc.disable()
    try:
        loop.run()
    except BaseException as exc:  # KeyboardInterrupt, or a failure outside the frame's try
        error = exc
        raise
    finally:
        try:
            loop.shutdown(error)
        finally:
            if collecting:
                gc.enable()
    return loop.summary()


def monitor_session(
    session: Session,
    rig: CameraRig,
    interlock: Interlock,
    cameras: Sequence[ProjectiveCamera],
    reference: MonitoringReference,
    thresholds: Sequence[int],
    **kwargs: Any,
) -> tuple[MonitoringSummary, Session]:
    """:func:`run_monitoring` behind the session check (§8 order).

    Returns
    -------
    (MonitoringSummary, Session)
        The session after the run: :meth:`Session.held` after a movement or a fault (positioning
        must be repeated), unchanged after dose complete or an operator stop.

    Raises
    ------
    StageRefused
        "monitoring needs a positioning within tolerance for plan …" and the like.
    """
    session.require(Stage.MONITORING, reference.plan_id)
    summary = run_monitoring(rig, interlock, cameras, reference, thresholds, **kwargs)
    return summary, (session.held() if summary.held else session)
