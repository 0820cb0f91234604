"""Command-line options shared by several commands (one spelling, one help text)."""

from __future__ import annotations

from typing import Annotated

import typer

__all__ = ["DbOption", "JsonOption"]

#: ``--db``: the records database.
DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Records database: an SQLite file or postgresql://USER@HOST:PORT/DB "
        "(default: $SPG_DB, else ./spg-records.sqlite).",
    ),
]

#: ``--json``: one JSON object instead of the readable report.
JsonOption = Annotated[
    bool, typer.Option("--json", help="Print one JSON object instead of a report.")
]
