"""SPG's record store: SQLite through SQLAlchemy, Alembic migrations, a hash-chained audit log.

The workflow writes every result through :class:`RecordStore` (thesis §8.1.5, §8.3, §8.4, §8.5:
"the full results … are stored for possible later reference"); :func:`verify` checks the audit
chain and the records it covers.  See ``docs/RECORDS.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from spg._lazy import lazy_attributes

if TYPE_CHECKING:
    from spg.devices.protocols import PermitState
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
        verify,
        verify_file,
    )
    from spg.store.verification import AuditReport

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

# Imported on first use (PEP 562), so that importing one submodule does not load the
# others' libraries (SQLAlchemy, Alembic): see docs/BENCHMARKS.md, "Start-up".
_LAZY: dict[str, str] = {
    "PermitState": "spg.devices.protocols",
    "AuditReport": "spg.store.verification",
    "DeliveryRecord": "spg.store.clinic",
    "FractionRecord": "spg.store.clinic",
    "MonitoringListing": "spg.store.clinic",
    "PatientRecord": "spg.store.clinic",
    "PlanListing": "spg.store.clinic",
    "Provenance": "spg.store.clinic",
    "MonitoringEnd": "spg.store.db",
    "PlanItemKind": "spg.store.db",
    "PositioningOutcome": "spg.store.db",
    "CalibrationCheckRecord": "spg.store.records",
    "CalibrationRecord": "spg.store.records",
    "ChairExchangeRecord": "spg.store.records",
    "FrameFigures": "spg.store.records",
    "FrameTable": "spg.store.records",
    "MonitoringEventRecord": "spg.store.records",
    "MonitoringRecord": "spg.store.records",
    "MonitoringSummaryRecord": "spg.store.records",
    "OperatorActionRecord": "spg.store.records",
    "PermitChangeRecord": "spg.store.records",
    "PlanPoint": "spg.store.records",
    "PlanRecord": "spg.store.records",
    "PositioningIterationRecord": "spg.store.records",
    "PositioningRecord": "spg.store.records",
    "PositioningResultRecord": "spg.store.records",
    "SystemCheckRecord": "spg.store.records",
    "DEFAULT_DATABASE": "spg.store.recordstore",
    "RecordStore": "spg.store.recordstore",
    "StoreError": "spg.store.recordstore",
    "default_database": "spg.store.recordstore",
    "local_directory": "spg.store.recordstore",
    "verify": "spg.store.recordstore",
    "verify_file": "spg.store.recordstore",
}


__getattr__, __dir__ = lazy_attributes(__name__, globals(), _LAZY, __all__)
