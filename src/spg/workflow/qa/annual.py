"""Annual (commissioning) QA: the end-to-end hidden-target test and the interlock fault check.

* **End to end** (MPPG 9.a): the phantom with a hidden target planned in its (simulated) CT is
  positioned by the full chain — calibration check, system check (§8.3), automatic naming of
  its reference targets (§8.4.1), positioning with chair moves (§8.4) — and the hidden target's
  true distance from the isocentre is compared with ``end_to_end_mm``.  These stages record
  themselves as they always do.
* **Interlock faults** (TG-142's safety checks; issue 13's fault matrix): the phantom is
  monitored with the permit on and one fault is injected a few frames in (:data:`FAULTS`) — a
  camera exception, a camera hang (SPG stalled), a frozen, stale, dropped, out-of-sync or
  missing frame, the targets occluded, the lights off, one target occluded in one camera, a
  stray reflection touching a target, a relay read-back mismatch, the relay module deaf to
  refreshes (its watchdog expires), and the relay module's simulator process killed (the only
  one that starts a process: a few seconds).  Every one must end with the permit off and the
  relay contact really open.  Then the process-level faults
  (:mod:`~spg.workflow.qa.process_faults`): SIGTERM and SIGSTOP of a monitoring process, a full
  disk, a corrupt database.  In a configured room the check is
  :mod:`~spg.workflow.qa.room_faults` (software faults, then physical ones, prompted).
* In a configured room the end-to-end test's error is the physicist's measurement, independent
  of SPG, entered through the operator interface (no default: without it, not run).
"""

from __future__ import annotations

import numpy as np

from spg.devices.protocols import PermitState
from spg.errors import SPGError
from spg.workflow.calibration_check import check_calibrations
from spg.workflow.monitoring.run import MonitoringSettings, run_monitoring
from spg.workflow.operator import Entry
from spg.workflow.positioning import position_patient
from spg.workflow.qa._measure import locate_phantom, monitoring_reference
from spg.workflow.qa.daily import place_phantom
from spg.workflow.qa.environment import FaultBench
from spg.workflow.qa.fault_rig import (
    RIG_FAULTS,
    FaultTally,
    FaultyRig,
    judge_fault,
    one_camera_target,
)
from spg.workflow.qa.process_faults import PROCESS_FAULTS, ProcessFaultSetup, run_process_faults
from spg.workflow.qa.room_faults import room_interlock_faults
from spg.workflow.qa.types import QAContext, QAResult
from spg.workflow.references import identify_references
from spg.workflow.system_check import run_system_check

__all__ = ["FAULTS", "PROCESS", "end_to_end", "interlock_faults"]

#: The faults of the interlock check, in the order they are injected.
FAULTS = (
    *RIG_FAULTS,
    "targets-occluded",
    "lights-off",
    "target-occluded-in-one-camera",
    "stray-reflection",
    "relay-read-back",
    "watchdog-expiry",
    "relay-simulator-killed",
)
_FAULT_AT_FRAME = 4
_MAX_FRAMES = 60
#: The process-level faults run after them (:mod:`~spg.workflow.qa.process_faults`).
PROCESS = PROCESS_FAULTS
#: The faults that act through time rather than in one frame (the relay module's watchdog, the
#: keeper's next refresh and read-back, every quarter of the heartbeat timeout — several frames
#: at 30 Hz): the beam must be off before the run's end, not in the fault's frame.
_TIMED = ("relay-read-back", "watchdog-expiry", "relay-simulator-killed")


