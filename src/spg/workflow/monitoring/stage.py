"""Monitoring as a workflow stage: from a positioning result in a workflow context (§8.4 → §8.5).

* :func:`reference_from_positioning` — the :class:`~spg.workflow.monitoring.types.
  MonitoringReference` a positioning run leaves: the last determination's reference targets,
  tumour and entry points (the desired positions) and which camera saw which target.
* :func:`monitor_positioned` — :func:`~spg.workflow.monitoring.run.monitor_session` on the
  context's rig, session and records, with the positioning's cameras and thresholds.
* :func:`run_monitor_stage` — what ``spg monitor`` does: optionally re-determine the patient's
  position first (§8.4.5, through positioning: a patient still in place needs no move), set the
  patient's breathing and movement and take the truth when the room offers them
  (:class:`~spg.workflow.monitoring.aids.MonitoringAids`), then monitor.

Positioning does not carry over between commands (:func:`~spg.workflow.context.
restore_session`): without a positioning in this process the session refuses monitoring, with
the message naming the missing step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from spg.devices.protocols import Interlock
from spg.errors import InputError, StageRefused
from spg.geometry.validate import FloatArray
from spg.room.plan import Plan
from spg.workflow.context import WorkflowContext
from spg.workflow.monitoring.aids import MonitoringAids, SimulatedPatient
from spg.workflow.monitoring.publish import FramePublisher
from spg.workflow.monitoring.run import (
    MonitoringRecords,
    MonitoringReference,
    MonitoringSettings,
    MonitoringSummary,
    TruthSource,
    monitor_session,
)
from spg.workflow.monitoring.types import Publisher
from spg.workflow.positioning import PositioningResult, identify_and_position
from spg.workflow.qa_gate import require_daily_qa
from spg.workflow.references import ReferenceIdentification
from spg.workflow.session import Stage

__all__ = [
    "MonitorStageResult",
    "SimulatedPatient",
    "monitor_positioned",
    "reference_from_positioning",
    "room_frame_interval_s",
    "run_monitor_stage",
]


def room_frame_interval_s(room: object) -> float | None:
    """The cameras' frame interval of an open room (the slowest camera), s; None if unknown.

    A room that knows its interval says so (``room.frame_interval_s``); otherwise it is taken
    from its room model's frame rates (``room.room.frame_rates_hz()``).
    """
    interval = getattr(room, "frame_interval_s", None)
    if isinstance(interval, int | float):
        return float(interval)
    model = getattr(room, "room", None)
    rates = getattr(model, "frame_rates_hz", None)
    if callable(rates):
        values = [float(v) for v in rates().values()]
        if values and min(values) > 0:
            return 1.0 / min(values)
    return None


def reference_from_positioning(
    positioned: PositioningResult,
    *,
    diameters_mm: FloatArray | float = 8.0,
    neighbours_beam_mm: FloatArray | None = None,
) -> MonitoringReference:
    """The desired positions monitoring compares with: the end of positioning (§8.5).

    Raises
    ------
    StageRefused
        When the positioning did not end aligned (nothing may be monitored).
    """
    last = positioned.last
    if not positioned.aligned or last is None:
        raise StageRefused(
            f"monitoring needs a positioning within tolerance; run {positioned.run_id} ended "
            f"{positioned.outcome.value}: {positioned.reason}"
        )
    return MonitoringReference(
        target_ids=last.ids,
        targets_beam_mm=last.references_beam_mm,
        tumour_beam_mm=last.tumour_beam_mm,
        entry_beam_mm=last.entry_beam_mm,
        diameters_mm=diameters_mm,
        seen=~np.isnan(positioned.image_mm[..., 0]),
        neighbours_beam_mm=neighbours_beam_mm,
        plan_id=str(positioned.plan_id),
    )


def monitor_positioned(
    ctx: WorkflowContext,
    positioned: PositioningResult,
    interlock: Interlock,
    *,
    settings: MonitoringSettings | None = None,
    permit_reason: str | None = None,
    stop: Callable[[], bool] | None = None,
    truth: TruthSource | None = None,
    progress: Callable[[int], None] | None = None,
    diameters_mm: FloatArray | float = 8.0,
    publisher: FramePublisher | None = None,
    publish: Publisher | None = None,
) -> MonitoringSummary:
    """Monitor the patient ``positioned`` left aligned, on the context's devices and records.

    The context's session is checked first and replaced by the session after the run
    (:meth:`~spg.workflow.session.Session.held` after a hold).

    Raises
    ------
    StageRefused
        The session refuses monitoring (e.g. no positioning within tolerance for this plan).
    """
    require_daily_qa(ctx, "monitoring")
    reference = reference_from_positioning(positioned, diameters_mm=diameters_mm)
    names = ctx.camera_names
    missing = [n for n in names if n not in positioned.cameras or n not in positioned.thresholds]
    if missing:
        raise InputError(
            f"the positioning has no camera or threshold for {', '.join(missing)}",
            field="positioned",
        )
    reason = permit_reason or (
        f"operator {ctx.operator}: positioning run {positioned.run_id} aligned, plan "
        f"{positioned.plan_id}, entry {positioned.entry_id}"
    )
    summary, ctx.session = monitor_session(
        ctx.session,
        ctx.rig,
        interlock,
        [positioned.cameras[n] for n in names],
        reference,
        [positioned.thresholds[n] for n in names],
        permit_reason=reason,
        settings=settings,
        camera_names=names,
        stop=stop,
        truth=truth,
        records=MonitoringRecords(ctx.store, positioned.calibration_ids, positioned.run_id),
        progress=progress,
        publisher=publisher,
        publish=publish,
    )
    return summary


@dataclass(frozen=True)
class MonitorStageResult:
    """What ``spg monitor`` did.

    Attributes
    ----------
    identification : ReferenceIdentification or None
        The re-identification, when a plan was given.
    positioning : PositioningResult or None
        The re-determination (and any correction), when a plan was given.
    summary : MonitoringSummary or None
        None when monitoring did not start (identification unconfirmed, patient not aligned).
    """

    identification: ReferenceIdentification | None
    positioning: PositioningResult | None
    summary: MonitoringSummary | None


def run_monitor_stage(
    ctx: WorkflowContext,
    interlock: Interlock,
    *,
    plan: Plan | None = None,
    confirmed: bool = False,
    entry_id: str | None = None,
    settings: MonitoringSettings | None = None,
    aids: MonitoringAids | None = None,
    patient: SimulatedPatient | None = None,
    stop: Callable[[], bool] | None = None,
    progress: Callable[[int], None] | None = None,
    publisher_for: Callable[[PositioningResult], FramePublisher | None] | None = None,
) -> MonitorStageResult:
    """``spg monitor``: (re-)position with ``plan`` if given, then monitor (§8.4.5, §8.5).

    Parameters
    ----------
    ctx : WorkflowContext
    interlock : Interlock
        The room's beam permit (off).
    plan : Plan, optional
        Re-determine the patient's position with this plan first.  Without it the session must
        already hold a positioning within tolerance (it never does in a new process).
    confirmed : bool
        The operator confirmed the identification of the reference targets.
    entry_id : str, optional
    settings : MonitoringSettings, optional
        Without a frame interval, the room's is used (late-frame check).
    aids : MonitoringAids, optional
        What the open room offers (``room.monitoring_aids()``): its frame interval, and in a
        simulated room the truth and the patient's motion driver, which gets ``patient``.
    patient : SimulatedPatient, optional
        The motion given to the room's patient-motion driver (default: breathing only).
    stop, progress : callable, optional
        As for :func:`~spg.workflow.monitoring.run.run_monitoring`.
    publisher_for : callable, optional
        Makes the live stream for the aligned positioning (e.g. OpenIGTLink with its pose).

    Raises
    ------
    StageRefused
        Without ``plan``, when the session has no positioning within tolerance.
    """
    if plan is None:
        try:
            ctx.session.require(Stage.MONITORING)
        except StageRefused as exc:
            raise StageRefused(
                f"{exc} (positioning does not carry over between commands: give --plan FILE "
                "--yes to determine the patient's position first)"
            ) from None
        raise StageRefused(
            "monitoring needs this process's positioning result: give --plan FILE --yes"
        )
    identification, positioned = identify_and_position(
        ctx, plan, confirmed=confirmed, entry_id=entry_id
    )
    if positioned is None or not positioned.aligned:
        return MonitorStageResult(identification, positioned, None)
    cfg = settings if settings is not None else MonitoringSettings()
    if cfg.frame_interval_s is None and aids is not None:
        cfg = replace(cfg, frame_interval_s=aids.frame_interval_s)
    truth: TruthSource | None = None
    diameters: FloatArray | float = 8.0
    observer = aids.truth if aids is not None else None
    if observer is not None:
        truth = observer.monitoring_truth(positioned.reference_ids, positioned.entry_id)
    driver = aids.patient_motion if aids is not None else None
    if driver is not None:
        driver.set_patient_motion(patient or SimulatedPatient())
    if observer is not None:
        diameters = observer.target_diameters_mm(positioned.reference_ids)
    try:
        summary = monitor_positioned(
            ctx,
            positioned,
            interlock,
            settings=cfg,
            stop=stop,
            truth=truth,
            progress=progress,
            diameters_mm=diameters,
            publisher=None if publisher_for is None else publisher_for(positioned),
        )
    finally:
        if driver is not None:
            driver.set_patient_motion(None)
    return MonitorStageResult(identification, positioned, summary)
