"""Writing the records of monitoring: runs, frames, events, summaries, permit (thesis §8.5)."""

from __future__ import annotations

import datetime as dt
import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sqlalchemy import func, insert, select
from sqlalchemy.orm import Session

from spg.devices.protocols import PermitState
from spg.errors import InputError
from spg.store import db, queries
from spg.store.convert import (
    enum_member,
    finite,
    json_object,
    names,
    nonnegative,
    optional_finite,
    optional_int,
    stored_permit,
    text,
    whole,
)
from spg.store.core import StoreCore
from spg.store.db import MonitoringEnd, PositioningOutcome
from spg.store.mapping import row_values, to_row
from spg.store.records import (
    FrameFigures,
    MonitoringEventRecord,
    MonitoringRecord,
    MonitoringSummaryRecord,
    PermitChangeRecord,
)

__all__ = ["MonitoringWrites"]


class MonitoringWrites(StoreCore):
    """Record methods for monitoring with the beam on (§8.5) and the beam permit."""

    def start_monitoring(
        self,
        *,
        calibration_ids: Sequence[int],
        targets: Sequence[str],
        tolerance_mm: float,
        positioning_run_id: int | None = None,
        settings: Mapping[str, Any] | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record the start of monitoring (§8.5).

        Parameters
        ----------
        calibration_ids : sequence of int
            The calibrations in use.
        targets : sequence of str
            The reference targets monitored, in processing order.
        tolerance_mm : float
            Movement tolerance, mm.
        positioning_run_id : int, optional
            The positioning run, which must have ended ``ALIGNED``.
        settings : mapping, optional
            Window sizes, frame rate, … (JSON-ready).

        Returns
        -------
        int
            The monitoring id.
        """
        monitored = names(targets, "targets")
        tol = nonnegative(tolerance_mm, "tolerance_mm")
        now = self._now(at)
        with self._write("monitoring start") as session:
            run = None
            if positioning_run_id is not None:
                run = queries.require(
                    session, db.PositioningRun, positioning_run_id, "positioning_run_id"
                ).id
                outcome = session.scalar(
                    select(db.PositioningResult.outcome).where(db.PositioningResult.run_id == run)
                )
                if outcome is not PositioningOutcome.ALIGNED:
                    raise InputError(
                        f"positioning run {run} did not end aligned", field="positioning_run_id"
                    )
            row = to_row(
                db.MonitoringRun,
                MonitoringRecord,
                created_at=now,
                positioning_run_id=run,
                calibration_ids=self._calibration_ids(session, calibration_ids),
                targets=monitored,
                tolerance_mm=tol,
                settings=json_object(settings, "settings"),
            )
            return self._insert(session, row, "monitoring.start", {"positioning_run_id": run})

    def _live_monitoring(self, session: Session, monitoring_id: int) -> db.MonitoringRun:
        return self._unfinished(
            session,
            db.MonitoringRun,
            monitoring_id,
            "monitoring_id",
            db.MonitoringSummary.monitoring_id,
        )

    def record_frames(self, monitoring_id: int, frames: Sequence[FrameFigures]) -> range:
        """Record a batch of monitored frames in one transaction (25-120 frames/s, §8.5).

        Parameters
        ----------
        monitoring_id : int
            An unfinished monitoring run.
        frames : sequence of FrameFigures
            Frame numbers strictly increasing, after those already stored.  NaN displacements are
            stored as "not computed".

        Returns
        -------
        range
            The row ids written (empty for an empty batch, which writes nothing).
        """
        rows = [_frame_row(f, i) for i, f in enumerate(frames)]
        if not rows:
            return range(0)
        numbers = [r["frame"] for r in rows]
        if any(b <= a for a, b in itertools.pairwise(numbers)):
            raise InputError("frame numbers must increase strictly", field="frames")
        with self._write("monitoring frames") as session:
            run = self._live_monitoring(session, monitoring_id)
            last = session.scalar(
                select(func.max(db.MonitoringFrame.frame)).where(
                    db.MonitoringFrame.monitoring_id == run.id
                )
            )
            if last is not None and numbers[0] <= last:
                raise InputError(
                    f"frame {numbers[0]} is not after stored frame {last}", field="frames"
                )
            for r in rows:
                r["monitoring_id"] = run.id
            statement = insert(db.MonitoringFrame).returning(
                db.MonitoringFrame.id, sort_by_parameter_order=True
            )
            ids = list(session.scalars(statement, rows))
            span = self._span("monitoring_frames", ids)
            payload = {
                "monitoring_id": run.id,
                "first_frame": numbers[0],
                "last_frame": numbers[-1],
            }
            self._audit(session, "monitoring.frames", payload, [span])
            return range(span.first_id, span.last_id + 1)

    def record_monitoring_event(
        self,
        *,
        monitoring_id: int,
        kind: str,
        frame: int | None = None,
        detail: Mapping[str, Any] | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record a monitoring event (a fault, a hold, an operator stop …) of a live run.

        Returns
        -------
        int
            The event id.
        """
        what = text(kind, "kind", max_length=64)
        now = self._now(at)
        with self._write("monitoring event") as session:
            run = self._live_monitoring(session, monitoring_id)
            row = to_row(
                db.MonitoringEvent,
                MonitoringEventRecord,
                {"monitoring_id": run.id},
                created_at=now,
                frame=optional_int(frame, "frame"),
                kind=what,
                detail=json_object(detail, "detail"),
            )
            payload = {"monitoring_id": run.id, "kind": what, "frame": row.frame}
            return self._insert(session, row, "monitoring.event", payload)

    def finish_monitoring(
        self,
        *,
        monitoring_id: int,
        end: MonitoringEnd,
        reason: str | None = None,
        beam_off_frame: int | None = None,
        details: Mapping[str, Any] | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record the end of monitoring; frame count and p50/p99 come from the stored frames.

        Returns
        -------
        int
            The summary id.
        """
        why = enum_member(MonitoringEnd, end, "end")
        now = self._now(at)
        with self._write("monitoring summary") as session:
            run = self._live_monitoring(session, monitoring_id)
            f = db.MonitoringFrame
            figures = session.execute(
                select(f.processing_ms, f.max_displacement_mm).where(f.monitoring_id == run.id)
            ).all()
            ms = np.array([r[0] for r in figures], dtype=np.float64)
            moved = [r[1] for r in figures if r[1] is not None]
            row = to_row(
                db.MonitoringSummary,
                MonitoringSummaryRecord,
                {"monitoring_id": run.id},
                created_at=now,
                end=why,
                reason=None if reason is None else text(reason, "reason"),
                frames=len(figures),
                processing_ms_p50=float(np.percentile(ms, 50)) if len(ms) else None,
                processing_ms_p99=float(np.percentile(ms, 99)) if len(ms) else None,
                max_displacement_mm=max(moved) if moved else None,
                beam_off_frame=optional_int(beam_off_frame, "beam_off_frame"),
                details=json_object(details, "details"),
            )
            payload = {"monitoring_id": run.id, "end": why, "frames": row.frames}
            return self._insert(session, row, "monitoring.finish", payload)

    def record_permit_change(
        self,
        *,
        state: PermitState,
        reason: str,
        monitoring_id: int | None = None,
        frame: int | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record a change of the beam permit and its reason.

        Returns
        -------
        int
            The permit-change id.
        """
        permit = stored_permit(state, "state")
        why = text(reason, "reason")
        now = self._now(at)
        with self._write("permit change") as session:
            run = None
            if monitoring_id is not None:
                run = queries.require(session, db.MonitoringRun, monitoring_id, "monitoring_id").id
            row = to_row(
                db.PermitChange,
                PermitChangeRecord,
                created_at=now,
                monitoring_id=run,
                frame=optional_int(frame, "frame"),
                state=permit,
                reason=why,
            )
            payload = {"state": permit, "reason": why, "monitoring_id": run}
            return self._insert(session, row, "permit_change", payload)


def _frame_row(figures: FrameFigures, i: int) -> dict[str, Any]:
    """One frame's figures as a row for the compact frame table."""
    if not isinstance(figures, FrameFigures):
        raise InputError(
            f"expected FrameFigures, got {type(figures).__name__}", field=f"frames[{i}]"
        )
    where = f"frames[{i}]"
    return row_values(
        db.MonitoringFrame,
        FrameFigures,
        frame=whole(figures.frame, f"{where}.frame", minimum=0),
        timestamp_s=finite(figures.timestamp_s, f"{where}.timestamp_s"),
        processing_ms=nonnegative(figures.processing_ms, f"{where}.processing_ms"),
        max_displacement_mm=optional_finite(
            figures.max_displacement_mm, f"{where}.max_displacement_mm"
        ),
        tumour_displacement_mm=optional_finite(
            figures.tumour_displacement_mm, f"{where}.tumour_displacement_mm"
        ),
        entry_displacement_mm=optional_finite(
            figures.entry_displacement_mm, f"{where}.entry_displacement_mm"
        ),
        permit=stored_permit(figures.permit, f"{where}.permit"),
        fault=None
        if figures.fault is None
        else text(figures.fault, f"{where}.fault", max_length=64),
    )
