"""The treatment workflow on the command line: ``spg demo``, ``spg calibrate-room``,
``spg system-check`` and ``spg position`` (thesis chapter 8; docs/WORKFLOW.md).

Each stage command opens the configured room (``--config room.toml``; the simulated room by
default), continues the session recorded in the records database (``--db``) and runs one stage.
Exit status: 0 when the stage succeeded, 1 when it ran and failed (a rejected calibration, a
failed check, a patient not aligned, an unconfirmed identification), 2 when it was refused (the
session names the missing step) or the input was bad.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, Progress, TaskID, TextColumn
from rich.table import Table

from spg.cli._render import console, emit_json, err_console
from spg.cli.app import app
from spg.config import load_config
from spg.errors import InputError
from spg.formats.plan import read_plan
from spg.sim.demo import DemoSettings, DemoStage, run_demo
from spg.store import RecordStore, default_database
from spg.workflow.calibration import CameraCalibration, calibrate_room
from spg.workflow.context import WorkflowContext
from spg.workflow.positioning import PositioningResult, identify_and_position
from spg.workflow.references import ReferenceIdentification
from spg.workflow.registration_export import export_registration, require_dicom_frame
from spg.workflow.rooms import open_room
from spg.workflow.system_check import SystemCheck, run_system_check

ConfigOption = Annotated[
    Path | None,
    typer.Option("--config", help="room.toml (default: the fully simulated room).", dir_okay=False),
]
DbOption = Annotated[
    Path | None,
    typer.Option(
        "--db",
        help="Records database (default: $SPG_DB, else ./spg-records.sqlite).",
        dir_okay=False,
    ),
]
CalibrationsOption = Annotated[
    Path | None,
    typer.Option(
        "--calibrations",
        help="Directory of the stations' parameter files (default: spg-calibrations/ beside "
        "the database).",
        file_okay=False,
    ),
]
SeedOption = Annotated[
    int, typer.Option("--sim-seed", help="Seed of the simulated room (same in every command).")
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]


@contextmanager
def _stage_context(
    config: Path | None, db: Path | None, calibrations: Path | None, seed: int
) -> Iterator[WorkflowContext]:
    """Open the configured room and the records, and continue the recorded session."""
    room_config = load_config(config)
    database = db if db is not None else default_database()
    directory = calibrations if calibrations is not None else database.parent / "spg-calibrations"
    room = open_room(room_config, seed=seed)
    try:
        with RecordStore.open(database) as store:
            yield room.context(store, directory, operator="spg command line")
    finally:
        room.close()


def _num(value: float | None, digits: int = 3) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}"


# ---------------------------------------------------------------------------------------------
# spg calibrate-room


def _calibration_json(c: CameraCalibration) -> dict[str, Any]:
    ident = c.identification
    return {
        "camera": c.camera,
        "channel": c.channel,
        "station": c.station,
        "calibration_id": c.calibration_id,
        "accepted": c.accepted,
        "reason": c.reason,
        "sigma0": c.sigma0_mm,
        "points": c.points,
        "threshold": c.threshold,
        "predicted": len(ident.target_ids),
        "missing": list(ident.missing),
        "unassigned": list(ident.unassigned),
        "parameter_file": None if c.parameter_file is None else str(c.parameter_file),
    }


@app.command("calibrate-room")
def calibrate_room_command(
    config: ConfigOption = None,
    db: DbOption = None,
    calibrations: CalibrationsOption = None,
    seed: SeedOption = 0,
    threshold: Annotated[
        list[str] | None,
        typer.Option("--threshold", help="CAMERA=T: the operator's threshold for a camera."),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Calibrate every camera at its station (§8.1) and check the calibrations (§9.1)."""
    thresholds = {}
    for item in threshold or []:
        name, _, value = item.partition("=")
        if not value.strip().isdigit():
            raise InputError(f"expected CAMERA=T, got {item!r}", field="--threshold")
        thresholds[name] = int(value)
    with _stage_context(config, db, calibrations, seed) as ctx:
        result = calibrate_room(ctx, thresholds=thresholds)
    check = result.check
    if json_output:
        emit_json(
            {
                "ok": result.ok,
                "calibration": [_calibration_json(c) for c in result.calibrations],
                "calibration_check": None
                if check is None
                else {
                    "check_id": check.check_id,
                    "passed": check.passed,
                    "rmse_mm": check.rmse_mm,
                    "rmse_xyz_mm": check.rmse_xyz_mm,
                    "max_mm": check.max_mm,
                    "limit_mm": check.limit_mm,
                    "targets": list(check.targets),
                },
            }
        )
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
                _num(c.sigma0_mm, 5),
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


