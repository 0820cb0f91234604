"""The ``spg`` command line.

Each command group lives in its own module and registers itself on :data:`spg.cli.app.app`;
importing the modules below is what makes the commands available.
"""

from __future__ import annotations

import sys

# Command modules, imported for their registration side effect: add yours to this list.  The
# order is the order of ``spg --help``: the treatment's stages first (calibrate-room,
# system-check, position, monitor, demo: spg.cli.workflow registers them in that order), the
# console, then the records, the devices, and the single photogrammetric tools.
# isort: off
from spg.cli import _render, workflow, console  # noqa: F401
from spg.cli import records, report, audit  # noqa: F401
from spg.cli import qa, devices  # noqa: F401
from spg.cli import calibrate, core_commands, imaging, bundle  # noqa: F401
from spg.cli import plan  # noqa: F401

# isort: on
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
        app(args=argv, prog_name="spg")
    except SPGError as exc:
        print(f"spg: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # typer/click always end by raising SystemExit
        code = exc.code
        if code is None:
            return 0
        if isinstance(code, int):
            return code
        print(code, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("spg: interrupted", file=sys.stderr)
        return 130
    return 0
