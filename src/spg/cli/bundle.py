"""``spg bundle`` and ``spg survey``: bundle adjustment (§2.2) and control-frame survey (§6.2).

``spg bundle PROJECT.json [--json] [--report FILE]`` reads a project (docs/BUNDLE.md), runs
:func:`spg.geometry.bundle.adjust.adjust_bundle` and prints the Appendix-A style report, or one JSON
object with ``--json``; ``--report`` also writes the report to a file.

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
from spg.geometry.survey import VerticalAngle
from spg.outputs import write_private_text
from spg.report.bundle import format_report, result_to_json
from spg.report.survey import survey_report, survey_to_json
from spg.workflow.core_tasks import adjust_project, survey_files


def _write(path: Path, text: str) -> None:
    try:
        write_private_text(path, text)
    except OSError as exc:
        raise InputError(f"cannot write the report: {exc}", source=str(path)) from None


@app.command("bundle")
def bundle_command(
    project: Annotated[
        Path, typer.Argument(help="PROJECT.json: cameras, images, points, observations.")
    ],
    json_output: ReportJsonOption = False,
    report: ReportOption = None,
) -> None:
    """Adjust a bundle of images with additional parameters (§2.2); exit 1 if not converged."""
    result = adjust_project(project)
    text = format_report(result, f"BUNDLE ADJUSTMENT {project.name}")
    if report is not None:
        _write(report, text)
    if json_output:
        emit_json(result_to_json(result))
    else:
        console.print(text, end="", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(0 if result.converged else 1)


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
