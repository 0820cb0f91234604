"""Plain-text point files: one target a line, ``id X Y Z`` (object mm) or ``id column row``
(pixels) or ``id x y`` (image mm), whitespace- or comma-separated, ``#`` starts a comment.

Every defect — a duplicate id, a non-numeric or non-finite field, a missing or extra column, an
empty file — raises :class:`~spg.errors.InputError` naming the file and the 1-based line.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spg import inputs
from spg.errors import InputError
from spg.geometry.validate import FloatArray

__all__ = [
    "MAX_POINTS",
    "PointTable",
    "data_lines",
    "format_points",
    "match_ids",
    "parse_numbers",
    "parse_points",
    "read_points",
    "read_text",
    "write_points",
]

_SPLIT = re.compile(r"[,\s]+")


@dataclass(frozen=True)
class PointTable:
    """Named points read from a file.

    Attributes
    ----------
    ids : tuple of str
        Point ids in file order.
    values : (N, D) ndarray of float64
        Coordinates (D = 3 for object points, 2 for image points).
    source : str
        Where the table came from (for error messages).
    lines : tuple of int
        The 1-based line each point was read from.
    """

    ids: tuple[str, ...]
    values: FloatArray
    source: str
    lines: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.ids)

    def as_dict(self) -> dict[str, FloatArray]:
        """``{id: coordinates}``."""
        return {i: self.values[k] for k, i in enumerate(self.ids)}

    def subset(self, ids: Iterable[str]) -> PointTable:
        """The rows for ``ids``, in that order (each must exist)."""
        index = {i: k for k, i in enumerate(self.ids)}
        wanted = list(ids)
        missing = [i for i in wanted if i not in index]
        if missing:
            raise InputError(f"no point with id {', '.join(missing)}", source=self.source)
        rows = [index[i] for i in wanted]
        return PointTable(
            tuple(wanted), self.values[rows], self.source, tuple(self.lines[r] for r in rows)
        )


#: Most points in one file.  A room has tens of targets; the limit bounds the work and the
#: size of every report made from a file (200,000 points once took 515 s as a text report).
MAX_POINTS = 10_000


def data_lines(text: str) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(line number, fields)`` of every non-empty line, ``#`` comments removed.

    Fields are separated by whitespace and/or commas; line numbers are 1-based.
    """
    for number, raw in enumerate(text.splitlines(), start=1):
        content = raw.split("#", 1)[0].strip()
        fields = [f for f in _SPLIT.split(content) if f]
        if fields:  # a line of separators only (",") is empty too
            yield number, fields


def parse_numbers(
    fields: Sequence[str], *, first_position: int, source: str, line: int
) -> list[float]:
    """Convert ``fields`` to finite floats, or raise :class:`InputError` naming the field.

    Parameters
    ----------
    fields : sequence of str
        The numeric fields of one line.
    first_position : int
        1-based position of ``fields[0]`` on its line (for the message).
    source : str
        File name for the message.
    line : int
        1-based line number for the message.
    """
    values = []
    for position, field in enumerate(fields, start=first_position):
        try:
            value = float(field)
        except ValueError:
            raise InputError(
                f"field {position} ({field!r}) is not a number", source=source, line=line
            ) from None
        if not math.isfinite(value):
            raise InputError(
                f"field {position} ({field!r}) is not finite", source=source, line=line
            )
        values.append(value)
    return values


def read_text(path: str | Path) -> str:
    """The UTF-8 text of ``path``; a missing, unreadable, non-regular or too large file (the
    limits of :mod:`spg.inputs`) raises :class:`InputError`.
    """
    return inputs.read_text(path)


def parse_points(text: str, columns: int, source: str = "<text>") -> PointTable:
    """Parse point text with ``columns`` numeric columns after the id.

    Parameters
    ----------
    text : str
        File contents.
    columns : int
        2 (``id column row`` / ``id x y``) or 3 (``id X Y Z``).
    source : str
        Name used in error messages.

    Returns
    -------
    PointTable
    """
    ids: list[str] = []
    rows: list[list[float]] = []
    lines: list[int] = []
    seen: dict[str, int] = {}
    for number, fields in data_lines(text):
        if len(ids) >= MAX_POINTS:
            raise InputError(
                f"more than {MAX_POINTS:,} points: the limit of a point file",
                source=source,
                line=number,
            )
        if len(fields) != columns + 1:
            raise InputError(
                f"expected an id and {columns} numbers, found {len(fields)} field(s)",
                source=source,
                line=number,
            )
        point_id = fields[0]
        if point_id in seen:
            raise InputError(
                f"duplicate id {point_id!r} (first on line {seen[point_id]})",
                source=source,
                line=number,
            )
        values = parse_numbers(fields[1:], first_position=2, source=source, line=number)
        seen[point_id] = number
        ids.append(point_id)
        rows.append(values)
        lines.append(number)
    if not ids:
        raise InputError("the file holds no points", source=source)
    return PointTable(tuple(ids), np.array(rows, dtype=np.float64), source, tuple(lines))


def read_points(path: str | Path, columns: int) -> PointTable:
    """Read a point file; see :func:`parse_points`.  Unreadable files raise :class:`InputError`."""
    return parse_points(read_text(path), columns, source=str(path))


def match_ids(first: PointTable, second: PointTable) -> tuple[PointTable, PointTable]:
    """Pair two tables by id; an id in ``second`` with no partner in ``first`` is an error.

    Ids of ``first`` that ``second`` lacks are allowed (e.g. control points not seen by a
    camera).  Returns both tables restricted to the common ids, in ``second``'s order.
    """
    index = set(first.ids)
    for point_id, line in zip(second.ids, second.lines, strict=True):
        if point_id not in index:
            raise InputError(
                f"id {point_id!r} has no partner in {first.source}", source=second.source, line=line
            )
    return first.subset(second.ids), second


def format_points(points: Mapping[str, FloatArray] | PointTable, digits: int = 4) -> str:
    """Format points as ``id v1 v2 …`` lines."""
    items = points.as_dict().items() if isinstance(points, PointTable) else points.items()
    return "".join(
        f"{i} " + " ".join(f"{float(v):.{digits}f}" for v in np.atleast_1d(vals)) + "\n"
        for i, vals in items
    )


def write_points(path: str | Path, points: Mapping[str, FloatArray] | PointTable) -> None:
    """Write points in the format :func:`read_points` reads."""
    Path(path).write_text(format_points(points), encoding="utf-8")
