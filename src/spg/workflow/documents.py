"""The JSON documents of the stages' results, as the ``--json`` commands print them.

Each function turns one workflow result into plain dictionaries and lists (numpy arrays, enums
and paths are left for the printer, :func:`spg.cli._render.to_jsonable`).  They live beside the
stages because the results are the workflow's own types (:mod:`spg.report` sits below the
workflow in the layers and may not import it).
"""

from __future__ import annotations

from typing import Any

from spg.workflow.calibration import CameraCalibration, RoomCalibration
from spg.workflow.monitoring.stage import MonitorStageResult
from spg.workflow.positioning import PositioningResult
from spg.workflow.references import ReferenceIdentification
from spg.workflow.system_check import SystemCheck

__all__ = [
    "calibrate_room_json",
    "calibration_json",
    "identification_json",
    "monitor_stage_json",
    "position_json",
    "positioning_json",
    "system_check_json",
]


def calibration_json(c: CameraCalibration) -> dict[str, Any]:
    """One camera's calibration, as ``spg calibrate-room --json`` prints it."""
    ident = c.identification
    return {
        "camera": c.camera,
        "channel": c.channel,
        "station": c.station,
        "calibration_id": c.calibration_id,
        "accepted": c.accepted,
        "reason": c.reason,
        "sigma0": c.sigma0_mm,
        "points": c.points,
        "threshold": c.threshold,
        "predicted": len(ident.target_ids),
        "missing": list(ident.missing),
        "unassigned": list(ident.unassigned),
        "parameter_file": None if c.parameter_file is None else str(c.parameter_file),
    }


def system_check_json(s: SystemCheck) -> dict[str, Any]:
    """The system check, as ``spg system-check --json`` prints it."""
    return {
        "check_id": s.check_id,
        "passed": s.passed,
        "reason": s.reason,
        "max_discrepancy_mm": s.max_discrepancy_mm,
        "limit_mm": s.limit_mm,
        "calibration_ids": list(s.calibration_ids),
        "targets": [
            {"id": t, "d_mm": d} for t, d in zip(s.targets, s.discrepancies_mm, strict=True)
        ],
        "chair_axes": s.chair_axes,
    }


def identification_json(ident: ReferenceIdentification) -> dict[str, Any]:
    """The reference-target identification, as ``spg position --json`` prints it."""
    return {
        "mode": ident.mode.value,
        "ok": ident.ok,
        "reason": ident.reason,
        "targets": [
            {
                "id": target,
                "beam_mm": ident.points_beam_mm[k],
                "detections": {cam: ident.detections[cam][k] for cam in ident.cameras},
            }
            for k, target in enumerate(ident.ids)
        ],
        "missing": list(ident.missing),
        "unnamed": {cam: list(v) for cam, v in ident.unnamed.items()},
        "detections": {cam: ident.captures[cam].pixel for cam in ident.cameras},
    }


def positioning_json(r: PositioningResult) -> dict[str, Any]:
    """A positioning run and its iterations, as ``spg position --json`` prints it."""
    return {
        "run_id": r.run_id,
        "plan_id": r.plan_id,
        "entry": r.entry_id,
        "outcome": r.outcome.value,
        "reason": r.reason,
        "collimator_deg": r.collimator_deg,
        "iterations": [
            {
                "number": it.number,
                "transform_sigma0": it.transform.sigma0,
                "scale": it.transform.scale,
                "tumour_beam_mm": it.tumour_beam_mm,
                "entry_beam_mm": it.entry_beam_mm,
                "tumour_error_mm": it.tumour_error_mm,
                "entry_axis_error_deg": it.entry_axis_error_deg,
                "within_tolerance": it.within_tolerance,
                "iec61217": it.iec61217.degrees(),
                "move": None
                if it.move is None
                else {
                    "translation_mm": it.alignment.translation,
                    "alpha_deg": it.alignment.alpha_deg,
                    "beta_deg": it.alignment.beta_deg,
                    "chair_axes": it.move.axes,
                },
            }
            for it in r.iterations
        ],
    }


def calibrate_room_json(result: RoomCalibration) -> dict[str, Any]:
    """``spg calibrate-room --json``: every camera's calibration and the calibration check."""
    check = result.check
    return {
        "ok": result.ok,
        "calibration": [calibration_json(c) for c in result.calibrations],
        "calibration_check": None
        if check is None
        else {
            "check_id": check.check_id,
            "passed": check.passed,
            "rmse_mm": check.rmse_mm,
            "rmse_xyz_mm": check.rmse_xyz_mm,
            "max_mm": check.max_mm,
            "limit_mm": check.limit_mm,
            "targets": list(check.targets),
        },
    }


def position_json(
    ident: ReferenceIdentification, result: PositioningResult | None
) -> dict[str, Any]:
    """``spg position --json``: the identification and, once confirmed, the positioning run."""
    return {
        "confirmed": result is not None,
        "identification": identification_json(ident),
        "positioning": None if result is None else positioning_json(result),
    }


def monitor_stage_json(r: MonitorStageResult) -> dict[str, Any]:
    """``spg monitor --json``: what was identified, the re-positioning and the monitoring."""
    p = r.positioning
    return {
        "identified": None if r.identification is None else list(r.identification.ids),
        "positioning": None
        if p is None
        else {
            "run_id": p.run_id,
            "outcome": p.outcome.value,
            "iterations": len(p.iterations),
            "reason": p.reason,
        },
        "monitoring": None if r.summary is None else r.summary.figures(),
    }
