"""Command-line options shared by several commands (one spelling, one help text each).

A command whose option says something different (``spg monitor``'s shorter ``--calibrations``
help, ``spg devices check``'s ``--config`` that also names a directory's error itself) keeps its
own declaration, so that every ``--help`` stays as it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, get_args

import typer
from typer import _click
from typer.core import TyperOption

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
    "number_count_error",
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


#: What the numbers of each option that takes a fixed count of them are, for the error that
#: says how many were given (``tests/cli/test_options.py`` checks every such option is here).
NUMBER_MEANINGS: dict[str, str] = {
    "--tumour": "x y z in mm",
    "--entry": "x y z in mm",
    "--second-tumour-point": "x y z in mm",
    "--pixel-scale": "SH SV in mm",
    "--pixel-origin": "CX CY in pixels",
    "--image-size": "W H in pixels",
    "--min-size": "W H in pixels",
    "--max-size": "W H in pixels",
}


def _is_number(token: str, whole: bool) -> bool:
    try:
        int(token) if whole else float(token)
    except ValueError:
        return False
    return True


def _leaf(root: Any, ctx: Any, args: Sequence[str]) -> tuple[Any, list[str]]:
    """The command that ``args`` name under the group ``root``, and the arguments it gets."""
    command, rest = root, list(args)
    while isinstance(command, _click.core.Command) and hasattr(command, "get_command") and rest:
        names = [i for i, token in enumerate(rest) if not token.startswith("-")]
        if not names:
            break
        sub = command.get_command(ctx, rest[names[0]])
        if sub is None:
            break
        command, rest = sub, rest[names[0] + 1 :]
    return command, rest


def number_count_error(root: Any, ctx: Any, args: Sequence[str], error: Exception) -> str | None:
    """Say what an option that takes a fixed count of numbers was given, instead of ``error``.

    ``--tumour 0 0 --entry 1 2 3`` makes the parser take ``--entry`` as the third number and
    fail with "unable to parse"; at the end of the line it says "requires 3 arguments".  Both
    become "--tumour needs 3 numbers (x y z in mm), got 2".

    Parameters
    ----------
    root : click group
        The ``spg`` group whose ``invoke`` caught ``error``.
    ctx : click context
        Its context.
    args : sequence of str
        The arguments after ``spg`` (command names, options and values).
    error : Exception
        The usage error the parser raised.

    Returns
    -------
    str or None
        The message, or None when ``error`` is not about the count of an option's numbers.
    """
    if not isinstance(error, _click.exceptions.UsageError):
        return None
    command, rest = _leaf(root, ctx, args)
    param = getattr(error, "param", None)
    name = getattr(error, "option_name", None)
    for candidate in getattr(command, "params", ()):
        if param is None and name is not None and name in getattr(candidate, "opts", ()):
            param = candidate
    if not isinstance(param, TyperOption) or param.nargs < 2:
        return None
    given = [i for i, token in enumerate(rest) if token in param.opts]
    if not given:
        return None
    annotation = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    whole = bool(get_args(annotation)) and all(a is int for a in get_args(annotation))
    values = rest[given[-1] + 1 : given[-1] + 1 + param.nargs]
    count = 0
    while count < len(values) and _is_number(values[count], whole):
        count += 1
    if count == param.nargs:
        return None
    flag = max(param.opts, key=len)
    meaning = NUMBER_MEANINGS.get(flag)
    kind = "whole numbers" if whole else "numbers"
    message = f"{flag} needs {param.nargs} {kind}" + (f" ({meaning})" if meaning else "")
    if count < len(values) and not values[count].startswith("-"):
        number = "a whole number" if whole else "a number"
        return f"{message}, got {count} and {values[count]!r}, which is not {number}"
    return f"{message}, got {count}"
