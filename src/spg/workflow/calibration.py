"""Stage 1: calibrating the cameras and checking the calibrations (thesis §8.1, §9.1).

Per camera, in the thesis' order:

1. **Choosing the camera data** (§8.1.2) — :func:`preview_calibration`: the operator gives the
   channel and the station; SPG predicts where the visible control targets must appear, from the
   station's parameter file (its previous calibration) or, on first use, from the station's
   nominal geometry.  The predictions are returned (the circles on the live image) so that a
   wrong channel or station, or a camera that has moved, is obvious.
2. **Thresholding, capturing and searching** (§8.1.3) — :func:`capture_control`: the threshold is
   the one this camera kept from its last calibration, else its configured default, else one
   suggested from the image; it is kept with the new calibration.
3. **Identification** (§8.1.4): by an optimal assignment to the predicted positions
   (:func:`spg.identify.predicted.identify_by_prediction`).  From nominal geometry the pattern is
   first shifted onto the detections and re-predicted from a provisional DLT, so a first
   calibration is identified automatically too.  The operator confirms, renames or eliminates
   through the returned :class:`~spg.identify.predicted.PredictedIdentification`.
4. **Calibration** (§8.1.5) — :func:`calibrate_from_capture`: the DLT from the previous
   parameters, with the core's rejection rules (too few points, degenerate control, no
   convergence, σ̂0 above 0.010 mm).  Accepted or rejected, the full result is recorded; only an
   accepted one overwrites the station's parameter file and enters the session.

:func:`calibrate_camera` runs 1-4 in one call; :func:`calibrate_room` calibrates every camera and
then makes the calibration check (:mod:`spg.workflow.calibration_check`); steps 1-3 live in
:mod:`spg.workflow.calibration_capture`. Both are re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spg.errors import InputError, StageRefused
from spg.formats.stations import save_station_calibration
from spg.geometry.dlt_calibration import DLTCalibration, calibrate_dlt
from spg.identify.predicted import PredictedIdentification
from spg.workflow.calibration_capture import (
    CalibrationCapture,
    CalibrationPreview,
    PredictionSource,
    Review,
    capture_control,
    preview_calibration,
)
from spg.workflow.calibration_check import CalibrationCheck, check_calibrations
from spg.workflow.context import WorkflowContext
from spg.workflow.operator import Ask
from spg.workflow.session import Stage

__all__ = [
    "CalibrationCapture",
    "CalibrationCheck",
    "CalibrationPreview",
    "CameraCalibration",
    "PredictionSource",
    "RoomCalibration",
    "calibrate_camera",
    "calibrate_from_capture",
    "calibrate_room",
    "capture_control",
    "check_calibrations",
    "preview_calibration",
]


@dataclass(frozen=True)
class CameraCalibration:
    """The outcome of one camera's calibration (§8.1.5), as recorded.

    Attributes
    ----------
    camera : str
    channel, station : int
    calibration_id : int
        The record's id (accepted or rejected).
    accepted : bool
    reason : str
        Why it was rejected (empty when accepted).
    sigma0_mm : float
        σ̂0 of the adjustment, image mm (NaN when not adjusted).
    points : int
        Control targets used.
    threshold : int
    parameter_file : Path or None
        The station's parameter file, overwritten when accepted.
    result : DLTCalibration or None
        The adjustment (None when too few targets were identified to try).
    identification : PredictedIdentification
        The naming it used, with the operator's edits.
    """

    camera: str
    channel: int
    station: int
    calibration_id: int
    accepted: bool
    reason: str
    sigma0_mm: float
    points: int
    threshold: int
    parameter_file: Path | None
    result: DLTCalibration | None
    identification: PredictedIdentification


# ---------------------------------------------------------------------------------------------
# 4. the calibration (§8.1.5)


def _identification_detail(capture_: CalibrationCapture, ident: PredictedIdentification) -> dict:
    return {
        "prediction": capture_.preview.source.value,
        "prediction_file": None
        if capture_.preview.source_file is None
        else str(capture_.preview.source_file),
        "predicted": len(capture_.preview.prediction.ids),
        "detections": ident.n_detections,
        "shift_px": [float(v) for v in capture_.shift_px],
        "missing": list(ident.missing),
        "unassigned": list(ident.unassigned),
        "eliminated": list(ident.eliminated),
        "edits": [
            {
                "kind": e.kind.value,
                "detection": e.detection,
                "target": e.target_id,
                "previous": e.previous_id,
            }
            for e in ident.edits
        ],
        "threshold_source": capture_.capture.threshold_source,
    }


def calibrate_from_capture(
    ctx: WorkflowContext,
    capture_: CalibrationCapture,
    identification: PredictedIdentification | None = None,
) -> CameraCalibration:
    """Calibrate the camera by the DLT from a confirmed identification and record it (§8.1.5).

    Parameters
    ----------
    ctx : WorkflowContext
    capture_ : CalibrationCapture
    identification : PredictedIdentification, optional
        The operator's (edited and) confirmed naming; default the automatic one, which must then
        have been confirmed.

    Returns
    -------
    CameraCalibration
        Accepted or rejected (``reason``); both are recorded, only an accepted one replaces the
        station's parameter file and becomes the camera's current calibration.

    Raises
    ------
    StageRefused
        When the identification is not confirmed.
    """
    ctx.session.require(Stage.CALIBRATION)
    ident = identification if identification is not None else capture_.identification
    if not ident.confirmed:
        raise StageRefused(
            "calibration needs the operator to confirm the identification of the control targets"
        )
    preview = capture_.preview
    slot = ctx.slot(channel=preview.channel)
    control = ctx.survey.control.as_dict()
    unknown = [a.target_id for a in ident.assignments if a.target_id not in control]
    ids, px = ident.named_positions()
    keep = [k for k, i in enumerate(ids) if i in control]
    ids = tuple(ids[k] for k in keep)
    image_mm = slot.pixel.to_image_mm(px[keep]) if keep else np.zeros((0, 2))
    detail = _identification_detail(capture_, ident)
    detail["not_control_targets"] = unknown
    if ident.edits:
        ctx.record_action("calibration: identification edited", {"camera": slot.name, **detail})
    ctx.record_action("calibration: identification confirmed", {"camera": slot.name})

    result: DLTCalibration | None = None
    if len(ids) < ctx.settings.min_control_points:
        reason = (
            f"only {len(ids)} control targets identified; at least "
            f"{ctx.settings.min_control_points} are needed: repeat the capture and "
            "identification (§8.1.5)"
        )
        if unknown:
            reason += f" ({', '.join(unknown)} are not control targets)"
        accepted, sigma0 = False, math.nan
    else:
        result = calibrate_dlt(
            np.array([control[i] for i in ids]),
            image_mm,
            ids,
            initial=preview.initial,
            pixel=slot.pixel,
            sigma0_limit=ctx.settings.sigma0_limit_mm,
        )
        accepted, reason, sigma0 = result.accepted, result.reason, float(result.sigma0)
        if accepted:
            detail["removed"] = list(result.removed)
            detail["condition"] = float(result.condition)
        elif "repeat the image capture" not in reason:
            reason = f"{reason}: repeat the image capture and identification (§8.1.5)"
    if result is not None and accepted:
        used = set(result.ids)
        rows = [k for k, i in enumerate(ids) if i in used]
        record_ids = tuple(ids[k] for k in rows)
        record_xy = image_mm[rows]
        residuals = dict(zip(result.ids, result.residuals, strict=True))
        record_v = np.array([residuals[i] for i in record_ids])
    else:
        record_ids, record_xy, record_v = ids, image_mm, None
    calibration_id = ctx.store.record_calibration(
        camera=slot.name,
        station=str(preview.station),
        point_ids=record_ids,
        image_mm=record_xy.reshape(-1, 2),
        residuals_mm=record_v,
        parameters=dict(result.parameters) if result is not None and accepted else {},
        std_devs={k: v for k, v in result.std.items() if math.isfinite(v)}
        if result is not None and accepted
        else {},
        sigma0_mm=sigma0 if accepted else (sigma0 if math.isfinite(sigma0) else None),
        dof=result.dof if result is not None else 0,
        iterations=result.iterations if result is not None else 0,
        accepted=accepted,
        reason=None if accepted else reason,
        channel=preview.channel,
        threshold=capture_.capture.threshold,
        details=detail,
    )
    parameter_file: Path | None = None
    if accepted and result is not None:
        parameter_file = save_station_calibration(ctx.calibration_dir, preview.station, result)
        ctx.session = ctx.session.calibrated(slot.name, calibration_id)
    return CameraCalibration(
        camera=slot.name,
        channel=preview.channel,
        station=preview.station,
        calibration_id=calibration_id,
        accepted=accepted,
        reason="" if accepted else reason,
        sigma0_mm=sigma0,
        points=len(result.ids) if result is not None else len(ids),
        threshold=capture_.capture.threshold,
        parameter_file=parameter_file,
        result=result,
        identification=ident,
    )


def calibrate_camera(
    ctx: WorkflowContext,
    channel: int,
    station: int,
    *,
    threshold: int | None = None,
    review: Review | None = None,
) -> CameraCalibration:
    """Calibrate one camera: camera data, capture, identification, DLT and record (§8.1).

    Parameters
    ----------
    ctx : WorkflowContext
    channel, station : int
        The camera data (§8.1.2).
    threshold : int, optional
        See :func:`capture_control`.
    review : callable, optional
        The operator's review of the automatic identification: takes it and returns it edited
        and confirmed (``lambda i: i.eliminate(3).confirm()``).  Default: confirm as proposed.

    Returns
    -------
    CameraCalibration
    """
    preview = preview_calibration(ctx, channel, station)
    captured = capture_control(ctx, preview, threshold=threshold)
    ident = (review or (lambda i: i.confirm()))(captured.identification)
    return calibrate_from_capture(ctx, captured, ident)


# ---------------------------------------------------------------------------------------------
# the whole room


@dataclass(frozen=True)
class RoomCalibration:
    """Every camera calibrated, then the calibration check (§8.1.5: "all three cameras are
    calibrated in this way").

    Attributes
    ----------
    calibrations : tuple of CameraCalibration
    check : CalibrationCheck or None
        None when a calibration was rejected (the check needs them all).
    """

    calibrations: tuple[CameraCalibration, ...]
    check: CalibrationCheck | None

    @property
    def ok(self) -> bool:
        """Every calibration accepted and the check passed."""
        return self.check is not None and self.check.passed


def calibrate_room(
    ctx: WorkflowContext,
    *,
    stations: dict[str, int] | None = None,
    thresholds: dict[str, int] | None = None,
    review: Review | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> RoomCalibration:
    """Calibrate every camera at its station and check the calibrations (§8.1).

    Parameters
    ----------
    ctx : WorkflowContext
    stations : dict of str to int, optional
        A station other than the configured one, by camera name.
    thresholds : dict of str to int, optional
        The operator's thresholds by camera name (see :func:`capture_control`).
    review : callable, optional
        The operator's review of each identification (default: confirm as proposed).
    progress : callable, optional
        ``progress(step, done, total)`` after each camera and after the check: a long step
        (a few seconds a camera) shows that it moves.

    Returns
    -------
    RoomCalibration
    """
    report = progress or (lambda _step, _done, _total: None)
    stations = dict(stations or {})
    thresholds = dict(thresholds or {})
    unknown = sorted((set(stations) | set(thresholds)) - set(ctx.camera_names))
    if unknown:
        raise InputError(
            f"no camera {', '.join(unknown)}; cameras: {', '.join(ctx.camera_names)}",
            field="camera",
        )
    ctx.confirm(
        Ask.MOUNT_CONTROL_FRAME,
        f"calibrating {', '.join(ctx.camera_names)} on the control frame (§8.1)",
    )
    total = len(ctx.cameras) + 1
    calibrated = []
    for k, slot in enumerate(ctx.cameras, start=1):
        report(f"calibrating {slot.name}", k - 1, total)
        result = calibrate_camera(
            ctx,
            slot.channel,
            stations.get(slot.name, slot.station),
            threshold=thresholds.get(slot.name),
            review=review,
        )
        calibrated.append(result)
        verdict = "accepted" if result.accepted else "REJECTED"
        report(f"{slot.name} {verdict}", k, total)
    done = tuple(calibrated)
    if not all(c.accepted for c in done):
        report("calibration check skipped (a camera was rejected)", total, total)
        return RoomCalibration(done, None)
    report("checking the calibrations", total - 1, total)
    check = check_calibrations(ctx)
    if check.passed:
        ctx.confirm(Ask.REMOVE_CONTROL_FRAME, "the cameras are calibrated; the chair is next")
    report("calibration check " + ("passed" if check.passed else "FAILED"), total, total)
    return RoomCalibration(done, check)
