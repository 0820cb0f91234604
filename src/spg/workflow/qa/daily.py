"""Daily QA: the calibration check, static localisation of the phantom, the interlock.

* **Calibration** (TG-147 daily localisation; the thesis' §8.1.5 check made with fresh images):
  the control frame is put on its mounts, every camera's image is searched, the control targets
  are named by their positions predicted from the *accepted* calibrations and re-intersected;
  their discrepancies from the survey give the RMSE and the worst target.  A camera that moved,
  or a control frame that is no longer the one surveyed, shows up here.
* **Static localisation** (TG-302 / TG-147): the phantom is seated, located from one grab, and
  its hidden target's position and its orientation are compared with the truth.
* **Interlock** (TG-142 daily "door interlock / beam-off" check, here the permit relay): the
  permit is raised, a hold is commanded, and the relay's read-back must confirm it open within
  ``interlock_ms``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from spg.errors import DeviceFault, SPGError
from spg.geometry.intersection import intersect
from spg.identify.predicted import identify_by_prediction
from spg.workflow._capture import capture, predict_facing
from spg.workflow.context import SceneKind
from spg.workflow.operator import Ask
from spg.workflow.qa._measure import PhantomFix, locate_phantom, rotation_angle_deg
from spg.workflow.qa.environment import CheckedInterlock, PhantomTruth, QANotRun
from spg.workflow.qa.types import QAContext, QAResult

__all__ = [
    "calibration_rmse",
    "calibration_worst",
    "interlock_hold",
    "static_position",
    "static_rotation",
]

#: The interlock test waits this long at most for the read-back to confirm the hold, s.
_CONFIRM_WAIT_S = 1.0


@dataclass(frozen=True)
class _ControlCheck:
    """The control targets re-intersected from fresh images (mm)."""

    rmse_mm: float
    worst_mm: float
    worst_id: str
    targets: int


def _control_check(qa: QAContext) -> _ControlCheck | str:
    """The re-intersected control targets against their survey, or why they could not be."""
    if "calibration" in qa.memo:
        cached: _ControlCheck | str = qa.memo["calibration"]
        return cached
    ctx = qa.ctx
    try:
        cameras = ctx.calibrated_cameras()
        mount_control_frame(qa, "daily QA: the calibration check re-intersects its targets")
        ctx.setup.prepare(SceneKind.CALIBRATION)
        frames = ctx.grab()
    except SPGError as exc:
        qa.memo["calibration"] = str(exc)
        return str(exc)
    control = ctx.survey.control
    index = {i: k for k, i in enumerate(control.ids)}
    obs = np.full((len(cameras), len(control), 2), np.nan)
    for c, (name, camera) in enumerate(cameras.items()):
        slot = ctx.slot(name=name)
        found = capture(frames[name], slot.pixel, ctx.threshold(name), ctx.settings.target_size_px)
        predicted = predict_facing(camera, slot.pixel, control)
        ident = identify_by_prediction(
            found.pixel, predicted.pixel, predicted.ids, gate_px=ctx.settings.control_gate_px
        )
        for a in ident.assignments:
            obs[c, index[a.target_id]] = found.image_mm[a.detection]
    result = intersect(list(cameras.values()), obs)
    ok = result.intersected
    if ok.sum() < 6:
        why = f"only {int(ok.sum())} control targets were seen by two cameras; 6 needed"
        qa.memo["calibration"] = why
        return why
    d = np.linalg.norm(result.points[ok] - control.points[ok], axis=1)
    ids = [i for i, good in zip(control.ids, ok, strict=True) if good]
    worst = int(np.argmax(d))
    out = _ControlCheck(float(np.sqrt(np.mean(d**2))), float(d[worst]), ids[worst], len(ids))
    qa.memo["calibration"] = out
    return out


def mount_control_frame(qa: QAContext, detail: str) -> None:
    """Ask for the control frame on its mounts once per run (a refusal is remembered)."""
    _ask_once(qa, Ask.MOUNT_CONTROL_FRAME, detail)


def place_phantom(qa: QAContext, detail: str) -> None:
    """Ask for the QA phantom at the isocentre (control frame removed) once per run."""
    _ask_once(qa, Ask.PLACE_QA_PHANTOM, f"remove the control frame first; {detail}")


def _ask_once(qa: QAContext, question: Ask, detail: str) -> None:
    key = f"asked {question.name}"
    previous = qa.memo.get(key)
    if isinstance(previous, QANotRun):
        raise previous
    if previous is not None and qa.memo.get("scene") is question:
        return
    try:
        qa.ask(question, detail)
    except QANotRun as exc:
        qa.memo[key] = exc
        raise
    qa.memo[key] = True
    qa.memo["scene"] = question


def calibration_rmse(qa: QAContext) -> QAResult:
    """RMS discrepancy of the re-intersected control targets from their survey (mm)."""
    tol = qa.tolerances.calibration_rmse_mm
    check = _control_check(qa)
    if isinstance(check, str):
        return QAResult.failed("calibration-rmse", tol, "mm", check)
    return QAResult.judge(
        "calibration-rmse",
        check.rmse_mm,
        tol,
        "mm",
        f"{check.targets} control targets re-intersected from fresh images with the accepted "
        "calibrations",
    )


def calibration_worst(qa: QAContext) -> QAResult:
    """The largest discrepancy of a re-intersected control target (mm)."""
    tol = qa.tolerances.calibration_worst_mm
    check = _control_check(qa)
    if isinstance(check, str):
        return QAResult.failed("calibration-worst", tol, "mm", check)
    detail = f"control target {check.worst_id} (the worst of {check.targets})"
    return QAResult.judge("calibration-worst", check.worst_mm, tol, "mm", detail)


def _static_fix(qa: QAContext) -> tuple[PhantomFix, PhantomTruth] | str:
    if "static" in qa.memo:
        cached: tuple[PhantomFix, PhantomTruth] | str = qa.memo["static"]
        return cached
    out: tuple[PhantomFix, PhantomTruth] | str
    try:
        phantom = qa.env.placed_phantom_for("static localisation")
        place_phantom(qa, "daily QA: static localisation, the phantom at rest")
        phantom.seat()
        out = (locate_phantom(qa.ctx, phantom.plan), phantom)
    except SPGError as exc:
        out = str(exc)
    qa.memo["static"] = out
    return out


def static_position(qa: QAContext) -> QAResult:
    """The phantom's hidden target as SPG locates it, from where it truly is (mm)."""
    tol = qa.tolerances.static_mm
    located = _static_fix(qa)
    if isinstance(located, str):
        return QAResult.failed("static-position", tol, "mm", located)
    fix, phantom = located
    plan = phantom.plan
    true = phantom.true_beam_from_scan().apply(plan.tumour_scan[None])[0]
    error = float(np.linalg.norm(fix.target_beam_mm(plan) - true))
    return QAResult.judge(
        "static-position",
        error,
        tol,
        "mm",
        f"hidden target from {len(fix.ids)} reference targets (fit σ̂0 {fix.fit.sigma0:.3f} mm)",
    )


