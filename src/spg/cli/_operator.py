"""The command line's operator: the stages' questions as terminal prompts (``--yes``: scripted).

* ``--yes``: every question is answered yes (today's scripted use, and the tests);
* on a terminal: each question is a prompt on standard error (default yes for a step in the
  room, no for a confirmation of what SPG found);
* without a terminal and without ``--yes``: a confirmation is answered no (the identification is
  shown, nothing moves); a step in the room is taken as done in the simulated room, and refused in
  a room with real devices (nobody could be asked to mount the frame or seat the patient).
"""

from __future__ import annotations

import sys

import typer

from spg.errors import StageRefused
from spg.workflow.operator import Ask

__all__ = ["TerminalOperator"]


class TerminalOperator:
    """Asks on the terminal (see the module docstring).

    Parameters
    ----------
    yes : bool
        ``--yes``: answer every question yes.
    simulated : bool
        The room has no real device.
    interactive : bool, optional
        Whether a person can answer (default: standard input is a terminal).
    """

    def __init__(self, *, yes: bool, simulated: bool, interactive: bool | None = None) -> None:
        self.yes = yes
        self.simulated = simulated
        self.interactive = sys.stdin.isatty() if interactive is None else interactive

    def ask(self, question: Ask, detail: str) -> bool:
        """The operator's answer to ``question``."""
        if self.yes:
            return True
        if self.interactive:
            return bool(
                typer.confirm(
                    f"{question.value[0].upper()}{question.value[1:]} ({detail})?",
                    default=not question.is_confirmation,
                    err=True,
                )
            )
        if question.is_confirmation:
            return False
        if self.simulated:
            return True
        raise StageRefused(
            f"cannot ask the operator to {question.value}: no terminal; run the command on a "
            "terminal, or answer for the operator with --yes"
        )
