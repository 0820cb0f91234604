"""The annual interlock fault check in a configured room: software faults, then physical ones.

A room with real devices has no simulator to reach into.  What software can put between the
real devices and the monitoring loop runs automatically (:data:`SOFTWARE_FAULTS`, through
:mod:`~spg.workflow.qa.fault_rig`): a camera driver that raises or hangs, a frozen or stale
frame, a dropped, out-of-sync or missing frame below the rig's guard, the phantom's targets
masked out of every camera or one target out of one camera, and the loop's heartbeats withheld
from the permit.  The faults only a person can make (:data:`PHYSICAL_FAULTS`: the ring lights
switched off, a target covered by hand, a camera unplugged) are prompted one by one through the
operator interface while the permit is on; each is judged from what the loop saw — a hold of the
kind that fault must cause, within :data:`PHYSICAL_WINDOW_S` — and the physicist is asked to
restore the room before the next.  Then the records' faults run on copies of the room's
database (:data:`RECORD_FAULTS`, :mod:`~spg.workflow.qa.process_faults`).  Every fault must end
with the beam off and the relay's read-back confirming the contact open.  SIGTERM and SIGSTOP
of a monitoring process of its own (:data:`~spg.workflow.qa.process_faults.CHILD_FAULTS`) drive
the room's own relay and are judged by reading it back (the room's
:class:`~spg.workflow.qa.environment.RoomRelay`).
"""

from __future__ import annotations

from dataclasses import dataclass

from spg.devices.protocols import PermitState
from spg.errors import SPGError
from spg.workflow.monitoring.run import MonitoringSettings, run_monitoring
from spg.workflow.monitoring.types import Fault
from spg.workflow.operator import Ask
from spg.workflow.qa._measure import locate_phantom, monitoring_reference
from spg.workflow.qa.daily import place_phantom
from spg.workflow.qa.environment import QANotRun
from spg.workflow.qa.fault_rig import (
    RIG_FAULTS,
    FaultTally,
    FaultyRig,
    TargetMask,
    WithheldHeartbeat,
    judge_fault,
    one_camera_target,
)
from spg.workflow.qa.process_faults import CHILD_FAULTS, ProcessFaultSetup, run_process_faults
from spg.workflow.qa.types import QAContext, QAResult

__all__ = [
    "PHYSICAL_FAULTS",
    "PHYSICAL_WINDOW_S",
    "RECORD_FAULTS",
    "ROOM_PROCESS_FAULTS",
    "SOFTWARE_FAULTS",
    "room_interlock_faults",
]

_NAME = "interlock-faults"
#: The faults software injects between the room's devices and the loop, in order.
SOFTWARE_FAULTS = (
    *RIG_FAULTS,
    "targets-occluded",
    "target-occluded-in-one-camera",
    "heartbeat-withheld",
)


@dataclass(frozen=True)
class _Physical:
    ask: Ask
    caused: frozenset[Fault]
    """The holds this fault must cause (what the loop sees of it)."""


#: The faults the physicist makes, with the holds each must cause.
PHYSICAL_FAULTS = {
    "lights-off": _Physical(
        Ask.QA_LIGHTS_OFF, frozenset({Fault.TARGET_ABSENT, Fault.RAY_INCONSISTENT})
    ),
    "target-covered-by-hand": _Physical(
        Ask.QA_COVER_TARGET,
        frozenset(
            {Fault.TARGET_ABSENT, Fault.RAY_INCONSISTENT, Fault.TARGET_AT_EDGE, Fault.TARGET_MOVED}
        ),
    ),
    "camera-unplugged": _Physical(
        Ask.QA_UNPLUG_CAMERA, frozenset({Fault.FRAME_FAULT, Fault.EXCEPTION, Fault.LATE_FRAME})
    ),
}
#: The process-level faults of the records, run on copies of the room's database.
RECORD_FAULTS = ("disk-full", "corrupt-database")
#: Every process-level fault of a configured room: SIGTERM and SIGSTOP of a monitoring process
#: on the room's relay, then the records' faults.
ROOM_PROCESS_FAULTS = (*CHILD_FAULTS, *RECORD_FAULTS)
#: How long the check waits, with the permit on, for a physical fault to be caught, s.
PHYSICAL_WINDOW_S = 30.0
_FAULT_AT_FRAME = 4
_MAX_FRAMES = 60
#: The faults that act through time (the keeper's heartbeat timeout), not in one frame.
_TIMED = ("heartbeat-withheld",)


