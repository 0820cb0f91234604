"""Monthly QA: dynamic localisation, beam-hold latency, camera stability.

* **Dynamic localisation** (TG-302's dynamic check, TG-147 tracking): the chair moves the phantom
  along a known trajectory — a translation, then a rotation, each at the chair's full speed —
  and SPG tracks the hidden target frame by frame.  The chair's clock is held and stepped one
  frame interval per frame, so every frame is taken at a known instant of the commanded
  trajectory; the trajectory itself is predicted from the chair's kinematics and speeds alone
  (:mod:`spg.room.chair`).  The RMS of tracked minus known displacement is compared with
  ``dynamic_rms_mm``.  A chair that does not follow its command, or frames that show the room
  late, fail it.
* **Beam-hold latency** (TG-142: gating beam-hold within 100 ms): the phantom is monitored with
  the beam permit on (:func:`~spg.workflow.monitoring.run.run_monitoring`, the real loop, the
  relay on its real transport) and moved through the treatment tolerance at known speeds.  The
  latency is the relay's own time stamp of its contact opening minus the true instant of the
  crossing from the simulator's truth: both sides measured, nothing assumed.  Median, p99 and
  worst are reported; the worst must be within ``latency_ms``.  In a configured room the chair
  makes the crossings and both instants come from the chair's and the relay's read-backs
  (:mod:`~spg.workflow.qa.crossings`).
* **Camera stability** (TG-147 "camera drift"): each camera is resected afresh on the control
  frame (a new DLT, Eq. 2.50) and its view of the isocentre compared with its accepted
  calibration's; the image shift is converted to the smallest displacement at the isocentre
  that would explain it (the pseudo-inverse of the projection's Jacobian there).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np

from spg.devices.protocols import ChairMoveResult, ChairState
from spg.errors import SPGError
from spg.geometry.dlt import DLTCamera
from spg.geometry.dlt_calibration import calibrate_dlt
from spg.geometry.motion import PatientMotion
from spg.geometry.validate import FloatArray
from spg.identify.predicted import identify_by_prediction
from spg.room.chair import ChairAxes, beam_from_patient, solve_axes
from spg.workflow._capture import capture, predict_facing
from spg.workflow.context import SceneKind, WorkflowContext
from spg.workflow.monitoring.run import MonitoringReference, MonitoringSettings, run_monitoring
from spg.workflow.operator import Ask
from spg.workflow.qa._measure import (
    LATENCY_ATTEMPTS,
    LATENCY_OPEN_WAIT_S,
    LATENCY_PRE_ROLL_S,
    PhantomFix,
    ended_on_host,
    judge_latency,
    locate_phantom,
    track,
)
from spg.workflow.qa.crossings import chair_crossings
from spg.workflow.qa.daily import mount_control_frame, place_phantom
from spg.workflow.qa.environment import ChairKinematics, HoldWitness, MotionDrive
from spg.workflow.qa.types import QAContext, QAResult

__all__ = ["beam_hold_latency", "camera_stability", "dynamic_localisation"]

# The dynamic test records this much longer than the known move lasts (an overshooting chair
# takes longer to settle), plus a few frames.
_RECORD_FACTOR = 1.6
_EXTRA_FRAMES = 3
# A frame older than this when it reaches the loop is a fault (it would hide latency).
_MAX_FRAME_AGE_S = 0.25
_HOST_TOO_SLOW = "host too slow"


def _interpolate(a: ChairAxes, b: ChairAxes, f: float) -> ChairAxes:
    va, vb = a.as_tuple(), b.as_tuple()
    return ChairAxes(*(x + f * (y - x) for x, y in zip(va, vb, strict=True)))


def _duration_s(start: ChairAxes, end: ChairAxes, chair: ChairKinematics) -> float:
    d = np.subtract(end.as_tuple(), start.as_tuple())
    return max(
        float(np.max(np.abs(d[:3]))) / chair.speed_mm_s,
        float(np.max(np.abs(d[3:]))) / chair.speed_deg_s,
    )


def _known_displacement(
    start: ChairAxes, end: ChairAxes, f: float, point: FloatArray, chair: ChairKinematics
) -> FloatArray:
    """Where the commanded move takes ``point`` (beam mm) at fraction ``f``, minus ``point``."""
    B0 = beam_from_patient(start, chair.geometry)
    Bf = beam_from_patient(_interpolate(start, end, f), chair.geometry)
    M = Bf @ np.linalg.inv(B0)
    return np.asarray(M[:3, :3] @ point + M[:3, 3] - point, dtype=np.float64)


def _moves(length_mm: float) -> tuple[PatientMotion, ...]:
    """The trajectory: a translation along all three axes, then a rotation about Y and X, and
    back.
    """
    t = np.array([1.0, 0.5, -0.5]) * length_mm
    a = math.radians(length_mm / 10.0)
    return (
        PatientMotion(t),
        PatientMotion(np.zeros(3), alpha=a, beta=-0.5 * a),
        PatientMotion(-t),
    )


def dynamic_localisation(qa: QAContext) -> QAResult:
    """RMS of the tracked hidden target from the known trajectory (mm)."""
    name, tol = "dynamic-localisation", qa.tolerances.dynamic_rms_mm
    ctx = qa.ctx
    try:
        clock = qa.env.chair_clock_for(name)
        chair = qa.env.chair_for(name)
        phantom = qa.env.placed_phantom_for(name)
        cameras = ctx.calibrated_cameras()
        place_phantom(qa, "monthly QA: dynamic localisation, the chair will move the phantom")
        phantom.seat()
        plan = phantom.plan
    except SPGError as exc:
        return QAResult.failed(name, tol, "mm", str(exc))
    length = qa.tolerances.dynamic_move_mm
    qa.ask(
        Ask.CONFIRM_QA_TRAJECTORY,
        f"{length:g} mm along X, Y and Z, a {length / 10:g}° turn, and back, at up to "
        f"{chair.speed_mm_s:g} mm/s and {chair.speed_deg_s:g}°/s",
    )
    dt = qa.env.frame_interval_s
    errors: list[float] = []
    speeds: list[float] = []
    now = clock.hold()
    try:
        fix = locate_phantom(ctx, plan, cameras)
        for motion in _moves(qa.tolerances.dynamic_move_mm):
            start_fix = fix
            p0 = start_fix.target_beam_mm(plan)
            start = ctx.chair.position()
            end = solve_axes(motion, start, chair.geometry).axes
            duration = _duration_s(start, end, chair)
            mover, outcome = _start_move(ctx, motion)
            _wait_moving(ctx, outcome)
            t_move = now
            frames = math.ceil(_RECORD_FACTOR * duration / dt) + _EXTRA_FRAMES
            for _ in range(frames):
                now = clock.step(dt)
                fix = track(ctx, plan, cameras, fix)
                f = min(max((now - t_move) / duration, 0.0), 1.0) if duration > 0 else 1.0
                known = _known_displacement(start, end, f, p0, chair)
                measured = fix.target_beam_mm(plan) - p0
                errors.append(float(np.linalg.norm(measured - known)))
            while mover.is_alive():
                now = clock.step(dt)
                mover.join(0.02)
            failure = next((o for o in outcome if isinstance(o, BaseException)), None)
            if failure is not None:
                raise failure
            speeds.append(float(np.linalg.norm(motion.translation)) / duration)
    except SPGError as exc:
        return QAResult.failed(name, tol, "mm", f"tracking failed: {exc}")
    finally:
        clock.release()
    rms = float(np.sqrt(np.mean(np.square(errors))))
    return QAResult.judge(
        name,
        rms,
        tol,
        "mm",
        f"{len(errors)} frames over {len(speeds)} moves (up to {max(speeds):.1f} mm/s); "
        f"worst {max(errors):.2f} mm",
    )


def _start_move(
    ctx: WorkflowContext, motion: PatientMotion
) -> tuple[threading.Thread, list[ChairMoveResult | BaseException]]:
    """Command ``motion`` through the chair's driver on a thread (the move blocks until DONE)."""
    outcome: list[ChairMoveResult | BaseException] = []

    def drive() -> None:
        try:
            outcome.append(ctx.chair.move(motion))
        except BaseException as exc:  # reported by the caller
            outcome.append(exc)

    mover = threading.Thread(target=drive, name="qa-chair-move", daemon=True)
    mover.start()
    return mover, outcome


