"""The console's records screen: patients, plans, positioning and monitoring runs, console
sessions and the audited actions, and the reports and plots ``spg report`` writes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import select

from spg.report.runs import monitoring_run_plot, run_report
from spg.store import RecordStore, db

__all__ = ["monitoring_png", "records", "report"]


def records(store: RecordStore) -> dict[str, Any]:
    """Patients, plans, positioning runs, monitoring runs and logins, newest first."""
    out: dict[str, Any] = {}
    with store.read_connection() as c:
        out["plans"] = [
            {
                "id": r.id,
                "patient": r.patient_id,
                "created_at": r.created_at.isoformat(),
                "source": r.source,
            }
            for r in c.execute(select(db.PlanRow).order_by(db.PlanRow.id.desc()).limit(100))
        ]
        out["positioning"] = [
            {
                "id": r.id,
                "plan_id": r.plan_id,
                "entry": r.entry_point,
                "created_at": r.created_at.isoformat(),
            }
            for r in c.execute(
                select(db.PositioningRun).order_by(db.PositioningRun.id.desc()).limit(100)
            )
        ]
        ends = {
            r.monitoring_id: (r.end.value, r.reason)
            for r in c.execute(
                select(
                    db.MonitoringSummary.monitoring_id,
                    db.MonitoringSummary.end,
                    db.MonitoringSummary.reason,
                )
            )
        }
        out["monitoring"] = [
            {
                "id": r.id,
                "positioning_run_id": r.positioning_run_id,
                "created_at": r.created_at.isoformat(),
                "end": ends.get(r.id, (None, None))[0],
                "reason": ends.get(r.id, (None, None))[1],
            }
            for r in c.execute(
                select(db.MonitoringRun).order_by(db.MonitoringRun.id.desc()).limit(100)
            )
        ]
        out["sessions"] = [
            {
                "id": r.id,
                "user": r.user,
                "created_at": r.created_at.isoformat(),
                "expires_at": r.expires_at.isoformat(),
            }
            for r in c.execute(
                select(db.ConsoleSession).order_by(db.ConsoleSession.id.desc()).limit(50)
            )
        ]
        out["actions"] = [
            {
                "id": r.id,
                "operator": r.operator,
                "action": r.action,
                "created_at": r.created_at.isoformat(),
                "detail": r.detail,
            }
            for r in c.execute(
                select(db.OperatorAction).order_by(db.OperatorAction.id.desc()).limit(200)
            )
        ]
    out["patients"] = sorted({p["patient"] for p in out["plans"]})
    return out


def report(store: RecordStore, kind: str, record_id: int) -> str:
    """The text report of a positioning or monitoring run, headed by its provenance (as
    ``spg report``, with the records' audit status verified as it is made).
    """
    return run_report(store, kind, record_id)


def monitoring_png(store: RecordStore, record_id: int, directory: Path) -> bytes:
    """The monitoring trace plot (as ``spg report monitoring --plot``) as PNG bytes."""
    path = directory / f"monitoring-{record_id}.png"
    return monitoring_run_plot(store, record_id, path).read_bytes()
