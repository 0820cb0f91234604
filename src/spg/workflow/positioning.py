"""Stage 3: initial patient positioning (thesis §8.4).

Given the patient's plan and a confirmed naming of the reference targets
(:mod:`spg.workflow.references`), :func:`position_patient` repeats until the patient is aligned:

1. **Coordinate the reference targets** (§8.4.1): least-squares intersection of the named
   targets from every camera.
2. **Tumour and entry point in the beam system** (§8.4.2): the similarity transform scan → beam
   (Eq. 8.1-8.2) on the reference targets.  A discrepancy beyond the limit fails the run and
   names the target — "if an incorrect target identification occurred … very poor residuals will
   result" — as does a target whose rays do not meet.
3. **Alignment** (§8.4.3, Eq. 8.3-8.8): translations −Xt, −Yt, −Zt and the rotations α, β that
   put the entry point on the beam axis (:func:`spg.geometry.alignment.align`).
4. **Move** (§8.4.4): the motion goes to the chair through its protocol; SPG waits for it.
5. **Check** (§8.4.5): the targets are found again near where the move must have taken them
   (the thresholds of the last determination), re-coordinated and the errors re-computed: the
   tumour's distance from the isocentre and the entry direction's angle from the beam axis.

The run ends when both are within a fraction (``aim_fraction``) of the tolerances, or within the
tolerances when no move is left; otherwise after the last move it fails.  The collimator angle λ
(§8.4.5) is reported, and only an aligned run lets the session allow the beam.  Every iteration,
every chair exchange and the outcome are recorded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from spg.errors import InputError, SPGError, StageRefused
from spg.geometry.dlt import DLTCamera
from spg.geometry.iec61217 import BEAM_LINE_GANTRY_DEG, table_top_correction
from spg.geometry.motion import PatientMotion
from spg.geometry.validate import FloatArray
from spg.room.plan import Plan
from spg.store import PlanItemKind, PlanPoint, PositioningOutcome
from spg.workflow._chair import move_chair
from spg.workflow.context import SceneKind, WorkflowContext
from spg.workflow.determination import (
    PositioningIteration,
    determine,
    expected_after_move,
    reobserve,
)
from spg.workflow.operator import Ask, Unattended
from spg.workflow.qa_gate import require_daily_qa
from spg.workflow.references import (
    OperatorNaming,
    ReferenceIdentification,
    identify_references,
)
from spg.workflow.session import Stage

__all__ = [
    "PositioningIteration",
    "PositioningResult",
    "identify_and_position",
    "position_patient",
    "record_plan",
]


@dataclass(frozen=True)
class PositioningResult:
    """How positioning ended, with what monitoring needs to start (§8.4-8.5).

    Attributes
    ----------
    run_id, plan_id : int
        Record ids.
    plan : Plan
    entry_id : str
    outcome : PositioningOutcome
        ``ALIGNED``, ``MAX_ITERATIONS`` or ``FAILED``.
    reason : str
        Why not aligned (empty when aligned).
    iterations : tuple of PositioningIteration
    collimator_deg : float or None
        λ (§8.4.5) after the last determination; None without a second tumour point.
    calibration_ids : tuple of int
    cameras : dict of str to DLTCamera
        The calibrated cameras used.
    thresholds : dict of str to int
        The thresholds of the last determination, per camera.
    image_mm : (C, N, 2) ndarray
        The last determination's image coordinates of :attr:`reference_ids` per camera (NaN:
        unseen) — the expected positions for the monitoring windows (§8.5).
    image_px : (C, N, 2) ndarray
        The same in pixels.
    """

    run_id: int
    plan_id: int
    plan: Plan
    entry_id: str
    outcome: PositioningOutcome
    reason: str
    iterations: tuple[PositioningIteration, ...]
    collimator_deg: float | None
    calibration_ids: tuple[int, ...]
    cameras: dict[str, DLTCamera]
    thresholds: dict[str, int]
    image_mm: FloatArray
    image_px: FloatArray

    @property
    def aligned(self) -> bool:
        """True when the patient ended within tolerance."""
        return self.outcome is PositioningOutcome.ALIGNED

    @property
    def last(self) -> PositioningIteration | None:
        """The last determination (None if none succeeded)."""
        return self.iterations[-1] if self.iterations else None

    @property
    def reference_ids(self) -> tuple[str, ...]:
        """The reference targets of the last determination."""
        last = self.last
        return () if last is None else last.ids

    @property
    def references_beam_mm(self) -> FloatArray:
        """Their positions in the beam system at the end, mm (monitoring's expected positions)."""
        last = self.last
        return np.zeros((0, 3)) if last is None else last.references_beam_mm


def _describe_motion(motion: PatientMotion) -> str:
    """The chair move as the operator reads it: mm and degrees."""
    t = np.asarray(motion.translation, dtype=np.float64)
    return (
        f"X {t[0]:+.2f}, Y {t[1]:+.2f}, Z {t[2]:+.2f} mm, "
        f"α {math.degrees(motion.alpha):+.2f}°, β {math.degrees(motion.beta):+.2f}°"
    )


def _xyz(p: FloatArray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def record_plan(ctx: WorkflowContext, plan: Plan) -> int:
    """Record the patient plan (§8.2.2) and return its id."""
    points = [
        PlanPoint(i, PlanItemKind.REFERENCE, _xyz(p))
        for i, p in zip(plan.reference_ids, plan.references_scan, strict=True)
    ]
    points.append(PlanPoint(plan.tumour_id, PlanItemKind.TUMOUR, _xyz(plan.tumour_scan)))
    if plan.second_tumour_id is not None and plan.second_tumour_scan is not None:
        points.append(
            PlanPoint(
                plan.second_tumour_id, PlanItemKind.TUMOUR_AXIS, _xyz(plan.second_tumour_scan)
            )
        )
    points += [PlanPoint(i, PlanItemKind.ENTRY, _xyz(p)) for i, p in plan.entries_scan.items()]
    return ctx.store.record_plan(
        patient_id=plan.patient, points=points, source=plan.source, dicom=plan.dicom or None
    )


# ---------------------------------------------------------------------------------------------
# the run


def position_patient(
    ctx: WorkflowContext,
    plan: Plan,
    identification: ReferenceIdentification,
    *,
    entry_id: str | None = None,
    progress: Callable[[PositioningIteration], None] | None = None,
) -> PositioningResult:
    """Position the patient (§8.4) from a confirmed naming of the reference targets.

    Parameters
    ----------
    ctx : WorkflowContext
    plan : Plan
    identification : ReferenceIdentification
        From :func:`~spg.workflow.references.identify_references`, confirmed by the operator.
    entry_id : str, optional
        The entry point to treat through (default the plan's first).
    progress : callable, optional
        Called with each determination once it is recorded (and its move done).

    Returns
    -------
    PositioningResult
        ``ALIGNED`` lets the session allow the beam; ``FAILED`` and ``MAX_ITERATIONS`` say why
        in ``reason``.

    Raises
    ------
    StageRefused
        Without a passed system check for the current calibrations, or an unconfirmed naming.
    InputError
        An entry point the plan does not have.
    DeviceFault
        When the chair or a camera fails; the run is recorded as aborted first.
    """
    ctx.session.require(Stage.POSITIONING)
    require_daily_qa(ctx, "positioning")
    if not identification.confirmed:
        raise StageRefused(
            "positioning needs the operator to confirm the identification of the reference targets"
        )
    entry_name, entry_scan = plan.entry(entry_id)
    cameras = ctx.calibrated_cameras()
    if tuple(cameras) != identification.cameras:
        raise InputError("the identification was made with other cameras", field="identification")
    calibration_ids = tuple(ctx.session.calibrations[n] for n in cameras)
    check = ctx.store.latest_system_check(sorted(calibration_ids))
    assert check is not None and check.passed  # the session said so
    cfg = ctx.settings
    plan_id = record_plan(ctx, plan)
    fraction_id = ctx.store.open_fraction(
        plan_id=plan_id, room=ctx.room_name, operator=ctx.operator
    )
    run_id = ctx.store.start_positioning(
        plan_id=plan_id,
        system_check_id=check.id,
        entry_point=entry_name,
        tolerance_mm=cfg.positioning_mm,
        tolerance_deg=cfg.positioning_deg,
        max_iterations=cfg.max_positioning_moves + 1,
        fraction_id=fraction_id,
        operator=ctx.operator,
    )
    ctx.record_action(
        "positioning: identification confirmed",
        {"run_id": run_id, "mode": identification.mode.value, "ids": list(identification.ids)},
    )
    ctx.setup.prepare(SceneKind.TREATMENT)
    ids = identification.ids
    obs = identification.image_mm
    px = np.stack([identification.pixel(n) for n in cameras])
    thresholds = {n: identification.captures[n].threshold for n in cameras}
    iterations: list[PositioningIteration] = []
    outcome, reason = PositioningOutcome.FAILED, ""
    try:
        for number in range(1, cfg.max_positioning_moves + 2):
            try:
                it = determine(ctx, plan, entry_scan, cameras, ids, obs, number)
            except SPGError as exc:  # DeterminationFailed, or a degenerate/diverging transform
                reason = str(exc)
                break
            aimed = (
                it.tumour_error_mm <= cfg.aim_fraction * cfg.positioning_mm
                and it.entry_axis_error_deg <= cfg.aim_fraction * cfg.positioning_deg
            )
            moves_left = number <= cfg.max_positioning_moves
            done = aimed or (it.within_tolerance and not moves_left)
            if done or not moves_left:
                _record_iteration(ctx, run_id, it, None)
                iterations.append(it)
                if progress is not None:
                    progress(it)
                if done:
                    outcome = PositioningOutcome.ALIGNED
                else:
                    outcome = PositioningOutcome.MAX_ITERATIONS
                    reason = (
                        f"not within {cfg.positioning_mm:g} mm and {cfg.positioning_deg:g}° "
                        f"after {cfg.max_positioning_moves} moves (tumour {it.tumour_error_mm:.2f}"
                        f" mm, entry axis {it.entry_axis_error_deg:.2f}°)"
                    )
                break
            motion = it.alignment.motion
            _record_iteration(ctx, run_id, it, motion)
            ctx.confirm(
                Ask.CONFIRM_MOVE,
                f"determination {number}: tumour {it.tumour_error_mm:.2f} mm from the isocentre; "
                f"move by {_describe_motion(motion)}",
            )
            move = move_chair(ctx, motion, run_id=run_id)  # §8.4.4
            iterations.append(replace(it, move=move))
            if progress is not None:
                progress(iterations[-1])
            ids = it.ids
            obs, px, thresholds = reobserve(
                ctx, cameras, ids, expected_after_move(it, move, motion)
            )
    except SPGError as exc:  # a device failed: the run is aborted, the beam stays off
        ctx.store.finish_positioning(
            run_id=run_id, outcome=PositioningOutcome.ABORTED, reason=str(exc)
        )
        ctx.session = ctx.session.positioned(str(plan_id), within_tolerance=False)
        raise
    last = iterations[-1] if iterations else None
    collimator = None if last is None else last.alignment.collimator_deg
    ctx.store.finish_positioning(
        run_id=run_id,
        outcome=outcome,
        collimator_deg=collimator,
        reason=reason or None,
    )
    aligned = outcome is PositioningOutcome.ALIGNED
    ctx.session = ctx.session.positioned(str(plan_id), within_tolerance=aligned)
    if last is not None:
        keep = [ids.index(i) for i in last.ids] if ids else []
        obs, px = obs[:, keep], px[:, keep]
    return PositioningResult(
        run_id=run_id,
        plan_id=plan_id,
        plan=plan,
        entry_id=entry_name,
        outcome=outcome,
        reason=reason,
        iterations=tuple(iterations),
        collimator_deg=collimator,
        calibration_ids=calibration_ids,
        cameras=cameras,
        thresholds=thresholds,
        image_mm=obs,
        image_px=px,
    )


def _record_iteration(
    ctx: WorkflowContext, run_id: int, it: PositioningIteration, motion: PatientMotion | None
) -> None:
    ctx.store.record_iteration(
        run_id=run_id,
        number=it.number,
        transform_sigma0_mm=float(it.transform.sigma0),
        scale=float(it.transform.scale),
        tumour_beam_mm=it.tumour_beam_mm,
        entry_beam_mm=it.entry_beam_mm,
        tumour_error_mm=it.tumour_error_mm,
        entry_axis_error_deg=it.entry_axis_error_deg,
        within_tolerance=it.within_tolerance,
        reference_residuals_mm=dict(zip(it.ids, it.transform.residuals, strict=True)),
        move_translation_mm=None if motion is None else motion.translation,
        move_alpha_deg=None if motion is None else math.degrees(motion.alpha),
        move_beta_deg=None if motion is None else math.degrees(motion.beta),
        move_iec61217=None
        if motion is None
        else {
            **table_top_correction(motion).degrees(),
            "beam_line_gantry_deg": BEAM_LINE_GANTRY_DEG,
        },
    )


def identify_and_position(
    ctx: WorkflowContext,
    plan: Plan,
    *,
    confirmed: bool,
    operator_ids: OperatorNaming | None = None,
    entry_id: str | None = None,
    progress: Callable[[PositioningIteration], None] | None = None,
) -> tuple[ReferenceIdentification, PositioningResult | None]:
    """Name the reference targets and, if the operator confirmed, position the patient.

    The command line's form of §8.4.1-8.4.5: the naming is always returned so that it can be
    shown; positioning runs only with a naming that was found, confirmed by ``confirmed`` or, when
    not, by the operator's answer (``ctx.asks``; an unattended run does not confirm for them).

    Returns
    -------
    (ReferenceIdentification, PositioningResult or None)
    """
    ctx.confirm(Ask.SEAT_PATIENT, f"patient {plan.patient}, plan {plan.source or '-'}")
    identification = identify_references(ctx, plan, operator_ids=operator_ids)
    if not identification.ok:
        return identification, None
    if not confirmed:
        if isinstance(ctx.asks, Unattended):
            return identification, None  # nobody to ask: shown, not confirmed
        try:
            ctx.confirm(
                Ask.CONFIRM_IDENTIFICATION,
                f"reference targets {', '.join(identification.ids)}",
            )
        except StageRefused:
            return identification, None  # shown, not confirmed: nothing is positioned
    return identification, position_patient(
        ctx, plan, identification.confirm(), entry_id=entry_id, progress=progress
    )
