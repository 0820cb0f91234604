"""The Typer application that every ``spg`` command module registers on.

Command modules stay thin: they parse arguments, call one library or workflow function and render
the result (a readable report, or one JSON object with ``--json``).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Annotated, get_args

import typer
from typer import _click
from typer.core import TyperOption

__all__ = ["app", "spg_version"]


def spg_version() -> str:
    """The installed version of SPG (distribution ``spg-positioning``)."""
    try:
        return version("spg-positioning")
    except PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
        return "unknown"


# Typer's help shows every option's type, flags included ("--yes <bool>", as if it took a
# value) and a pair as "<float,float>..." (as if commas separated repeated values).  Show no
# type for a flag and one placeholder per value of a tuple: "--pixel-scale <float> <float>".
_typer_display = TyperOption.display_type_rich


def _display_type(self: TyperOption, ctx: _click.Context) -> str | None:
    if self.metavar is None and self.is_flag:
        return None
    descriptor = self.type_descriptor
    if self.metavar is None and descriptor.is_tuple:
        return " ".join(f"<{self._bare_type(a)}>" for a in get_args(descriptor.annotation))
    return _typer_display(self, ctx)


TyperOption.display_type_rich = _display_type  # type: ignore[method-assign]

app = typer.Typer(
    name="spg",
    help="SPG: stereo-photogrammetric patient positioning and monitoring.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"spg {spg_version()}")
        raise typer.Exit(0)


@app.callback()
def _main(
    _version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print the version of SPG and exit.",
            callback=_print_version,
            is_eager=True,
        ),
    ] = False,
) -> None:
    """SPG: stereo-photogrammetric patient positioning and monitoring."""
