"""Reports of the QA programme: one run as text or HTML, and a test's trend plot (docs/QA.md).

* :func:`qa_text_report` — a run as plain text: who, when, the room, every test's value against
  its tolerance, pass/fail, and any acknowledgement.
* :func:`qa_html_report` — the same as a self-contained HTML page (print it to PDF from a
  browser), with the trend plots embedded when given.
* :func:`qa_pdf_report` — the text report as an A4 PDF (:mod:`spg.report.pdf`).
* :func:`qa_trend_plot` — one test's values over time against its tolerance band (PNG, Agg
  canvas; no pyplot state), failed runs marked.
"""

from __future__ import annotations

import base64
import datetime as dt
import html
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from spg.config.qa import qa_status
from spg.errors import InputError
from spg.outputs import private_file
from spg.report._text import Text, number, when
from spg.report.audit import UNCHECKED, AuditStatus, add_audit_section, audit_html
from spg.report.pdf import write_text_pdf
from spg.store.write_qa import QAAcknowledgementRecord, QAResultRecord, QARunRecord

__all__ = ["qa_html_report", "qa_pdf_report", "qa_text_report", "qa_trend_plot"]

TrendPoint = tuple[dt.datetime, int, QAResultRecord]


def _value(r: QAResultRecord) -> str:
    digits = 0 if r.unit == "count" else (1 if r.unit == "ms" else 3)
    return number(r.value, digits)


def _verdict(r: QAResultRecord) -> str:
    return {"passed": "pass", "not run": "NOT RUN"}.get(qa_status(r.passed, r.detail), "FAIL")


def qa_pdf_report(
    run: QARunRecord,
    path: Path,
    acknowledgements: Sequence[QAAcknowledgementRecord] = (),
    audit: AuditStatus | None = None,
) -> Path:
    """Write the run's report as an A4 PDF (the text report's content, its audit status too)."""
    title = f"SPG {run.frequency} QA, run {run.id} ({run.room})"
    text = qa_text_report(run, acknowledgements, audit)
    return write_text_pdf(path, text, title=title, created=run.created_at)


def qa_text_report(
    run: QARunRecord,
    acknowledgements: Sequence[QAAcknowledgementRecord] = (),
    audit: AuditStatus | None = None,
) -> str:
    """The run as plain text, ending with the records' audit status (``audit``, from
    :func:`spg.report.audit.audit_status`; without it the report says it was not verified).
    """
    t = Text(f"SPG {run.frequency} QA, run {run.id}")
    t.fields(
        [
            ("room", run.room + (" (simulated)" if run.simulated else "")),
            ("when", when(run.created_at)),
            ("operator", run.operator),
            ("result", "PASSED" if run.passed else "FAILED"),
        ]
    )
    t.section("Tests")
    t.table(
        ["test", "value", "tolerance", "unit", "result"],
        [[r.name, _value(r), number(r.tolerance, 3), r.unit, _verdict(r)] for r in run.results],
    )
    t.section("Details")
    for r in run.results:
        t.line(f"{r.name}: {r.detail}")
    if acknowledgements:
        t.section("Acknowledged")
        for a in acknowledgements:
            t.line(f"{when(a.created_at)} by {a.physicist}: {a.reason}")
    elif not run.passed:
        t.section("Not acknowledged")
        t.line(f"a physicist must review this run: spg qa acknowledge {run.id} --reason …")
    add_audit_section(t, audit or UNCHECKED)
    return t.render()


