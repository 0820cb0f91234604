"""``spg qa``: the QA programme on the command line (docs/QA.md).

``spg qa daily|monthly|annual [--test NAME …] [--json] [--sim-defect NAME …] [--report DIR]``
runs the tests of a frequency in the configured room (simulated by default) and records the run;
``spg qa list`` lists the tests; ``spg qa trend NAME --plot FILE`` plots a test over its runs;
``spg qa acknowledge RUN --reason TEXT`` records a physicist's review of a failed run;
``spg qa report RUN --out FILE`` writes a run's report (``.txt``, ``.html`` or ``.pdf``).

Exit status: 0 every test passed; 1 a test failed; 2 bad input or a refusal.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from spg.cli._operator import TerminalOperator, parse_numbers
from spg.cli._options import CalibrationsOption, ConfigOption, DbOption, SeedOption, YesOption
from spg.cli._render import console, emit_json, err_console
from spg.cli._stage import announce, warn_failed_daily_qa
from spg.cli.app import app
from spg.errors import InputError

# The room, the records and the tests load SQLAlchemy, OpenCV, matplotlib …: inside the commands.
if TYPE_CHECKING:
    from spg.report.audit import AuditStatus
    from spg.store import RecordStore
    from spg.workflow.operator import Entry
    from spg.workflow.qa.types import Frequency, QARun, QATest

#: The values of :class:`spg.workflow.qa.types.Frequency`, one command each (a test checks).
FREQUENCIES = ("daily", "monthly", "annual")

qa_app = typer.Typer(
    help="The QA programme: daily, monthly and annual tests, trends and reports (docs/QA.md).",
    no_args_is_help=True,
)
app.add_typer(qa_app, name="qa")

TestOption = Annotated[
    list[str] | None, typer.Option("--test", help="Run only this test (repeatable).")
]
DefectOption = Annotated[
    list[str] | None,
    typer.Option(
        "--sim-defect",
        help="Build a defect into the simulated room (repeatable): camera-bump, "
        "scaled-control-frame, slow-relay, chair-overshoot, frame-latency.",
    ),
]
ReportOption = Annotated[
    Path | None,
    typer.Option("--report", help="Write qa-RUN.txt, qa-RUN.html and qa-RUN.pdf into this "
                 "directory.", file_okay=False),
]  # fmt: skip
OperatorOption = Annotated[str, typer.Option("--operator", help="Who runs the QA (recorded).")]
OffsetOption = Annotated[
    str | None,
    typer.Option("--measured-offset", help="End to end in a configured room: the hidden target's "
                 "offset from the isocentre measured independently of SPG (film, portal or CBCT "
                 "image), 'X Y Z' mm in the beam frame; recorded with --operator as who entered "
                 "it. Without it the physicist is prompted on a terminal."),
]  # fmt: skip
JsonOption = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]


def _database(db: str | None) -> Path | str:
    from spg.store import default_database

    return db if db is not None else default_database()


def _run(
    frequency: Frequency,
    config: Path | None,
    db: str | None,
    calibrations: Path | None,
    seed: int,
    tests: list[str] | None,
    defects: list[str] | None,
    report: Path | None,
    operator: str,
    json_output: bool,
    yes: bool = False,
    measured_offset: str | None = None,
) -> None:
    from spg.assembly.rooms import open_stage
    from spg.config import load_config
    from spg.report.audit import audit_json, audit_line, audit_status
    from spg.workflow.qa.runner import run_qa

    room_config = load_config(config)
    entries = _entries(measured_offset)
    with open_stage(
        room_config, db=db, calibrations=calibrations, seed=seed, operator=operator
    ) as stage:
        env = stage.room.qa_environment(defects or [])
        if not room_config.simulated:
            # The physicist places the phantom, mounts the control frame and confirms the
            # chair's trajectory; in the simulated room the simulator does it.
            stage.context.asks = TerminalOperator(yes=yes, simulated=False, values=entries)
        store = stage.context.store
        announce(stage.notes)  # on standard error: the JSON on standard output stays clean
        if not json_output:
            warn_failed_daily_qa(store)

        def progress(test: QATest, result: object) -> None:
            if not json_output:
                err_console.print(f"  {test.name} done", soft_wrap=True)

        run = run_qa(
            stage.context, env, frequency, tests=tests or [], tolerances=room_config.qa,
            progress=progress,
        )  # fmt: skip
        audit = audit_status(store)
        written = _write_report(store, run.run_id, report, audit) if report is not None else []
    if json_output:
        reports = [str(p) for p in written]
        emit_json(run.to_json() | {"reports": reports, "audit": audit_json(audit)})
    else:
        _print(run)
        console.print(audit_line(audit), soft_wrap=True, markup=False)
        for path in written:
            console.print(f"report: {path}")
    raise typer.Exit(0 if run.passed else 1)


def _entries(measured_offset: str | None) -> dict[Entry, tuple[float, ...]]:
    from spg.workflow.operator import Entry

    if measured_offset is None:
        return {}
    entry = Entry.HIDDEN_TARGET_OFFSET
    try:
        return {entry: parse_numbers(measured_offset, entry.size)}
    except ValueError as exc:
        raise InputError(str(exc), field="--measured-offset") from None


def _write_report(
    store: RecordStore, run_id: int, directory: Path, audit: AuditStatus
) -> list[Path]:
    from spg.outputs import write_private_text
    from spg.report.qa import qa_html_report, qa_pdf_report, qa_text_report

    directory.mkdir(parents=True, exist_ok=True)
    record = store.qa_run(run_id)
    acks = store.qa_acknowledgements(run_id)
    text_path = directory / f"qa-{run_id}.txt"
    write_private_text(text_path, qa_text_report(record, acks, audit))
    html_path = directory / f"qa-{run_id}.html"
    write_private_text(html_path, qa_html_report(record, acks, audit=audit))
    pdf_path = qa_pdf_report(record, directory / f"qa-{run_id}.pdf", acks, audit)
    return [text_path, html_path, pdf_path]


def _print(run: QARun) -> None:
    from rich.table import Table

    table = Table(title=f"{run.frequency.value} QA, run {run.run_id} ({run.room})")
    for column in ("test", "value", "tolerance", "unit", "result", "detail"):
        table.add_column(column)
    for r in run.results:
        value = "-" if r.value is None else f"{r.value:.3f}"
        verdict = {"passed": "[green]pass[/green]", "not run": "[yellow]NOT RUN[/yellow]"}.get(
            r.status, "[red]FAIL[/red]"
        )
        table.add_row(r.name, value, f"{r.tolerance:g}", r.unit, verdict, r.detail)
    console.print(table)
    if run.passed:
        console.print(f"{run.frequency.value} QA [green]passed[/green].")
    else:
        console.print(
            f"{run.frequency.value} QA [red]FAILED[/red]: {', '.join(run.failed)}. A physicist "
            f"must review it: spg qa acknowledge {run.run_id} --reason …",
            soft_wrap=True,
        )


def _command(frequency: str) -> None:
    def command(
        config: ConfigOption = None,
        db: DbOption = None,
        calibrations: CalibrationsOption = None,
        seed: SeedOption = 0,
        test: TestOption = None,
        sim_defect: DefectOption = None,
        report: ReportOption = None,
        operator: OperatorOption = "spg command line",
        json_output: JsonOption = False,
        yes: YesOption = False,
        measured_offset: OffsetOption = None,
    ) -> None:
        from spg.workflow.qa.types import Frequency

        _run(Frequency(frequency), config, db, calibrations, seed, test, sim_defect, report,
             operator, json_output, yes, measured_offset)  # fmt: skip

    command.__doc__ = f"Run the {frequency} QA tests (spg qa list names them) and record the run."
    qa_app.command(frequency)(command)


for _frequency in FREQUENCIES:
    _command(_frequency)


@qa_app.command("list")
def list_command(json_output: JsonOption = False) -> None:
    """List the QA tests with their frequency and source."""
    from rich.table import Table

    from spg.workflow.qa.runner import TESTS

    if json_output:
        emit_json(
            {
                "tests": [
                    {"name": t.name, "frequency": t.frequency.value, "summary": t.summary,
                     "source": t.source}
                    for t in TESTS
                ]
            }
        )  # fmt: skip
        return
    table = Table(title="QA tests (docs/QA.md)")
    for column in ("test", "frequency", "checks", "source"):
        table.add_column(column)
    for t in TESTS:
        table.add_row(t.name, t.frequency.value, t.summary, t.source)
    console.print(table)


@qa_app.command("trend")
def trend_command(
    name: Annotated[str, typer.Argument(help="The test (spg qa list).")],
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write the trend plot (PNG).", dir_okay=False)
    ] = None,
    db: DbOption = None,
    json_output: JsonOption = False,
) -> None:
    """A test's values over its runs, against the tolerance band."""
    from rich.table import Table

    from spg.store import RecordStore
    from spg.workflow.qa.runner import find_test

    find_test(name)
    with RecordStore.open(_database(db), create=False) as store:
        points = store.qa_trend(name)
    if not points:
        raise InputError(f"no stored result of QA test {name!r}", field="NAME")
    written = None
    if plot is not None:
        from spg.report.qa import qa_trend_plot  # matplotlib: only for a plot

        written = qa_trend_plot(points, plot)
    if json_output:
        emit_json(
            {
                "name": name,
                "plot": None if written is None else str(written),
                "runs": [
                    {"run_id": run_id, "at": at.isoformat(), "passed": r.passed,
                     "value": r.value, "tolerance": r.tolerance, "unit": r.unit}
                    for at, run_id, r in points
                ],
            }
        )  # fmt: skip
        return
    table = Table(title=f"QA trend: {name}")
    for column in ("run", "when", "value", "tolerance", "result"):
        table.add_column(column)
    for at, run_id, r in points:
        value = "-" if r.value is None else f"{r.value:.3f}"
        table.add_row(
            str(run_id), f"{at:%Y-%m-%d %H:%M}", value, f"{r.tolerance:g} {r.unit}",
            "pass" if r.passed else "FAIL",
        )  # fmt: skip
    console.print(table)
    if written is not None:
        console.print(f"plot: {written}")


