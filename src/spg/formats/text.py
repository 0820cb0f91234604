"""The text and JSON reading every SPG file format shares: one tokeniser, one number parser and
one file reader, each raising :class:`~spg.errors.InputError` naming the file, line or field.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from spg.errors import InputError

__all__ = ["data_lines", "expect_fields", "new_id", "parse_numbers", "read_json", "read_text"]

_SPLIT = re.compile(r"[,\s]+")


def data_lines(text: str) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(line number, fields)`` of every non-empty line, ``#`` comments removed.

    Fields are separated by whitespace and/or commas; line numbers are 1-based.
    """
    for number, raw in enumerate(text.splitlines(), start=1):
        content = raw.split("#", 1)[0].strip()
        if content:
            yield number, [f for f in _SPLIT.split(content) if f]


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
    """The UTF-8 text of ``path``; a missing or unreadable file raises :class:`InputError`."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such file", source=str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the file: {exc}", source=str(p)) from None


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


def read_json(path: str | Path) -> Any:
    """Load a JSON file; unreadable or malformed files raise :class:`InputError` (with the line)."""
    p = Path(path)
    text = read_text(p)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", source=str(p), line=exc.lineno) from None
