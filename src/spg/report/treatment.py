"""The printable treatment report of one fraction: self-contained HTML (Jinja2, autoescaped)
or PDF (:mod:`spg.report.pdf`, the same content as text pages and the traces as figures).

For each field positioned in the fraction: the positioning result, every determination with
the correction sent to the chair (§8.4), and each monitoring run that followed (§8.5) with its
trace, events and beam-permit changes; then the patient, plan, fraction, room and operators,
and the audit status with the head hash to keep on paper (``docs/RECORDS.md``).  Print it from
a browser, or write the PDF.  Nothing is computed here that the records do not hold.  Every
correction is given both as SPG's chair move and in IEC 61217 table-top terms when recorded.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape
from matplotlib.backends.backend_agg import FigureCanvasAgg

from spg.report._text import Text, number, when
from spg.report.audit import add_audit_section, audit_html, audit_status
from spg.report.pdf import write_text_pdf
from spg.report.plots import monitoring_figure
from spg.store import DeliveryRecord, FractionRecord, RecordStore
from spg.store.records import MonitoringRecord, PermitChangeRecord, PositioningRecord

__all__ = ["fraction_report_html", "fraction_report_pdf", "fraction_report_text"]


@dataclasses.dataclass(frozen=True)
class _Monitoring:
    record: MonitoringRecord
    permits: Sequence[PermitChangeRecord]
    plot: str | None  # base64 PNG


@dataclasses.dataclass(frozen=True)
class _Field:
    delivery: DeliveryRecord
    run: PositioningRecord
    monitoring: Sequence[_Monitoring]


def _vector(v: np.ndarray | None) -> str:
    return "-" if v is None else ", ".join(number(float(c), 2, signed=True) for c in v)


def _plot(store: RecordStore, record: MonitoringRecord) -> str | None:
    frames = store.frames(record.id)
    if len(frames) == 0:
        return None
    beam_off = None if record.summary is None else record.summary.beam_off_frame
    fig = monitoring_figure(
        frames, record.tolerance_mm, beam_off_frame=beam_off, title=f"Monitoring run {record.id}"
    )
    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _gather(
    store: RecordStore, fraction_id: int, *, plots: bool = True
) -> tuple[FractionRecord, list[_Field]]:
    """The fraction and its fields (positioning and monitoring records)."""
    fraction: FractionRecord = store.fraction(fraction_id)
    fields = []
    for delivery in fraction.deliveries:
        run = store.positioning(delivery.positioning_run_id)
        monitoring = []
        for mid in delivery.monitoring_ids:
            record = store.monitoring(mid)
            monitoring.append(
                _Monitoring(
                    record,
                    store.permit_changes(monitoring_id=mid),
                    _plot(store, record) if plots else None,
                )
            )
        fields.append(_Field(delivery, run, tuple(monitoring)))
    return fraction, fields


def fraction_report_html(
    store: RecordStore, fraction_id: int, *, printed: dt.datetime | None = None
) -> str:
    """The treatment report of fraction ``fraction_id`` as one self-contained HTML page.

    Parameters
    ----------
    store : RecordStore
    fraction_id : int
        A fraction (session) id, as ``spg records list sessions`` shows.
    printed : datetime, optional
        The time printed on the report (default: now).

    Returns
    -------
    str
        HTML5 with the styles and the monitoring plots (PNG) embedded.

    Raises
    ------
    InputError
        An unknown fraction.
    """
    fraction, fields = _gather(store, fraction_id)
    env = Environment(
        loader=PackageLoader("spg.report", "templates"),
        autoescape=select_autoescape(["html", "j2"]),
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    template = env.get_template("fraction.html.j2")
    return template.render(
        f=fraction,
        plan_source=store.plan(fraction.plan_id).source,
        fields=fields,
        audit=audit_html(audit_status(store)),
        printed=printed or dt.datetime.now(dt.UTC),
        when=when,
        num=lambda v, digits=3: number(v, digits),
        vec=_vector,
        iec=lambda move: "-" if move is None else _iec(move),
    )


def _iec(c: Mapping[str, float]) -> str:
    return (
        f"lat {number(c['lateral_mm'], 2, signed=True)}, "
        f"lng {number(c['longitudinal_mm'], 2, signed=True)}, "
        f"vrt {number(c['vertical_mm'], 2, signed=True)} mm; "
        f"pitch {number(c['pitch_deg'], 3, signed=True)}, "
        f"roll {number(c['roll_deg'], 3, signed=True)}, "
        f"rot {number(c['rotation_deg'], 3, signed=True)} deg "
        f"(gantry {c['beam_line_gantry_deg']:g})"
    )


def fraction_report_text(
    store: RecordStore, fraction_id: int, *, printed: dt.datetime | None = None
) -> str:
    """The treatment report of fraction ``fraction_id`` as plain text (the PDF's pages).

    Raises
    ------
    InputError
        An unknown fraction.
    """
    f, fields = _gather(store, fraction_id, plots=False)
    return _text(store, f, fields, printed)


def _text(
    store: RecordStore, f: FractionRecord, fields: Sequence[_Field], printed: dt.datetime | None
) -> str:
    """The text report of a gathered fraction (:func:`_gather`)."""
    t = Text(f"Treatment report - fraction {f.number}")
    t.fields(
        [
            ("patient", f.patient),
            ("plan", f"{f.plan_id} ({store.plan(f.plan_id).source})"),
            ("fraction", f"{f.number} (session {f.id})"),
            ("room", f.room),
            ("started", when(f.created_at)),
            ("operator", f.operator),
            ("fields", ", ".join(d.delivery.field for d in fields) or "none positioned"),
        ]
    )
    for d in fields:
        run = d.run
        t.section(f"Field {d.delivery.field} - positioning run {run.id}")
        pairs = [
            ("operator", d.delivery.operator),
            ("started", when(run.created_at)),
            ("tolerances", f"{number(run.tolerance_mm, 2)} mm, {number(run.tolerance_deg, 2)} deg"),
        ]
        if run.result is not None:
            r = run.result
            reason = f": {r.reason}" if r.reason else ""
            pairs += [
                ("result", f"{r.outcome.value}{reason}"),
                ("tumour from isocentre", f"{number(r.tumour_error_mm)} mm"),
                ("entry point from beam axis", f"{number(r.entry_axis_error_deg)} deg"),
                ("collimator angle lambda", f"{number(r.collimator_deg, 2)} deg"),
            ]
        else:
            pairs.append(("result", "NOT FINISHED (no result recorded)"))
        t.fields(pairs)
        t.line("Determinations and corrections (8.4):")
        t.table(
            ["#", "sigma0 mm", "tumour mm", "axis deg", "within", "move X, Y, Z mm", "alpha",
             "beta"],
            [
                [str(it.number), number(it.transform_sigma0_mm), number(it.tumour_error_mm),
                 number(it.entry_axis_error_deg), "yes" if it.within_tolerance else "no",
                 _vector(it.move_translation_mm), number(it.move_alpha_deg, 2),
                 number(it.move_beta_deg, 2)]
                for it in run.iterations
            ],
        )  # fmt: skip
        for it in run.iterations:
            if it.move_iec61217 is not None:
                t.line(f"  move {it.number} in IEC 61217 table-top terms: {_iec(it.move_iec61217)}")
        for m in d.monitoring:
            rec = m.record
            t.line()
            t.line(f"Monitoring run {rec.id} (8.5):")
            if rec.summary is None:
                t.line("  MONITORING DID NOT FINISH: no summary recorded - this run cannot be "
                       "trusted as complete.")  # fmt: skip
            else:
                s = rec.summary
                off = "" if s.beam_off_frame is None else f", beam off at frame {s.beam_off_frame}"
                t.fields(
                    [
                        ("end", s.end.value + (f": {s.reason}" if s.reason else "")),
                        ("frames", f"{s.frames}{off}"),
                        ("largest displacement", f"{number(s.max_displacement_mm)} mm "
                         f"(tolerance {number(rec.tolerance_mm, 2)} mm)"),
                        ("processing p50 / p99", f"{number(s.processing_ms_p50, 2)} / "
                         f"{number(s.processing_ms_p99, 2)} ms"),
                    ]
                )  # fmt: skip
            t.table(
                ["time", "frame", "event", "detail"],
                [[when(e.created_at), "-" if e.frame is None else str(e.frame), e.kind,
                  str(e.detail)] for e in rec.events] or [["-", "-", "no events", ""]],
                left=4,
            )  # fmt: skip
            t.table(
                ["time", "frame", "beam permit", "reason"],
                [[when(p.created_at), "-" if p.frame is None else str(p.frame), p.state.value,
                  p.reason] for p in m.permits],
                left=4,
            )  # fmt: skip
        if not d.monitoring:
            t.line("No monitoring recorded for this field.")
    add_audit_section(t, audit_status(store))
    t.fields([("printed", when(printed or dt.datetime.now(dt.UTC)))])
    t.line()
    t.line()
    t.line("Operator: ______________________        Physicist: ______________________")
    return t.render()


def fraction_report_pdf(
    store: RecordStore, fraction_id: int, path: Path, *, printed: dt.datetime | None = None
) -> Path:
    """Write the treatment report of fraction ``fraction_id`` as PDF (text, then the traces).

    Raises
    ------
    InputError
        An unknown fraction.
    """
    f, fields = _gather(store, fraction_id, plots=False)  # once, for the text and the figures
    text = _text(store, f, fields, printed)
    figures = []
    for d in fields:
        for m in d.monitoring:
            frames = store.frames(m.record.id)
            if len(frames):
                off = None if m.record.summary is None else m.record.summary.beam_off_frame
                figures.append(
                    monitoring_figure(frames, m.record.tolerance_mm, beam_off_frame=off,
                                      title=f"Monitoring run {m.record.id}")
                )  # fmt: skip
    title = f"SPG treatment report, patient {f.patient}, fraction {f.number}"
    return write_text_pdf(path, text, title=title, figures=figures, created=printed)