# ---------------------------------------------------------------------------------------------
# spg system-check


def _system_json(s: SystemCheck) -> dict[str, Any]:
    return {
        "check_id": s.check_id,
        "passed": s.passed,
        "reason": s.reason,
        "max_discrepancy_mm": s.max_discrepancy_mm,
        "limit_mm": s.limit_mm,
        "calibration_ids": list(s.calibration_ids),
        "targets": [
            {"id": t, "d_mm": d} for t, d in zip(s.targets, s.discrepancies_mm, strict=True)
        ],
        "chair_axes": s.chair_axes,
    }


@app.command("system-check")
def system_check_command(
    config: ConfigOption = None,
    db: DbOption = None,
    calibrations: CalibrationsOption = None,
    seed: SeedOption = 0,
    json_output: JsonOption = False,
) -> None:
    """Coordinate the chair targets at chair zero and compare with their survey (§8.3)."""
    with _stage_context(config, db, calibrations, seed) as ctx:
        result = run_system_check(ctx)
    if json_output:
        emit_json(_system_json(result))
    else:
        table = Table(title="System check: chair targets at zero (§8.3)")
        for column in ("target", "dX mm", "dY mm", "dZ mm", "vector mm"):
            table.add_column(column, justify="right")
        for t, d in zip(result.targets, result.discrepancies_mm, strict=True):
            vector = float((d**2).sum() ** 0.5)
            table.add_row(t, _num(d[0]), _num(d[1]), _num(d[2]), _num(vector))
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


# ---------------------------------------------------------------------------------------------
# spg position


def _parse_names(items: list[str]) -> dict[str, dict[int, str]]:
    naming: dict[str, dict[int, str]] = {}
    for item in items:
        camera, _, rest = item.partition(":")
        detection, _, target = rest.partition("=")
        if not (camera and detection.strip().isdigit() and target):
            raise InputError(f"expected CAMERA:DETECTION=ID, got {item!r}", field="--name")
        naming.setdefault(camera, {})[int(detection)] = target
    return naming


def _identification_json(ident: ReferenceIdentification) -> dict[str, Any]:
    return {
        "mode": ident.mode.value,
        "ok": ident.ok,
        "reason": ident.reason,
        "targets": [
            {
                "id": target,
                "beam_mm": ident.points_beam_mm[k],
                "detections": {cam: ident.detections[cam][k] for cam in ident.cameras},
            }
            for k, target in enumerate(ident.ids)
        ],
        "missing": list(ident.missing),
        "unnamed": {cam: list(v) for cam, v in ident.unnamed.items()},
        "detections": {cam: ident.captures[cam].pixel for cam in ident.cameras},
    }


def _positioning_json(r: PositioningResult) -> dict[str, Any]:
    return {
        "run_id": r.run_id,
        "plan_id": r.plan_id,
        "entry": r.entry_id,
        "outcome": r.outcome.value,
        "reason": r.reason,
        "collimator_deg": r.collimator_deg,
        "iterations": [
            {
                "number": it.number,
                "transform_sigma0": it.transform.sigma0,
                "scale": it.transform.scale,
                "tumour_beam_mm": it.tumour_beam_mm,
                "entry_beam_mm": it.entry_beam_mm,
                "tumour_error_mm": it.tumour_error_mm,
                "entry_axis_error_deg": it.entry_axis_error_deg,
                "within_tolerance": it.within_tolerance,
                "iec61217": it.iec61217.degrees(),
                "move": None
                if it.move is None
                else {
                    "translation_mm": it.alignment.translation,
                    "alpha_deg": it.alignment.alpha_deg,
                    "beta_deg": it.alignment.beta_deg,
                    "chair_axes": it.move.axes,
                },
            }
            for it in r.iterations
        ],
    }


