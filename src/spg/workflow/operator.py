"""The operator in the loop: what a stage asks the person at the console, through one interface.

The stages ask at the points where the thesis' procedure needs a person (§8.1-8.4): mount the
control frame before calibrating, remove it afterwards, seat the patient, confirm the
identification of the reference targets, confirm each chair move; and in the QA programme of a
configured room, place the QA phantom and confirm the chair's QA trajectory.  They ask through
:class:`Operator`, implemented by the command line (terminal prompts; ``--yes`` answers for the
operator in scripted use) and later by the console.  An answer "no" stops the stage: it raises
:class:`~spg.errors.StageRefused` naming what was declined, after recording the answer.
"""

from __future__ import annotations

import enum
from typing import Protocol

__all__ = ["Ask", "Operator", "Unattended"]


class Ask(enum.Enum):
    """What a stage asks the operator; the value is the question as shown."""

    MOUNT_CONTROL_FRAME = "mount the control frame on the chair"
    REMOVE_CONTROL_FRAME = "remove the control frame"
    SEAT_PATIENT = "seat the patient on the chair"
    CONFIRM_IDENTIFICATION = "confirm the identification of the reference targets"
    CONFIRM_MOVE = "confirm the chair move"
    PLACE_QA_PHANTOM = "place the QA phantom at the isocentre"
    CONFIRM_QA_TRAJECTORY = "confirm the chair moves along the QA trajectory"

    @property
    def is_confirmation(self) -> bool:
        """A judgement on what SPG found (identification, move), not a step in the room."""
        return self in (Ask.CONFIRM_IDENTIFICATION, Ask.CONFIRM_MOVE, Ask.CONFIRM_QA_TRAJECTORY)


class Operator(Protocol):
    """The person at the console, as the stages see them."""

    def ask(self, question: Ask, detail: str) -> bool:
        """Ask ``question`` (with ``detail``: what SPG found, what it will do); True to go on."""
        ...


class Unattended:
    """Answers yes to everything: scripted use (``--yes``), the demo and the tests."""

    def ask(self, question: Ask, detail: str) -> bool:
        """Always go on."""
        return True
