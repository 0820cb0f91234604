"""Reading records back: ORM rows → the frozen records of :mod:`spg.store.records`.

Each function takes a :class:`~sqlalchemy.orm.Session` (the record store opens a read-only one)
and returns plain records; an unknown id raises :class:`~spg.errors.InputError` naming it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from spg.errors import InputError
from spg.store import db
from spg.store.db import PermitState
from spg.store.records import (
    CalibrationCheckRecord,
    CalibrationRecord,
    ChairExchangeRecord,
    FrameTable,
    MonitoringEventRecord,
    MonitoringRecord,
    MonitoringSummaryRecord,
    OperatorActionRecord,
    PermitChangeRecord,
    PlanPoint,
    PlanRecord,
    PositioningIterationRecord,
    PositioningRecord,
    PositioningResultRecord,
    SystemCheckRecord,
)

__all__ = [
    "calibration",
    "calibration_check",
    "calibrations",
    "chair_exchanges",
    "frames",
    "latest_calibration",
    "latest_calibration_check",
    "latest_system_check",
    "monitoring",
    "operator_actions",
    "permit_changes",
    "plan",
    "positioning",
    "require",
    "system_check",
]

M = TypeVar("M", bound=db.Base)


def require(session: Session, model: type[M], row_id: Any, field: str) -> M:
    """The row of ``model`` with primary key ``row_id``, or an InputError naming ``field``."""
    if isinstance(row_id, bool) or not isinstance(row_id, int | np.integer):
        raise InputError(f"expected a record id, got {row_id!r}", field=field)
    row = session.get(model, int(row_id))
    if row is None:
        what = model.__tablename__.replace("_", " ")
        raise InputError(f"no record {int(row_id)} in {what}", field=field)
    return row


def _targets(items: Sequence[Any], key: str) -> tuple[tuple[str, ...], np.ndarray]:
    ids = tuple(str(item["id"]) for item in items)
    values = np.array([item[key] for item in items], dtype=np.float64).reshape(len(items), 3)
    return ids, values


def _calibration(session: Session, row: db.Calibration) -> CalibrationRecord:
    camera = session.get_one(db.Camera, row.camera_id)
    station = session.get_one(db.Station, row.station_id)
    points = row.points
    image = np.array([[p["x_mm"], p["y_mm"]] for p in points], dtype=np.float64).reshape(-1, 2)
    residuals: np.ndarray | None = None
    if points and all(p["vx_mm"] is not None for p in points):
        residuals = np.array([[p["vx_mm"], p["vy_mm"]] for p in points], dtype=np.float64)
    return CalibrationRecord(
        id=row.id,
        created_at=row.created_at,
        camera=camera.name,
        station=station.name,
        channel=row.channel,
        threshold=row.threshold,
        parameters=dict(row.parameters),
        std_devs=dict(row.std_devs),
        point_ids=tuple(str(p["id"]) for p in points),
        image_mm=image,
        residuals_mm=residuals,
        sigma0_mm=row.sigma0_mm,
        dof=row.dof,
        iterations=row.iterations,
        accepted=row.accepted,
        reason=row.reason,
        details=dict(row.details),
    )


def calibration(session: Session, calibration_id: int) -> CalibrationRecord:
    """The calibration with id ``calibration_id``."""
    return _calibration(session, require(session, db.Calibration, calibration_id, "calibration_id"))


def _calibration_query(station: str | None, camera: str | None, accepted_only: bool) -> Any:
    query = select(db.Calibration)
    if station is not None:
        query = query.join(db.Station, db.Station.id == db.Calibration.station_id).where(
            db.Station.name == station
        )
    if camera is not None:
        query = query.join(db.Camera, db.Camera.id == db.Calibration.camera_id).where(
            db.Camera.name == camera
        )
    if accepted_only:
        query = query.where(db.Calibration.accepted.is_(True))
    return query


def latest_calibration(
    session: Session, station: str, camera: str | None, accepted_only: bool
) -> CalibrationRecord | None:
    """The most recently recorded calibration at ``station`` (optionally of ``camera``)."""
    query = _calibration_query(station, camera, accepted_only)
    row = session.scalars(query.order_by(db.Calibration.id.desc()).limit(1)).first()
    return None if row is None else _calibration(session, row)


def calibrations(
    session: Session, station: str | None, camera: str | None, accepted_only: bool
) -> tuple[CalibrationRecord, ...]:
    """Every calibration matching the filters, in recording order."""
    query = _calibration_query(station, camera, accepted_only).order_by(db.Calibration.id)
    return tuple(_calibration(session, row) for row in session.scalars(query))


def _calibration_check(row: db.CalibrationCheck) -> CalibrationCheckRecord:
    targets, values = _targets(row.discrepancies_mm, "d_mm")
    return CalibrationCheckRecord(
        id=row.id,
        created_at=row.created_at,
        calibration_ids=tuple(int(i) for i in row.calibration_ids),
        targets=targets,
        discrepancies_mm=values,
        rmse_mm=row.rmse_mm,
        max_mm=row.max_mm,
        limit_mm=row.limit_mm,
        passed=row.passed,
    )


def calibration_check(session: Session, check_id: int) -> CalibrationCheckRecord:
    """The calibration check with id ``check_id``."""
    return _calibration_check(require(session, db.CalibrationCheck, check_id, "check_id"))


def latest_calibration_check(session: Session) -> CalibrationCheckRecord | None:
    """The most recently recorded calibration check."""
    query = select(db.CalibrationCheck).order_by(db.CalibrationCheck.id.desc()).limit(1)
    row = session.scalars(query).first()
    return None if row is None else _calibration_check(row)


def _system_check(row: db.SystemCheck) -> SystemCheckRecord:
    targets, values = _targets(row.discrepancies_mm, "d_mm")
    return SystemCheckRecord(
        id=row.id,
        created_at=row.created_at,
        calibration_ids=tuple(int(i) for i in row.calibration_ids),
        targets=targets,
        discrepancies_mm=values,
        max_mm=row.max_mm,
        limit_mm=row.limit_mm,
        passed=row.passed,
        reason=row.reason,
    )


def system_check(session: Session, check_id: int) -> SystemCheckRecord:
    """The system check with id ``check_id``."""
    return _system_check(require(session, db.SystemCheck, check_id, "check_id"))


def latest_system_check(
    session: Session, calibration_ids: Sequence[int] | None
) -> SystemCheckRecord | None:
    """The most recent system check (for exactly the set ``calibration_ids``, if given)."""
    query = select(db.SystemCheck).order_by(db.SystemCheck.id.desc())
    wanted = None if calibration_ids is None else sorted(int(i) for i in calibration_ids)
    for row in session.scalars(query):
        if wanted is None or sorted(int(i) for i in row.calibration_ids) == wanted:
            return _system_check(row)
    return None


def plan(session: Session, plan_id: int) -> PlanRecord:
    """The plan with id ``plan_id`` and its points in file order."""
    row = require(session, db.Plan, plan_id, "plan_id")
    items = session.scalars(
        select(db.PlanItem).where(db.PlanItem.plan_id == row.id).order_by(db.PlanItem.id)
    )
    points = tuple(PlanPoint(i.name, i.kind, (i.x_mm, i.y_mm, i.z_mm)) for i in items)
    dicom = {
        d.key: d.value
        for d in session.scalars(
            select(db.PlanDicom).where(db.PlanDicom.plan_id == row.id).order_by(db.PlanDicom.id)
        )
    }
    return PlanRecord(row.id, row.created_at, row.patient_id, row.source, points, dicom)


_IEC_KEYS = (
    "lateral_mm",
    "longitudinal_mm",
    "vertical_mm",
    "pitch_deg",
    "roll_deg",
    "rotation_deg",
    "beam_line_gantry_deg",
)


def _iteration(
    row: db.PositioningIteration, iec: db.TableTopCorrection | None = None
) -> PositioningIterationRecord:
    residuals = {
        str(r["id"]): np.asarray(r["v_mm"], dtype=np.float64) for r in row.reference_residuals_mm
    }
    move = row.move_translation_mm
    return PositioningIterationRecord(
        id=row.id,
        number=row.number,
        created_at=row.created_at,
        transform_sigma0_mm=row.transform_sigma0_mm,
        scale=row.scale,
        reference_residuals_mm=residuals,
        tumour_beam_mm=np.asarray(row.tumour_beam_mm, dtype=np.float64),
        entry_beam_mm=np.asarray(row.entry_beam_mm, dtype=np.float64),
        tumour_error_mm=row.tumour_error_mm,
        entry_axis_error_deg=row.entry_axis_error_deg,
        within_tolerance=row.within_tolerance,
        move_translation_mm=None if move is None else np.asarray(move, dtype=np.float64),
        move_alpha_deg=row.move_alpha_deg,
        move_beta_deg=row.move_beta_deg,
        move_iec61217=None if iec is None else {k: getattr(iec, k) for k in _IEC_KEYS},
    )


def positioning(session: Session, run_id: int) -> PositioningRecord:
    """The positioning run ``run_id`` with its iterations in order and its result, if any."""
    run = require(session, db.PositioningRun, run_id, "run_id")
    rows = list(
        session.scalars(
            select(db.PositioningIteration)
            .where(db.PositioningIteration.run_id == run.id)
            .order_by(db.PositioningIteration.number)
        )
    )
    corrections = {
        c.iteration_id: c
        for c in session.scalars(
            select(db.TableTopCorrection).where(
                db.TableTopCorrection.iteration_id.in_([r.id for r in rows])
            )
        )
    }
    done = session.scalars(
        select(db.PositioningResult).where(db.PositioningResult.run_id == run.id)
    ).first()
    result = None
    if done is not None:
        result = PositioningResultRecord(
            created_at=done.created_at,
            outcome=done.outcome,
            iterations=done.iterations,
            tumour_error_mm=done.tumour_error_mm,
            entry_axis_error_deg=done.entry_axis_error_deg,
            collimator_deg=done.collimator_deg,
            reason=done.reason,
        )
    return PositioningRecord(
        id=run.id,
        created_at=run.created_at,
        plan_id=run.plan_id,
        system_check_id=run.system_check_id,
        entry_point=run.entry_point,
        tolerance_mm=run.tolerance_mm,
        tolerance_deg=run.tolerance_deg,
        max_iterations=run.max_iterations,
        iterations=tuple(_iteration(r, corrections.get(r.id)) for r in rows),
        result=result,
    )


def chair_exchanges(
    session: Session, positioning_run_id: int | None
) -> tuple[ChairExchangeRecord, ...]:
    """Chair exchanges in recording order (of one positioning run, if given)."""
    query = select(db.ChairExchange).order_by(db.ChairExchange.id)
    if positioning_run_id is not None:
        query = query.where(db.ChairExchange.positioning_run_id == positioning_run_id)
    return tuple(
        ChairExchangeRecord(
            r.id,
            r.positioning_run_id,
            r.sequence,
            r.sent_at,
            r.sent,
            r.received_at,
            r.received,
            r.status,
        )
        for r in session.scalars(query)
    )


def monitoring(session: Session, monitoring_id: int) -> MonitoringRecord:
    """The monitoring run ``monitoring_id`` with its events and, once finished, its summary."""
    run = require(session, db.MonitoringRun, monitoring_id, "monitoring_id")
    events = tuple(
        MonitoringEventRecord(e.id, e.created_at, e.frame, e.kind, dict(e.detail))
        for e in session.scalars(
            select(db.MonitoringEvent)
            .where(db.MonitoringEvent.monitoring_id == run.id)
            .order_by(db.MonitoringEvent.id)
        )
    )
    done = session.scalars(
        select(db.MonitoringSummary).where(db.MonitoringSummary.monitoring_id == run.id)
    ).first()
    summary = None
    if done is not None:
        summary = MonitoringSummaryRecord(
            created_at=done.created_at,
            end=done.end,
            reason=done.reason,
            frames=done.frames,
            processing_ms_p50=done.processing_ms_p50,
            processing_ms_p99=done.processing_ms_p99,
            max_displacement_mm=done.max_displacement_mm,
            beam_off_frame=done.beam_off_frame,
            details=dict(done.details),
        )
    return MonitoringRecord(
        id=run.id,
        created_at=run.created_at,
        positioning_run_id=run.positioning_run_id,
        calibration_ids=tuple(int(i) for i in run.calibration_ids),
        targets=tuple(str(t) for t in run.targets),
        tolerance_mm=run.tolerance_mm,
        settings=dict(run.settings),
        events=events,
        summary=summary,
    )


def frames(session: Session, monitoring_id: int) -> FrameTable:
    """The frames of monitoring run ``monitoring_id`` as columns, in frame order."""
    run = require(session, db.MonitoringRun, monitoring_id, "monitoring_id")
    f = db.MonitoringFrame
    rows = session.execute(
        select(
            f.frame,
            f.timestamp_s,
            f.processing_ms,
            f.max_displacement_mm,
            f.tumour_displacement_mm,
            f.entry_displacement_mm,
            f.permit,
            f.fault,
        )
        .where(f.monitoring_id == run.id)
        .order_by(f.frame)
    ).all()

    def column(k: int, dtype: Any) -> np.ndarray:
        values = [np.nan if r[k] is None else r[k] for r in rows]
        return np.array(values, dtype=dtype).reshape(len(rows))

    return FrameTable(
        frame=column(0, np.int64),
        timestamp_s=column(1, np.float64),
        processing_ms=column(2, np.float64),
        max_displacement_mm=column(3, np.float64),
        tumour_displacement_mm=column(4, np.float64),
        entry_displacement_mm=column(5, np.float64),
        permit_on=np.array([r[6] is PermitState.ON for r in rows], dtype=bool).reshape(len(rows)),
        fault=tuple(r[7] for r in rows),
    )


def permit_changes(session: Session, monitoring_id: int | None) -> tuple[PermitChangeRecord, ...]:
    """Permit changes in recording order (of one monitoring run, if given)."""
    query = select(db.PermitChange).order_by(db.PermitChange.id)
    if monitoring_id is not None:
        query = query.where(db.PermitChange.monitoring_id == monitoring_id)
    return tuple(
        PermitChangeRecord(r.id, r.created_at, r.monitoring_id, r.frame, r.state, r.reason)
        for r in session.scalars(query)
    )


def operator_actions(session: Session) -> tuple[OperatorActionRecord, ...]:
    """Operator actions in recording order."""
    query = select(db.OperatorAction).order_by(db.OperatorAction.id)
    return tuple(
        OperatorActionRecord(r.id, r.created_at, r.operator, r.action, dict(r.detail))
        for r in session.scalars(query)
    )