def qa_html_report(
    run: QARunRecord,
    acknowledgements: Sequence[QAAcknowledgementRecord] = (),
    plots: Sequence[Path] = (),
    audit: AuditStatus | None = None,
) -> str:
    """The run as one self-contained HTML page (plots embedded as PNG data), ending with the
    records' audit status (as :func:`qa_text_report`).
    """
    e = html.escape
    rows = "\n".join(
        f'<tr class="{"pass" if r.passed else "fail"}"><td>{e(r.name)}</td>'
        f"<td>{e(_value(r))}</td><td>{e(number(r.tolerance, 3))}</td><td>{e(r.unit)}</td>"
        f"<td>{_verdict(r)}</td><td>{e(r.detail)}</td></tr>"
        for r in run.results
    )
    acks = "".join(
        f"<p>Acknowledged {e(when(a.created_at))} by {e(a.physicist)}: {e(a.reason)}</p>"
        for a in acknowledgements
    )
    if not acknowledgements and not run.passed:
        acks = '<p class="fail">Not acknowledged: a physicist must review this run.</p>'
    images = "".join(
        f'<figure><img alt="{e(p.stem)}" src="data:image/png;base64,'
        f'{base64.b64encode(p.read_bytes()).decode("ascii")}"></figure>'
        for p in plots
    )
    verdict = "PASSED" if run.passed else "FAILED"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>SPG {e(run.frequency)} QA, run {run.id}</title>
<style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:0.3em 0.6em;text-align:left}}
.fail{{color:#a00}}.pass{{color:#060}}</style></head>
<body><h1>SPG {e(run.frequency)} QA, run {run.id}: {verdict}</h1>
<p>Room {e(run.room)}{" (simulated)" if run.simulated else ""}, {e(when(run.created_at))},
operator {e(run.operator)}.</p>
<table><tr><th>test</th><th>value</th><th>tolerance</th><th>unit</th><th>result</th>
<th>detail</th></tr>
{rows}
</table>
{acks}
{images}
{audit_html(audit or UNCHECKED)}
</body></html>
"""


def qa_trend_plot(points: Sequence[TrendPoint], path: str | Path) -> Path:
    """One test's values over its runs against the tolerance band (PNG).

    Parameters
    ----------
    points : sequence of (datetime, run id, QAResultRecord)
        As :meth:`~spg.store.RecordStore.qa_trend` returns them (one test).
    path : path
        A ``.png`` file.

    Raises
    ------
    InputError
        No points, points of more than one test, or not a ``.png`` path.
    """
    out = Path(path)
    if out.suffix.lower() != ".png":
        raise InputError("plots are written as PNG: give a .png file", source=str(out))
    if not points:
        raise InputError("no stored results of this test to plot", field="NAME")
    names = {p[2].name for p in points}
    if len(names) != 1:
        raise InputError(f"points of several tests: {', '.join(sorted(names))}", field="points")
    name = names.pop()
    unit = points[-1][2].unit
    # numpy's datetime64 has no time zone: the record times (aware, UTC) go in as naive UTC.
    times = np.array(
        [p[0].astimezone(dt.UTC).replace(tzinfo=None) for p in points], dtype="datetime64[us]"
    )
    values = np.array([np.nan if p[2].value is None else p[2].value for p in points])
    limits = np.array([p[2].tolerance for p in points])
    failed = np.array([not p[2].passed for p in points])
    fig = Figure(figsize=(7.0, 3.6))
    ax = fig.add_subplot(1, 1, 1)
    low = min(0.0, float(np.nanmin(values)) if np.isfinite(values).any() else 0.0)
    ax.fill_between(times, low, limits, step="mid", color="#cfe8cf", label="within tolerance")
    ax.plot(times, limits, color="#2a7a2a", drawstyle="steps-mid", lw=1.0, label="tolerance")
    ax.plot(times, values, "o-", color="#1f4e9c", ms=4, lw=1.0, label=name)
    if failed.any():
        ax.plot(
            times[failed],
            values[failed],
            "x",
            color="#b00000",
            ms=9,
            mew=2,
            label="failed",
        )
    ax.set_ylabel(f"{name} ({unit})")
    ax.set_xlabel("run time (UTC)")
    ax.set_title(f"QA trend: {name} over {len(points)} run(s)")
    ax.legend(loc="best", fontsize=8)
    fig.autofmt_xdate()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    with private_file(out, "wb") as handle:
        fig.savefig(handle, format="png", dpi=110)
    return out
