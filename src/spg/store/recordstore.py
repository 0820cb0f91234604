"""The record store: every result of the treatment workflow, kept in SQLite with an audit chain.

:class:`RecordStore` is the one object the workflow writes its records through (thesis §8.1.5:
"the full results … are stored for possible later reference").  Its methods take plain values
(ids, floats, text, mappings, numpy arrays), so the store imports neither geometry nor workflow.

Every write is one transaction that also appends its audit entry (:mod:`spg.store.audit`) and is
committed before the method returns: a crash loses nothing that was reported as done.  Records
are never changed; the database refuses updates and deletes.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import sqlalchemy.exc
from sqlalchemy import select

from spg.store import clinic, db, queries
from spg.store.anchor import read_anchors
from spg.store.clinic import (
    FractionRecord,
    MonitoringListing,
    PatientRecord,
    PlanListing,
    Provenance,
)
from spg.store.convert import json_object, text
from spg.store.core import StoreError
from spg.store.engine import database_url, is_url
from spg.store.mapping import to_row
from spg.store.records import (
    CalibrationCheckRecord,
    CalibrationRecord,
    ChairExchangeRecord,
    FrameTable,
    MonitoringRecord,
    OperatorActionRecord,
    PermitChangeRecord,
    PlanRecord,
    PositioningRecord,
    SystemCheckRecord,
)
from spg.store.verification import AuditReport, Trust, verify_connection
from spg.store.write_calibration import CalibrationWrites
from spg.store.write_console import ConsoleWrites
from spg.store.write_qa import QAWrites
from spg.store.write_recovery import RecoveryWrites

__all__ = [
    "DEFAULT_DATABASE",
    "RecordStore",
    "StoreError",
    "default_database",
    "local_directory",
    "verify",
    "verify_file",
]

#: The records database used when none is named (in the current directory).
DEFAULT_DATABASE = "spg-records.sqlite"


class RecordStore(CalibrationWrites, RecoveryWrites, QAWrites, ConsoleWrites):
    """SPG's treatment records in one SQLite file, with a hash-chained audit log.

    Open it with :meth:`open`; use it as a context manager or call :meth:`close`.
    Every ``record_*``/``start_*``/``finish_*`` method is one committed transaction and returns
    the new record's id; every read method returns frozen records (:mod:`spg.store.records`).
    Times: each write takes an optional timezone-aware ``at`` (default: now, from the clock).
    The write methods are grouped by thesis stage in :mod:`~spg.store.write_calibration`,
    :mod:`~spg.store.write_positioning` and :mod:`~spg.store.write_monitoring`; the journal and
    the recovery after an abnormal end are in :mod:`~spg.store.write_recovery`.
    """

    # --------------------------------------------------------------------------- operator

    def record_operator_action(
        self,
        *,
        operator: str,
        action: str,
        detail: Mapping[str, Any] | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record what an operator did (confirmed targets, renamed one, stopped treatment …).

        Returns
        -------
        int
            The action id.
        """
        who = text(operator, "operator", max_length=128)
        what = text(action, "action", max_length=128)
        now = self._now(at)
        with self._write("operator action") as session:
            row = to_row(
                db.OperatorAction,
                OperatorActionRecord,
                created_at=now,
                operator=who,
                action=what,
                detail=json_object(detail, "detail"),
            )
            return self._insert(session, row, "operator_action", {"operator": who, "action": what})

    # ------------------------------------------------------------------------------------ reads

    def calibration(self, calibration_id: int) -> CalibrationRecord:
        """The calibration ``calibration_id`` (InputError if unknown)."""
        with self._read() as session:
            return queries.calibration(session, calibration_id)

    def latest_calibration(
        self, station: str, *, camera: str | None = None, accepted_only: bool = True
    ) -> CalibrationRecord | None:
        """The last calibration recorded at ``station`` (of ``camera``), by default accepted."""
        with self._read() as session:
            return queries.latest_calibration(session, station, camera, accepted_only)

    def calibrations(
        self, *, station: str | None = None, camera: str | None = None, accepted_only: bool = False
    ) -> tuple[CalibrationRecord, ...]:
        """Calibrations in recording order, optionally of one station and/or camera."""
        with self._read() as session:
            return queries.calibrations(session, station, camera, accepted_only)

    def calibration_check(self, check_id: int) -> CalibrationCheckRecord:
        """The calibration check ``check_id``."""
        with self._read() as session:
            return queries.calibration_check(session, check_id)

    def latest_calibration_check(
        self, calibration_ids: Sequence[int] | None = None
    ) -> CalibrationCheckRecord | None:
        """The last calibration check, or the last one for exactly the set ``calibration_ids``.

        With the set, another room's later check in a shared database does not hide this
        room's own.
        """
        with self._read() as session:
            return queries.latest_calibration_check(session, calibration_ids)

    def system_check(self, check_id: int) -> SystemCheckRecord:
        """The system check ``check_id``."""
        with self._read() as session:
            return queries.system_check(session, check_id)

    def latest_system_check(
        self, calibration_ids: Sequence[int] | None = None
    ) -> SystemCheckRecord | None:
        """The last system check, or the last one for exactly the set ``calibration_ids``."""
        with self._read() as session:
            return queries.latest_system_check(session, calibration_ids)

    def plan(self, plan_id: int) -> PlanRecord:
        """The plan ``plan_id`` with its points."""
        with self._read() as session:
            return queries.plan(session, plan_id)

    def positioning(self, run_id: int) -> PositioningRecord:
        """The positioning run ``run_id`` with its iterations and result."""
        with self._read() as session:
            return queries.positioning(session, run_id)

    def chair_exchanges(
        self, *, positioning_run_id: int | None = None
    ) -> tuple[ChairExchangeRecord, ...]:
        """Chair exchanges in order, optionally of one positioning run."""
        with self._read() as session:
            return queries.chair_exchanges(session, positioning_run_id)

    def monitoring(self, monitoring_id: int) -> MonitoringRecord:
        """The monitoring run ``monitoring_id`` with its events and summary."""
        with self._read() as session:
            return queries.monitoring(session, monitoring_id)

    def frames(self, monitoring_id: int) -> FrameTable:
        """The frames of monitoring run ``monitoring_id`` as columns."""
        with self._read() as session:
            return queries.frames(session, monitoring_id)

    def permit_changes(self, *, monitoring_id: int | None = None) -> tuple[PermitChangeRecord, ...]:
        """Permit changes in order, optionally of one monitoring run."""
        with self._read() as session:
            return queries.permit_changes(session, monitoring_id)

    def operator_actions(self) -> tuple[OperatorActionRecord, ...]:
        """Operator actions in order."""
        with self._read() as session:
            return queries.operator_actions(session)

    # ----------------------------------------------------------------------- the clinic's reads

    def patients(self) -> tuple[PatientRecord, ...]:
        """Every patient with a recorded plan, by identifier."""
        with self._read() as session:
            return clinic.patients(session)

    def plans(self, *, patient: str | None = None) -> tuple[PlanListing, ...]:
        """Plans in recording order, optionally of one patient."""
        with self._read() as session:
            return clinic.plans(session, patient)

    def fraction(self, fraction_id: int) -> FractionRecord:
        """The fraction ``fraction_id`` with the fields positioned in it."""
        with self._read() as session:
            return clinic.fraction(session, fraction_id)

    def fractions(self, *, patient: str | None = None) -> tuple[FractionRecord, ...]:
        """Fractions (treatment sessions) in recording order, optionally of one patient."""
        with self._read() as session:
            return clinic.fractions(session, patient)

    def monitoring_runs(self, *, patient: str | None = None) -> tuple[MonitoringListing, ...]:
        """Monitoring runs in recording order, optionally of one patient."""
        with self._read() as session:
            return clinic.monitoring_listing(session, patient)

    def provenance(self, positioning_run_id: int | None) -> Provenance:
        """Patient, plan, field, fraction and operator of a positioning run."""
        with self._read() as session:
            return clinic.provenance(session, positioning_run_id)

    def audit_head(self) -> tuple[int, str] | None:
        """Index and hash of the newest audit entry (``None`` for an empty log)."""
        with self._read() as session:
            head = session.execute(
                select(db.AuditEntry.index, db.AuditEntry.hash)
                .order_by(db.AuditEntry.index.desc())
                .limit(1)
            ).first()
            return None if head is None else (head[0], head[1])

    def trust(self) -> Trust:
        """The records key and the anchored heads this store verifies against."""
        key_source = f"the records key {self.key_path}" if self.key_path else "the records key"
        anchor_source = str(self.anchor_path) if self.anchor_path else "no anchor file"
        anchors = None
        problem = None
        path = self.anchor_path
        if path is not None and self.key is not None and (path.exists() or path.is_symlink()):
            if not path.is_file():
                problem = f"anchor file {path} is not a regular file"
            else:
                try:
                    anchors, problem = read_anchors(path, self.key)
                except OSError as exc:
                    problem = f"anchor file {path} cannot be read: {exc.strerror}"
        return Trust(self.key, key_source, anchors, anchor_source, problem)

    def verify(self) -> AuditReport:
        """Verify the records (see :func:`spg.store.verification.verify_connection`)."""
        trust = self.trust()
        try:
            with self.read_connection() as connection:
                return verify_connection(connection, trust)
        except (sqlalchemy.exc.DBAPIError, UnicodeError) as exc:  # broken under the snapshot
            why = exc.orig if isinstance(exc, sqlalchemy.exc.DBAPIError) else exc
            return AuditReport(False, 0, None, f"the database cannot be read: {why}")


