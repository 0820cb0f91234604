"""Writing and reading the QA programme's records (runs with their results, acknowledgements)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select

from spg.errors import InputError
from spg.store import db_qa
from spg.store.convert import finite, text
from spg.store.core import StoreCore
from spg.store.queries import require

__all__ = ["QAAcknowledgementRecord", "QAResultRecord", "QARunRecord", "QAWrites"]

_FREQUENCIES = ("daily", "monthly", "annual")


@dataclass(frozen=True)
class QAResultRecord:
    """One stored test result."""

    name: str
    passed: bool
    value: float | None
    tolerance: float
    unit: str
    detail: str


@dataclass(frozen=True)
class QARunRecord:
    """A stored QA run with its results."""

    id: int
    created_at: dt.datetime
    frequency: str
    room: str
    operator: str
    simulated: bool
    passed: bool
    results: tuple[QAResultRecord, ...]


@dataclass(frozen=True)
class QAAcknowledgementRecord:
    """A physicist's acknowledgement of a failed run."""

    id: int
    created_at: dt.datetime
    run_id: int
    physicist: str
    reason: str


def _result(item: Mapping[str, Any], k: int) -> db_qa.QAResult:
    field = f"results[{k}]"
    try:
        name, passed, value = item["name"], item["passed"], item["value"]
        tolerance, unit, detail = item["tolerance"], item["unit"], item["detail"]
    except (KeyError, TypeError):
        raise InputError(
            "needs name, passed, value, tolerance, unit and detail", field=field
        ) from None
    if not isinstance(passed, bool):
        raise InputError("passed must be true or false", field=f"{field}.passed")
    number = None if value is None else finite(value, f"{field}.value")
    limit = finite(tolerance, f"{field}.tolerance")
    if passed and (number is None or not number <= limit):
        raise InputError(f"passed but {number} is not within {limit}", field=f"{field}.passed")
    return db_qa.QAResult(
        name=text(name, f"{field}.name", max_length=64),
        passed=passed,
        value=number,
        tolerance=limit,
        unit=text(unit, f"{field}.unit", max_length=16, empty=True),
        detail=text(detail, f"{field}.detail", empty=True),
    )


def _run(row: db_qa.QARun, results: Sequence[db_qa.QAResult]) -> QARunRecord:
    return QARunRecord(
        row.id,
        row.created_at,
        row.frequency,
        row.room,
        row.operator,
        row.simulated,
        row.passed,
        tuple(
            QAResultRecord(r.name, r.passed, r.value, r.tolerance, r.unit, r.detail)
            for r in results
        ),
    )


