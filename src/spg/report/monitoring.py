"""Text report of a stored monitoring run (§8.5, §9.4): settings, how it ended, the processing
times, the largest displacements, every event and every change of the beam permit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from spg.report._text import Text, number, provenance_fields, when
from spg.report.audit import UNCHECKED, AuditStatus, add_audit_section
from spg.store.clinic import Provenance
from spg.store.records import FrameTable, MonitoringRecord, PermitChangeRecord

__all__ = ["monitoring_report"]


def _largest(values: np.ndarray) -> str:
    finite = values[np.isfinite(values)]
    return "-" if finite.size == 0 else f"{number(float(finite.max()))} mm"


def monitoring_report(
    record: MonitoringRecord,
    frames: FrameTable,
    permits: Sequence[PermitChangeRecord] = (),
    where: Provenance | None = None,
    audit: AuditStatus | None = None,
) -> str:
    """The report of one stored monitoring run.

    Parameters
    ----------
    record : MonitoringRecord
    frames : FrameTable
        Its frames (``RecordStore.frames``).
    permits : sequence of PermitChangeRecord
        Its permit changes (``RecordStore.permit_changes(monitoring_id=…)``).
    where : Provenance, optional
        Patient, plan, field, fraction and operator
        (``RecordStore.provenance(record.positioning_run_id)``).
    audit : AuditStatus, optional
        The records' audit status (:func:`spg.report.audit.audit_status`), printed at the end;
        without it the report says its records were not verified.
    """
    t = Text(f"Monitoring run {record.id} (§8.5)")
    t.fields(provenance_fields(where))
    t.line()
    windows = record.settings.get("windows_px", {})
    t.fields(
        [
            ("started", when(record.created_at)),
            (
                "positioning run",
                "-" if record.positioning_run_id is None else str(record.positioning_run_id),
            ),
            ("calibrations", ", ".join(str(i) for i in record.calibration_ids)),
            ("targets monitored", ", ".join(record.targets)),
            ("tolerance", f"{record.tolerance_mm:g} mm"),
            (
                "windows (w × h px)",
                ", ".join(f"{cam} {w}×{h}" for cam, (w, h) in windows.items()) or "-",
            ),
        ]
    )
    excluded = record.settings.get("excluded") or {}
    for target, why in excluded.items():
        t.line(f"  not monitored: {target}: {why}")
    t.section("Result")
    s = record.summary
    if s is None:
        t.line("the run has not finished (no summary recorded)")
    else:
        t.fields(
            [
                ("end", s.end.value),
                ("reason", s.reason or "-"),
                ("frames", str(s.frames)),
                ("beam off at frame", "-" if s.beam_off_frame is None else str(s.beam_off_frame)),
                (
                    "processing p50, p99",
                    f"{number(s.processing_ms_p50)}, {number(s.processing_ms_p99)} ms",
                ),
                ("largest target displacement", _largest(frames.max_displacement_mm)),
                ("largest tumour displacement", _largest(frames.tumour_displacement_mm)),
                ("largest entry displacement", _largest(frames.entry_displacement_mm)),
                ("frames with the beam on", str(int(np.count_nonzero(frames.permit_on)))),
            ]
        )
    if record.events:
        t.section("Events")
        t.table(
            ["frame", "kind", "detail"],
            [
                [
                    "-" if e.frame is None else str(e.frame),
                    e.kind,
                    str(e.detail.get("message", "")),
                ]
                for e in record.events
            ],
            left=3,
        )
    if permits:
        t.section("Beam permit")
        t.table(
            ["time", "frame", "state", "reason"],
            [
                [
                    when(p.created_at),
                    "-" if p.frame is None else str(p.frame),
                    p.state.value,
                    p.reason,
                ]
                for p in permits
            ],
            left=4,
        )
    add_audit_section(t, audit or UNCHECKED)
    return t.render()
