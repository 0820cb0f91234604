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

from spg.devices.protocols import PermitState
from spg.errors import InputError
from spg.store import db
from spg.store.mapping import from_row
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
C = TypeVar("C", CalibrationCheckRecord, SystemCheckRecord)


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
    camera = session.get_one(db.CameraRow, row.camera_id)
    station = session.get_one(db.StationRow, row.station_id)
    points = row.points
    image = np.array([[p["x_mm"], p["y_mm"]] for p in points], dtype=np.float64).reshape(-1, 2)
    residuals: np.ndarray | None = None
    if points and all(p["vx_mm"] is not None for p in points):
        residuals = np.array([[p["vx_mm"], p["vy_mm"]] for p in points], dtype=np.float64)
    return from_row(
        CalibrationRecord,
        row,
        camera=camera.name,
        station=station.name,
        point_ids=tuple(str(p["id"]) for p in points),
        image_mm=image,
        residuals_mm=residuals,
    )


def calibration(session: Session, calibration_id: int) -> CalibrationRecord:
    """The calibration with id ``calibration_id``."""
    return _calibration(session, require(session, db.Calibration, calibration_id, "calibration_id"))


def _calibration_query(station: str | None, camera: str | None, accepted_only: bool) -> Any:
    query = select(db.Calibration)
    if station is not None:
        query = query.join(db.StationRow, db.StationRow.id == db.Calibration.station_id).where(
            db.StationRow.name == station
        )
    if camera is not None:
        query = query.join(db.CameraRow, db.CameraRow.id == db.Calibration.camera_id).where(
            db.CameraRow.name == camera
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


def _check(record: type[C], row: db.CalibrationCheck | db.SystemCheck) -> C:
    targets, values = _targets(row.discrepancies_mm, "d_mm")
    return from_row(record, row, targets=targets, discrepancies_mm=values)


def _calibration_check(row: db.CalibrationCheck) -> CalibrationCheckRecord:
    return _check(CalibrationCheckRecord, row)


def calibration_check(session: Session, check_id: int) -> CalibrationCheckRecord:
    """The calibration check with id ``check_id``."""
    return _calibration_check(require(session, db.CalibrationCheck, check_id, "check_id"))


def latest_calibration_check(
    session: Session, calibration_ids: Sequence[int] | None = None
) -> CalibrationCheckRecord | None:
    """The most recent calibration check (for exactly the set ``calibration_ids``, if given)."""
    query = select(db.CalibrationCheck).order_by(db.CalibrationCheck.id.desc())
    wanted = None if calibration_ids is None else sorted(int(i) for i in calibration_ids)
    for row in session.scalars(query):
        if wanted is None or sorted(int(i) for i in row.calibration_ids) == wanted:
            return _calibration_check(row)
    return None


def _system_check(row: db.SystemCheck) -> SystemCheckRecord:
    return _check(SystemCheckRecord, row)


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
    row = require(session, db.PlanRow, plan_id, "plan_id")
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
    return from_row(PlanRecord, row, points=points, dicom=dicom)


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
    return from_row(
        PositioningIterationRecord,
        row,
        reference_residuals_mm=residuals,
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
    result = None if done is None else from_row(PositioningResultRecord, done)
    return from_row(
        PositioningRecord,
        run,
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
    return tuple(from_row(ChairExchangeRecord, r) for r in session.scalars(query))


def monitoring(session: Session, monitoring_id: int) -> MonitoringRecord:
    """The monitoring run ``monitoring_id`` with its events and, once finished, its summary."""
    run = require(session, db.MonitoringRun, monitoring_id, "monitoring_id")
    events = tuple(
        from_row(MonitoringEventRecord, e)
        for e in session.scalars(
            select(db.MonitoringEvent)
            .where(db.MonitoringEvent.monitoring_id == run.id)
            .order_by(db.MonitoringEvent.id)
        )
    )
    done = session.scalars(
        select(db.MonitoringSummary).where(db.MonitoringSummary.monitoring_id == run.id)
    ).first()
    summary = None if done is None else from_row(MonitoringSummaryRecord, done)
    return from_row(MonitoringRecord, run, events=events, summary=summary)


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
    return tuple(from_row(PermitChangeRecord, r) for r in session.scalars(query))


def operator_actions(session: Session) -> tuple[OperatorActionRecord, ...]:
    """Operator actions in recording order."""
    query = select(db.OperatorAction).order_by(db.OperatorAction.id)
    return tuple(from_row(OperatorActionRecord, r) for r in session.scalars(query))
