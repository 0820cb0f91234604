"""Stage 2: checking the system before use (thesis §8.3).

The chair goes to its zero position; the chair targets on the backrest are searched in every
camera's image, identified automatically from their predicted positions (the current
calibrations and the targets' surveyed coordinates), intersected and compared with the survey.
A discrepancy above the preset limit, or a chair target that cannot be found, fails the check:
either a camera is no longer where its calibration says, or the chair did not find its zero —
both need a recalibration of the cameras and a re-initialisation of the chair before any patient
is positioned (§8.3 (viii)).  The session then refuses positioning and monitoring until the
cameras are calibrated again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spg.geometry.intersection import intersect
from spg.geometry.validate import FloatArray
from spg.identify.predicted import PredictedIdentification, identify_by_prediction
from spg.room.chair import ChairAxes
from spg.workflow._capture import capture, predict_facing
from spg.workflow._chair import zero_chair
from spg.workflow.context import SceneKind, WorkflowContext
from spg.workflow.session import Stage

__all__ = ["SystemCheck", "run_system_check"]


@dataclass(frozen=True)
class SystemCheck:
    """The outcome of the system check (§8.3), as recorded.

    Attributes
    ----------
    check_id : int
    passed : bool
    reason : str
        Why it failed (empty when passed).
    calibration_ids : tuple of int
        The calibrations checked.
    chair_axes : ChairAxes
        The chair's readings at its zero position.
    targets : tuple of str
        Chair targets intersected.
    discrepancies_mm : (N, 3) ndarray
        Intersected minus surveyed coordinates, mm.
    max_discrepancy_mm : float
        Largest discrepancy vector, mm (0 when nothing was intersected).
    limit_mm : float
    identifications : dict of str to PredictedIdentification
        Per camera, the automatic naming of the chair targets.
    """

    check_id: int
    passed: bool
    reason: str
    calibration_ids: tuple[int, ...]
    chair_axes: ChairAxes
    targets: tuple[str, ...]
    discrepancies_mm: FloatArray
    max_discrepancy_mm: float
    limit_mm: float
    identifications: dict[str, PredictedIdentification]


def run_system_check(ctx: WorkflowContext, *, limit_mm: float | None = None) -> SystemCheck:
    """Run the system check (§8.3 (i)-(viii)) and record it.

    Parameters
    ----------
    ctx : WorkflowContext
    limit_mm : float, optional
        Largest acceptable discrepancy vector (default ``ctx.settings.system_check_mm``).

    Returns
    -------
    SystemCheck
        Passed or failed; a failure makes the session demand recalibration.

    Raises
    ------
    StageRefused
        Without a passed calibration check of the current calibrations.
    DeviceFault
        When the chair or a camera fails (nothing is recorded as a check then).
    """
    ctx.session.require(Stage.SYSTEM_CHECK)
    limit = ctx.settings.system_check_mm if limit_mm is None else float(limit_mm)
    cameras = ctx.calibrated_cameras()
    ids = tuple(ctx.session.calibrations[n] for n in cameras)
    ctx.setup.prepare(SceneKind.SYSTEM_CHECK)
    reading = zero_chair(ctx).axes  # (i)
    frames = ctx.grab()  # (v)
    survey = ctx.survey.chair_zero
    index = {i: k for k, i in enumerate(survey.ids)}
    obs = np.full((len(cameras), len(survey), 2), np.nan)
    identifications: dict[str, PredictedIdentification] = {}
    for c, (name, camera) in enumerate(cameras.items()):
        slot = ctx.slot(name=name)
        found = capture(frames[name], slot.pixel, ctx.threshold(name), ctx.settings.target_size_px)
        predicted = predict_facing(camera, slot.pixel, survey)  # (iii)
        ident = identify_by_prediction(  # (vi)
            found.pixel, predicted.pixel, predicted.ids, gate_px=ctx.settings.control_gate_px
        )
        identifications[name] = ident
        for a in ident.assignments:
            obs[c, index[a.target_id]] = found.image_mm[a.detection]
    result = intersect(list(cameras.values()), obs)  # (vii)
    ok = result.intersected
    targets = tuple(i for i, good in zip(survey.ids, ok, strict=True) if good)
    d = result.points[ok] - survey.points[ok]  # (viii)
    vectors = np.linalg.norm(d, axis=1)
    largest = float(vectors.max()) if len(vectors) else 0.0
    reasons = []
    if len(targets) < ctx.settings.min_chair_targets:
        unseen = [i for i, good in zip(survey.ids, ok, strict=True) if not good]
        reasons.append(
            f"only {len(targets)} of {len(survey)} chair targets were found by two or more "
            f"cameras (not found: {', '.join(unseen)})"
        )
    if largest > limit:
        worst = targets[int(np.argmax(vectors))]
        reasons.append(
            f"chair target {worst} is {largest:.2f} mm from its surveyed position "
            f"(limit {limit:g} mm)"
        )
    passed = not reasons
    reason = ""
    if reasons:
        reason = (
            "; ".join(reasons)
            + ": recalibrate the cameras and re-initialise the chair before positioning (§8.3)"
        )
    check_id = ctx.store.record_system_check(
        calibration_ids=ids,
        targets=targets,
        discrepancies_mm=d.reshape(-1, 3),
        max_mm=largest,
        limit_mm=limit,
        passed=passed,
        reason=reason or None,
    )
    ctx.session = ctx.session.system_checked(ids, passed)
    return SystemCheck(
        check_id=check_id,
        passed=passed,
        reason=reason,
        calibration_ids=ids,
        chair_axes=reading,
        targets=targets,
        discrepancies_mm=d,
        max_discrepancy_mm=largest if math.isfinite(largest) else 0.0,
        limit_mm=limit,
        identifications=identifications,
    )