def default_database(environ: Mapping[str, str] | None = None) -> Path | str:
    """The records database to use when none is named: ``$SPG_DB``, else ``spg-records.sqlite``.

    Parameters
    ----------
    environ : mapping, optional
        The environment to read (default ``os.environ``).

    Returns
    -------
    pathlib.Path or str
        A file path (relative paths are relative to the current directory), or a database URL
        such as ``postgresql://spg@db-host:5432/records``, kept as text.
    """
    env = os.environ if environ is None else environ
    named = env.get("SPG_DB") or DEFAULT_DATABASE
    return named if is_url(named) else Path(named)


def local_directory(database: str | os.PathLike[str], name: str) -> Path:
    """Where files that go with ``database`` are kept: beside an SQLite file, else here.

    Parameters
    ----------
    database : str or path-like
        A records database as given to :meth:`RecordStore.open`.
    name : str
        The directory's name, e.g. ``spg-calibrations``.

    Returns
    -------
    pathlib.Path
        ``<directory of the SQLite file>/name``; for a server database (PostgreSQL), whose
        rooms each keep their own files, ``name`` in the current directory.
    """
    url = database_url(database)
    if url.get_backend_name() == "sqlite" and url.database and url.database != ":memory:":
        return Path(url.database).parent / name
    return Path(name)


