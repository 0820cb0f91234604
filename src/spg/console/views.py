"""What the console's stage screens show (calibration, system check, positioning), built from
:class:`~spg.console.service.ConsoleStages` and the records as JSON-ready dictionaries.

Nothing here computes a result: every figure is the workflow's (σ̂0, residuals, suspects, the
check tables, the iterations, the proposed move and its IEC 61217 terms as recorded).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from spg.workflow.determination import PositioningIteration

#: A :class:`spg.console.service.ConsoleStages` (which calls these functions: typed loosely here
#: so that the two modules do not import each other).
ConsoleStages = Any

__all__ = ["calibration_view", "positioning_view", "system_view"]


def _f(value: float | None, digits: int = 4) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


def _xy(p: np.ndarray) -> list[float | None]:
    return [_f(float(v), 2) for v in p]


def _iec(it: PositioningIteration) -> dict[str, float | None]:
    """The iteration's move in IEC 61217 table-top terms (the workflow's
    :attr:`~spg.workflow.determination.PositioningIteration.iec61217`): lateral, longitudinal,
    vertical (mm), pitch, roll, rotation (degrees).
    """
    return {k: _f(v, 3) for k, v in it.iec61217.degrees().items()}


def calibration_view(st: ConsoleStages) -> dict[str, Any]:
    """The calibration screen's data."""
    cams: list[dict[str, Any]] = []
    for name, cap in st.captures.items():
        ident = st.edited[name]
        names = ident.names()
        px = cap.capture.pixel
        cams.append(
            {
                "camera": name,
                "warning": cap.warning,
                "threshold": cap.capture.threshold,
                "detections": [
                    {
                        "index": k,
                        "xy": _xy(px[k]),
                        "name": names.get(k),
                        "eliminated": k in ident.eliminated,
                    }
                    for k in range(len(px))
                ],
                "expected": [
                    {"id": i, "xy": _xy(p)}
                    for i, p in zip(
                        cap.preview.prediction.ids, cap.preview.prediction.pixel, strict=True
                    )
                ],
                "missing": list(ident.missing),
            }
        )
    results = []
    for c in st.calibrations:
        r = c.result
        residuals: list[dict[str, Any]] = []
        if r is not None and c.accepted:
            slot = st.ctx.slot(name=c.camera)
            ids, px = c.identification.named_positions()
            where = dict(zip(ids, px, strict=True))
            scale = np.array([1.0 / slot.pixel.sh, -1.0 / slot.pixel.sv])  # mm → px (rows down)
            for i, v in zip(r.ids, r.residuals, strict=True):
                if i in where:
                    residuals.append(
                        {"id": i, "xy": _xy(where[i]), "v_px": _xy(np.asarray(v) * scale)}
                    )
        results.append(
            {
                "camera": c.camera,
                "calibration_id": c.calibration_id,
                "accepted": c.accepted,
                "reason": c.reason,
                "sigma0_mm": _f(c.sigma0_mm, 6),
                "points": c.points,
                "suspects": []
                if r is None
                else [{"id": s.id, "w": _f(s.w, 2), "axis": s.axis} for s in r.suspects],
                "residuals": residuals,
            }
        )
    check = st.check
    return {
        "captured": cams,
        "results": results,
        "check": None
        if check is None
        else {
            "check_id": check.check_id,
            "passed": check.passed,
            "rmse_mm": _f(check.rmse_mm),
            "max_mm": _f(check.max_mm),
            "limit_mm": check.limit_mm,
            "targets": [
                {"id": t, "d_mm": [_f(v) for v in d], "vector_mm": _f(float(np.linalg.norm(d)))}
                for t, d in zip(check.targets, check.discrepancies_mm, strict=True)
            ],
        },
        "accepted": st.accepted(),
    }


def system_view(st: ConsoleStages) -> dict[str, Any] | None:
    """The system check's result (None before one ran in this console)."""
    s = st.system
    if s is None:
        return None
    vectors = np.linalg.norm(s.discrepancies_mm, axis=1) if len(s.targets) else np.zeros(0)
    return {
        "check_id": s.check_id,
        "passed": s.passed,
        "reason": s.reason,
        "limit_mm": s.limit_mm,
        "max_mm": _f(s.max_discrepancy_mm),
        "targets": [
            {
                "id": t,
                "d_mm": [_f(v) for v in d],
                "vector_mm": _f(float(v)),
                "passed": bool(v <= s.limit_mm),
            }
            for t, d, v in zip(s.targets, s.discrepancies_mm, vectors, strict=True)
        ],
    }


