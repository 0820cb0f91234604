"""The treatment workflow on the command line: ``spg demo``, ``spg calibrate-room``,
``spg system-check`` and ``spg position`` (thesis chapter 8; docs/WORKFLOW.md).

Each stage command opens the configured room (``--config room.toml``; the simulated room by
default), continues the session recorded in the records database (``--db``) and runs one stage.
Exit status: 0 when the stage succeeded, 1 when it ran and failed (a rejected calibration, a
failed check, a patient not aligned, an unconfirmed identification), 2 when it was refused (the
session names the missing step) or the input was bad.
"""

from __future__ import annotations

from typing import Annotated

import typer

from spg.cli._progress import steps
from spg.cli._render import console, emit_json
from spg.cli._stage import (
    CalibrationsOption,
    ConfigOption,
    DbOption,
    JsonOption,
    OperatorOption,
    SeedOption,
    YesOption,
    num,
    stage_context,
)
from spg.cli.app import app
from spg.errors import InputError


@app.command("calibrate-room")
def calibrate_room_command(
    config: ConfigOption = None,
    db: DbOption = None,
    calibrations: CalibrationsOption = None,
    seed: SeedOption = 0,
    operator: OperatorOption = None,
    yes: YesOption = False,
    threshold: Annotated[
        list[str] | None,
        typer.Option("--threshold", help="CAMERA=T: the operator's threshold for a camera."),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Calibrate every camera at its station (§8.1) and check the calibrations (§9.1)."""
    from rich.table import Table

    from spg.workflow.calibration import calibrate_room
    from spg.workflow.documents import calibrate_room_json

    thresholds = {}
    for item in threshold or []:
        name, _, value = item.partition("=")
        if not value.strip().isdigit():
            raise InputError(f"expected CAMERA=T, got {item!r}", field="--threshold")
        thresholds[name] = int(value)
    with (
        stage_context(config, db, calibrations, seed, operator, yes) as ctx,
        steps("calibrate-room") as step,
    ):
        result = calibrate_room(ctx, thresholds=thresholds, progress=step)
    check = result.check
    if json_output:
        emit_json(calibrate_room_json(result))
    else:
        table = Table(title="Camera calibrations (§8.1)")
        for column in ("camera", "channel", "station", "found", "threshold", "σ̂0 mm", "result"):
            table.add_column(column)
        for c in result.calibrations:
            found = f"{len(c.identification.assignments)} of {len(c.identification.target_ids)}"
            verdict = f"[green]accepted[/green] (id {c.calibration_id})"
            if not c.accepted:
                verdict = f"[red]rejected[/red]: {c.reason}"
            table.add_row(
                c.camera,
                str(c.channel),
                str(c.station),
                found,
                str(c.threshold),
                num(c.sigma0_mm, 5),
                verdict,
            )
        console.print(table)
        if check is None:
            console.print("Calibration check not made: a calibration was rejected.")
        else:
            state = "[green]passed[/green]" if check.passed else "[red]FAILED[/red]"
            console.print(
                f"Calibration check {state}: {len(check.targets)} control targets, RMSE "
                f"{check.rmse_mm:.3f} mm (dX {check.rmse_xyz_mm[0]:.3f}, dY "
                f"{check.rmse_xyz_mm[1]:.3f}, dZ {check.rmse_xyz_mm[2]:.3f}), largest "
                f"{check.max_mm:.3f} mm, limit {check.limit_mm:g} mm"
            )
            if not check.passed:
                console.print("Recalibrate the cameras (§8.1.5).")
    raise typer.Exit(0 if result.ok else 1)


@app.command("system-check")
def system_check_command(
    config: ConfigOption = None,
    db: DbOption = None,
    calibrations: CalibrationsOption = None,
    seed: SeedOption = 0,
    operator: OperatorOption = None,
    yes: YesOption = False,
    json_output: JsonOption = False,
) -> None:
    """Coordinate the chair targets at chair zero and compare with their survey (§8.3)."""
    from rich.table import Table

    from spg.workflow.documents import system_check_json
    from spg.workflow.system_check import run_system_check

    with (
        stage_context(config, db, calibrations, seed, operator, yes) as ctx,
        steps("system-check") as step,
    ):
        step("moving the chair to zero, coordinating its targets", 0, 1)
        result = run_system_check(ctx)
        step("system check " + ("passed" if result.passed else "FAILED"), 1, 1)
    if json_output:
        emit_json(system_check_json(result))
    else:
        table = Table(title="System check: chair targets at zero (§8.3)")
        for column in ("target", "dX mm", "dY mm", "dZ mm", "vector mm"):
            table.add_column(column, justify="right")
        for t, d in zip(result.targets, result.discrepancies_mm, strict=True):
            vector = float((d**2).sum() ** 0.5)
            table.add_row(t, num(d[0]), num(d[1]), num(d[2]), num(vector))
        console.print(table)
        if result.passed:
            console.print(
                f"System check [green]passed[/green]: largest discrepancy "
                f"{result.max_discrepancy_mm:.3f} mm (limit {result.limit_mm:g} mm). "
                "Positioning may start."
            )
        else:
            console.print(f"System check [red]FAILED[/red]: {result.reason}")
    raise typer.Exit(0 if result.passed else 1)


# The later stages' commands live in their own modules; registered here, after the first two
# stages, so that ``spg --help`` lists the stages in the order of a treatment.
# isort: off
from spg.cli import position  # noqa: E402, F401
from spg.cli import monitor  # noqa: E402, F401
from spg.cli import demo  # noqa: E402, F401

# isort: on
