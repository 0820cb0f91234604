"""The ``spg`` command line.

Each command group lives in its own module and registers itself on :data:`spg.cli.app.app`;
importing the modules below is what makes the commands available.
"""

from __future__ import annotations

import sys

# Command modules, imported for their registration side effect: add yours to this list.
from spg.cli import (  # noqa: F401
    _render,
)
from spg.cli.app import app
from spg.errors import SPGError

__all__ = ["app", "main"]


def main(argv: list[str] | None = None) -> int:
    """Run the ``spg`` command; a user error prints one line and exits with status 2.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; defaults to ``sys.argv[1:]``.

    Returns
    -------
    int
        The process exit status.
    """
    try:
        status = app(args=argv, prog_name="spg", standalone_mode=False)
    except SPGError as exc:
        print(f"spg: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # typer.Exit inside commands
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except KeyboardInterrupt:
        print("spg: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # click usage errors and the like
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            return exc.exit_code
        if isinstance(exc, click.exceptions.Exit):
            return exc.exit_code
        if isinstance(exc, click.exceptions.Abort):
            print("spg: aborted", file=sys.stderr)
            return 1
        raise
    return status if isinstance(status, int) else 0
