"""The console's QA screen and daily-QA gate (issue 14 from the console; docs/CONSOLE.md, "QA").

:class:`ConsoleQA` runs the QA tests through the same workflow function as ``spg qa``
(:func:`~spg.workflow.qa.runner.run_qa`, with the room's
:meth:`~spg.assembly.rooms.OpenRoom.qa_environment` and ``room.toml``'s ``[qa]`` tolerances), and
reads back what ``spg qa list|trend|report`` read: the runs with their results, each test's
values over the runs against its tolerance, a run's HTML report.

The gate is :mod:`spg.workflow.qa_gate`'s, unchanged: :func:`~spg.workflow.qa_gate.qa_notice`
gives the banner the console shows at the start of every stage (the line ``spg`` prints as a
warning), and the workflow's :func:`~spg.workflow.qa_gate.require_daily_qa` refuses the patient
stages in a configured room until a physicist acknowledges the failed run with a reason
(:meth:`ConsoleQA.acknowledge`, the console's ``spg qa acknowledge``).
"""

from __future__ import annotations

import copy
from typing import Any

from spg.config.qa import QATolerances
from spg.errors import InputError
from spg.report.audit import audit_status
from spg.report.qa import qa_html_report
from spg.store import RecordStore
from spg.workflow.context import WorkflowContext
from spg.workflow.qa.runner import TESTS, find_test, run_qa
from spg.workflow.qa.types import Frequency, QARun
from spg.workflow.qa_gate import qa_notice

__all__ = ["ConsoleQA"]


def _frequency(value: str) -> Frequency:
    try:
        return Frequency(value)
    except ValueError:
        names = ", ".join(f.value for f in Frequency)
        raise InputError(f"no QA frequency {value!r} ({names})", field="frequency") from None


class ConsoleQA:
    """QA runs, results, trends and the daily-QA gate for the console (see the module notes).

    Parameters
    ----------
    ctx : WorkflowContext
        The console's context.  A run uses a copy whose chair is ``chair`` (the QA tests' own
        chair moves are not patient moves: they do not wait for "Move chair").
    chair : Chair
        The room's chair itself.
    environment : callable
        ``defects -> QAEnvironment`` (the room's ``qa_environment``).
    tolerances : QATolerances
        ``room.toml``'s ``[qa]``.
    """

    def __init__(
        self, ctx: WorkflowContext, chair: Any, environment: Any, tolerances: QATolerances
    ) -> None:
        self.ctx = ctx
        self.chair = chair
        self.environment = environment
        self.tolerances = tolerances
        self.notice: str | None = qa_notice(ctx.store)

    @property
    def store(self) -> RecordStore:
        """The records."""
        return self.ctx.store

    def refresh(self) -> str | None:
        """Read the gate again (the banner's text, or None)."""
        self.notice = qa_notice(self.store)
        return self.notice

    def run(self, frequency: str, tests: list[str], by: str) -> QARun:
        """Run the tests of ``frequency`` (or only ``tests``) as ``spg qa`` does; recorded."""
        freq = _frequency(frequency)
        for name in tests:
            find_test(name)
        ctx = copy.copy(self.ctx)
        ctx.chair = self.chair
        ctx.operator = by
        try:
            return run_qa(ctx, self.environment(()), freq, tests=tests, tolerances=self.tolerances)
        finally:
            self.refresh()

    def acknowledge(self, run_id: int, reason: str, by: str) -> int:
        """A physicist's review of failed run ``run_id`` (``spg qa acknowledge``); audited."""
        if not reason.strip():
            raise InputError("an acknowledgement needs a reason", field="reason")
        ack = self.store.acknowledge_qa(run_id, physicist=by, reason=reason)
        self.refresh()
        return ack

    def view(self) -> dict[str, Any]:
        """The QA screen: the tests, the runs (newest first) with results and reviews."""
        acks: dict[int, list[dict[str, Any]]] = {}
        for a in self.store.qa_acknowledgements():
            acks.setdefault(a.run_id, []).append(
                {"by": a.physicist, "reason": a.reason, "at": a.created_at.isoformat()}
            )
        runs = list(self.store.qa_runs())[-30:]
        return {
            "notice": self.refresh(),
            "tests": [
                {"name": t.name, "frequency": t.frequency.value, "summary": t.summary}
                for t in TESTS
            ],
            "runs": [
                {
                    "id": r.id,
                    "at": r.created_at.isoformat(),
                    "frequency": r.frequency,
                    "operator": r.operator,
                    "passed": r.passed,
                    "results": [
                        {
                            "name": x.name,
                            "passed": x.passed,
                            "value": x.value,
                            "tolerance": x.tolerance,
                            "unit": x.unit,
                            "detail": x.detail,
                        }
                        for x in r.results
                    ],
                    "acknowledged": acks.get(r.id, []),
                }
                for r in reversed(runs)
            ],
        }

    def trend(self, name: str) -> dict[str, Any]:
        """Test ``name`` over its runs against its tolerance (``spg qa trend``)."""
        test = find_test(name)
        return {
            "name": test.name,
            "runs": [
                {
                    "run_id": run_id,
                    "at": at.isoformat(),
                    "passed": r.passed,
                    "value": r.value,
                    "tolerance": r.tolerance,
                    "unit": r.unit,
                }
                for at, run_id, r in self.store.qa_trend(test.name)
            ],
        }

    def report(self, run_id: int) -> str:
        """Run ``run_id``'s HTML report (``spg qa report --out FILE.html``), with the records'
        audit status verified as it is made.
        """
        run, acks = self.store.qa_run(run_id), self.store.qa_acknowledgements(run_id)
        return qa_html_report(run, acks, audit=audit_status(self.store))