def verify(store: RecordStore) -> AuditReport:
    """Verify the records of ``store``: see :func:`spg.store.verification.verify_connection`.

    Detects an entry modified, deleted, inserted, reordered, re-hashed or forged; a record row
    modified, deleted or inserted; the newest entries removed with their rows, a wiped or
    replaced file (through the anchor file); dropped triggers; a corrupt file.
    """
    return store.verify()


def verify_file(
    target: str | os.PathLike[str], *, expect_head: tuple[int, str] | None = None
) -> AuditReport:
    """Verify an existing records database (see :meth:`RecordStore.verify`), changing nothing.

    Parameters
    ----------
    target : str or path-like
        The database; its key and anchor file are found as :meth:`RecordStore.open` finds them.
    expect_head : (int, str), optional
        An audit head (index, hash) noted elsewhere, e.g. on a printed report: the chain must
        still hold that entry.

    Raises
    ------
    InputError
        The file is missing, corrupt beyond opening, not an SPG record store, or of another
        schema revision.
    """
    with RecordStore.open(target, create=False, migrate=False) as store:
        report = store.verify()
    if report.ok and expect_head is not None:
        index, digest = expect_head
        problem = _missing_head(target, index, digest)
        if problem is not None:
            return dataclasses.replace(report, ok=False, reason=problem)
    return report


def _missing_head(target: str | os.PathLike[str], index: int, digest: str) -> str | None:
    with RecordStore.open(target, create=False, migrate=False) as store:
        with store.read_connection() as connection:
            stored = connection.execute(
                select(db.AuditEntry.hash).where(db.AuditEntry.index == index)
            ).scalar_one_or_none()
    if stored is None:
        return f"entry {index}, noted on a report, is not in the chain (truncated)"
    if stored != digest:
        return f"entry {index} differs from the one noted on a report (the chain was rewritten)"
    return None
