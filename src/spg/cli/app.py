"""The Typer application that every ``spg`` command module registers on.

Command modules stay thin: they parse arguments, call one library or workflow function and render
the result (a readable report, or one JSON object with ``--json``).
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="spg",
    help="SPG: stereo-photogrammetric patient positioning and monitoring.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
