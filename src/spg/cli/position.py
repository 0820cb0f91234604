"""``spg position``: identify the reference targets and align the patient (thesis §8.4).

Opens the configured room (``--config``), continues the recorded session (``--db``) and runs the
positioning stage with the patient's plan.  Exit status: 0 aligned, 1 not aligned or the
identification not confirmed, 2 refused or bad input.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from spg.cli._progress import steps
from spg.cli._render import console, emit_json, err_console
from spg.cli._stage import (
    CalibrationsOption,
    ConfigOption,
    DbOption,
    JsonOption,
    OperatorOption,
    SeedOption,
    num,
    stage_context,
)
from spg.cli.app import app
from spg.errors import InputError

if TYPE_CHECKING:  # the workflow loads SQLAlchemy, OpenCV, SciPy: only when the stage runs
    from spg.workflow.determination import PositioningIteration
    from spg.workflow.positioning import PositioningResult
    from spg.workflow.references import ReferenceIdentification


def _parse_names(items: list[str]) -> dict[str, dict[int, str]]:
    naming: dict[str, dict[int, str]] = {}
    for item in items:
        camera, _, rest = item.partition(":")
        detection, _, target = rest.partition("=")
        if not (camera and detection.strip().isdigit() and target):
            raise InputError(f"expected CAMERA:DETECTION=ID, got {item!r}", field="--name")
        naming.setdefault(camera, {})[int(detection)] = target
    return naming


def _print_identification(ident: ReferenceIdentification) -> None:
    from rich.table import Table

    table = Table(title=f"Reference targets ({ident.mode.value} identification, §8.4.1)")
    table.add_column("id")
    for cam in ident.cameras:
        table.add_column(f"{cam} detection", justify="right")
    for column in ("X mm", "Y mm", "Z mm"):
        table.add_column(column, justify="right")
    for k, target in enumerate(ident.ids):
        cells = [str(ident.detections[cam][k]) for cam in ident.cameras]
        x, y, z = ident.points_beam_mm[k]
        table.add_row(target, *cells, num(x, 2), num(y, 2), num(z, 2))
    console.print(table)
    if ident.missing:
        console.print(f"Not named: {', '.join(ident.missing)}")
    for cam in ident.cameras:
        if ident.unnamed[cam]:
            px = ident.captures[cam].pixel
            listed = ", ".join(f"{d} ({px[d][0]:.0f}, {px[d][1]:.0f})" for d in ident.unnamed[cam])
            console.print(f"{cam}: unnamed detections (column, row): {listed}")
    if ident.reason:
        console.print(f"[red]{ident.reason}[/red]")


@app.command("position")
def position_command(
    plan: Annotated[Path, typer.Option("--plan", help="The patient's plan file.", dir_okay=False)],
    entry: Annotated[
        str | None, typer.Option("--entry", help="Entry point (default: the plan's first).")
    ] = None,
    yes: Annotated[
        bool,
        typer.Option(
            "--yes",
            help="Answer for the operator: seat the patient, confirm the identification and the "
            "chair moves (scripted use).",
        ),
    ] = False,
    name: Annotated[
        list[str] | None,
        typer.Option(
            "--name",
            help="CAMERA:DETECTION=ID, the operator's naming (repeat; replaces the automatic one).",
        ),
    ] = None,
    config: ConfigOption = None,
    db: DbOption = None,
    calibrations: CalibrationsOption = None,
    seed: SeedOption = 0,
    operator: OperatorOption = None,
    json_output: JsonOption = False,
    registration: Annotated[
        Path | None,
        typer.Option(
            "--registration",
            help="Write the aligned result as a DICOM Spatial Registration (plan imported from "
            "DICOM).",
            dir_okay=False,
        ),
    ] = None,
) -> None:
    """Identify the reference targets and align the patient with the beam (§8.4)."""
    from spg.formats.plan import read_plan
    from spg.workflow.documents import position_json
    from spg.workflow.positioning import identify_and_position
    from spg.workflow.registration_export import export_registration, require_dicom_frame

    patient_plan = read_plan(plan)
    if registration is not None:
        require_dicom_frame(patient_plan)  # fail before anything moves
    naming = _parse_names(name) if name else None
    with (
        stage_context(config, db, calibrations, seed, operator, yes) as ctx,
        steps("position") as step,
    ):
        moves = ctx.settings.max_positioning_moves + 1

        def determined(it: PositioningIteration) -> None:
            state = "within tolerance" if it.within_tolerance else "moving the chair"
            step(
                f"determination {it.number}: tumour {it.tumour_error_mm:.2f} mm, {state}",
                it.number,
                moves,
            )

        step("naming the reference targets", 0, moves)
        ident, result = identify_and_position(
            ctx,
            patient_plan,
            confirmed=yes,
            operator_ids=naming,
            entry_id=entry,
            progress=determined,
        )
    registration_uid = None
    if registration is not None and result is not None and result.aligned:
        registration_uid = export_registration(result, registration)
    if json_output:
        out = position_json(ident, result)
        if registration is not None:
            out["registration"] = (
                None
                if registration_uid is None
                else {"file": str(registration), "sop_instance_uid": registration_uid}
            )
        emit_json(out)
    else:
        _print_identification(ident)
        if result is None and ident.ok:
            console.print(
                "The identification is not confirmed: check it and run again with --yes "
                "(or name the targets with --name CAMERA:DETECTION=ID)."
            )
        if result is not None:
            _print_positioning(result)
        if registration_uid is not None:
            console.print(
                f"DICOM Spatial Registration written to {registration} ({registration_uid})",
                soft_wrap=True,
            )
    if result is None:
        if not json_output:
            why = ident.reason if not ident.ok else "the identification is not confirmed"
            err_console.print(f"spg: positioning not started: {why}")
        raise typer.Exit(1)
    raise typer.Exit(0 if result.aligned else 1)


def _print_positioning(r: PositioningResult) -> None:
    from rich.table import Table

    table = Table(title=f"Positioning run {r.run_id} (§8.4), entry {r.entry_id}")
    for column in (
        "it.",
        "σ̂0 mm",
        "tumour mm",
        "entry axis °",
        "move (tx ty tz mm, α β °)",
        "IEC 61217 (lat lng vrt mm, pitch roll rot °)",
    ):
        table.add_column(column, justify="right")
    for it in r.iterations:
        move = iec = "-"
        if it.move is not None:
            c = it.iec61217.degrees()
            iec = (
                f"{c['lateral_mm']:.2f} {c['longitudinal_mm']:.2f} {c['vertical_mm']:.2f}, "
                f"{c['pitch_deg']:.2f} {c['roll_deg']:.2f} {c['rotation_deg']:.2f}"
            )
            t = it.alignment.translation
            move = (
                f"{t[0]:.2f} {t[1]:.2f} {t[2]:.2f}, {it.alignment.alpha_deg:.2f} "
                f"{it.alignment.beta_deg:.2f}"
            )
        table.add_row(
            str(it.number),
            num(it.transform.sigma0),
            num(it.tumour_error_mm),
            num(it.entry_axis_error_deg),
            move,
            iec,
        )
    console.print(table)
    if r.aligned:
        console.print(
            f"Patient [green]aligned[/green]. Collimator angle λ = {num(r.collimator_deg, 2)}° "
            "(§8.4.5). The beam may be enabled."
        )
    else:
        console.print(f"Positioning [red]{r.outcome.value}[/red]: {r.reason}")
