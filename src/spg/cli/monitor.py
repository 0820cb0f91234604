"""``spg monitor``: monitor the patient with the beam on (thesis §8.5) in the configured room.

Positioning does not carry over between commands, so ``spg monitor`` without ``--plan`` is
refused by the session ("monitoring needs a positioning within tolerance …").  With ``--plan
FILE --yes`` it first re-determines the patient's position through positioning (§8.4.5: a
patient still in place needs no move) and then monitors until the dose (``--beam-on`` seconds
of beam, or ``--max-frames``), Ctrl-C or SIGTERM (an operator stop: the permit is dropped and
the run ends normally), or a movement or fault.  The room and its real chair and relay are
locked for the run: a second session is refused, naming the holder.  In the simulated room the
patient breathes and, with ``--sim-movement-after``, moves.

Exit status: 0 dose complete or operator stop; 1 the beam was held (movement or fault), the
identification was not confirmed or the patient is not aligned; 2 refused or bad input.
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from spg.cli._operator import TerminalOperator
from spg.cli._render import console, emit_json, err_console
from spg.cli._stage import OperatorOption, announce, operator_name, warn_failed_daily_qa
from spg.cli.app import app
from spg.errors import InputError

if TYPE_CHECKING:  # the room and the workflow load SQLAlchemy, OpenCV …: only when it runs
    from spg.devices.igtl import MonitoringStream
    from spg.workflow.monitoring.stage import MonitorStageResult
    from spg.workflow.positioning import PositioningResult


#: OpenIGTLink's registered port, ``--igtl``'s default in the help: the same as
#: ``spg.devices.igtl.DEFAULT_PORT``, which loads NumPy (``tests/cli/test_app.py`` checks).
IGTL_PORT = 18944


def _print(r: MonitorStageResult) -> None:
    p = r.positioning
    if p is not None:
        console.print(
            f"positioning run {p.run_id}: {p.outcome.value} after {len(p.iterations)} "
            f"determination(s){'' if p.aligned else ': ' + p.reason}",
            soft_wrap=True,
        )
    s = r.summary
    if s is None:
        return
    f = s.figures()
    console.print(
        f"monitoring {f['monitoring_id'] or ''}: {f['end']} — {f['reason']}", soft_wrap=True
    )
    console.print(
        f"  frames {f['frames']} (beam on {f['beam_on_frames']}), processing p50 "
        f"{f['processing_ms_p50'] or 0:.3f} ms, p99 {f['processing_ms_p99'] or 0:.3f} ms",
        soft_wrap=True,
    )
    console.print(
        f"  targets {', '.join(f['monitored'])}; windows "
        + ", ".join(f"{c} {w}×{h}" for c, (w, h) in f["windows_px"].items()),
        soft_wrap=True,
    )
    for target, why in f["excluded"]:
        console.print(f"  not monitored: {target}: {why}", soft_wrap=True)
    if f["movement_frame"] is not None or f["beam_off_frame"] is not None:
        console.print(
            f"  true movement at frame {f['movement_frame']}, beam off at frame "
            f"{f['beam_off_frame']}, false holds {f['false_holds']}",
            soft_wrap=True,
        )


# MonitoringSettings fields set from this command's options, for errors that name the option.
_SETTING_OPTIONS = {
    "tolerance_mm": "--tolerance",
    "beam_on_s": "--beam-on",
    "max_frames": "--max-frames",
}


@app.command("monitor")
def monitor_command(
    plan: Annotated[
        Path | None,
        typer.Option(
            "--plan",
            help="Re-determine the patient's position with this plan first.",
            dir_okay=False,
        ),
    ] = None,
    yes: Annotated[
        bool,
        typer.Option(
            "--yes",
            help="Answer for the operator: seat the patient, confirm the identification and the "
            "chair moves (scripted use).",
        ),
    ] = False,
    entry: Annotated[
        str | None, typer.Option("--entry", help="Entry point (default: the plan's first).")
    ] = None,
    beam_on: Annotated[float, typer.Option("--beam-on", help="Dose: seconds of beam.")] = 5.0,
    max_frames: Annotated[
        int | None, typer.Option("--max-frames", help="Dose: frames with the beam on.")
    ] = None,
    tolerance: Annotated[
        float | None,
        typer.Option("--tolerance", help="Movement tolerance, mm (default: room.toml)."),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Write the monitoring trace as a PNG.", dir_okay=False),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config", help="room.toml (default: the fully simulated room).", dir_okay=False
        ),
    ] = None,
    db: Annotated[
        str | None,
        typer.Option(
            "--db",
            help="Records database: an SQLite file or postgresql://USER@HOST:PORT/DB "
            "(default: $SPG_DB, else ./spg-records.sqlite).",
        ),
    ] = None,
    calibrations: Annotated[
        Path | None,
        typer.Option(
            "--calibrations",
            help="Stations' parameter files (default: spg-calibrations/ beside the database).",
            file_okay=False,
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--sim-seed", help="Seed of the simulated room.")] = 0,
    operator: OperatorOption = None,
    sway: Annotated[float, typer.Option("--sim-sway", help="Simulated breathing sway, mm.")] = 0.2,
    movement_after: Annotated[
        float | None,
        typer.Option("--sim-movement-after", help="Simulated sudden movement after this many s."),
    ] = None,
    movement_mm: Annotated[
        float, typer.Option("--sim-movement-mm", help="Size of the simulated movement, mm.")
    ] = 3.0,
    json_output: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    igtl: Annotated[
        bool,
        typer.Option("--igtl", help=f"Serve OpenIGTLink while monitoring (port {IGTL_PORT})."),
    ] = False,
    igtl_port: Annotated[
        int | None,
        typer.Option("--igtl-port", help="Serve OpenIGTLink on this port (implies --igtl)."),
    ] = None,
) -> None:
    """Monitor the patient with the beam on until the dose, Ctrl-C or a movement (§8.5)."""
    from rich.progress import BarColumn, Progress, TextColumn

    from spg.assembly.rooms import open_stage
    from spg.config import load_config
    from spg.devices.igtl import DEFAULT_PORT, IGTLServer, MonitoringStream
    from spg.formats.plan import read_plan
    from spg.report.audit import audit_json, audit_line, audit_status
    from spg.workflow.documents import monitor_stage_json
    from spg.workflow.monitoring.aids import SimulatedPatient
    from spg.workflow.monitoring.run import MonitoringSettings, RealtimeSettings
    from spg.workflow.monitoring.stage import run_monitor_stage

    room_config = load_config(config)
    try:
        settings = MonitoringSettings(
            tolerance_mm=tolerance
            if tolerance is not None
            else room_config.tolerances.monitoring_mm,
            beam_on_s=beam_on,
            max_frames=max_frames,
            realtime=RealtimeSettings.from_config(room_config.monitoring),
        )
    except InputError as exc:
        option = _SETTING_OPTIONS.get(exc.field or "")
        if option is None:
            raise
        raise InputError(exc.detail, field=option) from None
    patient_plan = read_plan(plan) if plan is not None else None
    patient = SimulatedPatient(sway, movement_after, movement_mm, seed)
    server = None
    configured = room_config.igtl
    if igtl or igtl_port is not None or configured is not None:
        port = (
            igtl_port
            if igtl_port is not None
            else (configured.port if configured is not None else DEFAULT_PORT)
        )
        if not 0 < port < 65536:
            raise InputError(f"{port} is not a TCP port", field="--igtl-port")
        server = IGTLServer(port, configured.host if configured is not None else "127.0.0.1")
    stop = threading.Event()
    # Ctrl-C is the operator's stop: the loop drops the permit and ends normally.  SIGTERM (a
    # service manager, `kill`) is handled the same way, so its clean-up and records run too.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set()) if main else None
    previous_term = signal.signal(signal.SIGTERM, lambda *_: stop.set()) if main else None
    streams: list[MonitoringStream] = []

    def publisher_for(positioned: PositioningResult) -> MonitoringStream | None:
        last = positioned.last
        if server is None or last is None:
            return None
        stream = MonitoringStream(
            server,
            beam_from_scan=last.transform.transform.as_matrix(),
            tumour_scan_mm=positioned.plan.tumour_scan,
        )
        streams.append(stream)
        return stream

    try:
        with (
            open_stage(
                room_config,
                db=db,
                calibrations=calibrations,
                seed=seed,
                operator=operator_name(room_config, operator),
            ) as stage,
            Progress(
                TextColumn("monitoring"),
                BarColumn(),
                TextColumn("{task.completed} frames"),
                console=err_console.rich,
                transient=True,
                disable=json_output,
            ) as bar,
        ):
            task = bar.add_task("monitoring", total=None)
            announce(stage.notes)
            stage.context.asks = TerminalOperator(yes=yes, simulated=room_config.simulated)
            warn_failed_daily_qa(stage.context.store)
            interlock = stage.room.interlock()
            try:
                result = run_monitor_stage(
                    stage.context,
                    interlock,
                    plan=patient_plan,
                    confirmed=yes,
                    entry_id=entry,
                    settings=settings,
                    aids=stage.room.monitoring_aids(),
                    patient=patient,
                    stop=stop.is_set,
                    progress=lambda done: bar.update(task, completed=done),
                    publisher_for=publisher_for if server is not None else None,
                )
            finally:
                interlock.close()
            # The summary ends with the records' audit status, verified now that the run is
            # recorded (the beam is off): its head is what a printed summary keeps.
            audit = audit_status(stage.context.store)
    finally:
        for stream in streams:
            stream.close()
        if server is not None:
            server.close()
        if main:
            signal.signal(signal.SIGINT, previous)
            signal.signal(signal.SIGTERM, previous_term)
    s = result.summary
    if plot is not None and s is not None:
        from spg.report.plots import monitoring_plot  # matplotlib: only for a plot

        monitoring_plot(
            s.trace,
            settings.tolerance_mm,
            plot,
            beam_off_frame=s.beam_off_frame,
            movement_frame=s.movement_frame,
        )
    if json_output:
        out = monitor_stage_json(result)
        if server is not None:
            out["igtl"] = {"port": server.port, "sent": server.sent, "dropped": server.dropped}
        emit_json(out | {"audit": audit_json(audit)})
    else:
        _print(result)
        console.print(audit_line(audit), soft_wrap=True, markup=False)
    if s is None:
        if result.positioning is None:
            err_console.print(
                "spg: monitoring not started: the identification is not confirmed (--yes)"
                if result.identification is not None and result.identification.ok
                else "spg: monitoring not started: the reference targets were not identified"
            )
        else:
            err_console.print(
                f"spg: monitoring not started: the patient is not aligned: "
                f"{result.positioning.reason}",
                soft_wrap=True,
            )
        raise typer.Exit(1)
    for note in (s.realtime or {}).get("notes", ()):
        err_console.print(f"spg: note: monitoring loop scheduling: {note}", soft_wrap=True)
    if s.held:
        err_console.print(f"spg: beam held: {s.reason}", soft_wrap=True)
        raise typer.Exit(1)
    raise typer.Exit(0)