def static_rotation(qa: QAContext) -> QAResult:
    """The angle between the phantom's located and true orientation (degrees)."""
    tol = qa.tolerances.static_deg
    located = _static_fix(qa)
    if isinstance(located, str):
        return QAResult.failed("static-rotation", tol, "deg", located)
    fix, phantom = located
    true = phantom.true_beam_from_scan().rotation
    angle = rotation_angle_deg(fix.fit.rotation @ true.T)
    return QAResult.judge(
        "static-rotation", angle, tol, "deg", f"from {len(fix.ids)} reference targets"
    )


def _confirm_open(interlock: CheckedInterlock, t0: float, limit_s: float) -> float | None:
    """Seconds from ``t0`` until the relay reads back open, or None within ``limit_s``."""
    while True:
        try:
            if not interlock.read_back():
                return time.monotonic() - t0
        except DeviceFault:
            return None
        if time.monotonic() - t0 > limit_s:
            return None
        time.sleep(0.002)


def interlock_hold(qa: QAContext) -> QAResult:
    """A commanded hold opens the relay and the read-back confirms it (ms to confirmation)."""
    tol = qa.tolerances.interlock_ms
    try:
        interlock = qa.env.interlock_for("interlock")()
    except SPGError as exc:
        return QAResult.failed("interlock", tol, "ms", str(exc))
    try:
        interlock.heartbeat()
        interlock.request_permit("daily QA: interlock test (no beam)")
        if not interlock.read_back():
            return QAResult.failed(
                "interlock", tol, "ms", "the permit was raised but the relay reads open"
            )
        t0 = time.monotonic()
        problem = ""
        try:
            interlock.drop("daily QA: commanded hold")
        except SPGError as exc:
            problem = f"the hold raised a fault: {exc}; "
        waited = _confirm_open(interlock, t0, _CONFIRM_WAIT_S)
        if waited is None:
            return QAResult.failed(
                "interlock",
                tol,
                "ms",
                f"{problem}the relay did not read back open within {_CONFIRM_WAIT_S:g} s",
            )
        ms = waited * 1000.0
        detail = f"{problem}hold commanded, relay read back open after {ms:.1f} ms"
        result = QAResult.judge("interlock", ms, tol, "ms", detail)
        if problem and result.passed:
            return QAResult("interlock", False, ms, tol, "ms", detail)
        return result
    except SPGError as exc:
        return QAResult.failed("interlock", tol, "ms", f"the permit could not be raised: {exc}")
    finally:
        interlock.close()
