"""Plain-text point files: one target a line, ``id X Y Z`` (object mm) or ``id column row``
(pixels) or ``id x y`` (image mm), whitespace- or comma-separated, ``#`` starts a comment.

Every defect — a duplicate id, a non-numeric or non-finite field, a missing or extra column, an
empty file — raises :class:`~spg.errors.InputError` naming the file and the 1-based line.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spg.errors import InputError
from spg.formats.text import data_lines, expect_fields, new_id, parse_numbers, read_text
from spg.geometry.validate import FloatArray
from spg.outputs import write_private_text

__all__ = [
    "MAX_POINTS",
    "PointTable",
    "format_points",
    "match_ids",
    "parse_points",
    "point_json",
    "read_points",
    "write_points",
]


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
        expect_fields(
            fields, columns + 1, f"an id and {columns} numbers", source=source, line=number
        )
        point_id = fields[0]
        new_id(seen, point_id, source=source, line=number)
        values = parse_numbers(fields[1:], first_position=2, source=source, line=number)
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
    write_private_text(path, format_points(points))


def point_json(
    xyz: FloatArray, std: FloatArray, number: Callable[[float], Any] = float
) -> dict[str, Any]:
    """A point and its standard deviations as the JSON keys ``X Y Z sX sY sZ`` (mm).

    Parameters
    ----------
    xyz, std : (3,) array_like of float, mm
        Coordinates and their standard deviations.
    number : callable, optional
        How each value is written (default :class:`float`; e.g. NaN → ``None``).
    """
    return {
        "X": number(xyz[0]),
        "Y": number(xyz[1]),
        "Z": number(xyz[2]),
        "sX": number(std[0]),
        "sY": number(std[1]),
        "sZ": number(std[2]),
    }