def _print_identification(ident: ReferenceIdentification) -> None:
    table = Table(title=f"Reference targets ({ident.mode.value} identification, §8.4.1)")
    table.add_column("id")
    for cam in ident.cameras:
        table.add_column(f"{cam} detection", justify="right")
    for column in ("X mm", "Y mm", "Z mm"):
        table.add_column(column, justify="right")
    for k, target in enumerate(ident.ids):
        cells = [str(ident.detections[cam][k]) for cam in ident.cameras]
        x, y, z = ident.points_beam_mm[k]
        table.add_row(target, *cells, _num(x, 2), _num(y, 2), _num(z, 2))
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
        typer.Option("--yes", help="Confirm the identification of the reference targets."),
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
    patient_plan = read_plan(plan)
    if registration is not None:
        require_dicom_frame(patient_plan)  # fail before anything moves
    naming = _parse_names(name) if name else None
    with _stage_context(config, db, calibrations, seed) as ctx:
        ident, result = identify_and_position(
            ctx, patient_plan, confirmed=yes, operator_ids=naming, entry_id=entry
        )
    registration_uid = None
    if registration is not None and result is not None and result.aligned:
        registration_uid = export_registration(result, registration)
    if json_output:
        out: dict[str, Any] = {
            "confirmed": result is not None,
            "identification": _identification_json(ident),
            "positioning": None if result is None else _positioning_json(result),
        }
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
            _num(it.transform.sigma0),
            _num(it.tumour_error_mm),
            _num(it.entry_axis_error_deg),
            move,
            iec,
        )
    console.print(table)
    if r.aligned:
        console.print(
            f"Patient [green]aligned[/green]. Collimator angle λ = {_num(r.collimator_deg, 2)}° "
            "(§8.4.5). The beam may be enabled."
        )
    else:
        console.print(f"Positioning [red]{r.outcome.value}[/red]: {r.reason}")


# ---------------------------------------------------------------------------------------------
# spg demo


@app.command("demo")
def demo_command(
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated treatment.")] = 0,
    keep: Annotated[
        Path | None,
        typer.Option(
            "--keep",
            help="Keep the records database, parameter files and plan in this directory.",
            file_okay=False,
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="A simulated room.toml (cameras, chair, tolerances; default: the standard one).",
            dir_okay=False,
        ),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Run the full simulated treatment: calibrate, check, position, monitor (chapter 8)."""
    settings = DemoSettings(seed=seed, config=load_config(config))
    with Progress(
        TextColumn("{task.description:<30}"),
        BarColumn(),
        TextColumn("{task.completed:>5.0f}/{task.total:<5.0f}"),
        console=err_console,
        transient=json_output,
    ) as bars:
        tasks: dict[DemoStage, TaskID] = {}

        def progress(stage: DemoStage, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bars.add_task(stage.value, total=total)
            bars.update(tasks[stage], completed=done, total=total)

        result = run_demo(settings, keep=keep, progress=progress)
    figures = result.figures()
    shortfalls = result.shortfalls()
    if json_output:
        emit_json({**figures, "shortfalls": shortfalls})
    else:
        _print_demo(figures, shortfalls)
    raise typer.Exit(0 if not shortfalls else 1)


def _print_demo(f: dict[str, Any], shortfalls: list[str]) -> None:
    table = Table(title=f"SPG simulated treatment (seed {f['seed']})")
    table.add_column("stage")
    table.add_column("result")
    cal = ", ".join(
        f"{cam} σ̂0 {_num(c['sigma0'] * 1000, 2)} µm ({c['points']} points)"
        for cam, c in f["calibration"].items()
    )
    table.add_row("calibration (§8.1)", cal)
    cc = f["calibration_check"]
    table.add_row(
        "calibration check (§9.1)", f"RMSE {_num(cc['rmse_mm'])} mm, max {_num(cc['max_mm'])} mm"
    )
    sc = f["system_check"]
    table.add_row(
        "system check (§8.3)",
        f"{'passed' if sc['passed'] else 'FAILED'}, max {_num(sc['max_discrepancy_mm'])} mm",
    )
    p = f["positioning"]
    table.add_row(
        "positioning (§8.4)",
        f"{p['outcome']} after {p['iterations']} iterations; true tumour error "
        f"{_num(p['tumour_error_mm'])} mm, entry axis {_num(p['entry_axis_error_deg'])}°, "
        f"collimator λ {_num(p['collimator_deg'], 2)}°",
    )
    m = f["monitoring"]
    if m is not None:
        table.add_row(
            "monitoring (§8.5)",
            f"{m['frames']} frames, processing p50 {_num(m['processing_ms_p50'])} ms, p99 "
            f"{_num(m['processing_ms_p99'])} ms; moved at frame {m['movement_frame']}, beam off "
            f"at frame {m['beam_off_frame']}; {m['false_holds']} false holds — {m['reason']}",
        )
    r = f["records"]
    table.add_row(
        "records",
        f"audit {'ok' if r['audit_ok'] else 'BROKEN'}, {r['audit_entries']} entries"
        + (f", {r['database']}" if r["database"] else ""),
    )
    console.print(table)
    for s in shortfalls:
        console.print(f"[red]shortfall:[/red] {s}")