class QAWrites(StoreCore):
    """Record and read QA runs (docs/QA.md)."""

    def record_qa_run(
        self,
        *,
        frequency: str,
        room: str,
        operator: str,
        simulated: bool,
        results: Sequence[Mapping[str, Any]],
        details: Mapping[str, Any] | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record one QA run and all its results in one audited transaction.

        Parameters
        ----------
        frequency : str
            ``daily``, ``monthly`` or ``annual``.
        room, operator : str
        simulated : bool
            Whether the room was simulated.
        results : sequence of mapping
            ``{name, passed, value, tolerance, unit, detail}`` per test (at least one).
        details : mapping, optional
        at : datetime, optional

        Returns
        -------
        int
            The run id.
        """
        if frequency not in _FREQUENCIES:
            raise InputError(f"must be one of {', '.join(_FREQUENCIES)}", field="frequency")
        if not results:
            raise InputError("a QA run needs at least one result", field="results")
        rows = [_result(item, k) for k, item in enumerate(results)]
        passed = all(r.passed for r in rows)
        now = self._now(at)
        with self._write("QA run") as session:
            run = db_qa.QARun(
                created_at=now,
                frequency=frequency,
                room=text(room, "room", max_length=128),
                operator=text(operator, "operator", max_length=128),
                simulated=bool(simulated),
                passed=passed,
                details=dict(details or {}),
            )
            spans = [self._add(session, run)]
            for r in rows:
                r.run_id = run.id
            spans.append(self._add(session, *rows))
            payload = {
                "id": run.id,
                "frequency": frequency,
                "passed": passed,
                "failed": [r.name for r in rows if not r.passed],
            }
            self._audit(session, "qa_run", payload, spans)
            return run.id

    def acknowledge_qa(
        self, run_id: int, *, physicist: str, reason: str, at: dt.datetime | None = None
    ) -> int:
        """Record a physicist's acknowledgement of a failed QA run (audited).

        Raises
        ------
        InputError
            An unknown run, a run that passed, or an empty name or reason.
        """
        who = text(physicist, "physicist", max_length=128)
        why = text(reason, "--reason")
        now = self._now(at)
        with self._write("QA acknowledgement") as session:
            run = require(session, db_qa.QARun, run_id, "run")
            if run.passed:
                raise InputError(f"QA run {run.id} passed: there is nothing to acknowledge")
            row = db_qa.QAAcknowledgement(created_at=now, run_id=run.id, physicist=who, reason=why)
            spans = [self._add(session, row)]
            self._audit(
                session, "qa_acknowledgement", {"id": row.id, "run_id": run.id, "by": who}, spans
            )
            return row.id

    def qa_run(self, run_id: int) -> QARunRecord:
        """The QA run ``run_id`` with its results."""
        with self._read() as session:
            row = require(session, db_qa.QARun, run_id, "run")
            return _run(row, self._qa_results(session, row.id))

    @staticmethod
    def _qa_results(session: Any, run_id: int) -> list[db_qa.QAResult]:
        query = select(db_qa.QAResult).where(db_qa.QAResult.run_id == run_id)
        return list(session.scalars(query.order_by(db_qa.QAResult.id)))

    def qa_runs(self, *, frequency: str | None = None) -> tuple[QARunRecord, ...]:
        """QA runs in recording order, optionally of one frequency."""
        with self._read() as session:
            query = select(db_qa.QARun).order_by(db_qa.QARun.id)
            if frequency is not None:
                query = query.where(db_qa.QARun.frequency == frequency)
            return tuple(_run(r, self._qa_results(session, r.id)) for r in session.scalars(query))

    def latest_qa_run(self, frequency: str) -> QARunRecord | None:
        """The most recent QA run of ``frequency``."""
        with self._read() as session:
            query = (
                select(db_qa.QARun)
                .where(db_qa.QARun.frequency == frequency)
                .order_by(db_qa.QARun.id.desc())
                .limit(1)
            )
            row = session.scalars(query).first()
            return None if row is None else _run(row, self._qa_results(session, row.id))

    def qa_acknowledgements(self, run_id: int | None = None) -> tuple[QAAcknowledgementRecord, ...]:
        """Acknowledgements in order, optionally of one run."""
        with self._read() as session:
            query = select(db_qa.QAAcknowledgement).order_by(db_qa.QAAcknowledgement.id)
            if run_id is not None:
                query = query.where(db_qa.QAAcknowledgement.run_id == run_id)
            return tuple(
                QAAcknowledgementRecord(a.id, a.created_at, a.run_id, a.physicist, a.reason)
                for a in session.scalars(query)
            )

    def qa_trend(self, name: str) -> tuple[tuple[dt.datetime, int, QAResultRecord], ...]:
        """Every stored result of test ``name``: (run time, run id, result), oldest first."""
        with self._read() as session:
            query = (
                select(db_qa.QARun, db_qa.QAResult)
                .join(db_qa.QAResult, db_qa.QAResult.run_id == db_qa.QARun.id)
                .where(db_qa.QAResult.name == name)
                .order_by(db_qa.QARun.id)
            )
            return tuple(
                (
                    run.created_at,
                    run.id,
                    QAResultRecord(r.name, r.passed, r.value, r.tolerance, r.unit, r.detail),
                )
                for run, r in session.execute(query).all()
            )
