"""Files of the theodolite survey (§6.2): stations and observations (the result's JSON is
:mod:`spg.report.survey`).

STATIONS — one station a line, ``name X Y Z`` (mm, the instrument centre in the laboratory
frame, Y up), whitespace- or comma-separated, ``#`` starts a comment (the point-file format of
:mod:`spg.formats.points`)::

    # pillar  X        Y       Z
    P1        3083.0   1300.0  5420.0

OBSERVATIONS — one sighting a line, ``station target horizontal vertical`` with the horizontal
circle reading and the vertical angle in decimal degrees (zenith angles unless elevations are
asked for).  A target that is also a station is a back-sight and orients the circle::

    # station target  Hz         V
    P1        1       183.41172  94.58211
    P1        P2      241.02210  90.17330

Every defect raises :class:`~spg.errors.InputError` naming the file and the 1-based line.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from pathlib import Path

from spg.errors import InputError
from spg.formats.points import read_points
from spg.formats.text import data_lines, expect_fields, parse_numbers, read_text
from spg.geometry.survey import Station, TheodoliteObservations, VerticalAngle

__all__ = ["parse_observations", "read_observations", "read_stations"]


def read_stations(path: str | Path) -> list[Station]:
    """Read a STATIONS file (``name X Y Z``, mm)."""
    table = read_points(path, 3)
    return [Station(n, table.values[k]) for k, n in enumerate(table.ids)]


def parse_observations(
    text: str,
    source: str = "<observations>",
    vertical: VerticalAngle = VerticalAngle.ZENITH,
    stations: Collection[str] | None = None,
) -> TheodoliteObservations:
    """Parse OBSERVATIONS text (``station target horizontal vertical``, degrees).

    With ``stations`` (the names of the STATIONS file) a sighting from any other station is an
    error naming its line.
    """
    st: list[str] = []
    tg: list[str] = []
    hz: list[float] = []
    vt: list[float] = []
    seen: dict[tuple[str, str], int] = {}
    for number, fields in data_lines(text):
        expect_fields(fields, 4, "station, target and two angles", source=source, line=number)
        values = parse_numbers(fields[2:], first_position=3, source=source, line=number)
        key = (fields[0], fields[1])
        if key in seen:
            raise InputError(
                f"{fields[1]} is observed again from {fields[0]} (first on line {seen[key]})",
                source=source,
                line=number,
            )
        if fields[0] == fields[1]:
            raise InputError("a station cannot observe itself", source=source, line=number)
        if stations is not None and fields[0] not in stations:
            raise InputError(
                f"unknown station {fields[0]!r} (not in the stations file)",
                source=source,
                line=number,
            )
        zen = values[1] if vertical is VerticalAngle.ZENITH else 90.0 - values[1]
        if not 0.0 < zen < 180.0:
            raise InputError(
                f"vertical angle {values[1]} is out of range for {vertical.value} angles",
                source=source,
                line=number,
            )
        seen[key] = number
        st.append(fields[0])
        tg.append(fields[1])
        hz.append(math.radians(values[0]))
        vt.append(math.radians(zen))
    if not st:
        raise InputError("the file holds no observations", source=source)
    return TheodoliteObservations(st, tg, hz, vt)


def read_observations(
    path: str | Path,
    vertical: VerticalAngle = VerticalAngle.ZENITH,
    stations: Collection[str] | None = None,
) -> TheodoliteObservations:
    """Read an OBSERVATIONS file; see :func:`parse_observations`."""
    return parse_observations(read_text(path), str(path), vertical, stations)
