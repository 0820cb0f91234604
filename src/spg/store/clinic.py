"""The clinic in the records: patients → plans → fields → fractions (sessions), and who did it.

A **patient** is known by the identifier of their plan file.  A **plan** belongs to one patient;
the same plan read again (same points, same coordinates) is recognised by its fingerprint and
not recorded twice.  Each entry point of a plan is a **field** (one beam direction, §8.4.5).  A
**fraction** is one treatment session of a plan in a room, numbered 1, 2, … per plan.  Each
positioning run (§8.4) belongs to a field of a fraction and names its operator; monitoring
(§8.5) belongs to the positioning run it follows.

This module holds the frozen records handed back and the read queries; the writes are
:class:`~spg.store.write_clinic.ClinicWrites`.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from spg.store import db
from spg.store.audit import canonical_json
from spg.store.db import MonitoringEnd, PositioningOutcome

__all__ = [
    "DeliveryRecord",
    "FractionRecord",
    "MonitoringListing",
    "PatientRecord",
    "PlanListing",
    "Provenance",
    "fingerprint",
    "fraction",
    "fractions",
    "monitoring_listing",
    "patients",
    "plans",
    "provenance",
]


def fingerprint(points: Sequence[tuple[str, str, Sequence[float]]]) -> str:
    """SHA-256 (hex) of a plan's points ``(name, kind, scan_mm)`` in file order, canonical JSON."""
    plain = [[name, kind, [float(v) for v in xyz]] for name, kind, xyz in points]
    return hashlib.sha256(canonical_json(plain).encode("utf-8")).hexdigest()


@dataclasses.dataclass(frozen=True)
class PatientRecord:
    """A patient and the ids of their plans, oldest first."""

    identifier: str
    created_at: dt.datetime
    plan_ids: tuple[int, ...]


@dataclasses.dataclass(frozen=True)
class PlanListing:
    """A plan as listed: its patient, fields (entry points) and how many fractions it has had."""

    id: int
    created_at: dt.datetime
    patient: str
    source: str | None
    fields: tuple[str, ...]
    fractions: int


@dataclasses.dataclass(frozen=True)
class DeliveryRecord:
    """One field positioned in a fraction: the positioning run, its outcome and its monitoring."""

    field: str
    positioning_run_id: int
    operator: str
    created_at: dt.datetime
    outcome: PositioningOutcome | None
    monitoring_ids: tuple[int, ...]


@dataclasses.dataclass(frozen=True)
class FractionRecord:
    """A fraction (treatment session) of a plan in a room, with what was done in it."""

    id: int
    created_at: dt.datetime
    patient: str
    plan_id: int
    number: int
    room: str
    operator: str
    deliveries: tuple[DeliveryRecord, ...]


@dataclasses.dataclass(frozen=True)
class MonitoringListing:
    """A monitoring run as listed, with the patient, field and fraction it belongs to."""

    id: int
    created_at: dt.datetime
    positioning_run_id: int | None
    patient: str | None
    field: str | None
    fraction_id: int | None
    end: MonitoringEnd | None
    frames: int | None
    beam_off_frame: int | None


@dataclasses.dataclass(frozen=True)
class Provenance:
    """Who and what a positioning or monitoring record belongs to (for every report's header).

    Fields are ``None`` for records made before the clinic was recorded (revision
    ``0006_clinic``) or outside a fraction.
    """

    patient: str | None
    plan_id: int | None
    field: str | None
    fraction_id: int | None
    fraction_number: int | None
    room: str | None
    operator: str | None


def patients(session: Session) -> tuple[PatientRecord, ...]:
    """Every patient with a recorded plan (also plans older than the patients table), by name."""
    plans: dict[str, list[db.PlanRow]] = {}
    for row in session.scalars(select(db.PlanRow).order_by(db.PlanRow.id)):
        plans.setdefault(row.patient_id, []).append(row)
    return tuple(
        PatientRecord(name, rows[0].created_at, tuple(r.id for r in rows))
        for name, rows in sorted(plans.items())
    )


def plans(session: Session, patient: str | None) -> tuple[PlanListing, ...]:
    """Plans in recording order, optionally of one patient."""
    query = select(db.PlanRow).order_by(db.PlanRow.id)
    if patient is not None:
        query = query.where(db.PlanRow.patient_id == patient)
    out = []
    for row in session.scalars(query):
        fields = tuple(
            session.scalars(
                select(db.PlanItem.name)
                .where(db.PlanItem.plan_id == row.id, db.PlanItem.kind == db.PlanItemKind.ENTRY)
                .order_by(db.PlanItem.id)
            )
        )
        count = session.scalar(
            select(func.count()).select_from(db.Fraction).where(db.Fraction.plan_id == row.id)
        )
        out.append(
            PlanListing(row.id, row.created_at, row.patient_id, row.source, fields, int(count or 0))
        )
    return tuple(out)


