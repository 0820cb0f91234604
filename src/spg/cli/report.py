"""``spg report …``: thesis-style reports and plots from the records database.

``spg report calibration ID``, ``calibration-check [ID]``, ``system-check [ID]``,
``positioning ID`` (the scan → beam transformation), ``monitoring ID [--plot PNG]`` print plain
text (or write it with ``--out``), ending with the records' audit status, verified as the report
is made (:mod:`spg.report.audit`: the head entry and hash when the chain verifies — kept on
paper, it lets ``spg audit verify --head`` prove nothing was removed since — else "BROKEN" and
no hash);
``spg report session ID --out FILE.html`` writes the printable treatment report of one fraction;
``spg report residuals --out PNG [ID …]`` plots the residual
vectors of calibrations (default: the latest accepted calibration of every camera).  The
database is only read.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, TypeVar

import typer

from spg.cli._options import DbOption
from spg.cli.app import app
from spg.errors import InputError

# The records (SQLAlchemy) and the plots (matplotlib) load inside the command that needs them.
if TYPE_CHECKING:
    from spg.store import CalibrationRecord, RecordStore

report_app = typer.Typer(
    name="report",
    help="Thesis-style reports and plots of the recorded calibrations, checks, positioning and "
    "monitoring.",
    no_args_is_help=True,
)
app.add_typer(report_app, name="report")

OutOption = Annotated[
    Path | None, typer.Option("--out", help="Write the report to this file.", dir_okay=False)
]


CheckIdArgument = Annotated[int | None, typer.Argument(help="Check id (default: the latest).")]

R = TypeVar("R")


def _chosen(record: R | None, what: str) -> R:
    """The record asked for, or an InputError when the records hold none (no id given)."""
    if record is None:
        raise InputError(f"the records hold no {what}", field="check_id")
    return record


def _store(db: str | None) -> RecordStore:
    from spg.store import RecordStore, default_database

    return RecordStore.open(
        db if db is not None else default_database(), create=False, migrate=False
    )


def _emit(text: str, out: Path | None) -> None:
    from spg.outputs import write_private_text

    if out is None:
        typer.echo(text, nl=False)
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    write_private_text(out, text)
    typer.echo(f"wrote {out}")


@report_app.command("calibration")
def calibration_command(
    calibration_id: Annotated[int, typer.Argument(help="Calibration id.")],
    db: DbOption = None,
    out: OutOption = None,
) -> None:
    """One DLT calibration: parameters, orientation, residuals, σ̂0 (§8.1.5, Appendix B)."""
    from spg.report import calibration_report
    from spg.report.audit import audit_status

    with _store(db) as store:
        text = calibration_report(store.calibration(calibration_id), audit_status(store))
    _emit(text, out)


@report_app.command("calibration-check")
def calibration_check_command(
    check_id: CheckIdArgument = None, db: DbOption = None, out: OutOption = None
) -> None:
    """The control targets re-intersected from every camera (§8.1.5, Fig. 9.4)."""
    from spg.report import calibration_check_report
    from spg.report.audit import audit_status

    with _store(db) as store:
        record = _chosen(
            store.calibration_check(check_id)
            if check_id is not None
            else store.latest_calibration_check(),
            "calibration check",
        )
        cals = {i: store.calibration(i) for i in record.calibration_ids}
        text = calibration_check_report(record, cals, audit_status(store))
    _emit(text, out)


@report_app.command("system-check")
def system_check_command(
    check_id: CheckIdArgument = None, db: DbOption = None, out: OutOption = None
) -> None:
    """The chair targets at chair zero against their survey (§8.3)."""
    from spg.report import system_check_report
    from spg.report.audit import audit_status

    with _store(db) as store:
        record = _chosen(
            store.system_check(check_id) if check_id is not None else store.latest_system_check(),
            "system check",
        )
        text = system_check_report(record, audit_status(store))
    _emit(text, out)


@report_app.command("positioning")
def positioning_command(
    run_id: Annotated[int, typer.Argument(help="Positioning run id.")],
    db: DbOption = None,
    out: OutOption = None,
) -> None:
    """The scan → beam transformation of every determination, the moves and λ (§8.4)."""
    from spg.report.runs import positioning_run_report

    with _store(db) as store:
        text = positioning_run_report(store, run_id)
    _emit(text, out)


@report_app.command("monitoring")
def monitoring_command(
    monitoring_id: Annotated[int, typer.Argument(help="Monitoring run id.")],
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Also write the trace as a PNG.", dir_okay=False)
    ] = None,
    db: DbOption = None,
    out: OutOption = None,
) -> None:
    """A monitoring run: end, processing times, events, permit changes (§8.5)."""
    from spg.report.runs import monitoring_run_report

    with _store(db) as store:
        text = monitoring_run_report(store, monitoring_id, plot=plot)
    _emit(text, out)
    if plot is not None:
        typer.echo(f"wrote {plot}")


@report_app.command("session")
def session_command(
    session_id: Annotated[
        int, typer.Argument(help="Session (fraction) id, as `spg records list sessions` shows.")
    ],
    out: Annotated[
        Path,
        typer.Option("--out", help="The file to write: .pdf, or .html (print it from a browser)."),
    ],
    db: DbOption = None,
) -> None:
    """The printable treatment report of one fraction: positioning, corrections (incl. IEC
    61217), monitoring trace and events, operators and the audit status (PDF or HTML).
    """
    from spg.outputs import write_private_text
    from spg.report import fraction_report_html, fraction_report_pdf

    suffix = out.suffix.lower()
    if suffix not in (".html", ".htm", ".pdf"):
        raise InputError(
            "the treatment report is written as PDF or HTML: give a .pdf or .html file",
            field="--out",
        )
    with _store(db) as store:
        if suffix == ".pdf":
            fraction_report_pdf(store, session_id, out)
        else:
            page = fraction_report_html(store, session_id)
            out.parent.mkdir(parents=True, exist_ok=True)
            write_private_text(out, page)
    typer.echo(f"wrote {out}")


@report_app.command("residuals")
def residuals_command(
    out: Annotated[Path, typer.Option("--out", help="The PNG to write.", dir_okay=False)],
    calibration_ids: Annotated[
        list[int] | None,
        typer.Argument(help="Calibration ids (default: the latest accepted of every camera)."),
    ] = None,
    db: DbOption = None,
) -> None:
    """Residual vectors of calibrations, one panel per camera (as Fig. 9.4, 9.7)."""
    from spg.report import residual_plot

    with _store(db) as store:
        if calibration_ids:
            cals = [store.calibration(i) for i in calibration_ids]
        else:
            latest: dict[str, CalibrationRecord] = {}
            for cal in store.calibrations(accepted_only=True):
                latest[cal.camera] = cal
            cals = [latest[k] for k in sorted(latest)]
        if not cals:
            raise InputError("the records hold no accepted calibration", field="calibration_ids")
        residual_plot(cals, out)
    typer.echo(f"wrote {out}")
