"""What the stage commands share: their options, opening the room and the records, figures."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from spg.assembly.rooms import open_stage
from spg.cli._render import err_console
from spg.config import load_config
from spg.store import RecordStore
from spg.workflow.context import WorkflowContext
from spg.workflow.qa_gate import qa_notice

__all__ = [
    "CalibrationsOption",
    "ConfigOption",
    "DbOption",
    "JsonOption",
    "SeedOption",
    "num",
    "stage_context",
    "warn_failed_daily_qa",
]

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
def stage_context(
    config: Path | None, db: Path | None, calibrations: Path | None, seed: int
) -> Iterator[WorkflowContext]:
    """Open the configured room and the records, and continue the recorded session."""
    with open_stage(load_config(config), db=db, calibrations=calibrations, seed=seed) as stage:
        warn_failed_daily_qa(stage.context.store)
        yield stage.context


def warn_failed_daily_qa(store: RecordStore) -> None:
    """Show an unacknowledged failed daily QA first, on standard error (docs/QA.md)."""
    notice = qa_notice(store)
    if notice is not None:
        err_console.print(f"[yellow]warning:[/yellow] {notice}", soft_wrap=True)


def num(value: float | None, digits: int = 3) -> str:
    """A figure with ``digits`` decimals, or ``-`` when missing or not finite."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}"