def positioning_view(st: ConsoleStages) -> dict[str, Any]:
    """The positioning screen's data."""
    ident = st.identification
    cfg = st.ctx.settings
    out: dict[str, Any] = {
        "plans": [
            {"key": k, "patient": p.patient, "entries": list(p.entries_scan)}
            for k, p in st.plans.items()
        ],
        "plan": st.plan_key,
        "references": [] if st.plan_key is None else list(st.plan().reference_ids),
        "identification": None,
        "iterations": [],
        "pending_move": None,
        "running": st.positioning_running(),
        "error": st.positioning_error,
        "result": None,
        "tolerance_mm": cfg.positioning_mm,
        "tolerance_deg": cfg.positioning_deg,
    }
    if ident is not None:
        out["identification"] = {
            "mode": ident.mode.value,
            "reason": ident.reason,
            "edited": st.naming_edited,
            "cameras": [
                {
                    "camera": cam,
                    "detections": [
                        {"index": k, "xy": _xy(p), "name": st.naming.get(cam, {}).get(k)}
                        for k, p in enumerate(ident.captures[cam].pixel)
                    ],
                }
                for cam in ident.cameras
            ],
        }
    for it in st.iterations:
        out["iterations"].append(
            {
                "number": it.number,
                "sigma0_mm": _f(it.transform.sigma0),
                "tumour_error_mm": _f(it.tumour_error_mm),
                "entry_axis_error_deg": _f(it.entry_axis_error_deg),
                "within_tolerance": it.within_tolerance,
                "residuals": [
                    {"id": i, "v_mm": [_f(v) for v in r]}
                    for i, r in zip(it.ids, it.transform.residuals, strict=True)
                ],
                "suspects": [s.id for s in it.transform.suspects],
                "iec61217": _iec(it),
            }
        )
    pending = st.chair.pending
    if pending is not None:
        m = pending.motion
        latest = _latest_iteration(st)
        current_t = (
            [None, None, None] if latest is None else [_f(v) for v in latest["tumour_beam_mm"]]
        )
        out["pending_move"] = {
            "number": pending.number,
            "rows": [
                {
                    "what": f"tumour {axis} (mm)",
                    "target": 0.0,
                    "current": current_t[k],
                    "delta": _f(float(m.translation[k])),
                }
                for k, axis in enumerate("XYZ")
            ]
            + [
                {
                    "what": "rotation α (°)",
                    "target": None,
                    "current": None,
                    "delta": _f(math.degrees(m.alpha)),
                },
                {
                    "what": "rotation β (°)",
                    "target": None,
                    "current": None,
                    "delta": _f(math.degrees(m.beta)),
                },
            ],
            "entry_axis_error_deg": None if latest is None else _f(latest["entry_axis_error_deg"]),
            # The same move as an IEC 61217 table-top correction, as the workflow recorded it.
            "iec61217": None if latest is None else latest["iec61217"],
            "chair_axes": pending.current_axes,
        }
    r = st.positioned
    if r is not None:
        out["result"] = {
            "run_id": r.run_id,
            "outcome": r.outcome.value,
            "aligned": r.aligned,
            "reason": r.reason,
            "collimator_deg": _f(r.collimator_deg, 2),
        }
    return out


def _latest_iteration(st: ConsoleStages) -> dict[str, Any] | None:
    """The positioning run's last recorded determination (written before its move), with
    its move in IEC 61217 table-top terms as the workflow recorded it.
    """
    from sqlalchemy import select

    from spg.store import db

    t = db.TableTopCorrection
    with st.ctx.store.read_connection() as c:
        row = c.execute(
            select(
                db.PositioningIteration.tumour_beam_mm,
                db.PositioningIteration.entry_axis_error_deg,
                t.lateral_mm,
                t.longitudinal_mm,
                t.vertical_mm,
                t.pitch_deg,
                t.roll_deg,
                t.rotation_deg,
                t.beam_line_gantry_deg,
            )
            .outerjoin(t, t.iteration_id == db.PositioningIteration.id)
            .order_by(db.PositioningIteration.id.desc())
            .limit(1)
        ).first()
    if row is None:
        return None
    keys = ("lateral_mm", "longitudinal_mm", "vertical_mm", "pitch_deg", "roll_deg")
    iec = dict(zip((*keys, "rotation_deg", "beam_line_gantry_deg"), row[2:], strict=True))
    return {
        "tumour_beam_mm": list(row[0]),
        "entry_axis_error_deg": row[1],
        "iec61217": None if iec["lateral_mm"] is None else {k: _f(v, 3) for k, v in iec.items()},
    }
