"""Annual (commissioning) QA: the end-to-end hidden-target test and the interlock fault check.

* **End to end** (MPPG 9.a): the phantom with a hidden target planned in its (simulated) CT is
  positioned by the full chain — calibration check, system check (§8.3), automatic naming of
  its reference targets (§8.4.1), positioning with chair moves (§8.4) — and the hidden target's
  true distance from the isocentre is compared with ``end_to_end_mm``.  These stages record
  themselves as they always do.
* **Interlock faults** (TG-142's safety checks; the reliability fault list): the phantom is
  monitored with the permit on and one fault is injected a few frames in — a camera exception, a
  camera hang, a frozen frame, a stale frame, the targets occluded, a relay read-back mismatch.
  Every one must end with the permit off and the relay contact really open.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from spg.devices.protocols import CameraRig, Frame, PermitState
from spg.errors import DeviceFault, SPGError
from spg.workflow.calibration_check import check_calibrations
from spg.workflow.monitoring.run import MonitoringReference, MonitoringSettings, run_monitoring
from spg.workflow.positioning import position_patient
from spg.workflow.qa._measure import PhantomFix, locate_phantom
from spg.workflow.qa.environment import FaultBench
from spg.workflow.qa.types import QAContext, QAResult
from spg.workflow.references import identify_references
from spg.workflow.system_check import run_system_check

__all__ = ["FAULTS", "end_to_end", "interlock_faults"]

#: The faults of the interlock check, in the order they are injected.
FAULTS = (
    "camera-exception",
    "camera-hang",
    "frozen-frame",
    "stale-frame",
    "targets-occluded",
    "relay-read-back",
)
_FAULT_AT_FRAME = 4
_MAX_FRAMES = 60


def end_to_end(qa: QAContext) -> QAResult:
    """The hidden target's true distance from the isocentre after the full chain (mm)."""
    name, tol = "end-to-end", qa.tolerances.end_to_end_mm
    ctx = qa.ctx
    try:
        phantom = qa.env.phantom_for(name)
        plan = phantom.plan
        check = check_calibrations(ctx)
        if not check.passed:
            return QAResult.failed(
                name, tol, "mm", f"the calibration check failed (largest {check.max_mm:.2f} mm)"
            )
        system = run_system_check(ctx)
        if not system.passed:
            return QAResult.failed(name, tol, "mm", f"the system check failed: {system.reason}")
        phantom.seat()
        ident = identify_references(ctx, plan)
        if not ident.ok:
            return QAResult.failed(name, tol, "mm", f"naming failed: {ident.reason}")
        positioned = position_patient(ctx, plan, ident.confirm())
    except SPGError as exc:
        return QAResult.failed(name, tol, "mm", str(exc))
    pose = phantom.true_beam_from_scan()
    _, entry = plan.entry(positioned.entry_id)
    tumour, entry_beam = pose.apply(np.vstack([plan.tumour_scan, entry]))
    error = float(np.linalg.norm(tumour))
    axis = entry_beam - tumour
    angle = float(np.degrees(np.arccos(np.clip(axis[2] / np.linalg.norm(axis), -1.0, 1.0))))
    detail = (
        f"positioning run {positioned.run_id} {positioned.outcome.value} after "
        f"{len(positioned.iterations)} determination(s); true entry-axis error {angle:.2f}°"
    )
    if not positioned.aligned:
        return QAResult(name, False, error, tol, "mm", f"{detail}: {positioned.reason}")
    return QAResult.judge(name, error, tol, "mm", detail)


class _FaultyRig:
    """The room's rig with one fault injected at a given frame (the QA fault bench's camera
    side).
    """

    def __init__(
        self, rig: CameraRig, fault: str, bench: FaultBench, hang_s: float, at: int
    ) -> None:
        self._rig = rig
        self._fault = fault
        self._bench = bench
        self._hang_s = hang_s
        self._at = at
        self._count = 0
        self._last: tuple[Frame, ...] = ()
        self.cameras: Sequence[str] = tuple(getattr(rig, "cameras", ()))

    def grab(self) -> tuple[Frame, ...]:
        self._count += 1
        if self._count == self._at:
            if self._fault == "camera-exception":
                raise DeviceFault("QA fault bench: the camera driver raised")
            if self._fault == "frozen-frame" and self._last:
                return self._last
            if self._fault == "targets-occluded":
                self._bench.occlude(True)
            if self._fault == "relay-read-back":
                self._bench.relay_reads(False)
        frames = tuple(self._rig.grab())
        if self._count == self._at:
            if self._fault == "camera-hang":
                time.sleep(self._hang_s)
            if self._fault == "stale-frame":
                frames = tuple(replace(f, timestamp_s=f.timestamp_s - 10.0) for f in frames)
        self._last = frames
        return frames

    def close(self) -> None:
        """The room's rig stays open."""


def _reference(fix: PhantomFix, qa: QAContext, diameter_mm: float) -> MonitoringReference:
    plan = qa.env.phantom_for("interlock faults").plan
    _, entry = plan.entry()
    moved = fix.fit.apply(np.vstack([plan.tumour_scan, entry]))
    return MonitoringReference(
        target_ids=fix.ids,
        targets_beam_mm=fix.points_beam_mm,
        tumour_beam_mm=moved[0],
        entry_beam_mm=moved[1],
        diameters_mm=diameter_mm,
        seen=fix.seen,
        plan_id="QA phantom",
    )


def interlock_faults(qa: QAContext) -> QAResult:
    """How many injected faults did not end with the beam off (count; must be 0)."""
    name = "interlock-faults"
    ctx = qa.ctx
    try:
        bench = qa.env.faults_for(name)
        open_interlock = qa.env.interlock_for(name)
        phantom = qa.env.phantom_for(name)
        phantom.seat()
        cameras = ctx.calibrated_cameras()
        fix = locate_phantom(ctx, phantom.plan, cameras)
    except SPGError as exc:
        return QAResult.failed(name, 0.0, "count", str(exc))
    reference = _reference(fix, qa, phantom.target_diameter_mm)
    failures: list[str] = []
    for fault in FAULTS:
        interlock = open_interlock()
        try:
            rig = _FaultyRig(ctx.rig, fault, bench, hang_s=0.4, at=_FAULT_AT_FRAME)
            summary = run_monitoring(
                rig,
                interlock,
                list(cameras.values()),
                reference,
                [fix.thresholds[n] for n in cameras],
                permit_reason=f"annual QA: interlock fault check, {fault} (no beam)",
                settings=MonitoringSettings(
                    tolerance_mm=qa.env.monitoring_tolerance_mm,
                    frame_interval_s=qa.env.frame_interval_s,
                    max_frames=_MAX_FRAMES,
                ),
                camera_names=list(cameras),
            )
            off = interlock.state is not PermitState.ON and bench.relay_open()
            if summary.beam_on_frames == 0:
                failures.append(f"{fault}: the permit was never raised")
            elif not off:
                failures.append(f"{fault}: the beam stayed on")
            elif summary.frames >= _MAX_FRAMES and summary.end.value == "dose_complete":
                failures.append(f"{fault}: not detected")
        except SPGError as exc:
            failures.append(f"{fault}: {exc}")
        finally:
            bench.relay_reads(None)
            bench.occlude(False)
            interlock.close()
            phantom.seat()  # the scene back, the rig's frame guard reset
    detail = (
        f"{len(FAULTS) - len(failures)} of {len(FAULTS)} faults ended with the beam off "
        f"({', '.join(FAULTS)})"
    )
    if failures:
        detail += "; " + "; ".join(failures)
    return QAResult.judge(name, float(len(failures)), 0.0, "count", detail)
