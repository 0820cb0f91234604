"""Exceptions shared by every layer of SPG.

Every error a user can provoke derives from :class:`SPGError`; the command line prints its message
and exits non-zero without a traceback.  Estimation that can fail either returns a result whose
``accepted``/``reason`` fields are honest or raises one of the specific subclasses below.  A gross
error found by data snooping is not an exception: the result lists its suspects, and an estimate
that cannot be accepted with them (a DLT calibration) says so in its ``reason``.
"""

from __future__ import annotations


class SPGError(Exception):
    """Base class of every error SPG reports to its user."""


class InputError(SPGError, ValueError):
    """Bad input: a file, line or field that cannot be used.

    Parameters
    ----------
    message : str
        What is wrong.
    source : str, optional
        The file (or other source) the input came from.
    line : int, optional
        1-based line number in ``source``.
    field : str, optional
        The field or key that is wrong.
    """

    def __init__(
        self,
        message: str,
        *,
        source: str | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.source = source
        self.line = line
        self.field = field
        self.detail = message
        where = ""
        if source is not None:
            where = f"{source}"
            if line is not None:
                where += f", line {line}"
            where += ": "
        if field is not None:
            message = f"{field}: {message}"
        super().__init__(where + message)


class ShapeError(InputError):
    """An array argument has the wrong shape or contains non-finite values."""


class DegenerateGeometry(SPGError):
    """The geometry of the problem does not determine the unknowns (e.g. coplanar control)."""


class ConvergenceError(SPGError):
    """An iterative adjustment did not converge."""


class CalibrationRejected(SPGError):
    """A camera calibration was computed but failed an acceptance rule."""


class DeviceFault(SPGError):
    """A device (camera, chair, interlock relay) failed or answered wrongly."""


class StageRefused(SPGError):
    """The session state machine refused an action; the message names the missing step."""


def describe_exception(exc: BaseException) -> str:
    """``Type: message`` of an exception (``Type`` alone when it has no message), for the
    reasons in records, event logs and replies: the one way SPG names an unexpected error.

    >>> describe_exception(ValueError("bad")), describe_exception(KeyboardInterrupt())
    ('ValueError: bad', 'KeyboardInterrupt')
    """
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
