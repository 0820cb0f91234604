"""The one mapping between the frozen records of :mod:`spg.store.records` and the ORM rows of
:mod:`spg.store.db`.

The record dataclasses are the source of truth for what a reader gets back: :func:`from_row`
fills every field of a record from the row's column of the same name, converted by the field's
annotation (JSON arrays → float64 ndarrays, JSON id lists → tuples, JSON objects → dicts; enums
and times come typed from the columns).  Fields with no column of their name (a plan's points, a
run's iterations) are given by the caller.

The writers (``write_*.py``) go the other way through the same field list: :func:`to_row` builds
the row of a record type from the validated values, converting each by the field's annotation
(ndarrays and tuples → JSON lists, mappings → JSON objects) and refusing a value that is not a
field of the record, or a record field with a column of its name that was left out — so a
record's fields are declared once, in :mod:`spg.store.records`, and written and read alike.
Columns that have no record field of their name (a camera's id for the record's camera name, a
calibration's point list), or whose stored shape is not the field's (a check's discrepancies kept
with their target ids), are given as ``columns`` — the same fields that :func:`from_row`'s
callers give.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np
from sqlalchemy import inspect as sa_inspect

__all__ = ["from_row", "row_values", "to_row"]

M = TypeVar("M")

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


def _to_json_list(value: Any) -> Any:
    return np.asarray(value, dtype=np.float64).tolist()


def _storer(hint: Any) -> Callable[[Any], Any]:
    """How a value of the annotation ``hint`` becomes a stored column value (``_converter``'s
    inverse).
    """
    args = typing.get_args(hint)
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        (inner,) = (a for a in args if a is not type(None))
        return _optional(_storer(inner))
    if hint is np.ndarray:
        return _to_json_list
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis and args[0] in (int, str):
        return list
    if origin in (Mapping, dict):
        return dict
    return _identity


_FIELDS: dict[type, tuple[tuple[str, Callable[[Any], Any]], ...]] = {}
_STORERS: dict[tuple[type, type], dict[str, Callable[[Any], Any]]] = {}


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


def _storers(model: type, record: type) -> dict[str, Callable[[Any], Any]]:
    """The record's fields that are columns of ``model``, each with its storer (once per pair)."""
    known = _STORERS.get((model, record))
    if known is None:
        assert dataclasses.is_dataclass(record)
        hints = typing.get_type_hints(record)
        columns: set[str] = set(sa_inspect(model).columns.keys())
        known = {
            f.name: _storer(hints[f.name])
            for f in dataclasses.fields(record)
            if f.name in columns and f.name != "id"  # the id is the database's to give
        }
        _STORERS[(model, record)] = known
    return known


def row_values(
    model: type, record: type, columns: Mapping[str, Any] | None = None, **fields: Any
) -> dict[str, Any]:
    """The column values of a row of ``model`` that stores a record of type ``record``.

    Parameters
    ----------
    model : ORM class
        The table's class in :mod:`spg.store.db`.
    record : type
        The frozen dataclass of :mod:`spg.store.records` that the row is read back as.
    columns : mapping, optional
        Columns stored as given: those with no record field of their name, and those whose
        stored shape differs from the field's (a check's ``discrepancies_mm`` kept with the
        target ids, read back by the caller's ``given`` of :func:`from_row`).
    **fields
        The record's fields that are columns (validated values); every one must be given.

    Raises
    ------
    TypeError
        On a value that is not a stored field of ``record``, or a stored field left out (a
        programming error, not bad input: the writer and the record disagree).
    """
    storers = _storers(model, record)
    unknown = sorted(set(fields) - set(storers))
    missing = sorted(set(storers) - set(fields) - set(columns or ()))
    if unknown or missing:
        raise TypeError(
            f"{record.__name__} → {model.__name__}: not stored fields {unknown}, "
            f"stored fields not given {missing}"
        )
    values = {name: storers[name](value) for name, value in fields.items()}
    if columns:
        values.update(columns)
    return values


def to_row(
    model: type[M], record: type, columns: Mapping[str, Any] | None = None, **fields: Any
) -> M:
    """The row of ``model`` for a record of type ``record``; see :func:`row_values`."""
    return model(**row_values(model, record, columns, **fields))
