"""Stage 1, steps 1-3 for one camera: the predictions, the capture, the search and the
identification of the control targets (thesis §8.1.2-8.1.4).

:func:`preview_calibration` predicts where the visible control targets must appear (from the
station's parameter file or its nominal geometry); :func:`capture_control` thresholds, captures,
searches and identifies them.  :mod:`spg.workflow.calibration` (step 4 and the whole room) is the
stage's entry point and holds the notes.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spg.errors import InputError
from spg.formats.stations import read_station_calibration, station_file
from spg.geometry.camera import Camera, ProjectiveCamera
from spg.geometry.dlt import DLTCamera
from spg.geometry.dlt_calibration import calibrate_dlt
from spg.geometry.validate import FloatArray
from spg.identify.predicted import PredictedIdentification, Prediction, identify_by_prediction
from spg.workflow._capture import Capture, capture, dominant_shift, predict_facing
from spg.workflow.context import CameraSlot, SceneKind, WorkflowContext
from spg.workflow.session import Stage

__all__ = [
    "CalibrationCapture",
    "CalibrationPreview",
    "PredictionSource",
    "Review",
    "capture_control",
    "preview_calibration",
]


Review = Callable[[PredictedIdentification], PredictedIdentification]


class PredictionSource(enum.Enum):
    """Where the predicted positions of a calibration come from."""

    PREVIOUS = "previous"  #: the station's parameter file (§8.1.2)
    NOMINAL = "nominal"  #: the station's design geometry (first use, §9.6 (i))


@dataclass(frozen=True)
class CalibrationPreview:
    """The camera data chosen and the control targets' predicted positions (§8.1.2).

    Attributes
    ----------
    camera : str
    channel, station : int
    source : PredictionSource
    source_file : Path or None
        The parameter file predicted from (``PREVIOUS``).
    initial : DLTCamera
        The camera predicted from; also the provisional values of the adjustment (§8.1.5).
    prediction : Prediction
        Ids and pixel positions of the control targets that should be visible.
    """

    camera: str
    channel: int
    station: int
    source: PredictionSource
    source_file: Path | None
    initial: DLTCamera
    prediction: Prediction


@dataclass(frozen=True)
class CalibrationCapture:
    """The searched image and the automatic identification, awaiting confirmation (§8.1.3-4).

    Attributes
    ----------
    preview : CalibrationPreview
    capture : Capture
        Threshold, detections (pixels and image mm).
    identification : PredictedIdentification
        The automatic naming (unconfirmed).
    shift_px : (2,) ndarray
        Shift applied to nominal predictions before naming (zero for ``PREVIOUS``).
    """

    preview: CalibrationPreview
    capture: Capture
    identification: PredictedIdentification
    shift_px: FloatArray

    @property
    def found_fraction(self) -> float:
        """Fraction of the predicted control targets that were named."""
        predicted = len(self.preview.prediction.ids)
        return len(self.identification.assignments) / predicted if predicted else 0.0

    @property
    def warning(self) -> str:
        """A hint for the operator when the predictions do not fit the image, else ``""``."""
        if self.found_fraction >= 0.75:
            return ""
        n = len(self.identification.assignments)
        return (
            f"only {n} of {len(self.preview.prediction.ids)} predicted control targets were "
            f"found at their predicted positions: wrong channel or station, or the camera has "
            f"moved (§8.1.2); correct the camera data or name the targets by hand"
        )


# ---------------------------------------------------------------------------------------------
# 1. camera data and predictions (§8.1.2)


def _as_dlt(camera: ProjectiveCamera, slot: CameraSlot) -> DLTCamera:
    if isinstance(camera, DLTCamera):
        return (
            camera
            if camera.pixel is not None
            else DLTCamera(camera.b, camera.distortion, slot.pixel)
        )
    if isinstance(camera, Camera):
        return DLTCamera(camera.dlt_parameters(), camera.interior.distortion, slot.pixel)
    return DLTCamera.from_projection_matrix(camera.projection_matrix, None, slot.pixel)


def preview_calibration(ctx: WorkflowContext, channel: int, station: int) -> CalibrationPreview:
    """Choose the camera data and predict the visible control targets (§8.1.2).

    Parameters
    ----------
    ctx : WorkflowContext
    channel : int
        The frame-grabber channel of the camera to calibrate.
    station : int
        The station the operator says it sits on.

    Raises
    ------
    InputError
        An unknown channel, or a station with neither a parameter file nor a nominal geometry.
    StageRefused
        Never: calibration is always allowed; the call checks it for uniformity.
    """
    ctx.session.require(Stage.CALIBRATION)
    slot = ctx.slot(channel=channel)
    previous = read_station_calibration(ctx.calibration_dir, station)
    source_file: Path | None
    if previous is not None:
        initial = _as_dlt(previous.camera, slot)
        source, source_file = PredictionSource.PREVIOUS, station_file(ctx.calibration_dir, station)
    else:
        if station not in ctx.nominal:
            known = ", ".join(str(s) for s in sorted(ctx.nominal))
            raise InputError(
                f"station {station} has no parameter file in {ctx.calibration_dir} and no lens "
                f"to predict from: give camera {slot.name} a lens in room.toml (cameras[].lens) "
                f"(stations with one: {known or 'none'})",
                field="station",
            )
        initial = _as_dlt(ctx.nominal[station], slot)
        source, source_file = PredictionSource.NOMINAL, None
    prediction = predict_facing(initial, slot.pixel, ctx.survey.control)
    return CalibrationPreview(slot.name, channel, station, source, source_file, initial, prediction)


# ---------------------------------------------------------------------------------------------
# 2-3. capture, search and identify (§8.1.3-8.1.4)


def _refined_prediction(
    ctx: WorkflowContext, preview: CalibrationPreview, detected_px: FloatArray
) -> tuple[Prediction, FloatArray]:
    """Nominal predictions shifted onto the image, then re-predicted from a provisional DLT."""
    cfg = ctx.settings
    pred = preview.prediction
    shift = dominant_shift(detected_px, pred.pixel, cfg.nominal_gate_px)
    first = identify_by_prediction(
        detected_px, pred.pixel + shift, pred.ids, gate_px=cfg.nominal_gate_px
    )
    if len(first.assignments) < 6:
        return Prediction(pred.ids, pred.pixel + shift, pred.hidden), shift
    slot = ctx.slot(channel=preview.channel)
    control = ctx.survey.control.as_dict()
    camera: DLTCamera = preview.initial
    named = first
    for _ in range(2):  # provisional DLT → re-predict → re-name: converges in one or two
        ids, px = named.named_positions()
        provisional = calibrate_dlt(
            np.array([control[i] for i in ids]),
            slot.pixel.to_image_mm(px),
            ids,
            initial=camera,
            pixel=slot.pixel,
            sigma0_limit=math.inf,
        )
        if provisional.camera is None:
            break
        camera = provisional.camera
        refined = predict_facing(camera, slot.pixel, ctx.survey.control)
        named = identify_by_prediction(
            detected_px, refined.pixel, refined.ids, gate_px=cfg.control_gate_px
        )
        if len(named.assignments) < 6:
            break
        pred = refined
    return pred, shift


def capture_control(
    ctx: WorkflowContext, preview: CalibrationPreview, *, threshold: int | None = None
) -> CalibrationCapture:
    """Capture and search the camera's image and name the control targets (§8.1.3-8.1.4).

    Parameters
    ----------
    ctx : WorkflowContext
    preview : CalibrationPreview
    threshold : int, optional
        The operator's threshold; default the one the camera kept, else its configured default,
        else one suggested from the image.

    Returns
    -------
    CalibrationCapture
        With the automatic, unconfirmed identification and a :attr:`~CalibrationCapture.warning`
        when the predictions do not fit.

    Raises
    ------
    DeviceFault
        When the camera rig fails.
    """
    ctx.setup.prepare(SceneKind.CALIBRATION)
    slot = ctx.slot(channel=preview.channel)
    if threshold is None:
        threshold = ctx.threshold(slot.name)
    frame = ctx.grab()[slot.name]
    found = capture(frame, slot.pixel, threshold, ctx.settings.target_size_px)
    detected = found.pixel
    if preview.source is PredictionSource.NOMINAL:
        prediction, shift = _refined_prediction(ctx, preview, detected)
    else:
        prediction, shift = preview.prediction, np.zeros(2)
    identification = identify_by_prediction(
        detected, prediction.pixel, prediction.ids, gate_px=ctx.settings.control_gate_px
    )
    return CalibrationCapture(preview, found, identification, shift)
