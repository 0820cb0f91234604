"""The operator in the loop: what a stage asks the person at the console, through one interface.

The stages ask at the points where the thesis' procedure needs a person (§8.1-8.4): mount the
control frame before calibrating, remove it afterwards, seat the patient, confirm the
identification of the reference targets, confirm each chair move; and in the QA programme of a
configured room, place the QA phantom, confirm the chair's QA trajectory and make the physical
faults of the annual interlock check.  They ask through :class:`Operator`, implemented by the
command line (terminal prompts; ``--yes`` answers for the operator in scripted use) and later by
the console.  An answer "no" stops the stage: it raises :class:`~spg.errors.StageRefused` naming
what was declined, after recording the answer.

A measurement SPG cannot make itself (the end-to-end test's hidden-target offset, measured on
film, a portal or CBCT image or the phantom's mechanical readout) is entered through
:class:`Measurer`, an operator that can also take values; an operator without it, or one who
enters nothing, leaves the test not run.  There is no default value.
"""

from __future__ import annotations

import enum
from typing import Protocol

__all__ = ["Ask", "Entry", "Measurer", "Operator", "Unattended"]


class Ask(enum.Enum):
    """What a stage asks the operator; the value is the question as shown."""

    MOUNT_CONTROL_FRAME = "mount the control frame on the chair"
    REMOVE_CONTROL_FRAME = "remove the control frame"
    SEAT_PATIENT = "seat the patient on the chair"
    CONFIRM_IDENTIFICATION = "confirm the identification of the reference targets"
    CONFIRM_MOVE = "confirm the chair move"
    PLACE_QA_PHANTOM = "place the QA phantom at the isocentre"
    CONFIRM_QA_TRAJECTORY = "confirm the chair moves along the QA trajectory"
    CONFIRM_QA_CROSSINGS = "confirm the chair moves the QA phantom through the tolerance"
    QA_LIGHTS_OFF = "switch the ring lights off once the beam permit is on"
    QA_COVER_TARGET = "cover one reference target by hand once the beam permit is on"
    QA_UNPLUG_CAMERA = "unplug one camera once the beam permit is on"
    QA_RESTORE_ROOM = "restore the room: lights on, hand away, every camera plugged in"

    @property
    def is_confirmation(self) -> bool:
        """A judgement on what SPG found (identification, move), not a step in the room."""
        return self in (
            Ask.CONFIRM_IDENTIFICATION,
            Ask.CONFIRM_MOVE,
            Ask.CONFIRM_QA_TRAJECTORY,
            Ask.CONFIRM_QA_CROSSINGS,
        )


class Entry(enum.Enum):
    """A value the operator enters (measured outside SPG); the value is the request as shown."""

    HIDDEN_TARGET_OFFSET = (
        "enter the hidden target's measured offset from the isocentre (mm: x y z, beam frame)"
    )

    @property
    def size(self) -> int:
        """How many numbers the entry holds."""
        return 3


class Operator(Protocol):
    """The person at the console, as the stages see them."""

    def ask(self, question: Ask, detail: str) -> bool:
        """Ask ``question`` (with ``detail``: what SPG found, what it will do); True to go on."""
        ...


class Measurer(Operator, Protocol):
    """An operator who can also enter measured values (a terminal, the console)."""

    def enter(self, entry: Entry, detail: str) -> tuple[float, ...] | None:
        """The values entered for ``entry`` (``entry.size`` finite numbers), or ``None`` when
        nothing was entered (the test is then not run: there is no default).
        """
        ...


class Unattended:
    """Answers yes to everything: scripted use (``--yes``), the demo and the tests."""

    def ask(self, question: Ask, detail: str) -> bool:
        """Always go on."""
        return True