def _wait_moving(ctx: WorkflowContext, outcome: Sequence[object], limit: int = 500) -> None:
    """Wait until the chair has accepted the move (its clock is held: it cannot finish yet)."""
    chair = ctx.chair
    for _ in range(limit):
        if outcome:
            return
        if chair.status().state is ChairState.MOVING:
            return
        time.sleep(0.002)


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def beam_hold_latency(qa: QAContext) -> QAResult:
    """Worst time from the true crossing of the tolerance to the relay opening (ms)."""
    name, tol = "beam-hold-latency", qa.tolerances.latency_ms
    ctx = qa.ctx
    if qa.env.motion is None and qa.env.chair is not None:
        return chair_crossings(qa)  # a configured room: the chair crosses, read-backs time it
    try:
        motion = qa.env.motion_for(name)
        open_witness = qa.env.witness_for(name)
        phantom = qa.env.phantom_for(name)
        phantom.seat()
        plan = phantom.plan
        cameras = ctx.calibrated_cameras()
        fix = locate_phantom(ctx, plan, cameras)
    except SPGError as exc:
        return QAResult.failed(name, tol, "ms", str(exc))
    tolerance_mm = qa.env.monitoring_tolerance_mm
    _, entry = plan.entry()
    extra = np.vstack([plan.tumour_scan, entry])
    moved = fix.fit.apply(extra)
    reference = MonitoringReference(
        target_ids=fix.ids,
        targets_beam_mm=fix.points_beam_mm,
        tumour_beam_mm=moved[0],
        entry_beam_mm=moved[1],
        diameters_mm=phantom.target_diameter_mm,
        seen=fix.seen,
        plan_id="QA phantom",
    )
    index = {i: k for k, i in enumerate(plan.reference_ids)}
    points_scan = np.vstack([plan.references_scan[[index[i] for i in fix.ids]], extra])
    directions = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.6, -0.8, 0.0]])
    latencies: list[float] = []
    faults: list[str] = []
    host: list[str] = []
    run = 0
    retried = 0
    phases = np.random.default_rng(14)
    for speed in qa.tolerances.latency_speeds_mm_s:
        for _ in range(qa.tolerances.latency_repeats):
            u = directions[run % len(directions)]
            run += 1
            try:
                for _attempt in range(LATENCY_ATTEMPTS):
                    latency, note = _one_crossing(
                        qa,
                        motion,
                        open_witness,
                        cameras,
                        fix,
                        reference,
                        points_scan,
                        speed * u,
                        tolerance_mm,
                        phases.uniform(),
                    )
                    if not note.startswith(_HOST_TOO_SLOW):
                        break
                    retried += 1
            except SPGError as exc:
                return QAResult.failed(name, tol, "ms", f"crossing {run} at {speed:g} mm/s: {exc}")
            if note.startswith(_HOST_TOO_SLOW):
                retried -= 1  # the last attempt is reported as not judged, not as repeated
                host.append(f"crossing {run}: {note}")
            elif note:
                faults.append(f"crossing {run}: {note}")
            if latency is not None:
                latencies.append(latency * 1000.0)
    measured = ""
    if latencies:
        measured = (
            f"{len(latencies)} crossings of {tolerance_mm:g} mm at "
            f"{', '.join(f'{v:g}' for v in qa.tolerances.latency_speeds_mm_s)} mm/s: median "
            f"{_percentile(latencies, 50):.1f} ms, p99 {_percentile(latencies, 99):.1f} ms, "
            f"worst {max(latencies):.1f} ms (true crossing → relay contact open)"
        )
        if retried:
            measured += f"; {retried} crossing(s) repeated: the host was too slow for the cameras"
    if latencies:
        qa.memo["latencies_ms"] = latencies
    return judge_latency(name, latencies, faults, host, tol, measured)


