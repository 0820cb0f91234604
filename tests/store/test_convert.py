"""Argument checking and conversion of the record store (spg.store.convert)."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from spg.errors import InputError, ShapeError
from spg.store import PermitState
from spg.store.audit import canonical_json
from spg.store.convert import (
    aware,
    enum_member,
    finite,
    json_object,
    json_value,
    matrix,
    names,
    nonnegative,
    optional_finite,
    stored_permit,
    text,
    vector,
    whole,
)


def test_numbers() -> None:
    assert finite(np.float32(0.5), "x") == 0.5 and type(finite(np.int64(3), "x")) is float
    for bad in (True, "1.0", None, math.inf, math.nan):
        with pytest.raises(InputError, match=r"^x: "):
            finite(bad, "x")
    with pytest.raises(InputError, match="x: must be ≥ 0"):
        nonnegative(-1e-12, "x")
    assert optional_finite(None, "x") is None and optional_finite(np.nan, "x") is None
    with pytest.raises(InputError, match="x: must be finite"):
        optional_finite(-math.inf, "x")
    assert whole(np.int16(4), "n") == 4 and type(whole(np.int16(4), "n")) is int
    for bad in (4.0, True, np.bool_(True), "4"):
        with pytest.raises(InputError, match="n: expected an integer"):
            whole(bad, "n")
    with pytest.raises(InputError, match="n: must be ≥ 1, got 0"):
        whole(0, "n", minimum=1)


def test_text_and_names() -> None:
    assert text("µ-target", "t") == "µ-target" and text("", "t", empty=True) == ""
    with pytest.raises(InputError, match="t: must not be empty"):
        text("  ", "t")
    with pytest.raises(InputError, match="t: longer than 3"):
        text("abcd", "t", max_length=3)
    assert names(("1", "2"), "ids") == ["1", "2"]
    with pytest.raises(InputError, match="ids: expected a sequence of names"):
        names(7, "ids")
    with pytest.raises(InputError, match=r"ids\[1\]: expected text"):
        names(["1", 2], "ids")


def test_times() -> None:
    sast = dt.timezone(dt.timedelta(hours=2))
    local = dt.datetime(2024, 5, 6, 10, 30, tzinfo=sast)
    assert aware(local, "at") == local and aware(local, "at").tzinfo is dt.UTC
    with pytest.raises(InputError, match="at: must be timezone-aware"):
        aware(dt.datetime(2024, 5, 6, 10, 30), "at")
    with pytest.raises(InputError, match="at: expected a datetime"):
        aware("2024-05-06", "at")  # type: ignore[arg-type]


def test_enums() -> None:
    assert enum_member(PermitState, "on", "p") is PermitState.ON
    assert enum_member(PermitState, PermitState.OFF, "p") is PermitState.OFF
    with pytest.raises(InputError, match="p: 'ON' is not one of 'on', 'off'"):
        stored_permit("ON", "p")
    with pytest.raises(InputError, match="p: 'ON' is not one of 'off', 'on', 'fault'"):
        enum_member(PermitState, "ON", "p")
    # The record keeps what the interlock was given: a fault is no permit.
    assert stored_permit(PermitState.FAULT, "p") is PermitState.OFF
    assert stored_permit("on", "p") is PermitState.ON


def test_arrays() -> None:
    assert matrix([], 3, "m").shape == (0, 3)
    with pytest.raises(ShapeError, match=r"m: expected shape \(N, 2\), got \(2, 3\)"):
        matrix(np.zeros((2, 3)), 2, "m")
    with pytest.raises(ShapeError, match="m: not a numeric array"):
        matrix([["a", "b"]], 2, "m")
    assert vector(np.array([1, 2, 3]), 3, "v") == [1.0, 2.0, 3.0]
    with pytest.raises(ShapeError, match=r"v: expected shape \(3,\), got \(0,\)"):
        vector(None, 3, "v")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="v: contains non-finite"):
        vector([0.0, math.nan, 0.0], 3, "v")


@dataclasses.dataclass(frozen=True)
class _Window:
    rows: int
    centre_px: np.ndarray


def test_json_values() -> None:
    when = dt.datetime(2024, 5, 6, 8, 30, tzinfo=dt.UTC)
    value = json_value(
        {
            "a": np.arange(3),
            "b": (np.float32(0.5), math.nan, None),
            "c": PermitState.OFF,
            "d": when,
            "e": _Window(7, np.array([1.5, 2.5])),
            "f": {"g": np.bool_(True)},
        },
        "x",
    )
    assert value == {
        "a": [0, 1, 2],
        "b": [0.5, None, None],
        "c": "off",
        "d": "2024-05-06T08:30:00.000000+00:00",
        "e": {"rows": 7, "centre_px": [1.5, 2.5]},
        "f": {"g": True},
    }
    canonical_json(value)  # storable
    assert json_object(None, "x") == {}
    with pytest.raises(InputError, match="x: expected a mapping"):
        json_object([1], "x")  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"x\.k: cannot store a set"):
        json_value({"k": {1, 2}}, "x")


json_data = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4),
    max_leaves=20,
)


def _without_infinities(value: object) -> object:
    if isinstance(value, float) and math.isinf(value):
        return None
    if isinstance(value, list):
        return [_without_infinities(v) for v in value]
    if isinstance(value, dict):
        return {k: _without_infinities(v) for k, v in value.items()}
    return value


@given(json_data)
def test_json_value_keeps_json_data(value: object) -> None:
    converted = json_value(value, "x")
    assert converted == _without_infinities(value)  # JSON has no infinities: they become null
    canonical_json(converted)
