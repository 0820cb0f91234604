"""What the stage commands share: their options, opening the room and the records, figures."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from spg.cli._operator import TerminalOperator
from spg.cli._options import (
    CalibrationsOption,
    ConfigOption,
    DbOption,
    OperatorOption,
    SeedOption,
    YesOption,
)
from spg.cli._options import JsonObjectOption as JsonOption
from spg.cli._render import err_console
from spg.errors import InputError

if TYPE_CHECKING:  # the room and the records load SQLAlchemy, OpenCV …: only when a stage runs
    from spg.config import RoomConfig
    from spg.store import RecordStore
    from spg.workflow.context import WorkflowContext

__all__ = [
    "CalibrationsOption",
    "ConfigOption",
    "DbOption",
    "JsonOption",
    "OperatorOption",
    "SeedOption",
    "YesOption",
    "num",
    "operator_name",
    "stage_context",
    "warn_failed_daily_qa",
]

#: The operator recorded when a simulated room runs without one.
SIMULATED_OPERATOR = "simulation (no operator named)"


def operator_name(config: RoomConfig, given: str | None) -> str:
    """The operator's name for the records: ``--operator``/``$SPG_OPERATOR``.

    A room with any real device refuses a stage without one; the fully simulated room records
    :data:`SIMULATED_OPERATOR`.

    Raises
    ------
    InputError
        No name (in a configured room), or a blank or over-long one.
    """
    if given is None or not given.strip():
        if given is not None:
            raise InputError("the operator's name is blank", field="--operator")
        if config.simulated:
            return SIMULATED_OPERATOR
        raise InputError(
            f"{config.name!r} has real devices: name the operator with --operator NAME "
            "(or SPG_OPERATOR), so that every record says who ran the stage",
            field="--operator",
        )
    name = given.strip()
    if len(name) > 128:
        raise InputError("the operator's name is longer than 128 characters", field="--operator")
    return name


@contextmanager
def stage_context(
    config: Path | None,
    db: str | None,
    calibrations: Path | None,
    seed: int,
    operator: str | None = None,
    yes: bool = True,
) -> Iterator[WorkflowContext]:
    """Open the configured room and the records, and continue the recorded session.

    ``operator`` (``--operator``/``$SPG_OPERATOR``) is refused when missing in a room with real
    devices (:func:`operator_name`); the stage asks the operator through the terminal
    (:class:`~spg.cli._operator.TerminalOperator`; ``yes``: every question answered yes).
    """
    from spg.assembly.rooms import open_stage
    from spg.config import load_config

    room_config = load_config(config)
    who = operator_name(room_config, operator)
    with open_stage(
        room_config, db=db, calibrations=calibrations, seed=seed, operator=who
    ) as stage:
        announce(stage.notes)
        stage.context.asks = TerminalOperator(yes=yes, simulated=room_config.simulated)
        warn_failed_daily_qa(stage.context.store)
        yield stage.context


def announce(notes: Sequence[str]) -> None:
    """Tell the operator what the start of the stage found (one ``spg: note:`` line each)."""
    for note in notes:
        err_console.print(f"spg: note: {note}", soft_wrap=True)


def warn_failed_daily_qa(store: RecordStore) -> None:
    """Show an unacknowledged failed daily QA first, on standard error (docs/QA.md)."""
    from spg.workflow.qa_gate import qa_notice

    notice = qa_notice(store)
    if notice is not None:
        err_console.print(f"[yellow]warning:[/yellow] {notice}", soft_wrap=True)


def num(value: float | None, digits: int = 3) -> str:
    """A figure with ``digits`` decimals, or ``-`` when missing or not finite."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}"
