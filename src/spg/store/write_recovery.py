"""Honest records after any end: the journal reconciled, unfinished runs closed, permit off.

After ``kill -9``, a power cut or a full disk the beam is off — the relay module's watchdog
opens it — but the records may still say the permit is on, with a monitoring or positioning run
that never ended.  :meth:`RecoveryWrites.recover`, called by every stage **while it holds the
room's lock** (so no live session owns those runs), puts that right:

1. the beam-off journal (:mod:`spg.store.journal`) is written into the records, with the times
   it was taken at, and renamed ``…journal.reconciled``;
2. every monitoring run without a summary is closed as ``ended_abnormally`` and every
   positioning run without a result as ``aborted``, at the best-known time: that of the last
   record written before the end;
3. a permit last recorded ON gets an OFF record with the reason.

Each step returns a sentence for the operator.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from sqlalchemy import select

from spg.errors import SPGError
from spg.store import db
from spg.store.db import MonitoringEnd, PermitState, PositioningOutcome
from spg.store.journal import append_journal, journal_path_for, read_journal
from spg.store.write_monitoring import MonitoringWrites
from spg.store.write_positioning import PositioningWrites

__all__ = ["Recovery", "RecoveryWrites"]

_ABNORMAL = (
    "ended abnormally: SPG stopped without closing the run (killed, crashed or lost power); "
    "closed at the next start"
)


@dataclasses.dataclass(frozen=True)
class Recovery:
    """What :meth:`RecoveryWrites.recover` did.

    Attributes
    ----------
    notes : tuple of str
        One sentence per thing done, for the operator.
    monitoring_ids, positioning_ids : tuple of int
        Runs closed as ended abnormally.
    journal_entries : int
        Journal entries written into the records.
    """

    notes: tuple[str, ...] = ()
    monitoring_ids: tuple[int, ...] = ()
    positioning_ids: tuple[int, ...] = ()
    journal_entries: int = 0


def _when(value: Any) -> dt.datetime | None:
    try:
        stamp = dt.datetime.fromisoformat(str(value))
    except ValueError:
        return None
    return stamp if stamp.tzinfo is not None else None


class RecoveryWrites(PositioningWrites, MonitoringWrites):
    """The journal of beam-off events and the recovery at start (see the module)."""

    @property
    def journal_path(self) -> Path | None:
        """``<database>.journal`` (``None`` for an in-memory database; see ``local_base``)."""
        if self.local_base is None:
            return None
        return journal_path_for(self.local_base)

    def journal(self, entry: Mapping[str, Any]) -> Path:
        """Keep ``entry`` (a permit change or the end of a run) in the local journal.

        Used when the database cannot be written; :meth:`recover` writes it in later.

        Returns
        -------
        pathlib.Path
            The journal file.

        Raises
        ------
        StoreError
            There is no journal (in-memory database) or it cannot be written either.
        """
        from spg.store.core import StoreError

        path = self.journal_path
        if path is None:
            raise StoreError(f"{self.source}: an in-memory database has no journal")
        try:
            append_journal(path, entry)
        except OSError as exc:
            raise StoreError(f"{path}: the beam-off journal cannot be written: {exc}") from exc
        return path

    def _best_time(self) -> dt.datetime:
        """The time of the last record written (the audit head's), else now."""
        with self._read() as session:
            stamp = session.scalar(
                select(db.AuditEntry.timestamp).order_by(db.AuditEntry.index.desc()).limit(1)
            )
        when = _when(stamp)
        return when if when is not None else self._now()

    def _reconcile_journal(self) -> tuple[list[str], int]:
        path = self.journal_path
        if path is None or not (path.exists() or path.is_symlink()):
            return [], 0
        entries, notes = read_journal(path)
        done = 0
        for entry in entries:
            try:
                self._replay(entry)
                done += 1
            except (SPGError, KeyError, TypeError, ValueError) as exc:
                notes.append(f"journal entry {entry!r} could not be recorded: {exc}")
        reconciled = path.with_name(path.name + ".reconciled")
        with path.open("rb") as source:
            data = source.read()
        with reconciled.open("ab") as target:
            target.write(data)
        reconciled.chmod(0o600)
        path.unlink()
        if done:
            notes.append(
                f"{done} beam-off record(s) kept in {path} while the database could not be "
                "written are now in the records"
            )
        return notes, done

    def _replay(self, entry: Mapping[str, Any]) -> None:
        at = _when(entry.get("at"))
        note = " [from the beam-off journal: the database could not be written then]"
        kind = entry["kind"]
        monitoring_id = entry.get("monitoring_id")
        if kind == "permit":
            self.record_permit_change(
                state=PermitState(entry["state"]),
                reason=str(entry["reason"]) + note,
                monitoring_id=None if monitoring_id is None else int(monitoring_id),
                frame=None if entry.get("frame") is None else int(entry["frame"]),
                at=at,
            )
        elif kind == "finish" and monitoring_id is not None:
            if self._unfinished_monitoring(int(monitoring_id)):
                self.finish_monitoring(
                    monitoring_id=int(monitoring_id),
                    end=MonitoringEnd(entry["end"]),
                    reason=str(entry["reason"]) + note,
                    beam_off_frame=entry.get("beam_off_frame"),
                    details={"journal": True},
                    at=at,
                )
        else:
            raise ValueError(f"unknown journal entry kind {kind!r}")

    def _unfinished_monitoring(self, monitoring_id: int) -> bool:
        with self._read() as session:
            done = session.scalar(
                select(db.MonitoringSummary.id).where(
                    db.MonitoringSummary.monitoring_id == monitoring_id
                )
            )
        return done is None

    def recover(self) -> Recovery:
        """Reconcile the journal, close unfinished runs, record a permit left ON as OFF.

        Call it only while holding the room's lock (:mod:`spg.workflow.locks`): a run of a live
        session is not unfinished.

        Returns
        -------
        Recovery
        """
        notes, journaled = self._reconcile_journal()
        at = self._best_time()
        stamp = at.isoformat(timespec="seconds")
        with self._read() as session:
            monitoring = list(
                session.scalars(
                    select(db.MonitoringRun.id)
                    .outerjoin(db.MonitoringSummary)
                    .where(db.MonitoringSummary.id.is_(None))
                    .order_by(db.MonitoringRun.id)
                )
            )
            positioning = list(
                session.scalars(
                    select(db.PositioningRun.id)
                    .outerjoin(db.PositioningResult)
                    .where(db.PositioningResult.id.is_(None))
                    .order_by(db.PositioningRun.id)
                )
            )
        for run in monitoring:
            self._permit_off_if_on(f"{_ABNORMAL} (monitoring run {run})", at, run)
            self.finish_monitoring(
                monitoring_id=run,
                end=MonitoringEnd.ENDED_ABNORMALLY,
                reason=f"{_ABNORMAL}; last record at {stamp}",
                details={"recovered": True},
                at=at,
            )
            notes.append(
                f"monitoring run {run} had not ended (SPG was stopped abnormally): closed as "
                f"ended abnormally at {stamp}, the time of the last record; the beam permit is "
                "recorded off"
            )
        for run in positioning:
            self.finish_positioning(
                run_id=run,
                outcome=PositioningOutcome.ABORTED,
                reason=f"{_ABNORMAL}; last record at {stamp}",
                at=at,
            )
            notes.append(
                f"positioning run {run} had not ended (SPG was stopped abnormally): closed as "
                f"aborted at {stamp}, the time of the last record"
            )
        if self._permit_off_if_on(f"{_ABNORMAL} (the permit was recorded on)", at, None):
            notes.append(f"the beam permit was recorded on at the end: recorded off at {stamp}")
        return Recovery(tuple(notes), tuple(monitoring), tuple(positioning), journaled)

    def _permit_off_if_on(self, reason: str, at: dt.datetime, monitoring_id: int | None) -> bool:
        with self._read() as session:
            last = session.scalar(
                select(db.PermitChange.state).order_by(db.PermitChange.id.desc()).limit(1)
            )
        if last is not PermitState.ON:
            return False
        self.record_permit_change(
            state=PermitState.OFF, reason=reason, monitoring_id=monitoring_id, at=at
        )
        return True
