"""Thesis-style text reports of a camera calibration and of the checks that follow it.

* :func:`calibration_report` — one DLT calibration (§8.1.5, Appendix B): camera, station,
  channel and threshold; the eleven DLT parameters and the lens-distortion parameters with their
  standard deviations; the interior and exterior orientation implied by the DLT; every control
  target's image coordinates and residuals; σ̂0, degrees of freedom, iterations; accepted or
  rejected and why.
* :func:`calibration_check_report` — the control targets re-intersected from every calibrated
  camera (§8.1.5, Fig. 9.4): each discrepancy vector, RMSE, largest, limit, passed.
* :func:`system_check_report` — the chair targets at chair zero against their survey (§8.3).

All take the stored records (:mod:`spg.store.records`), so a report can be made at any time
after the event, from the records database alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from spg.errors import SPGError
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import B_NAMES, DLTCamera
from spg.report._text import Text, number, when
from spg.report.audit import UNCHECKED, AuditStatus, add_audit_section
from spg.store.records import CalibrationCheckRecord, CalibrationRecord, SystemCheckRecord

__all__ = ["calibration_check_report", "calibration_report", "system_check_report"]


def _orientation(record: CalibrationRecord) -> list[tuple[str, str]]:
    """Interior and exterior orientation implied by the DLT (empty when it cannot be had)."""
    if not all(n in record.parameters for n in B_NAMES):
        return []
    coefficients = {
        n: record.parameters[n] for n in BrownDistortion.NAMES if n in record.parameters
    }
    try:
        camera = DLTCamera(
            np.array([record.parameters[n] for n in B_NAMES]),
            BrownDistortion(**coefficients) if coefficients else None,
        )
        dec = camera.decompose()
    except SPGError:
        return []
    i, e = dec.camera.interior, dec.camera.exterior
    return [
        ("principal distance c", f"{i.c:.4f} mm"),
        ("principal point xp, yp", f"{i.xp:.4f}, {i.yp:.4f} mm"),
        ("aspect, skew", f"{dec.aspect:.5f}, {dec.skew:.2e}"),
        ("perspective centre X, Y, Z", f"{e.Xc:.2f}, {e.Yc:.2f}, {e.Zc:.2f} mm"),
        (
            "omega, kappa, phi",
            f"{math.degrees(e.omega):.4f}, {math.degrees(e.kappa):.4f}, "
            f"{math.degrees(e.phi):.4f} deg",
        ),
    ]


def calibration_report(record: CalibrationRecord, audit: AuditStatus | None = None) -> str:
    """The report of one stored DLT calibration (§8.1.5, in the manner of Appendix B).

    Parameters
    ----------
    record : CalibrationRecord
    audit : AuditStatus, optional
        The records' audit status (:func:`spg.report.audit.audit_status`), printed at the end;
        without it the report says its records were not verified.

    Returns
    -------
    str
        Plain text, one trailing newline.
    """
    t = Text(f"DLT calibration {record.id}: camera {record.camera}, station {record.station}")
    t.fields(
        [
            ("recorded", when(record.created_at)),
            ("channel", "-" if record.channel is None else str(record.channel)),
            ("threshold", "-" if record.threshold is None else str(record.threshold)),
            ("control targets", str(len(record.point_ids))),
            ("result", "ACCEPTED" if record.accepted else f"REJECTED: {record.reason or ''}"),
        ]
    )
    if record.parameters:
        t.section("Transformation parameters")
        rows = []
        for name, value in record.parameters.items():
            std = record.std_devs.get(name)
            rows.append([name, f"{value + 0.0: .9e}", "-" if std is None else f"{std:.3e}"])
        t.table(["parameter", "value", "std. dev."], rows)
    orientation = _orientation(record)
    if orientation:
        t.section("Orientation implied by the DLT")
        t.fields(orientation)
    t.section("Image coordinates and residuals (mm)")
    res = record.residuals_mm
    rows = []
    for k, pid in enumerate(record.point_ids):
        x, y = record.image_mm[k]
        vx, vy = (math.nan, math.nan) if res is None else res[k]
        rows.append(
            [
                pid,
                number(x, 4),
                number(y, 4),
                number(vx, 4, signed=True),
                number(vy, 4, signed=True),
            ]
        )
    t.table(["target", "x", "y", "vx", "vy"], rows)
    if res is not None and len(res):
        t.line()
        t.line(
            f"largest residual {number(float(np.abs(res).max()), 4)} mm, "
            f"RMS {number(float(np.sqrt(np.mean(res**2))), 4)} mm"
        )
    t.section("Adjustment")
    t.fields(
        [
            ("sigma0 (a posteriori)", f"{number(record.sigma0_mm, 5)} mm"),
            ("degrees of freedom", str(record.dof)),
            ("iterations", str(record.iterations)),
        ]
    )
    add_audit_section(t, audit or UNCHECKED)
    return t.render()


def _discrepancies(t: Text, title: str, record: CalibrationCheckRecord | SystemCheckRecord) -> None:
    """The table of a check's discrepancies per target, under ``title``."""
    rows = [
        [pid, *(number(c, 3, signed=True) for c in v), number(float(np.linalg.norm(v)), 3)]
        for pid, v in zip(record.targets, record.discrepancies_mm, strict=True)
    ]
    t.section(title)
    t.table(["target", "dX", "dY", "dZ", "|d|"], rows)


