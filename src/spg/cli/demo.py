"""``spg demo``: the full simulated treatment — calibrate, check, position, monitor (chapter 8).

Exit status 0 when every figure the demo must reach was reached, 1 otherwise (the shortfalls
are printed).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from spg.cli._render import console, emit_json, err_console
from spg.cli._stage import JsonOption, num
from spg.cli.app import app

if TYPE_CHECKING:  # the simulated treatment loads SQLAlchemy, OpenCV, matplotlib …
    from spg.sim.demo import DemoStage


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
    db: Annotated[
        str | None,
        typer.Option(
            "--db",
            help="Records database instead of one in the --keep or a temporary directory: an "
            "SQLite file or postgresql://USER@HOST:PORT/DB (kept).",
        ),
    ] = None,
    json_output: JsonOption = False,
) -> None:
    """Run the full simulated treatment: calibrate, check, position, monitor (chapter 8)."""
    from rich.progress import BarColumn, Progress, TaskID, TextColumn

    from spg.config import load_config
    from spg.sim.demo import DemoSettings, claim_directory, run_demo

    settings = DemoSettings(seed=seed, config=load_config(config))
    if keep is not None and keep.is_dir():  # refused before the progress bars start
        claim_directory(keep, seed)
    with Progress(
        TextColumn("{task.description:<30}"),
        BarColumn(),
        TextColumn("{task.completed:>5.0f}/{task.total:<5.0f}"),
        console=err_console.rich,
        transient=json_output,
    ) as bars:
        tasks: dict[DemoStage, TaskID] = {}

        def progress(stage: DemoStage, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bars.add_task(stage.value, total=total)
            bars.update(tasks[stage], completed=done, total=total)

        result = run_demo(settings, keep=keep, database=db, progress=progress)
    figures = result.figures()
    shortfalls = result.shortfalls()
    # What the operating system did not grant the monitoring loop (as `spg monitor` says it).
    for note in (figures["monitoring"] or {}).get("realtime", {}).get("notes", ()):
        err_console.print(f"spg: note: monitoring loop scheduling: {note}", soft_wrap=True)
    if json_output:
        emit_json({**figures, "shortfalls": shortfalls})
    else:
        _print_demo(figures, shortfalls)
    raise typer.Exit(0 if not shortfalls else 1)


def _print_demo(f: dict[str, Any], shortfalls: list[str]) -> None:
    from rich.table import Table

    table = Table(title=f"SPG simulated treatment (seed {f['seed']})")
    table.add_column("stage")
    table.add_column("result")
    cal = ", ".join(
        f"{cam} σ̂0 {num(c['sigma0'] * 1000, 2)} µm ({c['points']} points)"
        for cam, c in f["calibration"].items()
    )
    table.add_row("calibration (§8.1)", cal)
    cc = f["calibration_check"]
    table.add_row(
        "calibration check (§9.1)", f"RMSE {num(cc['rmse_mm'])} mm, max {num(cc['max_mm'])} mm"
    )
    sc = f["system_check"]
    table.add_row(
        "system check (§8.3)",
        f"{'passed' if sc['passed'] else 'FAILED'}, max {num(sc['max_discrepancy_mm'])} mm",
    )
    p = f["positioning"]
    table.add_row(
        "positioning (§8.4)",
        f"{p['outcome']} after {p['iterations']} iterations; true tumour error "
        f"{num(p['tumour_error_mm'])} mm, entry axis {num(p['entry_axis_error_deg'])}°, "
        f"collimator λ {num(p['collimator_deg'], 2)}°",
    )
    m = f["monitoring"]
    if m is not None:
        table.add_row(
            "monitoring (§8.5)",
            f"{m['frames']} frames, processing p50 {num(m['processing_ms_p50'])} ms, p99 "
            f"{num(m['processing_ms_p99'])} ms; moved at frame {m['movement_frame']}, beam off "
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