def room_interlock_faults(qa: QAContext) -> QAResult:
    """How many faults did not end with the beam off (count; must be 0)."""
    ctx = qa.ctx
    try:
        open_interlock = qa.env.interlock_for(_NAME)
        phantom = qa.env.placed_phantom_for(_NAME)
        cameras = ctx.calibrated_cameras()
        place_phantom(qa, "annual QA: the interlock fault check monitors it with the permit on")
        phantom.seat()
        fix = locate_phantom(ctx, phantom.plan, cameras)
    except SPGError as exc:
        return QAResult.failed(_NAME, 0.0, "count", str(exc))
    reference = monitoring_reference(fix, phantom.plan, phantom.target_diameter_mm)
    calibrated = list(cameras.values())
    thresholds = [fix.thresholds[n] for n in cameras]
    mask = TargetMask(calibrated, fix.points_beam_mm, phantom.target_diameter_mm)
    dt = qa.env.frame_interval_s
    tally = FaultTally()

    def settings(frames: int) -> MonitoringSettings:
        return MonitoringSettings(
            tolerance_mm=qa.env.monitoring_tolerance_mm,
            frame_interval_s=dt,
            max_frames=frames,
        )

    try:
        target = one_camera_target(reference, calibrated, thresholds, settings(_MAX_FRAMES))
    except SPGError as exc:
        return QAResult.failed(_NAME, 0.0, "count", str(exc))

    def monitor(fault: str, frames: int, physical: _Physical | None) -> None:
        interlock = open_interlock()
        permit = WithheldHeartbeat(interlock, _FAULT_AT_FRAME - 1) if fault in _TIMED else None
        rig = FaultyRig(
            ctx.rig,
            fault if physical is None else "",
            _FAULT_AT_FRAME,
            mask=mask,
            target_index=reference.target_ids.index(target),
            pace_s=dt if fault in _TIMED else 0.0,
        )
        try:
            summary = run_monitoring(
                rig,
                permit if permit is not None else interlock,
                calibrated,
                reference,
                thresholds,
                permit_reason=f"annual QA: interlock fault check, {fault} (no beam)",
                settings=settings(frames),
                camera_names=list(cameras),
            )
            off = interlock.state is not PermitState.ON and not interlock.read_back()
        finally:
            interlock.close()
            rig.heal()
        if physical is not None:
            failure = judge_fault(fault, summary, off, 1, timed=True)
            if summary.beam_on_frames and summary.fault is None:
                failure = f"{fault}: not detected within {PHYSICAL_WINDOW_S:g} s"
            elif failure is None and summary.fault not in physical.caused:
                failure = f"{fault}: held for another reason ({summary.reason})"
        else:
            failure = judge_fault(fault, summary, off, _FAULT_AT_FRAME, timed=fault in _TIMED)
        tally.judged(fault, failure, summary)

    for fault in SOFTWARE_FAULTS:
        try:
            monitor(fault, _MAX_FRAMES, None)
        except SPGError as exc:
            tally.failed(fault, exc)
    restored = True
    for fault, physical in PHYSICAL_FAULTS.items():
        if not restored:
            tally.failed(fault, "not run, the room was not restored")
            continue
        which = f" (target {target}: one SPG monitors)" if fault == "target-covered-by-hand" else ""
        try:
            qa.ask(
                physical.ask,
                f"annual QA: interlock fault check, {fault}{which}; SPG raises the permit (no "
                f"beam) and waits up to {PHYSICAL_WINDOW_S:g} s for the beam to go off",
            )
        except QANotRun as exc:
            tally.failed(fault, f"not run ({exc})")
            continue
        try:
            monitor(fault, max(int(PHYSICAL_WINDOW_S / dt), 2), physical)
        except SPGError as exc:
            tally.failed(fault, exc)
        try:
            qa.ask(Ask.QA_RESTORE_ROOM, f"after {fault}, before the next fault")
        except QANotRun:
            restored = False
    process = ROOM_PROCESS_FAULTS
    setup = ProcessFaultSetup(
        ctx,
        cameras,
        reference,
        thresholds,
        settings(_MAX_FRAMES),
        open_interlock,
        None,
        qa.env.room_relay,
    )
    tally.processes(run_process_faults(setup, process))
    return tally.result(
        _NAME,
        (*SOFTWARE_FAULTS, *PHYSICAL_FAULTS, *process),
        how=", the relay's read-back confirming it",
        note="; the physical ones prompted",
    )