def _one_crossing(
    qa: QAContext,
    drive: MotionDrive,
    open_witness: Callable[[], HoldWitness],
    cameras: dict[str, DLTCamera],
    fix: PhantomFix,
    reference: MonitoringReference,
    points_scan: FloatArray,
    velocity: FloatArray,
    tolerance_mm: float,
    phase: float,
) -> tuple[float | None, str]:
    """One crossing: (latency s or None, a note on anything wrong)."""
    witness = open_witness()
    ctx = qa.ctx
    speed = float(np.linalg.norm(velocity))
    try:
        interlock = witness.open_interlock()
        try:
            drive.realtime(True)
            # The crossing falls anywhere between two frame triggers, as a real one does.
            t_start = drive.clock() + LATENCY_PRE_ROLL_S + float(phase) * qa.env.frame_interval_s
            drive.start(velocity, t_start)
            dt = qa.env.frame_interval_s
            summary = run_monitoring(
                ctx.rig,
                interlock,
                list(cameras.values()),
                reference,
                [fix.thresholds[n] for n in cameras],
                permit_reason="monthly QA: beam-hold latency (no beam)",
                settings=MonitoringSettings(
                    tolerance_mm=tolerance_mm,
                    frame_interval_s=dt,
                    max_frame_age_s=_MAX_FRAME_AGE_S,
                    max_frames=int((LATENCY_PRE_ROLL_S + 4.0 * tolerance_mm / speed + 1.0) / dt),
                    realtime=qa.env.realtime,
                ),
                camera_names=list(cameras),
                frame_clock=drive.clock,
            )
            crossing = drive.crossing_s(points_scan, tolerance_mm)
        finally:
            drive.stop()
            drive.realtime(False)
            interlock.close()
        # A slow contact opens after the loop has returned: wait for the relay's own record.
        deadline = time.monotonic() + LATENCY_OPEN_WAIT_S
        while True:
            openings = [t for t in witness.openings() if t >= t_start - LATENCY_PRE_ROLL_S]
            if openings or time.monotonic() > deadline:
                break
            time.sleep(0.005)
    finally:
        witness.close()
    if summary.end.value != "movement":
        if summary.reason and ended_on_host(summary.reason):
            return None, f"{_HOST_TOO_SLOW}: {summary.reason}"
        return None, f"monitoring ended {summary.end.value}: {summary.reason}"
    if not openings:
        return None, "the relay never opened"
    latency = openings[0] - crossing
    if latency < 0:
        return None, f"the relay opened {-latency * 1000:.0f} ms before the true crossing"
    return latency, ""


