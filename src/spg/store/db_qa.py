"""SQLAlchemy models of the QA programme's records (docs/QA.md): runs, results, acknowledgements.

Append-only like every record table (migration ``0004_qa``): a QA run is written once with all
its results; a physicist's acknowledgement of a failed run is a new row, never an edit.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import Float, ForeignKey, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from spg.store.db import Base

__all__ = ["QA_TABLES", "QAAcknowledgement", "QAResult", "QARun"]


class QARun(Base):
    """One QA run: who ran which frequency's tests, when, in which room, and the verdict."""

    __tablename__ = "qa_runs"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    frequency: Mapped[str] = mapped_column(String(16))
    room: Mapped[str] = mapped_column(String(128))
    operator: Mapped[str] = mapped_column(String(128))
    simulated: Mapped[bool]
    passed: Mapped[bool]
    details: Mapped[dict[str, Any]]


class QAResult(Base):
    """One test's figure in a QA run (mm, degrees, ms or a count)."""

    __tablename__ = "qa_results"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("qa_runs.id"))
    name: Mapped[str] = mapped_column(String(64))
    passed: Mapped[bool]
    value: Mapped[float | None] = mapped_column(Float)
    tolerance: Mapped[float] = mapped_column(Float)
    unit: Mapped[str] = mapped_column(String(16))
    detail: Mapped[str] = mapped_column(Text)


class QAAcknowledgement(Base):
    """A physicist's acknowledgement of a failed QA run, with the reason."""

    __tablename__ = "qa_acknowledgements"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[dt.datetime]
    run_id: Mapped[int] = mapped_column(ForeignKey("qa_runs.id"))
    physicist: Mapped[str] = mapped_column(String(128))
    reason: Mapped[str] = mapped_column(Text)


#: The QA record tables, in reference order (appended to :data:`spg.store.db.RECORD_TABLES`).
QA_TABLES: tuple[str, ...] = ("qa_runs", "qa_results", "qa_acknowledgements")
