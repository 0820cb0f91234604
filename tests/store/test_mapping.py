"""The generic row → record mapping: fields by column name, converted by their annotation."""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Mapping
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from spg.devices.protocols import PermitState
from spg.store import db
from spg.store.mapping import from_row, row_values, to_row
from spg.store.records import (
    MonitoringRecord,
    OperatorActionRecord,
    PermitChangeRecord,
    PositioningIterationRecord,
)

AT = dt.datetime(2024, 5, 6, 7, 8, 9, tzinfo=dt.UTC)


@dataclasses.dataclass(frozen=True, eq=False)
class _Sample:
    ids: tuple[int, ...]
    names: tuple[str, ...]
    xyz: np.ndarray
    maybe: np.ndarray | None
    detail: Mapping[str, float]
    given_only: str
    plain: float | None


def test_fields_are_converted_by_their_annotation() -> None:
    row = SimpleNamespace(
        ids=[3, 1], names=[7, "b"], xyz=[1, 2, 3], maybe=None, detail={"a": 1.0}, plain=None
    )
    out = from_row(_Sample, row, given_only="x")
    assert out.ids == (3, 1) and out.names == ("7", "b")
    assert out.xyz.dtype == np.float64 and out.xyz.tolist() == [1.0, 2.0, 3.0]
    assert out.maybe is None and out.plain is None and out.given_only == "x"
    assert type(out.detail) is dict and out.detail == {"a": 1.0} and out.detail is not row.detail
    assert from_row(
        _Sample, SimpleNamespace(**{**vars(row), "maybe": [0, 1]}), given_only=""
    ).maybe.tolist() == [0.0, 1.0]


def test_a_field_with_no_column_and_not_given_fails() -> None:
    with pytest.raises(AttributeError, match="given_only"):
        from_row(_Sample, SimpleNamespace(ids=[], names=[], xyz=[], maybe=None, detail={}))


def test_store_records_read_from_rows() -> None:
    change = from_row(
        PermitChangeRecord,
        SimpleNamespace(
            id=4, created_at=AT, monitoring_id=None, frame=9, state=PermitState.OFF, reason="x"
        ),
    )
    assert change == PermitChangeRecord(4, AT, None, 9, PermitState.OFF, "x")
    run = from_row(
        MonitoringRecord,
        SimpleNamespace(
            id=1,
            created_at=AT,
            positioning_run_id=2,
            calibration_ids=[5, 6],
            targets=["R1", "R2"],
            tolerance_mm=1.0,
            settings={"fps": 25},
        ),
        events=(),
        summary=None,
    )
    assert run.calibration_ids == (5, 6) and run.targets == ("R1", "R2")
    assert run.settings == {"fps": 25}


@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=3, max_size=3),
    st.none() | st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3),
)
def test_iteration_arrays_round_trip_from_json_lists(tumour: list[float], move) -> None:
    row = SimpleNamespace(
        id=1,
        number=1,
        created_at=AT,
        transform_sigma0_mm=0.1,
        scale=1.0,
        tumour_beam_mm=tumour,
        entry_beam_mm=tumour,
        tumour_error_mm=0.0,
        entry_axis_error_deg=0.0,
        within_tolerance=True,
        move_translation_mm=move,
        move_alpha_deg=None,
        move_beta_deg=None,
    )
    out = from_row(PositioningIterationRecord, row, reference_residuals_mm={})
    assert out.tumour_beam_mm.tolist() == tumour
    assert (out.move_translation_mm is None) == (move is None)
    if move is not None:
        assert out.move_translation_mm is not None
        assert out.move_translation_mm.tolist() == move


def test_a_row_is_written_by_the_record_it_is_read_as() -> None:
    values = row_values(
        db.MonitoringRun,
        MonitoringRecord,
        created_at=AT,
        positioning_run_id=None,
        calibration_ids=(3, 4),
        targets=("R1", "R2"),
        tolerance_mm=2.0,
        settings={"rate_hz": 100},
    )
    assert values["calibration_ids"] == [3, 4] and values["targets"] == ["R1", "R2"]
    assert "id" not in values and "events" not in values  # the database's id; no column
    row = to_row(
        db.PermitChange,
        PermitChangeRecord,
        created_at=AT,
        monitoring_id=7,
        frame=12,
        state=PermitState.OFF,
        reason="stale frame",
    )
    back = from_row(PermitChangeRecord, SimpleNamespace(**{**vars(row), "id": 1}))
    assert back == PermitChangeRecord(1, AT, 7, 12, PermitState.OFF, "stale frame")


def test_iteration_arrays_are_stored_as_json_lists() -> None:
    values = row_values(
        db.PositioningIteration,
        PositioningIterationRecord,
        {"run_id": 1, "reference_residuals_mm": [{"id": "R1", "v_mm": [0.1, 0.0, 0.0]}]},
        number=1,
        created_at=AT,
        transform_sigma0_mm=0.2,
        scale=1.0,
        tumour_beam_mm=np.array([1.0, 2.0, 3.0]),
        entry_beam_mm=(4.0, 5.0, 6.0),
        tumour_error_mm=0.1,
        entry_axis_error_deg=0.2,
        within_tolerance=True,
        move_translation_mm=None,
        move_alpha_deg=None,
        move_beta_deg=None,
    )
    assert values["tumour_beam_mm"] == [1.0, 2.0, 3.0] and values["entry_beam_mm"] == [
        4.0,
        5.0,
        6.0,
    ]
    assert values["move_translation_mm"] is None and values["run_id"] == 1


def test_a_writer_that_disagrees_with_its_record_fails() -> None:
    with pytest.raises(TypeError, match=r"stored fields not given \['reason'\]"):
        row_values(db.PermitChange, PermitChangeRecord, created_at=AT, monitoring_id=None,
                   frame=None, state=PermitState.ON)  # fmt: skip
    with pytest.raises(TypeError, match=r"not stored fields \['colour'\]"):
        row_values(db.OperatorAction, OperatorActionRecord, created_at=AT, operator="a",
                   action="b", detail={}, colour="red")  # fmt: skip
