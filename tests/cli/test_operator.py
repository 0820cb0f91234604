"""The command line's operator: --yes, terminal prompts, and what happens without a terminal."""

from __future__ import annotations

import pytest

from spg.cli._operator import TerminalOperator
from spg.errors import StageRefused
from spg.workflow.operator import Ask


def test_yes_answers_every_question() -> None:
    for simulated in (True, False):
        operator = TerminalOperator(yes=True, simulated=simulated, interactive=False)
        assert all(operator.ask(q, "x") for q in Ask)


def test_without_a_terminal() -> None:
    simulated = TerminalOperator(yes=False, simulated=True, interactive=False)
    assert simulated.ask(Ask.MOUNT_CONTROL_FRAME, "x")  # a step in the simulated room: done
    assert not simulated.ask(Ask.CONFIRM_IDENTIFICATION, "x")  # shown, not confirmed
    assert not simulated.ask(Ask.CONFIRM_MOVE, "x")
    real = TerminalOperator(yes=False, simulated=False, interactive=False)
    with pytest.raises(StageRefused, match="cannot ask the operator to seat the patient on"):
        real.ask(Ask.SEAT_PATIENT, "patient P-1")
    assert not real.ask(Ask.CONFIRM_MOVE, "x")


def test_on_a_terminal_each_question_is_a_prompt(monkeypatch: pytest.MonkeyPatch) -> None:
    asked: list[tuple[str, bool]] = []

    def confirm(text: str, default: bool, err: bool) -> bool:
        assert err  # prompts go to standard error, the report to standard output
        asked.append((text, default))
        return "chair move" not in text

    monkeypatch.setattr("spg.cli._operator.typer.confirm", confirm)
    operator = TerminalOperator(yes=False, simulated=False, interactive=True)
    assert operator.ask(Ask.MOUNT_CONTROL_FRAME, "calibrating cam1")
    assert not operator.ask(Ask.CONFIRM_MOVE, "X +1.00 mm")
    assert asked == [
        ("Mount the control frame on the chair (calibrating cam1)?", True),
        ("Confirm the chair move (X +1.00 mm)?", False),
    ]
