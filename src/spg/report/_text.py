"""Plain-text building blocks of the reports: a title, ``key: value`` lines, fixed-width tables.

Reports are plain UTF-8 text so that they can be printed, kept beside the records and read
without SPG (the thesis stores "the full results … in an output file for possible later
reference", §8.1.5).
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Sequence

from spg.store.clinic import Provenance

__all__ = ["Text", "number", "provenance_fields"]


def number(value: float | None, digits: int = 3, *, signed: bool = False) -> str:
    """``value`` with ``digits`` decimals; ``-`` for None or a non-finite value."""
    if value is None or not math.isfinite(float(value)):
        return "-"
    v = float(value) + 0.0  # no "-0.000"
    if round(v, digits) == 0.0:
        v = 0.0
    return f"{v:+.{digits}f}" if signed else f"{v:.{digits}f}"


class Text:
    """A report under construction."""

    def __init__(self, title: str) -> None:
        self._lines: list[str] = [title, "=" * len(title), ""]

    def section(self, title: str) -> None:
        """A sub-heading."""
        if self._lines[-1] != "":
            self._lines.append("")
        self._lines.extend([title, "-" * len(title)])

    def line(self, text: str = "") -> None:
        """One line of text."""
        self._lines.append(text)

    def fields(self, pairs: Sequence[tuple[str, str]]) -> None:
        """``key : value`` lines with the colons aligned."""
        width = max((len(k) for k, _ in pairs), default=0)
        for key, value in pairs:
            self._lines.append(f"{key.ljust(width)} : {value}")

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]], *, left: int = 1) -> None:
        """A fixed-width table; the first ``left`` columns are left-aligned, the rest right."""
        cells = [list(header), *[list(r) for r in rows]]
        widths = [max(len(row[i]) for row in cells) for i in range(len(header))]

        def fmt(row: Sequence[str]) -> str:
            parts = [
                c.ljust(w) if i < left else c.rjust(w)
                for i, (c, w) in enumerate(zip(row, widths, strict=True))
            ]
            return "  ".join(parts).rstrip()

        self._lines.append(fmt(header))
        self._lines.append("  ".join("-" * w for w in widths))
        self._lines.extend(fmt(r) for r in rows)

    def render(self) -> str:
        """The report, ending with one newline."""
        lines = list(self._lines)
        while lines and lines[-1] == "":
            lines.pop()
        return "\n".join(lines) + "\n"


def when(value: dt.datetime) -> str:
    """A record's time as ``YYYY-MM-DD HH:MM:SS UTC``."""
    return value.astimezone(dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def provenance_fields(where: Provenance | None) -> list[tuple[str, str]]:
    """The header every treatment report starts with: patient, plan, field, fraction, operator.

    A value the records do not hold (a record made before revision ``0006_clinic``, or outside a
    fraction) reads ``not recorded``, never a guess.
    """
    missing = "not recorded"
    if where is None:
        where = Provenance(None, None, None, None, None, None, None)
    fraction = missing
    if where.fraction_id is not None:
        fraction = f"{where.fraction_number} (session {where.fraction_id}, room {where.room})"
    return [
        ("patient", where.patient or missing),
        ("plan", missing if where.plan_id is None else str(where.plan_id)),
        ("field", where.field or missing),
        ("fraction", fraction),
        ("operator", where.operator or missing),
    ]
