"""The one mapping between the frozen records of :mod:`spg.store.records` and the ORM rows of
:mod:`spg.store.db`.

The record dataclasses are the source of truth for what a reader gets back: :func:`from_row`
fills every field of a record from the row's column of the same name, converted by the field's
annotation (JSON arrays → float64 ndarrays, JSON id lists → tuples, JSON objects → dicts; enums
and times come typed from the columns).  Fields with no column of their name (a plan's points, a
run's iterations) are given by the caller.  The writers (``write_*.py``) validate each argument
and build the row by its column names; the row's JSON columns take the validated lists.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

__all__ = ["from_row"]

R = TypeVar("R")


def _optional(convert: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda v: None if v is None else convert(v)


def _identity(value: Any) -> Any:
    return value


def _converter(hint: Any) -> Callable[[Any], Any]:
    """How a stored column value becomes a value of the annotation ``hint``."""
    args = typing.get_args(hint)
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        (inner,) = (a for a in args if a is not type(None))
        return _optional(_converter(inner))
    if hint is np.ndarray:
        return lambda v: np.asarray(v, dtype=np.float64)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis and args[0] in (int, str):
        item = args[0]
        return lambda v: tuple(item(i) for i in v)
    if origin in (Mapping, dict):
        return dict
    return _identity


_FIELDS: dict[type, tuple[tuple[str, Callable[[Any], Any]], ...]] = {}


def _fields(record: type) -> tuple[tuple[str, Callable[[Any], Any]], ...]:
    """Each field of the dataclass ``record`` and its converter (worked out once per type)."""
    known = _FIELDS.get(record)
    if known is None:
        assert dataclasses.is_dataclass(record)
        hints = typing.get_type_hints(record)
        known = tuple((f.name, _converter(hints[f.name])) for f in dataclasses.fields(record))
        _FIELDS[record] = known
    return known


def from_row(record: type[R], row: Any, **given: Any) -> R:
    """The record of type ``record`` read from ``row``.

    Parameters
    ----------
    record : type
        A frozen dataclass of :mod:`spg.store.records`.
    row : ORM row
        The stored row; each field not in ``given`` is read from its column of the same name.
    **given
        Fields that have no column of their name (already converted).  A field with a default
        that is neither given nor a column of the row keeps its default (a record field that a
        later revision added in a table of its own).
    """
    values = dict(given)
    defaults = _defaulted(record)
    for name, convert in _fields(record):
        if name not in values:
            if name in defaults and not hasattr(row, name):
                continue
            values[name] = convert(getattr(row, name))
    return record(**values)


def _defaulted(record: type) -> frozenset[str]:
    """The fields of ``record`` that have a default value."""
    return frozenset(
        f.name
        for f in dataclasses.fields(record)
        if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
    )
