"""``spg devices check`` and the device simulators ``spg sim chair`` / ``spg sim interlock``.

``spg devices check [--config room.toml] [--json]`` exercises every configured device
(:func:`spg.assembly.check.check_configured_devices`); exit status 0 when all pass, 1 otherwise.

``spg sim chair`` serves the simulated chair controller on a pseudo-terminal and prints the device
path as its first line; ``spg sim interlock`` serves the simulated Modbus TCP relay module and
prints ``host:port``.  Both run until interrupted (Ctrl-C or SIGTERM).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Annotated

import typer

from spg.cli._options import JsonObjectOption
from spg.cli._render import console, emit_json, err_console
from spg.cli.app import app

devices_app = typer.Typer(help="The treatment room's devices.", no_args_is_help=True)
sim_app = typer.Typer(help="Device simulators, each run as its own process.", no_args_is_help=True)
app.add_typer(devices_app, name="devices")
app.add_typer(sim_app, name="sim")


def _quiet_pymodbus() -> None:
    """Silence pymodbus, which logs every connection failure with a packet dump."""
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


@devices_app.command("check")
def devices_check(
    config: Annotated[
        Path | None,
        typer.Option("--config", help="room.toml (default: the fully simulated room)."),
    ] = None,
    json_output: JsonObjectOption = False,
) -> None:
    """Exercise each configured device: query the chair, cycle the permit, grab a frame."""
    from rich.table import Table

    from spg.assembly.check import check_configured_devices  # the room's drivers, OpenCV …
    from spg.config import load_config

    _quiet_pymodbus()
    report = check_configured_devices(load_config(config))
    if json_output:
        emit_json({"config": report.config, "passed": report.passed, "devices": report.devices})
    else:
        table = Table(title=f"Devices of {report.config}")
        for column in ("device", "kind", "result", "detail"):
            table.add_column(column)
        for d in report.devices:
            result = "[green]pass[/green]" if d.passed else "[red]FAIL[/red]"
            table.add_row(d.name, d.kind, result, d.detail)
        console.print(table)
    raise typer.Exit(0 if report.passed else 1)


@sim_app.command("chair")
def sim_chair(
    speed_mm_s: Annotated[float, typer.Option(help="Translation speed, mm/s.")] = 20.0,
    speed_deg_s: Annotated[float, typer.Option(help="Rotation speed, degrees/s.")] = 3.0,
    load_kg: Annotated[float, typer.Option(help="Seated patient's mass, kg.")] = 70.0,
    seed: Annotated[int, typer.Option(help="Seed of the load deformation.")] = 0,
    roll_axis: Annotated[
        bool, typer.Option("--roll-axis", help="Simulate a 6-DOF couch with a roll axis.")
    ] = False,
) -> None:
    """Serve the simulated chair controller on a pseudo-terminal (prints its path)."""
    import numpy as np

    from spg.room.chair import ChairGeometry
    from spg.sim.chair import ChairModel
    from spg.sim.chair_pty import serve_chair

    model = ChairModel(
        ChairGeometry(has_roll_axis=roll_axis),
        rng=np.random.default_rng(seed),
        load_kg=load_kg,
        speed_mm_s=speed_mm_s,
        speed_deg_s=speed_deg_s,
    )

    def ready(path: str) -> None:
        print(path, flush=True)
        err_console.print(f"simulated chair on {path}; Ctrl-C to stop")

    serve_chair(model, ready)


@sim_app.command("interlock")
def sim_interlock(
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="TCP port (0: any free port).")] = 5020,
    coil: Annotated[int, typer.Option(help="Coil address of the permit relay.")] = 0,
    unit: Annotated[int, typer.Option(help="Modbus device id.")] = 1,
    watchdog_ms: Annotated[float, typer.Option(help="Module watchdog time, ms.")] = 100.0,
) -> None:
    """Serve the simulated Modbus TCP relay module (prints host:port)."""
    from spg.sim.relay import ModbusRelaySimulator, RelayModule, serve_modbus_relay

    _quiet_pymodbus()
    simulator = ModbusRelaySimulator(
        RelayModule(watchdog_ms / 1000.0), host=host, port=port, coil=coil, unit=unit
    )

    def ready(bound_host: str, bound_port: int) -> None:
        print(f"{bound_host}:{bound_port}", flush=True)
        err_console.print(
            f"simulated relay module on modbus tcp {bound_host}:{bound_port}, unit {unit}, "
            f"coil {coil}, watchdog {watchdog_ms:.0f} ms; Ctrl-C to stop"
        )

    serve_modbus_relay(simulator, ready)
    sys.stdout.flush()
