"""One determination of the patient's position and the re-observation after a move (§8.4).

:func:`determine` coordinates the named reference targets (§8.4.1), transforms the tumour and
the entry point into the beam system (§8.4.2, Eq. 8.1-8.2) and computes the alignment
(§8.4.3, Eq. 8.3-8.8); :func:`reobserve` finds the targets again near where a chair move must
have taken them (§8.4.5, :func:`expected_after_move`).  :mod:`spg.workflow.positioning` runs
the loop and holds the notes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spg.devices.protocols import ChairMoveResult
from spg.errors import SPGError
from spg.geometry.alignment import Alignment, align
from spg.geometry.dlt import DLTCamera
from spg.geometry.iec61217 import TableTopCorrection, table_top_correction
from spg.geometry.intersection import intersect
from spg.geometry.motion import PatientMotion
from spg.geometry.rotation import rot_z
from spg.geometry.similarity_fit import SimilarityFit, fit_similarity
from spg.geometry.validate import FloatArray
from spg.identify.predicted import identify_by_prediction
from spg.room.plan import Plan
from spg.workflow._capture import capture
from spg.workflow.context import WorkflowContext

__all__ = [
    "DeterminationFailed",
    "PositioningIteration",
    "alignment_errors",
    "determine",
    "expected_after_move",
    "reobserve",
]


#: Largest σ̂0 of a reference target's intersection, image mm (the thesis' 0.010 of §4.3.2):
#: rays that do not meet mean a target named differently in two images.
_RAY_SIGMA0_MM = 0.010
#: Fewest reference targets the transform needs (four give it redundancy, §8.4.2).
_MIN_REFERENCES = 4


@dataclass(frozen=True)
class PositioningIteration:
    """One determination of the patient's position and the move it led to (§8.4.2-8.4.5).

    Attributes
    ----------
    number : int
        1, 2, …
    ids : tuple of str
        Reference targets coordinated.
    references_beam_mm : (N, 3) ndarray
        Their intersected positions, beam mm.
    transform : SimilarityFit
        ``beam_from_scan`` (Eq. 8.1) with residuals and σ̂0.
    tumour_beam_mm, entry_beam_mm : (3,) ndarray
        Tumour and entry point in the beam system, mm.
    second_tumour_beam_mm : (3,) ndarray or None
    tumour_error_mm : float
        Distance of the tumour point from the isocentre, mm.
    entry_axis_error_deg : float
        Angle between the tumour → entry direction and the +Z beam axis, degrees.
    within_tolerance : bool
    alignment : Alignment
        The motion that would align the patient now (Eq. 8.3-8.8).
    move : ChairMoveResult or None
        The chair's report when :attr:`alignment` was sent.
    """

    number: int
    ids: tuple[str, ...]
    references_beam_mm: FloatArray
    transform: SimilarityFit
    tumour_beam_mm: FloatArray
    entry_beam_mm: FloatArray
    second_tumour_beam_mm: FloatArray | None
    tumour_error_mm: float
    entry_axis_error_deg: float
    within_tolerance: bool
    alignment: Alignment
    move: ChairMoveResult | None = None

    @property
    def iec61217(self) -> TableTopCorrection:
        """:attr:`alignment` as an IEC 61217 table-top correction: lateral, longitudinal,
        vertical, pitch, roll, rotation (:mod:`spg.geometry.iec61217`, beam line at gantry 90°).
        """
        return table_top_correction(self.alignment.motion)


class DeterminationFailed(SPGError):
    """A determination that cannot be used; the run fails with this reason."""


def alignment_errors(tumour: FloatArray, entry: FloatArray) -> tuple[float, float]:
    """Tumour distance from the isocentre (mm) and entry-axis angle from +Z (degrees)."""
    axis = entry - tumour
    cos = float(np.clip(axis[2] / np.linalg.norm(axis), -1.0, 1.0))
    return float(np.linalg.norm(tumour)), math.degrees(math.acos(cos))


def determine(
    ctx: WorkflowContext,
    plan: Plan,
    entry_scan: FloatArray,
    cameras: dict[str, DLTCamera],
    ids: tuple[str, ...],
    obs: FloatArray,
    number: int,
) -> PositioningIteration:
    """Intersect, transform and compare (§8.4.1-8.4.3)."""
    result = intersect(list(cameras.values()), obs)
    ok = result.intersected
    bad_rays = [
        (i, float(s))
        for i, s, good in zip(ids, result.sigma0, ok, strict=True)
        if good and s > _RAY_SIGMA0_MM
    ]
    if bad_rays:
        bad_id, bad_sigma0 = max(bad_rays, key=lambda x: x[1])
        raise DeterminationFailed(
            f"the rays of reference target {bad_id} do not meet (σ̂0 {bad_sigma0:.4f} mm, "
            f"limit {_RAY_SIGMA0_MM} mm): it is probably named differently in two images"
        )
    named = tuple(i for i, good in zip(ids, ok, strict=True) if good)
    if len(named) < _MIN_REFERENCES:
        raise DeterminationFailed(
            f"only {len(named)} reference targets were coordinated (seen by two cameras); "
            f"the transform needs {_MIN_REFERENCES}"
        )
    index = {i: k for k, i in enumerate(plan.reference_ids)}
    scan = plan.references_scan[[index[i] for i in named]]
    points = result.points[ok]
    fit = fit_similarity(scan, points, source="scan", target="beam", ids=named)  # Eq. 8.1-8.2
    discrepancy = fit.discrepancies
    worst = int(np.argmax(discrepancy))
    if discrepancy[worst] > ctx.settings.transform_residual_mm:
        suspect = fit.suspects[0].id if fit.suspects else named[worst]
        raise DeterminationFailed(
            f"the scan → beam transform does not fit: reference target {named[worst]} is "
            f"{discrepancy[worst]:.1f} mm off (limit {ctx.settings.transform_residual_mm:g} mm, "
            f"σ̂0 {fit.sigma0:.2f} mm); prime suspect {suspect}: a misidentification? (§8.4.2)"
        )
    extra = [plan.tumour_scan, entry_scan]
    if plan.second_tumour_scan is not None:
        extra.append(plan.second_tumour_scan)
    moved = fit.apply(np.vstack(extra))
    tumour, entry = moved[0], moved[1]
    second = moved[2] if len(moved) > 2 else None
    tumour_error, axis_error = alignment_errors(tumour, entry)
    within = (
        tumour_error <= ctx.settings.positioning_mm and axis_error <= ctx.settings.positioning_deg
    )
    return PositioningIteration(
        number=number,
        ids=named,
        references_beam_mm=points,
        transform=fit,
        tumour_beam_mm=tumour,
        entry_beam_mm=entry,
        second_tumour_beam_mm=second,
        tumour_error_mm=tumour_error,
        entry_axis_error_deg=axis_error,
        within_tolerance=within,
        alignment=align(tumour, entry, second),  # Eq. 8.3-8.8
    )


def expected_after_move(
    last: PositioningIteration, move: ChairMoveResult, motion: PatientMotion
) -> FloatArray:
    """Where the move must have taken the reference targets (beam mm)."""
    moved = motion.apply(last.references_beam_mm)
    # A five-axis chair realises the pose up to a turn about the beam axis (room.chair).
    return moved @ rot_z(-math.radians(move.dropped_roll_deg)).T


def reobserve(
    ctx: WorkflowContext,
    cameras: dict[str, DLTCamera],
    ids: tuple[str, ...],
    expected_beam: FloatArray,
) -> tuple[FloatArray, FloatArray, dict[str, int]]:
    """Search the images again and name the targets near their expected positions (§8.4.5)."""
    frames = ctx.grab()
    obs = np.full((len(cameras), len(ids), 2), np.nan)
    px = np.full((len(cameras), len(ids), 2), np.nan)
    thresholds: dict[str, int] = {}
    for c, (name, camera) in enumerate(cameras.items()):
        slot = ctx.slot(name=name)
        found = capture(frames[name], slot.pixel, ctx.threshold(name), ctx.settings.target_size_px)
        thresholds[name] = found.threshold
        predicted = slot.pixel.to_pixel(camera.project(expected_beam))
        named = identify_by_prediction(
            found.pixel, predicted, ids, gate_px=ctx.settings.reference_gate_px
        )
        column = {i: k for k, i in enumerate(ids)}
        for a in named.assignments:
            obs[c, column[a.target_id]] = found.image_mm[a.detection]
            px[c, column[a.target_id]] = found.pixel[a.detection]
    return obs, px, thresholds
