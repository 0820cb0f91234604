"""The printable treatment report of one fraction: self-contained HTML (Jinja2, autoescaped).

For each field positioned in the fraction: the positioning result, every determination with
the correction sent to the chair (§8.4), and each monitoring run that followed (§8.5) with its
trace, events and beam-permit changes; then the patient, plan, fraction, room and operators,
and the audit status with the head hash to keep on paper (``docs/RECORDS.md``).  Print it from
a browser (or to PDF).  Nothing is computed here that the records do not hold.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import io
from collections.abc import Sequence

import numpy as np
from jinja2 import Environment, PackageLoader, StrictUndefined, select_autoescape
from matplotlib.backends.backend_agg import FigureCanvasAgg

from spg.report._text import number, when
from spg.report.plots import monitoring_figure
from spg.store import AuditReport, DeliveryRecord, FractionRecord, RecordStore
from spg.store.records import MonitoringRecord, PermitChangeRecord, PositioningRecord

__all__ = ["fraction_report_html"]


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
    fraction: FractionRecord = store.fraction(fraction_id)
    fields = []
    for delivery in fraction.deliveries:
        run = store.positioning(delivery.positioning_run_id)
        monitoring = []
        for mid in delivery.monitoring_ids:
            record = store.monitoring(mid)
            monitoring.append(
                _Monitoring(record, store.permit_changes(monitoring_id=mid), _plot(store, record))
            )
        fields.append(_Field(delivery, run, tuple(monitoring)))
    audit: AuditReport = store.verify()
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
        audit=audit,
        printed=printed or dt.datetime.now(dt.UTC),
        when=when,
        num=lambda v, digits=3: number(v, digits),
        vec=_vector,
    )
