"""The ``spg`` command line.

Each command group lives in its own module and registers itself on :data:`spg.cli.app.app`;
:data:`spg.cli.app.COMMANDS` names each command's module, which is imported only when that command
runs, so that ``spg --help`` and every command start without the libraries of the others.
"""

from __future__ import annotations

import signal
import sys
import threading
from types import FrameType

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
    # SIGTERM (a service manager, ``kill``) ends SPG as Ctrl-C does, so every clean-up runs:
    # devices released, the permit dropped, the records closed.  ``spg monitor`` turns both into
    # the operator's stop for the length of its loop.
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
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
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    return 0


def _terminate(_signum: int, _frame: FrameType | None) -> None:
    raise KeyboardInterrupt