def _deliveries(session: Session, fraction_id: int) -> tuple[DeliveryRecord, ...]:
    out = []
    rows = session.execute(
        select(db.FieldPositioning, db.TreatmentField.entry_point)
        .join(db.TreatmentField, db.TreatmentField.id == db.FieldPositioning.field_id)
        .where(db.FieldPositioning.fraction_id == fraction_id)
        .order_by(db.FieldPositioning.id)
    )
    for link, entry in rows:
        outcome = session.scalar(
            select(db.PositioningResult.outcome).where(
                db.PositioningResult.run_id == link.positioning_run_id
            )
        )
        monitoring_ids = tuple(
            session.scalars(
                select(db.MonitoringRun.id)
                .where(db.MonitoringRun.positioning_run_id == link.positioning_run_id)
                .order_by(db.MonitoringRun.id)
            )
        )
        out.append(
            DeliveryRecord(
                entry,
                link.positioning_run_id,
                link.operator,
                link.created_at,
                outcome,
                monitoring_ids,
            )
        )
    return tuple(out)


def _fraction(session: Session, row: db.Fraction) -> FractionRecord:
    plan = session.get(db.PlanRow, row.plan_id)
    assert plan is not None  # a foreign key
    return FractionRecord(
        id=row.id,
        created_at=row.created_at,
        patient=plan.patient_id,
        plan_id=row.plan_id,
        number=row.number,
        room=row.room,
        operator=row.operator,
        deliveries=_deliveries(session, row.id),
    )


def fraction(session: Session, fraction_id: int) -> FractionRecord:
    """The fraction ``fraction_id`` with its deliveries (InputError if unknown)."""
    from spg.store.queries import require

    return _fraction(session, require(session, db.Fraction, fraction_id, "fraction_id"))


def fractions(session: Session, patient: str | None) -> tuple[FractionRecord, ...]:
    """Fractions in recording order, optionally of one patient."""
    query = select(db.Fraction).order_by(db.Fraction.id)
    if patient is not None:
        query = query.join(db.PlanRow, db.PlanRow.id == db.Fraction.plan_id).where(
            db.PlanRow.patient_id == patient
        )
    return tuple(_fraction(session, row) for row in session.scalars(query))


def provenance(session: Session, positioning_run_id: int | None) -> Provenance:
    """Patient, plan, field, fraction and operator of a positioning run (or of its monitoring)."""
    if positioning_run_id is None:
        return Provenance(None, None, None, None, None, None, None)
    run = session.get(db.PositioningRun, positioning_run_id)
    if run is None:
        return Provenance(None, None, None, None, None, None, None)
    plan = session.get(db.PlanRow, run.plan_id)
    patient = None if plan is None else plan.patient_id
    found = session.execute(
        select(db.FieldPositioning, db.Fraction)
        .join(db.Fraction, db.Fraction.id == db.FieldPositioning.fraction_id)
        .where(db.FieldPositioning.positioning_run_id == run.id)
    ).first()
    if found is None:
        return Provenance(patient, run.plan_id, run.entry_point, None, None, None, None)
    link, frac = found
    return Provenance(
        patient, run.plan_id, run.entry_point, frac.id, frac.number, frac.room, link.operator
    )


def monitoring_listing(session: Session, patient: str | None) -> tuple[MonitoringListing, ...]:
    """Monitoring runs in recording order, optionally of one patient's positionings."""
    out = []
    for run in session.scalars(select(db.MonitoringRun).order_by(db.MonitoringRun.id)):
        where = provenance(session, run.positioning_run_id)
        if patient is not None and where.patient != patient:
            continue
        done = session.scalars(
            select(db.MonitoringSummary).where(db.MonitoringSummary.monitoring_id == run.id)
        ).first()
        out.append(
            MonitoringListing(
                id=run.id,
                created_at=run.created_at,
                positioning_run_id=run.positioning_run_id,
                patient=where.patient,
                field=where.field,
                fraction_id=where.fraction_id,
                end=None if done is None else done.end,
                frames=None if done is None else done.frames,
                beam_off_frame=None if done is None else done.beam_off_frame,
            )
        )
    return tuple(out)
