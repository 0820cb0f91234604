"""SQLAlchemy models of SPG's treatment records (thesis §8.1-8.5) and of the audit log.

Every table is written once and never changed: a correction is a new record.  The migrations in
:mod:`spg.store.migrations` add SQLite triggers that refuse ``UPDATE`` and ``DELETE`` on every
table listed in :data:`RECORD_TABLES` and on the audit log, and each write of the record store
appends a hash-chained audit entry naming the rows it wrote (see :mod:`spg.store.audit`).

Units: millimetres and degrees in every stored value; image coordinates in image millimetres,
points in the beam (or, for plans, scan) frame.  Arrays are stored as JSON lists.  Times are
timezone-aware UTC datetimes, stored as ISO-8601 text so the file reads well in ``sqlite3``.
"""

from __future__ import annotations

import datetime as dt
import enum
from typing import Any

from sqlalchemy import (
    JSON,
    Enum,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

from spg.devices.protocols import PermitState

__all__ = [
    "RECORD_TABLES",
    "AuditEntry",
    "Base",
    "Calibration",
    "CalibrationCheck",
    "CameraRow",
    "ChairExchange",
    "ConsoleSession",
    "ConsoleSessionEnd",
    "ConsoleUser",
    "FieldPositioning",
    "Fraction",
    "MonitoringEnd",
    "MonitoringEvent",
    "MonitoringFrame",
    "MonitoringRun",
    "MonitoringSummary",
    "OperatorAction",
    "Patient",
    "PatientPlan",
    "PermitChange",
    "PlanDicom",
    "PlanItem",
    "PlanItemKind",
    "PlanRow",
    "PositioningIteration",
    "PositioningOutcome",
    "PositioningResult",
    "PositioningRun",
    "StationRow",
    "StoredPermit",
    "SystemCheck",
    "TableTopCorrection",
    "TreatmentField",
    "UTCDateTime",
]

# Constraint names are fixed so that migrations and the metadata agree on every backend.
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class PlanItemKind(enum.Enum):
    """Role of a point in a patient plan (§8.2): reference target, tumour points, entry point."""

    REFERENCE = "reference"
    TUMOUR = "tumour"
    TUMOUR_AXIS = "tumour_axis"  # the second tumour point that defines the collimator axis, §8.4.5
    ENTRY = "entry"


class PositioningOutcome(enum.Enum):
    """How a positioning run (§8.4) ended."""

    ALIGNED = "aligned"
    MAX_ITERATIONS = "max_iterations"
    FAILED = "failed"
    ABORTED = "aborted"


class MonitoringEnd(enum.Enum):
    """Why monitoring (§8.5) ended: dose complete, operator stop, patient movement, a fault, or
    an abnormal end (the process was killed or lost power; closed on the next start).
    """

    DOSE_COMPLETE = "dose_complete"
    OPERATOR_STOP = "operator_stop"
    MOVEMENT = "movement"
    FAULT = "fault"
    ENDED_ABNORMALLY = "ended_abnormally"


class UTCDateTime(TypeDecorator[dt.datetime]):
    """A timezone-aware datetime stored as ISO-8601 UTC text with microseconds.

    Naive datetimes are refused: a record whose clock is ambiguous is not a record.
    """

    impl = String(32)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> str | None:
        """Aware datetime → ISO-8601 UTC text; refuse a naive one."""
        if value is None:
            return None
        if value.tzinfo is None or value.utcoffset() is None:
            raise ValueError("naive datetime: record times must be timezone-aware")
        return value.astimezone(dt.UTC).isoformat(timespec="microseconds")

    def process_result_value(self, value: str | None, dialect: Dialect) -> dt.datetime | None:
        """ISO-8601 text → aware datetime (UTC)."""
        if value is None:
            return None
        return dt.datetime.fromisoformat(value)


class StoredPermit(TypeDecorator[PermitState]):
    """The domain's :class:`~spg.devices.protocols.PermitState` stored as ``on`` or ``off``.

    The record keeps what the interlock was given; FAULT (no permit because something failed)
    is refused here: the writers store it as OFF with the fault beside it
    (:func:`spg.store.convert.stored_permit`), so the column keeps its two values of three
    characters.
    """

    impl = String(3)
    cache_ok = True

    def process_bind_param(self, value: PermitState | None, dialect: Dialect) -> str | None:
        """ON/OFF → ``"on"``/``"off"``; FAULT is not a stored state."""
        if value is None:
            return None
        if value not in (PermitState.ON, PermitState.OFF):
            raise ValueError(f"the record stores the permit on or off, not {value!r}")
        return value.value

    def process_result_value(self, value: str | None, dialect: Dialect) -> PermitState | None:
        """``"on"``/``"off"`` → the domain's PermitState."""
        return None if value is None else PermitState(value)


def _enum(kind: type[enum.Enum], length: int) -> Enum:
    """Store an enum by its value, as plain text (no native type, no CHECK constraint)."""
    return Enum(
        kind,
        native_enum=False,
        create_constraint=False,
        length=length,
        values_callable=lambda e: [m.value for m in e],
        validate_strings=True,
    )


class Base(DeclarativeBase):
    """Declarative base of every SPG record table."""

    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {  # noqa: RUF012  (SQLAlchemy reads this class attribute)
        dt.datetime: UTCDateTime(),
        dict[str, Any]: JSON(),
        list[Any]: JSON(),
    }


class AuditEntry(Base):
    """One entry of the append-only, hash-chained audit log.

    ``hash`` is the SHA-256 of the canonical JSON of ``(index, timestamp, kind, payload,
    previous)``; see :func:`spg.store.audit.entry_hash`.  ``mac`` is the HMAC-SHA256 of the same
    text under the records key (:func:`spg.store.audit.entry_mac`); it is ``NULL`` only in entries
    written before revision ``0002_reliability``.
    """

    __tablename__ = "audit_entries"

    index: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    timestamp: Mapped[str] = mapped_column(String(32))
    kind: Mapped[str] = mapped_column(String(64))
    payload: Mapped[dict[str, Any]]
    previous: Mapped[str] = mapped_column(String(64))
    hash: Mapped[str] = mapped_column(String(64), unique=True)
    mac: Mapped[str | None] = mapped_column(String(64))


class StationRow(Base):
    """A camera station (mount) in the room, §8.1.2; created on first use."""

    __tablename__ = "stations"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[dt.datetime]


class CameraRow(Base):
    """A camera, by name; created on first use."""

    __tablename__ = "cameras"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[dt.datetime]


class Calibration(Base):
    """One DLT calibration of a camera at a station, accepted or rejected (§8.1.5).

    ``parameters`` and ``std_devs`` map names (``b11`` … ``b33``, ``k1`` … ``p2``) to values;
    ``points`` is a list of ``{"id", "x_mm", "y_mm", "vx_mm", "vy_mm"}`` in image mm (residuals
    ``null`` when the adjustment did not get that far).
    """

    __tablename__ = "calibrations"
    __table_args__ = (Index("ix_calibrations_station", "station_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    camera_id: Mapped[int] = mapped_column(ForeignKey("cameras.id"))
    station_id: Mapped[int] = mapped_column(ForeignKey("stations.id"))
    channel: Mapped[int | None]
    threshold: Mapped[int | None]
    parameters: Mapped[dict[str, Any]]
    std_devs: Mapped[dict[str, Any]]
    points: Mapped[list[Any]]
    sigma0_mm: Mapped[float | None] = mapped_column(Float)
    dof: Mapped[int]
    iterations: Mapped[int]
    accepted: Mapped[bool]
    reason: Mapped[str | None] = mapped_column(Text)
    details: Mapped[dict[str, Any]]


class CalibrationCheck(Base):
    """Re-intersection of the control targets from all calibrated cameras (§8.1.5, §9.1).

    ``discrepancies_mm`` lists ``{"id", "d_mm": [dX, dY, dZ]}`` per target, intersected minus
    surveyed, in millimetres, in the order measured.
    """

    __tablename__ = "calibration_checks"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    calibration_ids: Mapped[list[Any]]
    discrepancies_mm: Mapped[list[Any]]
    rmse_mm: Mapped[float] = mapped_column(Float)
    max_mm: Mapped[float] = mapped_column(Float)
    limit_mm: Mapped[float] = mapped_column(Float)
    passed: Mapped[bool]


class SystemCheck(Base):
    """The chair targets at chair zero intersected and compared with their survey (§8.3)."""

    __tablename__ = "system_checks"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    calibration_ids: Mapped[list[Any]]
    discrepancies_mm: Mapped[list[Any]]
    max_mm: Mapped[float] = mapped_column(Float)
    limit_mm: Mapped[float] = mapped_column(Float)
    passed: Mapped[bool]
    reason: Mapped[str | None] = mapped_column(Text)


class PlanRow(Base):
    """A patient plan: scan coordinates of reference targets, tumour and entry points (§8.2.2)."""

    __tablename__ = "plans"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    patient_id: Mapped[str] = mapped_column(String(128))
    source: Mapped[str | None] = mapped_column(Text)


class PlanItem(Base):
    """One named point of a plan, in scan-frame millimetres."""

    __tablename__ = "plan_items"
    __table_args__ = (UniqueConstraint("plan_id", "name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id"))
    name: Mapped[str] = mapped_column(String(64))
    kind: Mapped[PlanItemKind] = mapped_column(_enum(PlanItemKind, 16))
    x_mm: Mapped[float] = mapped_column(Float)
    y_mm: Mapped[float] = mapped_column(Float)
    z_mm: Mapped[float] = mapped_column(Float)


class PositioningRun(Base):
    """The start of an initial patient positioning (§8.4) with its tolerances."""

    __tablename__ = "positioning_runs"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id"))
    system_check_id: Mapped[int] = mapped_column(ForeignKey("system_checks.id"))
    entry_point: Mapped[str] = mapped_column(String(64))
    tolerance_mm: Mapped[float] = mapped_column(Float)
    tolerance_deg: Mapped[float] = mapped_column(Float)
    max_iterations: Mapped[int]


class PositioningIteration(Base):
    """One re-determination of the patient's position and the move commanded (§8.4.2-8.4.5).

    ``reference_residuals_mm`` lists ``{"id", "v_mm": [vX, vY, vZ]}``, the similarity transform's
    residuals per reference target; ``tumour_beam_mm`` and ``entry_beam_mm`` are ``[X, Y, Z]`` in
    the beam frame (Eq. 8.1);
    ``move_translation_mm`` (Eq. 8.3-8.5) and the rotations α, β (Eq. 8.6-8.7) are ``null``
    when no move was commanded.
    """

    __tablename__ = "positioning_iterations"
    __table_args__ = (UniqueConstraint("run_id", "number"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("positioning_runs.id"))
    number: Mapped[int]
    created_at: Mapped[dt.datetime]
    transform_sigma0_mm: Mapped[float] = mapped_column(Float)
    scale: Mapped[float] = mapped_column(Float)
    reference_residuals_mm: Mapped[list[Any]]
    tumour_beam_mm: Mapped[list[Any]]
    entry_beam_mm: Mapped[list[Any]]
    tumour_error_mm: Mapped[float] = mapped_column(Float)
    entry_axis_error_deg: Mapped[float] = mapped_column(Float)
    within_tolerance: Mapped[bool]
    move_translation_mm: Mapped[list[Any] | None] = mapped_column(JSON(none_as_null=True))
    move_alpha_deg: Mapped[float | None] = mapped_column(Float)
    move_beta_deg: Mapped[float | None] = mapped_column(Float)


class TableTopCorrection(Base):
    """A commanded chair move in IEC 61217 table-top terms (:mod:`spg.geometry.iec61217`).

    Lateral, longitudinal and vertical along the table-top axes, mm; pitch, roll and the
    support rotation (yaw), degrees, right-handed as IEC 61217 defines them; the fixed beam line's
    gantry angle (90° or 270°) that relates SPG's beam frame to the IEC fixed system.
    """

    __tablename__ = "table_top_corrections"

    id: Mapped[int] = mapped_column(primary_key=True)
    iteration_id: Mapped[int] = mapped_column(ForeignKey("positioning_iterations.id"), unique=True)
    lateral_mm: Mapped[float] = mapped_column(Float)
    longitudinal_mm: Mapped[float] = mapped_column(Float)
    vertical_mm: Mapped[float] = mapped_column(Float)
    pitch_deg: Mapped[float] = mapped_column(Float)
    roll_deg: Mapped[float] = mapped_column(Float)
    rotation_deg: Mapped[float] = mapped_column(Float)
    beam_line_gantry_deg: Mapped[float] = mapped_column(Float)


class PlanDicom(Base):
    """Where an imported plan came from: its DICOM UIDs (``spg plan import``), one key a row."""

    __tablename__ = "plan_dicom"
    __table_args__ = (UniqueConstraint("plan_id", "key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id"))
    key: Mapped[str] = mapped_column(String(64))
    value: Mapped[str] = mapped_column(Text)


class PositioningResult(Base):
    """How a positioning run ended, with the collimator angle λ (§8.4.5)."""

    __tablename__ = "positioning_results"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("positioning_runs.id"), unique=True)
    created_at: Mapped[dt.datetime]
    outcome: Mapped[PositioningOutcome] = mapped_column(_enum(PositioningOutcome, 16))
    iterations: Mapped[int]
    tumour_error_mm: Mapped[float | None] = mapped_column(Float)
    entry_axis_error_deg: Mapped[float | None] = mapped_column(Float)
    collimator_deg: Mapped[float | None] = mapped_column(Float)
    reason: Mapped[str | None] = mapped_column(Text)


class ChairExchange(Base):
    """One command line sent to the chair computer and its reply, verbatim (§8.4.4)."""

    __tablename__ = "chair_exchanges"

    id: Mapped[int] = mapped_column(primary_key=True)
    positioning_run_id: Mapped[int | None] = mapped_column(ForeignKey("positioning_runs.id"))
    sequence: Mapped[int]
    sent_at: Mapped[dt.datetime]
    sent: Mapped[str] = mapped_column(Text)
    received_at: Mapped[dt.datetime | None]
    received: Mapped[str | None] = mapped_column(Text)
    status: Mapped[str] = mapped_column(String(64))


class MonitoringRun(Base):
    """The start of monitoring with the beam on (§8.5) and its settings."""

    __tablename__ = "monitoring_runs"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    positioning_run_id: Mapped[int | None] = mapped_column(ForeignKey("positioning_runs.id"))
    calibration_ids: Mapped[list[Any]]
    targets: Mapped[list[Any]]
    tolerance_mm: Mapped[float] = mapped_column(Float)
    settings: Mapped[dict[str, Any]]


class MonitoringFrame(Base):
    """Figures of one monitored frame (compact: one row per frame, 25-120 rows per second).

    Displacements are ``null`` when the frame ended before they were computed (early exit).
    ``fault`` is ``null`` for a good frame, else the fault code that dropped the permit.
    """

    __tablename__ = "monitoring_frames"
    __table_args__ = (Index("ix_monitoring_frames_run_frame", "monitoring_id", "frame"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    monitoring_id: Mapped[int] = mapped_column(ForeignKey("monitoring_runs.id"))
    frame: Mapped[int]
    timestamp_s: Mapped[float] = mapped_column(Float)
    processing_ms: Mapped[float] = mapped_column(Float)
    max_displacement_mm: Mapped[float | None] = mapped_column(Float)
    tumour_displacement_mm: Mapped[float | None] = mapped_column(Float)
    entry_displacement_mm: Mapped[float | None] = mapped_column(Float)
    # The stored permit is what the interlock was given: on or off (a fault is off, with its
    # code in ``fault``); see :func:`spg.store.convert.stored_permit`.
    permit: Mapped[PermitState] = mapped_column(StoredPermit())
    fault: Mapped[str | None] = mapped_column(String(64))


class MonitoringEvent(Base):
    """Something that happened during monitoring: a fault, a hold, an operator stop."""

    __tablename__ = "monitoring_events"

    id: Mapped[int] = mapped_column(primary_key=True)
    monitoring_id: Mapped[int] = mapped_column(ForeignKey("monitoring_runs.id"))
    created_at: Mapped[dt.datetime]
    frame: Mapped[int | None]
    kind: Mapped[str] = mapped_column(String(64))
    detail: Mapped[dict[str, Any]]


class MonitoringSummary(Base):
    """The end of monitoring; frame figures are computed by the store from the stored frames."""

    __tablename__ = "monitoring_summaries"

    id: Mapped[int] = mapped_column(primary_key=True)
    monitoring_id: Mapped[int] = mapped_column(ForeignKey("monitoring_runs.id"), unique=True)
    created_at: Mapped[dt.datetime]
    end: Mapped[MonitoringEnd] = mapped_column(_enum(MonitoringEnd, 16))
    reason: Mapped[str | None] = mapped_column(Text)
    frames: Mapped[int]
    processing_ms_p50: Mapped[float | None] = mapped_column(Float)
    processing_ms_p99: Mapped[float | None] = mapped_column(Float)
    max_displacement_mm: Mapped[float | None] = mapped_column(Float)
    beam_off_frame: Mapped[int | None]
    details: Mapped[dict[str, Any]]


class PermitChange(Base):
    """A change of the beam permit, with its reason (§8.5)."""

    __tablename__ = "permit_changes"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    monitoring_id: Mapped[int | None] = mapped_column(ForeignKey("monitoring_runs.id"))
    frame: Mapped[int | None]
    state: Mapped[PermitState] = mapped_column(StoredPermit())
    reason: Mapped[str] = mapped_column(Text)


class OperatorAction(Base):
    """Something an operator did: who, what, and the detail (e.g. a renamed target)."""

    __tablename__ = "operator_actions"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    operator: Mapped[str] = mapped_column(String(128))
    action: Mapped[str] = mapped_column(String(128))
    detail: Mapped[dict[str, Any]]


# ------------------------------------------------------------------------ the clinic (0006)
# Patients -> plans -> fields -> fractions.  New tables only: a column added to an existing table
# would change the stored rows' digests and break the audit of every older record.


class Patient(Base):
    """A patient, by the identifier the plan file gives (created with their first plan)."""

    __tablename__ = "patients"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    identifier: Mapped[str] = mapped_column(String(128), unique=True)


class PatientPlan(Base):
    """Which patient a plan belongs to, and the fingerprint of its points.

    ``fingerprint`` is the SHA-256 of the canonical JSON of the plan's points (name, kind,
    scan mm) in file order: the same plan read again is recognised and not recorded twice.
    """

    __tablename__ = "patient_plans"
    __table_args__ = (Index("ix_patient_plans_patient_fingerprint", "patient_id", "fingerprint"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id"))
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id"), unique=True)
    fingerprint: Mapped[str] = mapped_column(String(64))


class TreatmentField(Base):
    """A field of a plan: one entry point, i.e. one beam direction (§8.2.2, §8.4.5)."""

    __tablename__ = "fields"
    __table_args__ = (UniqueConstraint("plan_id", "entry_point"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id"))
    entry_point: Mapped[str] = mapped_column(String(64))


class Fraction(Base):
    """One treatment session of a plan in a room, numbered 1, 2, … per plan."""

    __tablename__ = "fractions"
    __table_args__ = (UniqueConstraint("plan_id", "number"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id"))
    number: Mapped[int]
    room: Mapped[str] = mapped_column(String(128))
    operator: Mapped[str] = mapped_column(String(128))


class FieldPositioning(Base):
    """A positioning run of a field in a fraction (its monitoring follows from the run), by whom."""

    __tablename__ = "field_positionings"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    fraction_id: Mapped[int] = mapped_column(ForeignKey("fractions.id"))
    field_id: Mapped[int] = mapped_column(ForeignKey("fields.id"))
    positioning_run_id: Mapped[int] = mapped_column(ForeignKey("positioning_runs.id"), unique=True)
    operator: Mapped[str] = mapped_column(String(128))


class ConsoleUser(Base):
    """A user of the operator console (``spg users add``; docs/CONSOLE.md).

    Append-only like every record: a new row for the same ``name`` replaces the previous one
    (a new password or role, or ``active`` False to disable the user).  ``password_hash`` is an
    argon2 hash (:mod:`spg.console.users`), never the password.
    """

    __tablename__ = "console_users"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    name: Mapped[str] = mapped_column(String(64), index=True)
    role: Mapped[str] = mapped_column(String(16))
    password_hash: Mapped[str] = mapped_column(Text)
    active: Mapped[bool]
    created_by: Mapped[str] = mapped_column(String(128))


class ConsoleSession(Base):
    """A console login: the SHA-256 of its cookie token (never the token), its CSRF token and
    its expiry.
    """

    __tablename__ = "console_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    user: Mapped[str] = mapped_column(String(64))
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    expires_at: Mapped[dt.datetime]


class ConsoleSessionEnd(Base):
    """The end of a console login (logout, expiry seen, user disabled)."""

    __tablename__ = "console_session_ends"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    session_id: Mapped[int] = mapped_column(ForeignKey("console_sessions.id"), unique=True)
    reason: Mapped[str] = mapped_column(Text)


#: The record tables (everything but the audit log), in the order their rows may reference each
#: other.  The audit verification walks these to find rows that no audit entry covers.
RECORD_TABLES: tuple[str, ...] = (
    "stations",
    "cameras",
    "calibrations",
    "calibration_checks",
    "system_checks",
    "plans",
    "plan_items",
    "positioning_runs",
    "positioning_iterations",
    "positioning_results",
    "chair_exchanges",
    "monitoring_runs",
    "monitoring_frames",
    "monitoring_events",
    "monitoring_summaries",
    "permit_changes",
    "operator_actions",
    "table_top_corrections",
    "plan_dicom",
    # The QA programme (spg.store.db_qa, migration 0004_qa).
    "qa_runs",
    "qa_results",
    "qa_acknowledgements",
    "patients",
    "patient_plans",
    "fields",
    "fractions",
    "field_positionings",
    # The operator console (spg.console, migration 0005_console).
    "console_users",
    "console_sessions",
    "console_session_ends",
)
