"""The command line's operator: the stages' questions as terminal prompts (``--yes``: scripted).

* ``--yes``: every question is answered yes (today's scripted use, and the tests);
* on a terminal: each question is a prompt on standard error (default yes for a step in the
  room, no for a confirmation of what SPG found);
* without a terminal and without ``--yes``: a confirmation is answered no (the identification is
  shown, nothing moves); a step in the room is taken as done in the simulated room, and refused in
  a room with real devices (nobody could be asked to mount the frame or seat the patient).

A measured value (:class:`~spg.workflow.operator.Entry`: the end-to-end test's hidden-target
offset) is taken from its command-line option when one was given (scripted use), else prompted
for on a terminal; without either nothing is entered, and the test is not run.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping

import typer

from spg.errors import StageRefused
from spg.workflow.operator import Ask, Entry

__all__ = ["TerminalOperator", "parse_numbers"]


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
    values : mapping of Entry to tuple of float, optional
        Values given on the command line for the entries (scripted use).
    """

    def __init__(
        self,
        *,
        yes: bool,
        simulated: bool,
        interactive: bool | None = None,
        values: Mapping[Entry, tuple[float, ...]] | None = None,
    ) -> None:
        self.yes = yes
        self.simulated = simulated
        self.interactive = sys.stdin.isatty() if interactive is None else interactive
        self.values = dict(values or {})

    def enter(self, entry: Entry, detail: str) -> tuple[float, ...] | None:
        """The values for ``entry``: from the command line, else prompted; None: not entered."""
        if entry in self.values:
            return self.values[entry]
        if not self.interactive:
            return None
        while True:
            text = str(
                typer.prompt(
                    f"{entry.value[0].upper()}{entry.value[1:]} ({detail}); empty: not measured",
                    default="",
                    show_default=False,
                    err=True,
                )
            ).strip()
            if not text:
                return None
            try:
                numbers = parse_numbers(text, entry.size)
            except ValueError as exc:
                typer.echo(f"  {exc}", err=True)
                continue
            return numbers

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


def parse_numbers(text: str, size: int) -> tuple[float, ...]:
    """``size`` finite numbers separated by spaces or commas (ValueError otherwise)."""
    parts = text.replace(",", " ").split()
    try:
        numbers = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"expected {size} numbers, got {text!r}") from None
    if len(numbers) != size or not all(math.isfinite(v) for v in numbers):
        raise ValueError(f"expected {size} finite numbers, got {text!r}")
    return numbers
