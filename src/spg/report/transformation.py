"""Thesis-style text report of a positioning run: the scan → beam transformation of every
determination, the tumour and entry points, the chair moves and the collimator angle (§8.4).

For each iteration (a determination of the patient's position, §8.4.2-8.4.5): σ̂0 and scale of
the similarity transform (Eq. 8.1), the residual vector of every reference target (a
misidentified target stands out here, §8.4.2), the tumour and entry points in the beam system,
their errors against the goal (the tumour at the isocentre, the entry point on the beam axis)
and the move sent to the chair (Eq. 8.3-8.8).  Then how the run ended and λ (§8.4.5).
"""

from __future__ import annotations

import numpy as np

from spg.report._text import Text, number, provenance_fields, when
from spg.report.audit import UNCHECKED, AuditStatus, add_audit_section
from spg.store.clinic import Provenance
from spg.store.records import PlanRecord, PositioningIterationRecord, PositioningRecord

__all__ = ["transformation_report"]


def _vector(v: np.ndarray | None, digits: int = 3) -> str:
    if v is None:
        return "-"
    return ", ".join(number(float(c), digits, signed=True) for c in v)


def _iteration(
    t: Text, it: PositioningIterationRecord, tolerance_mm: float, tolerance_deg: float
) -> None:
    t.section(f"Determination {it.number}")
    t.fields(
        [
            ("recorded", when(it.created_at)),
            ("transformation sigma0", f"{number(it.transform_sigma0_mm)} mm"),
            ("scale", f"{it.scale:.6f}"),
        ]
    )
    t.line()
    rows = []
    for pid, v in it.reference_residuals_mm.items():
        v = np.asarray(v, dtype=np.float64)
        rows.append(
            [
                pid,
                *(number(float(c), 3, signed=True) for c in v),
                number(float(np.linalg.norm(v)), 3),
            ]
        )
    if rows:
        t.table(["reference", "vX", "vY", "vZ", "|v|"], rows)
        lengths = [float(np.linalg.norm(np.asarray(v))) for v in it.reference_residuals_mm.values()]
        t.line()
        t.line(f"mean discrepancy vector {number(float(np.mean(lengths)))} mm (Fig. 9.5)")
    t.line()
    fields = [
        ("tumour (beam) X, Y, Z", f"{_vector(it.tumour_beam_mm, 2)} mm"),
        ("entry (beam) X, Y, Z", f"{_vector(it.entry_beam_mm, 2)} mm"),
        (
            "tumour from isocentre",
            f"{number(it.tumour_error_mm)} mm (tolerance {tolerance_mm:g} mm)",
        ),
        (
            "entry from beam axis",
            f"{number(it.entry_axis_error_deg)} deg (tolerance {tolerance_deg:g} deg)",
        ),
        ("within tolerance", "yes" if it.within_tolerance else "no"),
    ]
    if it.move_translation_mm is not None:
        fields.append(("chair move tX, tY, tZ", f"{_vector(it.move_translation_mm, 2)} mm"))
        fields.append(
            (
                "chair move alpha, beta",
                f"{number(it.move_alpha_deg, 3, signed=True)}, "
                f"{number(it.move_beta_deg, 3, signed=True)} deg",
            )
        )
    if it.move_iec61217 is not None:
        c = it.move_iec61217
        fields.append(
            (
                "IEC lat, lng, vrt",
                f"{number(c['lateral_mm'], 2, signed=True)}, "
                f"{number(c['longitudinal_mm'], 2, signed=True)}, "
                f"{number(c['vertical_mm'], 2, signed=True)} mm",
            )
        )
        fields.append(
            (
                "IEC pitch, roll, rot",
                f"{number(c['pitch_deg'], 3, signed=True)}, "
                f"{number(c['roll_deg'], 3, signed=True)}, "
                f"{number(c['rotation_deg'], 3, signed=True)} deg "
                f"(IEC 61217, beam line at gantry {c['beam_line_gantry_deg']:g})",
            )
        )
    t.fields(fields)


def transformation_report(
    run: PositioningRecord,
    plan: PlanRecord | None = None,
    where: Provenance | None = None,
    audit: AuditStatus | None = None,
) -> str:
    """The report of one stored positioning run (§8.4).

    Parameters
    ----------
    run : PositioningRecord
    plan : PlanRecord, optional
        The plan, to list the plan's points.
    where : Provenance, optional
        Patient, plan, field, fraction and operator (``RecordStore.provenance(run.id)``).
    audit : AuditStatus, optional
        The records' audit status (:func:`spg.report.audit.audit_status`), printed at the end;
        without it the report says its records were not verified.

    Returns
    -------
    str
        Plain text, one trailing newline.
    """
    t = Text(f"Positioning run {run.id}: scan → beam transformation (§8.4)")
    if where is None and plan is not None:
        where = Provenance(plan.patient_id, plan.id, run.entry_point, None, None, None, None)
    t.fields(provenance_fields(where))
    t.line()
    fields = [
        ("recorded", when(run.created_at)),
        ("system check", str(run.system_check_id)),
        ("entry point", run.entry_point),
        ("tolerances", f"{run.tolerance_mm:g} mm, {run.tolerance_deg:g} deg"),
        ("iterations allowed", str(run.max_iterations)),
    ]
    t.fields(fields)
    if plan is not None:
        t.section("Plan (scan frame, mm)")
        t.table(
            ["point", "kind", "X", "Y", "Z"],
            [[p.name, p.kind.value, *(f"{c:.2f}" for c in p.scan_mm)] for p in plan.points],
            left=2,
        )
    for it in run.iterations:
        _iteration(t, it, run.tolerance_mm, run.tolerance_deg)
    t.section("Result")
    r = run.result
    if r is None:
        t.line("the run has not finished (no result recorded)")
        add_audit_section(t, audit or UNCHECKED)
        return t.render()
    fields = [
        ("outcome", r.outcome.value),
        ("iterations", str(r.iterations)),
        ("tumour from isocentre", f"{number(r.tumour_error_mm)} mm"),
        ("entry from beam axis", f"{number(r.entry_axis_error_deg)} deg"),
        ("collimator angle lambda", f"{number(r.collimator_deg, 2, signed=True)} deg"),
    ]
    if r.reason:
        fields.append(("reason", r.reason))
    t.fields(fields)
    add_audit_section(t, audit or UNCHECKED)
    return t.render()
