"""Checking and converting the plain arguments of the record store into storable values.

The store takes ids, floats, strings, mappings and numpy arrays from the workflow; these helpers
turn them into Python scalars and JSON-ready lists, and refuse what cannot be stored honestly
(a non-finite required figure, a wrongly shaped array, a naive time) with an
:class:`~spg.errors.InputError` naming the field.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import math
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from spg.devices.protocols import PermitState
from spg.errors import InputError, ShapeError

__all__ = [
    "aware",
    "enum_member",
    "finite",
    "json_object",
    "json_value",
    "matrix",
    "names",
    "nonnegative",
    "optional_finite",
    "optional_int",
    "stored_permit",
    "text",
    "vector",
    "whole",
]

E = TypeVar("E", bound=enum.Enum)


def finite(value: Any, field: str) -> float:
    """``value`` as a finite Python float."""
    if isinstance(value, bool | np.bool_ | str | bytes):
        raise InputError(f"expected a number, got {value!r}", field=field)
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected a number, got {value!r}", field=field) from exc
    if not math.isfinite(number):
        raise InputError(f"must be finite, got {number!r}", field=field)
    return number


def nonnegative(value: Any, field: str) -> float:
    """``value`` as a finite float ≥ 0 (a distance, a time, a standard deviation)."""
    number = finite(value, field)
    if number < 0.0:
        raise InputError(f"must be ≥ 0, got {number!r}", field=field)
    return number


def optional_finite(value: Any, field: str) -> float | None:
    """``None`` for ``None`` or NaN (a figure not computed), else a finite float."""
    if value is None:
        return None
    if isinstance(value, float | np.floating) and math.isnan(value):
        return None
    return finite(value, field)


def whole(value: Any, field: str, *, minimum: int | None = None) -> int:
    """``value`` as a Python int (numpy integers accepted; floats and bools refused)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise InputError(f"expected an integer, got {value!r}", field=field)
    number = int(value)
    if minimum is not None and number < minimum:
        raise InputError(f"must be ≥ {minimum}, got {number}", field=field)
    return number


def optional_int(value: Any, field: str, *, minimum: int | None = None) -> int | None:
    """``None`` or :func:`whole`."""
    return None if value is None else whole(value, field, minimum=minimum)


def text(value: Any, field: str, *, max_length: int | None = None, empty: bool = False) -> str:
    """``value`` as a string, non-empty unless ``empty``, at most ``max_length`` characters."""
    if not isinstance(value, str):
        raise InputError(f"expected text, got {type(value).__name__}", field=field)
    if not empty and not value.strip():
        raise InputError("must not be empty", field=field)
    if max_length is not None and len(value) > max_length:
        raise InputError(f"longer than {max_length} characters", field=field)
    return value


def names(values: Any, field: str, *, max_length: int = 64) -> list[str]:
    """A sequence of distinct, non-empty names (target or point ids)."""
    if isinstance(values, str) or not hasattr(values, "__iter__"):
        raise InputError("expected a sequence of names", field=field)
    out = [text(v, f"{field}[{i}]", max_length=max_length) for i, v in enumerate(values)]
    seen: set[str] = set()
    for name in out:
        if name in seen:
            raise InputError(f"name {name!r} appears twice", field=field)
        seen.add(name)
    return out


def aware(value: dt.datetime, field: str) -> dt.datetime:
    """A timezone-aware datetime, converted to UTC."""
    if not isinstance(value, dt.datetime):
        raise InputError(f"expected a datetime, got {type(value).__name__}", field=field)
    if value.tzinfo is None or value.utcoffset() is None:
        raise InputError("must be timezone-aware (e.g. datetime.now(UTC))", field=field)
    return value.astimezone(dt.UTC)


def enum_member(kind: type[E], value: Any, field: str) -> E:
    """``value`` (a member or its value) as a member of ``kind``."""
    try:
        return kind(value)
    except ValueError as exc:
        allowed = ", ".join(repr(m.value) for m in kind)
        raise InputError(f"{value!r} is not one of {allowed}", field=field) from exc


def stored_permit(value: Any, field: str) -> PermitState:
    """The permit as the record keeps it: what the interlock was given, ON or OFF.

    The domain's :class:`~spg.devices.protocols.PermitState` also has FAULT (no permit because
    something failed); the record stores it as OFF, the fault itself being recorded beside it
    (the frame's ``fault``, the change's ``reason``), so the stored column keeps its two values.
    """
    if isinstance(value, PermitState):
        return PermitState.ON if value is PermitState.ON else PermitState.OFF
    if value in ("on", "off"):
        return PermitState(value)
    raise InputError(f"{value!r} is not one of 'on', 'off'", field=field)


def matrix(value: ArrayLike, columns: int, field: str, *, rows: int | None = None) -> np.ndarray:
    """A finite ``(N, columns)`` float64 array (``rows`` fixes N)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"not a numeric array: {exc}", field=field) from exc
    if array.ndim == 1 and array.size == 0:
        array = array.reshape(0, columns)
    if array.ndim != 2 or array.shape[1] != columns or (rows is not None and len(array) != rows):
        want = f"({'N' if rows is None else rows}, {columns})"
        raise ShapeError(f"expected shape {want}, got {array.shape}", field=field)
    if not np.all(np.isfinite(array)):
        raise ShapeError("contains non-finite values", field=field)
    return array


def vector(value: ArrayLike, length: int, field: str) -> list[float]:
    """A finite vector of ``length`` floats, as a list."""
    array = np.asarray(value, dtype=np.float64) if value is not None else np.zeros(0)
    if array.shape != (length,):
        raise ShapeError(f"expected shape ({length},), got {array.shape}", field=field)
    if not np.all(np.isfinite(array)):
        raise ShapeError("contains non-finite values", field=field)
    return [float(v) for v in array]


def json_value(value: Any, field: str) -> Any:
    """``value`` as a JSON-ready value; non-finite floats become ``None`` (JSON has no NaN).

    Accepts mappings with string keys, sequences, numpy arrays and scalars, enums (by value),
    dataclasses (by field), datetimes (ISO-8601 UTC), strings, numbers, booleans and ``None``.
    """
    if value is None or isinstance(value, str | bool):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.generic):
        return json_value(value.item(), field)
    if isinstance(value, np.ndarray):
        return json_value(value.tolist(), field)
    if isinstance(value, enum.Enum):
        return json_value(value.value, field)
    if isinstance(value, dt.datetime):
        return aware(value, field).isoformat(timespec="microseconds")
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: json_value(getattr(value, f.name), field) for f in dataclasses.fields(value)
        }
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise InputError(f"mapping keys must be text, got {key!r}", field=field)
            out[key] = json_value(item, f"{field}.{key}")
        return out
    if isinstance(value, list | tuple):
        return [json_value(item, field) for item in value]
    raise InputError(f"cannot store a {type(value).__name__}", field=field)


def json_object(value: Mapping[str, Any] | None, field: str) -> dict[str, Any]:
    """A JSON-ready object from a mapping (``None`` → ``{}``)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise InputError(f"expected a mapping, got {type(value).__name__}", field=field)
    out = json_value(value, field)
    assert isinstance(out, dict)
    return out
