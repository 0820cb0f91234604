"""``spg bundle`` and ``spg survey``: bundle adjustment (§2.2) and control-frame survey (§6.2).

``spg bundle PROJECT.json [--json] [--report FILE]`` reads a project (docs/BUNDLE.md), runs
:func:`spg.geometry.bundle.adjust.adjust_bundle` and prints the Appendix-A style report, or one JSON
object with ``--json``; ``--report`` also writes the report to a file.

``spg bundle --bal FILE [--json] [--out FILE]`` adjusts a "Bundle Adjustment in the Large" problem
(:mod:`spg.formats.bal`, :func:`spg.geometry.bundle.bal_adjust.adjust_bal`), prints the initial
and final cost, the RMS reprojection error, the iterations and the time, and writes the adjusted
problem in BAL format with ``--out``.

``spg survey STATIONS OBSERVATIONS [--json] [--report FILE]`` reads the theodolite files
(:mod:`spg.formats.survey`) and runs :func:`spg.geometry.survey.adjust_survey`.

Exit status 0 when the adjustment converged, 1 when it did not (the result is still printed),
2 for bad input or a datum defect (the message names what is missing).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from spg.cli._options import ReportJsonOption, ReportOption
from spg.cli._render import console, emit_json
from spg.cli.app import app
from spg.errors import InputError
from spg.geometry.choices import VerticalAngle


def _write(path: Path, text: str) -> None:
    from spg.outputs import write_private_text

    try:
        write_private_text(path, text)
    except OSError as exc:
        raise InputError(f"cannot write the report: {exc}", source=str(path)) from None


@app.command("bundle")
def bundle_command(
    project: Annotated[
        Path | None,
        typer.Argument(help="PROJECT.json: cameras, images, points, observations."),
    ] = None,
    bal: Annotated[
        Path | None,
        typer.Option(
            "--bal",
            help="Adjust this 'Bundle Adjustment in the Large' problem file instead of a project.",
            dir_okay=False,
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="With --bal: write the adjusted problem (BAL format) here.",
            dir_okay=False,
        ),
    ] = None,
    json_output: ReportJsonOption = False,
    report: ReportOption = None,
) -> None:
    """Adjust a bundle of images with additional parameters (§2.2); exit 1 if not converged."""
    from spg.report.bundle import format_report, result_to_json
    from spg.workflow.core_tasks import adjust_project

    if (project is None) == (bal is None):
        raise InputError("give either PROJECT.json or --bal FILE (one of them)", field="PROJECT")
    if bal is not None:
        _bal(bal, out, json_output, report)
        return
    if out is not None:
        raise InputError("--out writes a BAL problem: it needs --bal FILE", field="--out")
    assert project is not None
    result = adjust_project(project)
    text = format_report(result, f"BUNDLE ADJUSTMENT {project.name}")
    if report is not None:
        _write(report, text)
    if json_output:
        emit_json(result_to_json(result))
    else:
        console.print(text, end="", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(0 if result.converged else 1)


def _bal(path: Path, out: Path | None, json_output: bool, report: Path | None) -> None:
    from spg.report.bal import bal_report, bal_to_json
    from spg.workflow.core_tasks import adjust_bal_file

    run = adjust_bal_file(path, out)
    text = bal_report(run.result, run.seconds, path.name)
    if report is not None:
        _write(report, text)
    if json_output:
        emit_json(bal_to_json(run.result, run.seconds, str(path)))
    else:
        console.print(text, end="", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(0 if run.result.converged else 1)


@app.command("survey")
def survey_command(
    stations: Annotated[Path, typer.Argument(help="STATIONS: name X Y Z (mm).")],
    observations: Annotated[
        Path, typer.Argument(help="OBSERVATIONS: station target Hz V (degrees).")
    ],
    vertical: Annotated[
        VerticalAngle,
        typer.Option("--vertical", help="How the vertical angles are counted."),
    ] = VerticalAngle.ZENITH,
    control: Annotated[
        Path | None,
        typer.Option("--control", help="Targets of known position: id X Y Z (mm).", dir_okay=False),
    ] = None,
    max_off_axis: Annotated[
        float,
        typer.Option(
            "--max-off-axis",
            help="Directions further off a fictitious image's axis "
            "(degrees) only orient the station.",
        ),
    ] = 30.0,
    json_output: ReportJsonOption = False,
    report: ReportOption = None,
) -> None:
    """Coordinate targets from theodolite angles by fictitious images (§6.2)."""
    from spg.report.survey import survey_report, survey_to_json
    from spg.workflow.core_tasks import survey_files

    result = survey_files(
        stations, observations, vertical=vertical, control=control, max_off_axis_deg=max_off_axis
    )
    text = survey_report(result)
    if report is not None:
        _write(report, text)
    if json_output:
        emit_json(survey_to_json(result))
    else:
        console.print(text, end="", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(0 if result.bundle.converged else 1)