def end_to_end(qa: QAContext) -> QAResult:
    """The hidden target's distance from the isocentre after the full chain (mm).

    In the simulated room the truth gives it; in a configured room the physicist measures it
    independently of SPG and enters it (:data:`~spg.workflow.operator.Entry.HIDDEN_TARGET_OFFSET`).
    """
    name, tol = "end-to-end", qa.tolerances.end_to_end_mm
    ctx = qa.ctx
    try:
        phantom = qa.env.placed_phantom_for(name)
        truth = qa.env.phantom is not None
        plan = phantom.plan
        check = check_calibrations(ctx)
        if not check.passed:
            return QAResult.failed(
                name, tol, "mm", f"the calibration check failed (largest {check.max_mm:.2f} mm)"
            )
        system = run_system_check(ctx)
        if not system.passed:
            return QAResult.failed(name, tol, "mm", f"the system check failed: {system.reason}")
        if not truth:
            place_phantom(qa, "annual QA: end to end, SPG positions it by the full chain")
        phantom.seat()
        ident = identify_references(ctx, plan)
        if not ident.ok:
            return QAResult.failed(name, tol, "mm", f"naming failed: {ident.reason}")
        positioned = position_patient(ctx, plan, ident.confirm())
    except SPGError as exc:
        return QAResult.failed(name, tol, "mm", str(exc))
    detail = (
        f"positioning run {positioned.run_id} {positioned.outcome.value} after "
        f"{len(positioned.iterations)} determination(s)"
    )
    if truth:
        pose = phantom.true_beam_from_scan()
        _, entry = plan.entry(positioned.entry_id)
        tumour, entry_beam = pose.apply(np.vstack([plan.tumour_scan, entry]))
        error = float(np.linalg.norm(tumour))
        axis = entry_beam - tumour
        angle = float(np.degrees(np.arccos(np.clip(axis[2] / np.linalg.norm(axis), -1.0, 1.0))))
        detail += f"; true entry-axis error {angle:.2f}°"
    else:
        if not positioned.aligned:  # nothing to measure: the chain itself failed
            return QAResult.failed(name, tol, "mm", f"{detail}: {positioned.reason}")
        offset = qa.enter(
            Entry.HIDDEN_TARGET_OFFSET,
            f"{detail}; measure it independently of SPG (film, portal or CBCT image, or the "
            "phantom's mechanical readout)",
        )
        error = float(np.linalg.norm(offset))
        detail += (
            f"; measured offset ({offset[0]:.2f}, {offset[1]:.2f}, {offset[2]:.2f}) mm "
            f"entered by {ctx.operator}"
        )
    if not positioned.aligned:
        return QAResult(name, False, error, tol, "mm", f"{detail}: {positioned.reason}")
    return QAResult.judge(name, error, tol, "mm", detail)


def _heal(bench: FaultBench) -> None:
    """Every fault of the bench taken out again."""
    bench.relay_reads(None)
    bench.relay_deaf(False)
    bench.camera_fault(None)
    bench.disturb_target(None, "")
    bench.lights(True)
    bench.occlude(False)


def interlock_faults(qa: QAContext) -> QAResult:
    """How many injected faults did not end with the beam off (count; must be 0)."""
    name = "interlock-faults"
    ctx = qa.ctx
    if qa.env.faults is None and qa.env.phantom is None and qa.env.placed_phantom is not None:
        return room_interlock_faults(qa)  # a configured room: software faults, then physical
    try:
        bench = qa.env.faults_for(name)
        open_interlock = qa.env.interlock_for(name)
        phantom = qa.env.phantom_for(name)
        phantom.seat()
        cameras = ctx.calibrated_cameras()
        fix = locate_phantom(ctx, phantom.plan, cameras)
    except SPGError as exc:
        return QAResult.failed(name, 0.0, "count", str(exc))
    reference = monitoring_reference(fix, phantom.plan, phantom.target_diameter_mm)
    settings = MonitoringSettings(
        tolerance_mm=qa.env.monitoring_tolerance_mm,
        frame_interval_s=qa.env.frame_interval_s,
        max_frames=_MAX_FRAMES,
    )
    calibrated = list(cameras.values())
    thresholds = [fix.thresholds[n] for n in cameras]
    tally = FaultTally()
    bench.prepare()
    phantom.seat()
    for fault in FAULTS:
        spawned = None
        interlock = None
        try:
            target = one_camera_target(reference, calibrated, thresholds, settings)
            inject = None
            if fault == "relay-simulator-killed":
                spawned = bench.spawn_relay()
                interlock = spawned.open_interlock()
                inject = spawned.kill
            else:
                interlock = open_interlock()
            rig = FaultyRig(
                ctx.rig,
                fault,
                _FAULT_AT_FRAME,
                bench=bench,
                target=target,
                inject=inject,
                pace_s=qa.env.frame_interval_s if fault in _TIMED else 0.0,
            )
            summary = run_monitoring(
                rig,
                interlock,
                calibrated,
                reference,
                thresholds,
                permit_reason=f"annual QA: interlock fault check, {fault} (no beam)",
                settings=settings,
                camera_names=list(cameras),
            )
            relay_open = spawned.relay_open() if spawned is not None else bench.relay_open()
            off = interlock.state is not PermitState.ON and relay_open
            failure = judge_fault(fault, summary, off, _FAULT_AT_FRAME, timed=fault in _TIMED)
            tally.judged(fault, failure, summary)
        except SPGError as exc:
            tally.failed(fault, exc)
        finally:
            if interlock is not None:
                interlock.close()
            if spawned is not None:
                spawned.close()
            _heal(bench)
            phantom.seat()  # the scene back, the rig's frame guard reset
    setup = ProcessFaultSetup(
        ctx, cameras, reference, thresholds, settings, open_interlock, bench.serve_relay
    )
    tally.processes(run_process_faults(setup, PROCESS))
    return tally.result(name, (*FAULTS, *PROCESS))
