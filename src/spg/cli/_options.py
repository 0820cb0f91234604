"""Command-line options shared by several commands (one spelling, one help text)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

__all__ = ["DbOption", "JsonOption"]

#: ``--db``: the records database.
DbOption = Annotated[
    Path | None,
    typer.Option(
        "--db",
        help="Records database (default: $SPG_DB, else ./spg-records.sqlite).",
        dir_okay=False,
    ),
]

#: ``--json``: one JSON object instead of the readable report.
JsonOption = Annotated[
    bool, typer.Option("--json", help="Print one JSON object instead of a report.")
]
