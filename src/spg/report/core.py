"""The JSON documents of ``spg calibrate``, ``intersect``, ``transform`` and ``align`` (issue 2).

Lengths in mm, angles in degrees; a figure that could not be computed is ``null``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from spg.formats.points import point_json

if TYPE_CHECKING:  # names of the results only: ``spg align`` need not load the calibration's
    from spg.geometry.alignment import Alignment
    from spg.geometry.control_check import ControlCheck
    from spg.geometry.dlt_calibration import DLTCalibration
    from spg.geometry.intersection import Intersections
    from spg.geometry.motion import PatientMotion
    from spg.geometry.pixel import PixelGeometry
    from spg.geometry.similarity_fit import SimilarityFit, TransformedPoints

__all__ = ["align_json", "calibration_json", "intersect_json", "json_number", "transform_json"]


def json_number(value: float) -> float | None:
    """A JSON number, or null for NaN/inf."""
    return float(value) if math.isfinite(value) else None


_num = json_number


def intersect_json(
    ids: tuple[str, ...],
    result: Intersections,
    checked: list[str] | None = None,
    check: ControlCheck | None = None,
) -> dict[str, Any]:
    """The ``--json`` object of ``spg intersect`` (keys of issue 2).

    Parameters
    ----------
    ids : tuple of str
        The targets, in the order of ``result``.
    result : Intersections
    checked : list of str, optional
        The targets compared with surveyed control (the key ``check`` appears only with it).
    check : ControlCheck, optional
        That comparison (``None``: no target could be compared).
    """
    points = [
        {
            "id": pid,
            **point_json(result.points[k], result.std[k], _num),
            "rays": int(result.rays[k]),
            "sigma0": _num(result.sigma0[k]),
        }
        for k, pid in enumerate(ids)
    ]
    out: dict[str, Any] = {"points": points}
    if checked is not None:
        rows = []
        if check is not None:
            for pid, d, v in zip(checked, check.discrepancies, check.vector, strict=True):
                rows.append(
                    {
                        "id": pid,
                        "dX": float(d[0]),
                        "dY": float(d[1]),
                        "dZ": float(d[2]),
                        "vector": float(v),
                    }
                )
        out["check"] = rows
        out["rmse"] = (
            None
            if check is None
            else {
                "dX": float(check.rmse[0]),
                "dY": float(check.rmse[1]),
                "dZ": float(check.rmse[2]),
                "vector": check.rmse_vector,
            }
        )
    return out


def transform_json(
    fit: SimilarityFit, moved: TransformedPoints | None = None, moved_ids: tuple[str, ...] = ()
) -> dict[str, Any]:
    """The ``--json`` object of ``spg transform`` (keys of issue 2); ``moved`` are the further
    points carried into the new frame (ids ``moved_ids``).
    """
    transformed = []
    if moved is not None:
        transformed = [
            {"id": pid, **point_json(p, s)}
            for pid, p, s in zip(moved_ids, moved.points, moved.std, strict=True)
        ]
    return {
        "scale": fit.scale,
        "scale_std": fit.scale_std,
        "rotation": fit.rotation.tolist(),
        "rodrigues": [_num(v) for v in fit.rodrigues],
        "rodrigues_std": [_num(v) for v in fit.rodrigues_std],
        "translation": fit.translation.tolist(),
        "sigma0": _num(fit.sigma0),
        "dof": fit.dof,
        "iterations": fit.iterations,
        "residuals": [
            {"id": pid, "vx": float(v[0]), "vy": float(v[1]), "vz": float(v[2])}
            for pid, v in zip(fit.ids, fit.residuals, strict=True)
        ],
        "mean_discrepancy": fit.mean_discrepancy,
        "suspects": [{"id": s.id, "w": s.w, "axis": s.axis} for s in fit.suspects],
        "transformed": transformed,
    }


def _motion_json(motion: PatientMotion) -> dict[str, Any]:
    return {
        "translation": motion.translation.tolist(),
        "alpha_deg": math.degrees(motion.alpha),
        "beta_deg": math.degrees(motion.beta),
        "gamma_deg": math.degrees(motion.gamma),
    }


def align_json(result: Alignment) -> dict[str, Any]:
    """The ``--json`` object of ``spg align`` (keys of issue 2)."""
    return {
        "translation": result.translation.tolist(),
        "alpha_deg": result.alpha_deg,
        "beta_deg": result.beta_deg,
        "collimator_deg": result.collimator_deg,
        "six_dof": _motion_json(result.six_dof),
        "entry_after": result.entry_after.tolist(),
    }


def calibration_json(cal: DLTCalibration, pixel: PixelGeometry, out: Path | None) -> dict[str, Any]:
    """The ``--json`` object (keys of issue 2, plus ``condition``, ``distortion``, ``test``)."""
    return {
        "accepted": cal.accepted,
        "reason": cal.reason,
        "sigma0": cal.sigma0,
        "dof": cal.dof,
        "iterations": cal.iterations,
        "parameters": cal.parameters,
        "std": cal.std,
        "residuals": [
            {"id": i, "vx": float(v[0]), "vy": float(v[1])}
            for i, v in zip(cal.ids, cal.residuals, strict=True)
        ],
        "suspects": [{"id": s.id, "w": s.w, "axis": s.axis} for s in cal.suspects],
        "gross_errors": list(cal.gross_errors),
        "removed": list(cal.removed),
        "pixel": {"sh": pixel.sh, "sv": pixel.sv, "cx": pixel.cx, "cy": pixel.cy},
        "condition": cal.condition,
        "distortion": cal.distortion.value,
        "test": cal.test,
        "out": str(out) if out is not None and cal.accepted else None,
    }
