"""Command-line options shared by several commands (one spelling, one help text each).

A command whose option says something different (``spg monitor``'s shorter ``--calibrations``
help, ``spg devices check``'s ``--config`` that also names a directory's error itself) keeps its
own declaration, so that every ``--help`` stays as it is.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

__all__ = [
    "CalibrationsOption",
    "ConfigOption",
    "DbOption",
    "JsonObjectOption",
    "JsonOption",
    "OperatorOption",
    "ReportJsonOption",
    "ReportOption",
    "SeedOption",
    "YesOption",
]

#: ``--db``: the records database.
DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Records database: an SQLite file or postgresql://USER@HOST:PORT/DB "
        "(default: $SPG_DB, else ./spg-records.sqlite).",
    ),
]

#: ``--json`` of the file commands (calibrate, intersect, …): instead of the readable report.
JsonOption = Annotated[
    bool, typer.Option("--json", help="Print one JSON object instead of a report.")
]

#: ``--json`` of the stage and device commands.
JsonObjectOption = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]

#: ``--json`` of the commands that also write their text report (``--report``).
ReportJsonOption = Annotated[
    bool, typer.Option("--json", help="Print one JSON object instead of the report.")
]

#: ``--report``: the text report also written to a file.
ReportOption = Annotated[
    Path | None,
    typer.Option("--report", help="Also write the text report to this file.", dir_okay=False),
]

#: ``--config``: the room configuration of the stage commands.
ConfigOption = Annotated[
    Path | None,
    typer.Option("--config", help="room.toml (default: the fully simulated room).", dir_okay=False),
]

#: ``--calibrations``: where the stations' parameter files are.
CalibrationsOption = Annotated[
    Path | None,
    typer.Option(
        "--calibrations",
        help="Directory of the stations' parameter files (default: spg-calibrations/ beside "
        "the database).",
        file_okay=False,
    ),
]

#: ``--sim-seed``: the simulated room's seed.
SeedOption = Annotated[
    int, typer.Option("--sim-seed", help="Seed of the simulated room (same in every command).")
]

#: ``--yes``: scripted use, the operator's answers given.
YesOption = Annotated[
    bool,
    typer.Option(
        "--yes",
        help="Answer the stage's questions for the operator (mount/remove the control frame, "
        "seat the patient, confirm): scripted use.",
    ),
]
#: ``--operator``: who runs the stage.
OperatorOption = Annotated[
    str | None,
    typer.Option(
        "--operator",
        envvar="SPG_OPERATOR",
        help="Who runs the stage, for every record it makes (default: $SPG_OPERATOR; required "
        "in a room with real devices).",
        show_envvar=False,
    ),
]
