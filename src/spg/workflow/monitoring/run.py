"""Monitoring the patient with the beam on (thesis §8.5, §9.4): SPG's safety-critical hot path.

The loop
--------
:func:`run_monitoring` grabs a frame from every camera, processes it and then either refreshes
the beam permit (a fully healthy frame) or drops it at once, and repeats until the dose is
complete, the operator stops, or the patient moves.  Processing one frame (§8.5 (i)-(iv)):

1. **Frame checks.**  The rig's frame guard already refused dropped, duplicated, frozen and
   out-of-sync frames (:mod:`spg.devices.frame_guard`; they arrive here as a
   :class:`~spg.errors.DeviceFault`); the loop checks that every camera delivered, in order,
   a newer frame than before with a valid capture time later than the previous one's, not later
   than ``late_factor`` frame intervals after it and not older (nor further ahead) than
   ``max_frame_age_s`` on the frame clock — each in the frame that carries it.
2. **Centring** in fixed windows around each reference target's expected image position — no
   thresholding dialogue, no identification, no search (§8.5 (i)-(ii)); the window size follows
   Fig. 8.5 from the target's image size and the tolerance
   (:mod:`spg.geometry.windows`).  All windows are centred together in one
   vectorised pass (a few microseconds; cheaper than a single window handled alone in Python).
3. **Targets one by one** in processing order (§8.5 (iii)): for each target, its windows' sums
   — zero means the target left its window and the beam goes off "without any further
   calculations" (§8.5 (iv)); weight on a window's border means it is leaving — then its
   intersection, compared with its desired position (the position at the end of positioning).
   The first target beyond the tolerance ends the frame.
4. **Tumour and entry point** by the non-iterative least-squares transform of the targets'
   displacements (:class:`~spg.geometry.monitoring.PointTransfer`), each checked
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
The run executes in its own thread under the real-time runner
(:mod:`spg.workflow.monitoring.realtime`: scheduling, ``gc.freeze`` and automatic collection
off — a collection pause can take milliseconds — BLAS threads, switch interval); the young
generations are collected between frames after each batch.

Public API
----------
``run_monitoring(rig, interlock, cameras, reference, thresholds, *, permit_reason,
settings=None, camera_names=None, stop=None, truth=None, records=None, frame_clock=None,
progress=None) -> MonitoringSummary`` and :func:`monitor_session`, which adds the session
check (§8 order: monitoring needs a positioning within tolerance) and returns the session
after the run (:meth:`~spg.workflow.session.Session.held` after a hold).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from spg.devices.deadline import DEFAULT_GRAB_DEADLINE_S, DeadlineRig
from spg.devices.protocols import CameraRig, Interlock, PermitState
from spg.devices.scheduling import SchedulingOutcome
from spg.errors import InputError, StageRefused
from spg.geometry.camera import ProjectiveCamera
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.log import MonitoringRecorder, MonitoringRecords
from spg.workflow.monitoring.loop import MonitoringLoop
from spg.workflow.monitoring.publish import FramePublisher
from spg.workflow.monitoring.realtime import RealtimeSettings, run_in_loop_thread
from spg.workflow.monitoring.setup import PreparedMonitoring, prepare_monitoring
from spg.workflow.monitoring.types import (
    Fault,
    MonitoringEvent,
    MonitoringReference,
    MonitoringSettings,
    MonitoringSummary,
    Publisher,
    TruthSource,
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
    "RealtimeSettings",
    "TruthSource",
    "monitor_session",
    "prepare_monitoring",
    "run_monitoring",
]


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
    publisher: FramePublisher | None = None,
    publish: Publisher | None = None,
    grab_deadline_s: float = DEFAULT_GRAB_DEADLINE_S,
) -> MonitoringSummary:
    """Monitor the patient with the beam on until dose, stop or movement (§8.5).

    Parameters
    ----------
    rig : CameraRig
        Grabs one frame per camera (rig order); faulty frames raise
        :class:`~spg.errors.DeviceFault` (a :class:`~spg.devices.rig.GuardedRig`).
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
    publisher : FramePublisher, optional
        A live stream (OpenIGTLink, :mod:`spg.workflow.monitoring.publish`), handed each frame's
        displacements and the permit state; it never blocks the loop.
    publish : callable, optional
        Called with a :class:`~spg.workflow.monitoring.types.FramePublication` after every
        decided frame (after the permit action), from the loop's thread; it must not wait (the
        console stores it in a latest-value slot).
    grab_deadline_s : float
        A grab that takes longer is a frame fault ("the camera read hangs"): the beam is held,
        the fault recorded and the run ends cleanly (:class:`~spg.devices.deadline.DeadlineRig`).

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
    prepared = PreparedMonitoring(cameras, names, reference, thresholds, cfg)
    abort = threading.Event()

    def stopped() -> bool:
        return abort.is_set() or (stop is not None and stop())

    def body(outcome: SchedulingOutcome) -> MonitoringSummary:
        # In the loop's own thread (monitoring.realtime): the grab worker started here inherits
        # its scheduling; the records are written from here too.
        recorder = MonitoringRecorder(records, interlock)
        timed = DeadlineRig(rig, grab_deadline_s)
        loop = MonitoringLoop(
            timed,
            interlock,
            prepared,
            cfg,
            permit_reason,
            stopped,
            truth,
            recorder,
            frame_clock,
            progress,
            publisher,
            publish,
        )
        loop.realtime = {"thread": cfg.realtime.thread, **outcome.as_dict()}
        error: BaseException | None = None
        try:
            if publisher is not None:
                rows = {t: k for k, t in enumerate(reference.target_ids)}
                expected = np.asarray(reference.targets_beam_mm)[
                    [rows[t] for t in prepared.monitored_ids]
                ]
                publisher.start(prepared.monitored_ids, expected)
            recorder.start(
                prepared.monitored_ids,
                cfg.tolerance_mm,
                {**prepared.record_settings(cfg), "realtime": loop.realtime},
            )
            if outcome.degraded:
                loop.record_realtime_refusal("; ".join(outcome.notes))
            loop.run()
        except BaseException as exc:  # KeyboardInterrupt, or a failure outside the frame's try
            error = exc
            raise
        finally:
            try:
                loop.shutdown(error)
            finally:
                timed.stop()
        return loop.summary()

    # Garbage collection, scheduling, BLAS threads and the switch interval are set up (and
    # restored) by the real-time runner around the whole run; see monitoring.realtime.
    return run_in_loop_thread(body, cfg.realtime, abort, grab_deadline_s, interlock.drop)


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
