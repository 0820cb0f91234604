"""The QA programme's vocabulary: frequencies, one test's result, the registry entry, a run."""

from __future__ import annotations

import datetime as dt
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from spg.config.qa import NOT_RUN, QATolerances, qa_status
from spg.errors import InputError, StageRefused
from spg.workflow.context import WorkflowContext
from spg.workflow.operator import Ask, Entry
from spg.workflow.qa.environment import QAEnvironment, QANotRun

__all__ = ["Frequency", "QAContext", "QAResult", "QARun", "QATest"]


class Frequency(enum.Enum):
    """How often a test is due (AAPM TG-142's daily, monthly and annual checks)."""

    DAILY = "daily"
    MONTHLY = "monthly"
    ANNUAL = "annual"


@dataclass(frozen=True)
class QAResult:
    """One QA test's outcome.

    Attributes
    ----------
    name : str
        The test (``static-position``); ``spg qa list`` lists them.
    passed : bool
        ``value <= tolerance`` and nothing else went wrong (``detail`` says what did).
    value : float or None
        The measured figure, in ``unit``; ``None`` when the test could not measure it.
    tolerance : float
        Its limit, in ``unit``.
    unit : str
        ``mm``, ``deg``, ``ms`` or ``count``.
    detail : str
        What was measured and how, or why it failed.
    """

    name: str
    passed: bool
    value: float | None
    tolerance: float
    unit: str
    detail: str

    def __post_init__(self) -> None:
        if self.value is not None and not math.isfinite(self.value):
            raise InputError(f"QA value must be finite, got {self.value}", field=self.name)
        if self.passed and (self.value is None or not self.value <= self.tolerance):
            raise InputError(
                f"a passed QA test needs a value within its tolerance, got {self.value}",
                field=self.name,
            )

    @classmethod
    def judge(cls, name: str, value: float, tolerance: float, unit: str, detail: str) -> QAResult:
        """Passed exactly when ``value <= tolerance`` (a NaN fails)."""
        ok = math.isfinite(value) and value <= tolerance
        return cls(name, ok, value if math.isfinite(value) else None, tolerance, unit, detail)

    @classmethod
    def failed(cls, name: str, tolerance: float, unit: str, detail: str) -> QAResult:
        """A test that could not measure its figure."""
        return cls(name, False, None, tolerance, unit, detail)

    @classmethod
    def not_run(cls, name: str, why: str) -> QAResult:
        """A test the operator stopped (a step declined): not passed, recorded as not run."""
        return cls(name, False, None, 0.0, "", NOT_RUN + why)

    @property
    def status(self) -> str:
        """``passed``, ``failed`` or ``not run``."""
        return qa_status(self.passed, self.detail)

    def to_json(self) -> dict[str, Any]:
        """``{name, passed, status, value, tolerance, unit, detail}``."""
        return {
            "name": self.name,
            "passed": self.passed,
            "status": self.status,
            "value": self.value,
            "tolerance": self.tolerance,
            "unit": self.unit,
            "detail": self.detail,
        }


@dataclass
class QAContext:
    """What every QA test function is handed: the workflow context, the room's capabilities,
    the tolerances, and a memo for measurements two tests share (one grab, two figures).
    """

    ctx: WorkflowContext
    env: QAEnvironment
    tolerances: QATolerances
    memo: dict[str, Any] = field(default_factory=dict)

    def ask(self, question: Ask, detail: str) -> None:
        """Ask the operator (recorded); a "no" ends the test as not run (:class:`QANotRun`).

        In the simulated room the context's operator is unattended: the simulator places the
        phantom and mounts the control frame itself.
        """
        try:
            self.ctx.confirm(question, detail)
        except StageRefused as exc:
            raise QANotRun(str(exc)) from None

    def enter(self, entry: Entry, detail: str) -> tuple[float, ...]:
        """The values the operator enters for ``entry``, recorded with who entered them.

        Raises
        ------
        QANotRun
            The operator interface cannot take values, or nothing was entered: no default.
        InputError
            The operator entered something other than ``entry.size`` finite numbers.
        """
        enter = getattr(self.ctx.asks, "enter", None)
        if enter is None:
            raise QANotRun(f"this operator interface cannot {entry.value}")
        values = enter(entry, detail)
        who = self.ctx.operator
        if values is None:
            self.ctx.record_action(f"asked: {entry.value}", {"detail": detail, "answer": None})
            raise QANotRun(f"nothing was entered: {entry.value}")
        numbers = tuple(float(v) for v in values)
        if len(numbers) != entry.size or not all(math.isfinite(v) for v in numbers):
            raise InputError(
                f"{entry.value}: expected {entry.size} finite numbers, got {values!r}",
                field="entry",
            )
        self.ctx.record_action(
            f"entered: {entry.value}",
            {"detail": detail, "values": list(numbers), "entered_by": who},
        )
        return numbers


@dataclass(frozen=True)
class QATest:
    """A registered QA test: its name, frequency, function and one line on what it checks."""

    name: str
    frequency: Frequency
    run: Callable[[QAContext], QAResult]
    summary: str
    source: str


@dataclass(frozen=True)
class QARun:
    """A recorded QA run."""

    run_id: int
    frequency: Frequency
    results: tuple[QAResult, ...]
    room: str
    operator: str
    at: dt.datetime

    @property
    def passed(self) -> bool:
        """Every test passed."""
        return all(r.passed for r in self.results)

    @property
    def failed(self) -> tuple[str, ...]:
        """The names of the tests that failed."""
        return tuple(r.name for r in self.results if not r.passed)

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` object: ``run_id``, ``frequency``, ``passed``, ``tests``."""
        return {
            "run_id": self.run_id,
            "frequency": self.frequency.value,
            "room": self.room,
            "operator": self.operator,
            "at": self.at.isoformat(),
            "passed": self.passed,
            "tests": [r.to_json() for r in self.results],
        }
