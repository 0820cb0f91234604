"""The report of one stored positioning or monitoring run, read from its store: the one builder
that ``spg report positioning|monitoring``, ``spg records show``, the console's records screen
and the demo's ``reports/`` all print.

Each report is headed by the run's provenance (patient, plan, field, fraction, room and
operator: :meth:`~spg.store.RecordStore.provenance`) and ends with the records' audit status,
verified as the report is made unless the caller has just verified them
(:mod:`spg.report.audit`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from spg.errors import InputError
from spg.report.audit import AuditStatus, audit_status
from spg.report.monitoring import monitoring_report
from spg.report.transformation import transformation_report

if TYPE_CHECKING:
    from spg.store import RecordStore
    from spg.store.records import FrameTable, MonitoringRecord

__all__ = [
    "RUN_KINDS",
    "monitoring_run_plot",
    "monitoring_run_report",
    "positioning_run_report",
    "run_report",
]

#: The kinds of record :func:`run_report` reports.
RUN_KINDS = ("positioning", "monitoring")


def positioning_run_report(
    store: RecordStore, run_id: int, *, audit: AuditStatus | None = None
) -> str:
    """The report of positioning run ``run_id`` (§8.4), headed by its provenance.

    Parameters
    ----------
    store : RecordStore
    run_id : int
    audit : AuditStatus, optional
        The records' audit status when the caller has just verified them; by default they are
        verified now (:func:`spg.report.audit.audit_status`).

    Returns
    -------
    str
        Plain text (:func:`spg.report.transformation_report`).

    Raises
    ------
    InputError
        No such run.
    """
    run = store.positioning(run_id)
    plan, where = store.plan(run.plan_id), store.provenance(run.id)
    return transformation_report(run, plan, where, audit or audit_status(store))


def monitoring_run_report(
    store: RecordStore,
    monitoring_id: int,
    *,
    audit: AuditStatus | None = None,
    plot: Path | None = None,
) -> str:
    """The report of monitoring run ``monitoring_id`` (§8.5), headed by its provenance.

    Parameters
    ----------
    store : RecordStore
    monitoring_id : int
    audit : AuditStatus, optional
        As for :func:`positioning_run_report`.
    plot : Path, optional
        Also write the run's trace there as a PNG (:func:`monitoring_run_plot`), from the same
        frames read once.

    Returns
    -------
    str
        Plain text (:func:`spg.report.monitoring_report`).

    Raises
    ------
    InputError
        No such run.
    """
    record = store.monitoring(monitoring_id)
    frames = store.frames(monitoring_id)
    text = monitoring_report(
        record,
        frames,
        store.permit_changes(monitoring_id=monitoring_id),
        store.provenance(record.positioning_run_id),
        audit or audit_status(store),
    )
    if plot is not None:
        _plot(record, frames, plot)
    return text


def monitoring_run_plot(store: RecordStore, monitoring_id: int, path: Path) -> Path:
    """Write the trace of monitoring run ``monitoring_id`` as a PNG at ``path``: the
    displacement of every target per frame against the tolerance, the frame the beam went off
    and the run's title (:func:`spg.report.monitoring_plot`).

    Raises
    ------
    InputError
        No such run.
    """
    return _plot(store.monitoring(monitoring_id), store.frames(monitoring_id), path)


def _plot(record: MonitoringRecord, frames: FrameTable, path: Path) -> Path:
    from spg.report.plots import monitoring_plot  # matplotlib: only for a plot

    beam_off = None if record.summary is None else record.summary.beam_off_frame
    return monitoring_plot(
        frames,
        record.tolerance_mm,
        path,
        beam_off_frame=beam_off,
        title=f"Monitoring run {record.id}",
    )


def run_report(store: RecordStore, kind: str, record_id: int) -> str:
    """The report of a stored run of ``kind`` (one of :data:`RUN_KINDS`), its records' audit
    verified as it is made.

    Raises
    ------
    InputError
        Another kind, or no such run.
    """
    if kind == "positioning":
        return positioning_run_report(store, record_id)
    if kind == "monitoring":
        return monitoring_run_report(store, record_id)
    raise InputError(f"no report of kind {kind!r} ({', '.join(RUN_KINDS)})", field="kind")
