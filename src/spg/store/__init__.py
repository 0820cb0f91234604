"""SPG's record store: SQLite through SQLAlchemy, Alembic migrations, a hash-chained audit log.

The workflow writes every result through :class:`RecordStore` (thesis §8.1.5, §8.3, §8.4, §8.5:
"the full results … are stored for possible later reference"); :func:`verify` checks the audit
chain and the records it covers.  See ``docs/RECORDS.md``.
"""

from spg.devices.protocols import PermitState
from spg.store.audit import AuditReport, verify
from spg.store.clinic import (
    DeliveryRecord,
    FractionRecord,
    MonitoringListing,
    PatientRecord,
    PlanListing,
    Provenance,
)
from spg.store.db import MonitoringEnd, PlanItemKind, PositioningOutcome
from spg.store.records import (
    CalibrationCheckRecord,
    CalibrationRecord,
    ChairExchangeRecord,
    FrameFigures,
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
from spg.store.recordstore import (
    DEFAULT_DATABASE,
    RecordStore,
    StoreError,
    default_database,
    local_directory,
    verify_file,
)

__all__ = [
    "DEFAULT_DATABASE",
    "AuditReport",
    "CalibrationCheckRecord",
    "CalibrationRecord",
    "ChairExchangeRecord",
    "DeliveryRecord",
    "FractionRecord",
    "FrameFigures",
    "FrameTable",
    "MonitoringEnd",
    "MonitoringEventRecord",
    "MonitoringListing",
    "MonitoringRecord",
    "MonitoringSummaryRecord",
    "OperatorActionRecord",
    "PatientRecord",
    "PermitChangeRecord",
    "PermitState",
    "PlanItemKind",
    "PlanListing",
    "PlanPoint",
    "PlanRecord",
    "PositioningIterationRecord",
    "PositioningOutcome",
    "PositioningRecord",
    "PositioningResultRecord",
    "Provenance",
    "RecordStore",
    "StoreError",
    "SystemCheckRecord",
    "default_database",
    "local_directory",
    "verify",
    "verify_file",
]