@qa_app.command("acknowledge")
def acknowledge_command(
    run: Annotated[int, typer.Argument(help="The failed QA run.")],
    reason: Annotated[str, typer.Option("--reason", help="What was found and done (recorded).")],
    physicist: Annotated[
        str, typer.Option("--physicist", help="Who reviewed the run (recorded).")
    ] = "physicist",
    db: DbOption = None,
) -> None:
    """Record a physicist's review of a failed QA run: the stages stop warning about it."""
    from spg.store import RecordStore

    if not reason.strip():
        raise InputError("an acknowledgement needs a reason", field="--reason")
    with RecordStore.open(_database(db), create=False) as store:
        ack = store.acknowledge_qa(run, physicist=physicist, reason=reason)
    console.print(f"QA run {run} acknowledged by {physicist} (acknowledgement {ack}).")


@qa_app.command("report")
def report_command(
    run: Annotated[int, typer.Argument(help="The QA run.")],
    out: Annotated[Path, typer.Option("--out", help="A .txt, .html or .pdf file.", dir_okay=False)],
    db: DbOption = None,
) -> None:
    """Write a QA run's report as text, HTML or PDF, ending with the records' audit status."""
    from spg.outputs import write_private_text
    from spg.report.audit import audit_status
    from spg.report.qa import qa_html_report, qa_pdf_report, qa_text_report
    from spg.store import RecordStore

    suffix = out.suffix.lower()
    if suffix not in (".txt", ".html", ".pdf"):
        raise InputError("give a .txt, .html or .pdf file", source=str(out), field="--out")
    with RecordStore.open(_database(db), create=False) as store:
        record = store.qa_run(run)
        acks = store.qa_acknowledgements(run)
        audit = audit_status(store)
    if suffix == ".pdf":
        qa_pdf_report(record, out, acks, audit)
        console.print(f"report: {out}")
        return
    if suffix == ".txt":
        body = qa_text_report(record, acks, audit)
    else:
        body = qa_html_report(record, acks, audit=audit)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_private_text(out, body)
    console.print(f"report: {out}")