def calibration_check_report(
    record: CalibrationCheckRecord,
    calibrations: Mapping[int, CalibrationRecord] | None = None,
    audit: AuditStatus | None = None,
) -> str:
    """The report of a calibration check: control targets re-intersected (§8.1.5, Fig. 9.4).

    Parameters
    ----------
    record : CalibrationCheckRecord
    calibrations : mapping of int to CalibrationRecord, optional
        The calibrations checked, to name their cameras.
    audit : AuditStatus, optional
        The records' audit status (:func:`spg.report.audit.audit_status`), printed at the end;
        without it the report says its records were not verified.
    """
    t = Text(f"Calibration check {record.id}")
    cams = ", ".join(
        f"{i} ({calibrations[i].camera})" if calibrations and i in calibrations else str(i)
        for i in record.calibration_ids
    )
    t.fields(
        [
            ("recorded", when(record.created_at)),
            ("calibrations", cams),
            ("control targets", str(len(record.targets))),
            ("result", "PASSED" if record.passed else "FAILED"),
        ]
    )
    _discrepancies(t, "Discrepancies, intersected − surveyed (mm)", record)
    t.line()
    t.fields(
        [
            ("RMSE", f"{number(record.rmse_mm)} mm"),
            ("largest", f"{number(record.max_mm)} mm"),
            ("limit", f"{number(record.limit_mm)} mm"),
        ]
    )
    add_audit_section(t, audit or UNCHECKED)
    return t.render()


def system_check_report(record: SystemCheckRecord, audit: AuditStatus | None = None) -> str:
    """The report of a system check: chair targets at zero against their survey (§8.3), ending
    with the records' audit status (``audit``: see :func:`calibration_report`).
    """
    t = Text(f"System check {record.id}")
    fields = [
        ("recorded", when(record.created_at)),
        ("calibrations", ", ".join(str(i) for i in record.calibration_ids)),
        ("chair targets", str(len(record.targets))),
        ("result", "PASSED" if record.passed else "FAILED"),
    ]
    if record.reason:
        fields.append(("reason", record.reason))
    t.fields(fields)
    if len(record.targets):
        _discrepancies(t, "Discrepancies at chair zero, intersected − surveyed (mm)", record)
    t.line()
    t.fields(
        [("largest", f"{number(record.max_mm)} mm"), ("limit", f"{number(record.limit_mm)} mm")]
    )
    if not record.passed:
        t.line()
        t.line("Recalibrate the cameras or re-initialise the chair before positioning (§8.3).")
    add_audit_section(t, audit or UNCHECKED)
    return t.render()
