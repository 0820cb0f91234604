"""What the record store takes in (plan points, frame figures) and hands back (records).

Everything here is a frozen dataclass of plain values and numpy arrays, so the workflow and the
reports read records without touching SQLAlchemy.  Units: millimetres and degrees; image
coordinates in image millimetres; times timezone-aware UTC.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Mapping
from typing import Any

import numpy as np

from spg.devices.protocols import PermitState
from spg.store.db import MonitoringEnd, PlanItemKind, PositioningOutcome

__all__ = [
    "CalibrationCheckRecord",
    "CalibrationRecord",
    "ChairExchangeRecord",
    "FrameFigures",
    "FrameTable",
    "MonitoringEventRecord",
    "MonitoringRecord",
    "MonitoringSummaryRecord",
    "OperatorActionRecord",
    "PermitChangeRecord",
    "PlanPoint",
    "PlanRecord",
    "PositioningIterationRecord",
    "PositioningRecord",
    "PositioningResultRecord",
    "SystemCheckRecord",
]


@dataclasses.dataclass(frozen=True)
class PlanPoint:
    """One point of a patient plan (§8.2.2).

    Attributes
    ----------
    name : str
        The point id used in the scan and by SPG (e.g. ``"1"`` for the bridge of the nose).
    kind : PlanItemKind
    scan_mm : tuple of 3 float
        Coordinates in the scan frame, mm.
    """

    name: str
    kind: PlanItemKind
    scan_mm: tuple[float, float, float]


@dataclasses.dataclass(frozen=True, slots=True)
class FrameFigures:
    """The figures of one monitored frame (§8.5), as handed to ``RecordStore.record_frames``.

    Attributes
    ----------
    frame : int
        Frame number (strictly increasing within a monitoring run).
    timestamp_s : float
        The frame's capture time, seconds (camera clock).
    processing_ms : float
        Time SPG took to process the frame, ms.
    permit : PermitState
        Beam permit after the frame.
    max_displacement_mm : float or None
        Largest displacement of a reference target from its expected position; ``None`` when
        the frame ended early (a window without its target).
    tumour_displacement_mm, entry_displacement_mm : float or None
        Displacement of the tumour and entry points from their goal positions.
    fault : str or None
        Fault code that dropped the permit in this frame, ``None`` for a good frame.
    """

    frame: int
    timestamp_s: float
    processing_ms: float
    permit: PermitState
    max_displacement_mm: float | None = None
    tumour_displacement_mm: float | None = None
    entry_displacement_mm: float | None = None
    fault: str | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class CalibrationRecord:
    """A stored camera calibration (§8.1.5).

    Attributes
    ----------
    point_ids : tuple of str
        Control targets observed, in order.
    image_mm : (N, 2) float64 ndarray
        Their observed image coordinates, mm.
    residuals_mm : (N, 2) float64 ndarray or None
        Image residuals, mm (``None`` when the adjustment did not get that far).
    parameters, std_devs : mapping of str to float
        DLT and distortion parameters (``b11`` … ``b33``, ``k1`` … ``p2``) and their standard
        deviations.
    sigma0_mm : float or None
        A-posteriori standard deviation of unit weight, mm.
    """

    id: int
    created_at: dt.datetime
    camera: str
    station: str
    channel: int | None
    threshold: int | None
    parameters: Mapping[str, float]
    std_devs: Mapping[str, float]
    point_ids: tuple[str, ...]
    image_mm: np.ndarray
    residuals_mm: np.ndarray | None
    sigma0_mm: float | None
    dof: int
    iterations: int
    accepted: bool
    reason: str | None
    details: Mapping[str, Any]


@dataclasses.dataclass(frozen=True, eq=False)
class CalibrationCheckRecord:
    """A stored calibration check: control targets re-intersected (§8.1.5, §9.1).

    ``discrepancies_mm`` is ``(N, 3)``: intersected minus surveyed, per target, mm.
    """

    id: int
    created_at: dt.datetime
    calibration_ids: tuple[int, ...]
    targets: tuple[str, ...]
    discrepancies_mm: np.ndarray
    rmse_mm: float
    max_mm: float
    limit_mm: float
    passed: bool


@dataclasses.dataclass(frozen=True, eq=False)
class SystemCheckRecord:
    """A stored system check: chair targets at chair zero against their survey (§8.3).

    ``discrepancies_mm`` is ``(N, 3)``: intersected minus surveyed, per target, mm.
    """

    id: int
    created_at: dt.datetime
    calibration_ids: tuple[int, ...]
    targets: tuple[str, ...]
    discrepancies_mm: np.ndarray
    max_mm: float
    limit_mm: float
    passed: bool
    reason: str | None


@dataclasses.dataclass(frozen=True)
class PlanRecord:
    """A stored patient plan with its points in file order."""

    id: int
    created_at: dt.datetime
    patient_id: str
    source: str | None
    points: tuple[PlanPoint, ...]
    #: DICOM provenance of an imported plan (UIDs, beam number); empty otherwise.
    dicom: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def point(self, name: str) -> PlanPoint:
        """The point called ``name``; :class:`KeyError` if the plan has none."""
        for point in self.points:
            if point.name == name:
                return point
        raise KeyError(name)


@dataclasses.dataclass(frozen=True, eq=False)
class PositioningIterationRecord:
    """One stored positioning iteration (§8.4.2-8.4.5).

    Attributes
    ----------
    reference_residuals_mm : mapping of str to (3,) ndarray
        Residuals of the similarity transform per reference target (Eq. 8.1), mm.
    tumour_beam_mm, entry_beam_mm : (3,) float64 ndarray
        Tumour and entry point in the beam frame, mm.
    move_translation_mm : (3,) float64 ndarray or None
        Translation commanded (Eq. 8.3-8.5), ``None`` if no move was commanded.
    move_alpha_deg, move_beta_deg : float or None
        Rotations commanded (Eq. 8.6-8.7), degrees.
    move_iec61217 : mapping of str to float or None
        The move in IEC 61217 table-top terms (lateral, longitudinal, vertical mm; pitch, roll,
        rotation deg; the beam line's gantry angle), when recorded.
    """

    id: int
    number: int
    created_at: dt.datetime
    transform_sigma0_mm: float
    scale: float
    reference_residuals_mm: Mapping[str, np.ndarray]
    tumour_beam_mm: np.ndarray
    entry_beam_mm: np.ndarray
    tumour_error_mm: float
    entry_axis_error_deg: float
    within_tolerance: bool
    move_translation_mm: np.ndarray | None
    move_alpha_deg: float | None
    move_beta_deg: float | None
    move_iec61217: Mapping[str, float] | None = None


@dataclasses.dataclass(frozen=True)
class PositioningResultRecord:
    """How a stored positioning run ended; ``collimator_deg`` is λ (§8.4.5)."""

    created_at: dt.datetime
    outcome: PositioningOutcome
    iterations: int
    tumour_error_mm: float | None
    entry_axis_error_deg: float | None
    collimator_deg: float | None
    reason: str | None


@dataclasses.dataclass(frozen=True, eq=False)
class PositioningRecord:
    """A stored positioning run with its iterations and, once finished, its result."""

    id: int
    created_at: dt.datetime
    plan_id: int
    system_check_id: int
    entry_point: str
    tolerance_mm: float
    tolerance_deg: float
    max_iterations: int
    iterations: tuple[PositioningIterationRecord, ...]
    result: PositioningResultRecord | None


@dataclasses.dataclass(frozen=True)
class ChairExchangeRecord:
    """One stored chair command line and reply, verbatim (``received`` ``None``: no reply)."""

    id: int
    positioning_run_id: int | None
    sequence: int
    sent_at: dt.datetime
    sent: str
    received_at: dt.datetime | None
    received: str | None
    status: str


@dataclasses.dataclass(frozen=True)
class MonitoringEventRecord:
    """A stored monitoring event (a fault, a hold, an operator stop …)."""

    id: int
    created_at: dt.datetime
    frame: int | None
    kind: str
    detail: Mapping[str, Any]


@dataclasses.dataclass(frozen=True)
class MonitoringSummaryRecord:
    """The stored end of a monitoring run; frame figures computed from the stored frames."""

    created_at: dt.datetime
    end: MonitoringEnd
    reason: str | None
    frames: int
    processing_ms_p50: float | None
    processing_ms_p99: float | None
    max_displacement_mm: float | None
    beam_off_frame: int | None
    details: Mapping[str, Any]


@dataclasses.dataclass(frozen=True)
class MonitoringRecord:
    """A stored monitoring run: settings, events and (once finished) summary."""

    id: int
    created_at: dt.datetime
    positioning_run_id: int | None
    calibration_ids: tuple[int, ...]
    targets: tuple[str, ...]
    tolerance_mm: float
    settings: Mapping[str, Any]
    events: tuple[MonitoringEventRecord, ...]
    summary: MonitoringSummaryRecord | None


@dataclasses.dataclass(frozen=True, eq=False)
class FrameTable:
    """The stored frames of a monitoring run as columns, for reports and plots.

    Attributes
    ----------
    frame : (N,) int64 ndarray
    timestamp_s, processing_ms : (N,) float64 ndarray
    max_displacement_mm, tumour_displacement_mm, entry_displacement_mm : (N,) float64 ndarray
        NaN where the figure was not computed.
    permit_on : (N,) bool ndarray
    fault : tuple of (str or None)
    """

    frame: np.ndarray
    timestamp_s: np.ndarray
    processing_ms: np.ndarray
    max_displacement_mm: np.ndarray
    tumour_displacement_mm: np.ndarray
    entry_displacement_mm: np.ndarray
    permit_on: np.ndarray
    fault: tuple[str | None, ...]

    def __len__(self) -> int:
        return len(self.frame)


@dataclasses.dataclass(frozen=True)
class PermitChangeRecord:
    """A stored change of the beam permit."""

    id: int
    created_at: dt.datetime
    monitoring_id: int | None
    frame: int | None
    state: PermitState
    reason: str


@dataclasses.dataclass(frozen=True)
class OperatorActionRecord:
    """A stored operator action."""

    id: int
    created_at: dt.datetime
    operator: str
    action: str
    detail: Mapping[str, Any]
