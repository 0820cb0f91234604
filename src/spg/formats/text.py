"""The text and JSON reading every SPG file format shares: one tokeniser, one number parser and
one file reader, each raising :class:`~spg.errors.InputError` naming the file, line or field.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from spg import inputs
from spg.errors import InputError

__all__ = ["data_lines", "expect_fields", "new_id", "parse_numbers", "read_json", "read_text"]

_SPLIT = re.compile(r"[,\s]+")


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
    limits of :mod:`spg.inputs`, the shared reader) raises :class:`InputError`.
    """
    return inputs.read_text(path)


def expect_fields(
    fields: Sequence[str], count: int, expected: str, *, source: str, line: int
) -> None:
    """Raise :class:`InputError` ("expected …, found N field(s)") unless there are ``count``."""
    if len(fields) != count:
        raise InputError(
            f"expected {expected}, found {len(fields)} field(s)", source=source, line=line
        )


def new_id(seen: dict[str, int], point_id: str, *, source: str, line: int) -> str:
    """Record ``point_id`` as read on ``line``; an id seen before raises :class:`InputError`."""
    if point_id in seen:
        raise InputError(
            f"duplicate id {point_id!r} (first on line {seen[point_id]})",
            source=source,
            line=line,
        )
    seen[point_id] = line
    return point_id


def read_json(path: str | Path, *, finite: bool = True) -> Any:
    """Load a JSON file; unreadable, malformed or hostile files (nesting, integer digits,
    non-finite numbers: the limits of :mod:`spg.inputs`) raise :class:`InputError` (with the line).

    ``finite=False`` decodes ``NaN`` and ``±Infinity`` for a parser that refuses them naming the
    key.
    """
    return inputs.read_json(path, finite=finite)