def camera_stability(qa: QAContext) -> QAResult:
    """The largest camera drift, as a displacement at the isocentre (mm)."""
    name, tol = "camera-stability", qa.tolerances.camera_drift_mm
    ctx = qa.ctx
    try:
        cameras = ctx.calibrated_cameras()
        mount_control_frame(qa, "monthly QA: each camera is resected afresh on its targets")
        ctx.setup.prepare(SceneKind.CALIBRATION)
        frames = ctx.grab()
    except SPGError as exc:
        return QAResult.failed(name, tol, "mm", str(exc))
    control = ctx.survey.control
    points = {i: p for i, p in zip(control.ids, control.points, strict=True)}
    drifts: dict[str, float] = {}
    for cam_name, accepted in cameras.items():
        slot = ctx.slot(name=cam_name)
        found = capture(
            frames[cam_name], slot.pixel, ctx.threshold(cam_name), ctx.settings.target_size_px
        )
        predicted = predict_facing(accepted, slot.pixel, control)
        ident = identify_by_prediction(
            found.pixel, predicted.pixel, predicted.ids, gate_px=ctx.settings.control_gate_px
        )
        ids, px = ident.named_positions()
        if len(ids) < ctx.settings.min_control_points:
            return QAResult.failed(
                name, tol, "mm", f"camera {cam_name}: only {len(ids)} control targets found"
            )
        fresh = calibrate_dlt(
            np.array([points[i] for i in ids]),
            slot.pixel.to_image_mm(px),
            ids,
            initial=accepted,
            pixel=slot.pixel,
            sigma0_limit=math.inf,
        )
        if fresh.camera is None:
            return QAResult.failed(name, tol, "mm", f"camera {cam_name}: {fresh.reason}")
        drifts[cam_name] = _drift_at_isocentre(accepted, fresh.camera)
    worst = max(drifts, key=lambda n: drifts[n])
    detail = ", ".join(f"{n} {d:.3f} mm" for n, d in drifts.items())
    return QAResult.judge(name, drifts[worst], tol, "mm", f"worst {worst}; {detail}")


def _drift_at_isocentre(accepted: DLTCamera, fresh: DLTCamera, step_mm: float = 1.0) -> float:
    """The smallest displacement at the isocentre that moves its image as the drift did, mm."""
    iso = np.zeros((1, 3))
    shift = (fresh.project(iso) - accepted.project(iso))[0]
    J = np.empty((2, 3))
    for k in range(3):
        d = np.zeros((1, 3))
        d[0, k] = step_mm
        J[:, k] = (accepted.project(iso + d) - accepted.project(iso - d))[0] / (2 * step_mm)
    return float(np.linalg.norm(np.linalg.pinv(J) @ shift))
