"""Surveyed target coordinates with their standard deviations (room.toml ``[survey]``, §6.2).

Two forms are read, both in mm:

* the JSON object ``spg survey --json`` prints (its ``targets``: ``{id: {X, Y, Z, sX, sY, sZ}}``;
  the ``points`` of ``spg bundle --json`` have the same keys);
* a point file of :mod:`spg.formats.points` with either ``id X Y Z`` or ``id X Y Z sX sY sZ``
  on every line (the same number of columns on all lines)::

      # id   X         Y        Z        sX     sY     sZ
      1      -212.410  103.220  251.000  0.030  0.030  0.040

Every defect raises :class:`~spg.errors.InputError` naming the file (and the line or key).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spg.errors import InputError
from spg.formats.points import MAX_POINTS, parse_points
from spg.formats.text import data_lines, read_json, read_text
from spg.geometry.validate import FloatArray

__all__ = ["SurveyedPoints", "read_surveyed_points"]


@dataclass(frozen=True)
class SurveyedPoints:
    """Surveyed targets.

    Attributes
    ----------
    ids : tuple of str
    xyz_mm : (N, 3) ndarray of float64
        Coordinates, mm.
    sigma_mm : (N, 3) ndarray of float64
        Their standard deviations, mm; NaN where the file gives none.
    source : str
        The file.
    """

    ids: tuple[str, ...]
    xyz_mm: FloatArray
    sigma_mm: FloatArray
    source: str

    def as_dict(self) -> dict[str, FloatArray]:
        """``{id: (3,) coordinates}``, mm."""
        return {i: self.xyz_mm[k] for k, i in enumerate(self.ids)}


def _from_json(data: Any, source: str) -> SurveyedPoints:
    if not isinstance(data, dict):
        raise InputError("expected a JSON object", source=source)
    key = "targets" if "targets" in data else "points" if "points" in data else None
    if key is None:
        raise InputError(
            "expected the 'targets' of spg survey --json (or the 'points' of spg bundle --json)",
            source=source,
        )
    table = data[key]
    if not isinstance(table, dict) or not table:
        raise InputError("must be a non-empty object of targets", source=source, field=key)
    if len(table) > MAX_POINTS:
        raise InputError(f"more than {MAX_POINTS:,} targets", source=source, field=key)
    ids, xyz, sigma = [], [], []
    for name, entry in table.items():
        where = f"{key}.{name}"
        if not isinstance(entry, dict):
            raise InputError("must be an object with X, Y, Z", source=source, field=where)
        row = []
        for axis in ("X", "Y", "Z", "sX", "sY", "sZ"):
            value = entry.get(axis)
            if value is None and axis.startswith("s"):
                row.append(math.nan)
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InputError(
                    f"must be a number, got {value!r}", source=source, field=f"{where}.{axis}"
                )
            if not math.isfinite(value) or (axis.startswith("s") and value < 0):
                raise InputError(
                    f"must be finite{' and >= 0' if axis.startswith('s') else ''}, got {value}",
                    source=source,
                    field=f"{where}.{axis}",
                )
            row.append(float(value))
        ids.append(str(name))
        xyz.append(row[:3])
        sigma.append(row[3:])
    return SurveyedPoints(tuple(ids), np.array(xyz), np.array(sigma), source)


def _from_text(text: str, source: str) -> SurveyedPoints:
    first = next(data_lines(text), None)
    if first is None:
        raise InputError("the file holds no points", source=source)
    columns = 6 if len(first[1]) == 7 else 3
    table = parse_points(text, columns, source=source)
    values = table.values
    if columns == 6:
        negative = np.flatnonzero((values[:, 3:] < 0).any(axis=1))
        if negative.size:
            raise InputError(
                "a standard deviation (sX, sY or sZ) is negative",
                source=source,
                line=table.lines[int(negative[0])],
            )
        sigma = values[:, 3:].copy()
    else:
        sigma = np.full((len(table), 3), np.nan)
    return SurveyedPoints(table.ids, values[:, :3].copy(), sigma, source)


def read_surveyed_points(path: str | Path) -> SurveyedPoints:
    """Read surveyed targets (see the module notes): JSON when the file starts with ``{``.

    Raises
    ------
    InputError
        Unreadable, malformed, a duplicate id, a non-finite value, a negative σ.
    """
    source = str(path)
    text = read_text(path)
    if text.lstrip().startswith("{"):
        return _from_json(read_json(path), source)
    return _from_text(text, source)
