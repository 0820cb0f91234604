"""Patients -> plans -> fields -> fractions in the records (spg.store.clinic, write_clinic)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from spg.errors import InputError
from spg.store import PlanItemKind, PlanPoint, PositioningOutcome, RecordStore

from .conftest import PLAN_POINTS, T0, calibrate


class SettableClock:
    def __init__(self) -> None:
        self.now = T0

    def __call__(self) -> dt.datetime:
        self.now += dt.timedelta(milliseconds=1)
        return self.now


@pytest.fixture
def clock() -> SettableClock:
    return SettableClock()


@pytest.fixture
def store(db_path: Path, clock: SettableClock) -> Iterator[RecordStore]:
    with RecordStore.open(db_path, clock=clock) as opened:
        yield opened


TWO_FIELDS = (*PLAN_POINTS, PlanPoint("E2", PlanItemKind.ENTRY, (20.0, 2.5, 80.0)))


def system_check(store: RecordStore) -> int:
    cal = calibrate(store, "cam0", "3", np.random.default_rng(0))
    return store.record_system_check(
        calibration_ids=[cal],
        targets=["S1"],
        discrepancies_mm=[[0.0, 0.1, 0.0]],
        max_mm=0.1,
        limit_mm=0.5,
        passed=True,
    )


def test_the_same_plan_again_is_not_recorded_twice(store: RecordStore) -> None:
    first = store.record_plan(patient_id="P-1", points=TWO_FIELDS, source="plan.txt")
    entries = store.verify().entries
    again = store.record_plan(patient_id="P-1", points=TWO_FIELDS, source="./plan.txt")
    assert again == first
    assert store.verify().entries == entries  # nothing written
    moved = (*TWO_FIELDS[:-1], PlanPoint("E2", PlanItemKind.ENTRY, (20.0, 2.5, 80.5)))
    changed = store.record_plan(patient_id="P-1", points=moved)
    other = store.record_plan(patient_id="P-2", points=TWO_FIELDS)
    assert len({first, changed, other}) == 3
    (p1, p2) = store.patients()
    assert (p1.identifier, p1.plan_ids) == ("P-1", (first, changed))
    assert (p2.identifier, p2.plan_ids) == ("P-2", (other,))
    listed = store.plans(patient="P-1")
    assert [p.id for p in listed] == [first, changed]
    assert listed[0].fields == ("E", "E2") and listed[0].fractions == 0
    assert store.verify().ok


def test_fractions_are_numbered_per_plan_and_day_and_room(
    store: RecordStore, clock: SettableClock
) -> None:
    plan = store.record_plan(patient_id="P-1", points=TWO_FIELDS)
    first = store.open_fraction(plan_id=plan, room="G1", operator="ana")
    assert store.open_fraction(plan_id=plan, room="G1", operator="bob") == first
    second = store.open_fraction(plan_id=plan, room="G1", operator="bob", new=True)
    elsewhere = store.open_fraction(plan_id=plan, room="G2", operator="bob")
    clock.now += dt.timedelta(days=1)
    tomorrow = store.open_fraction(plan_id=plan, room="G2", operator="cy")
    numbers = [(f.id, f.number, f.room, f.operator) for f in store.fractions(patient="P-1")]
    assert numbers == [
        (first, 1, "G1", "ana"),
        (second, 2, "G1", "bob"),
        (elsewhere, 3, "G2", "bob"),
        (tomorrow, 4, "G2", "cy"),
    ]
    assert store.fractions(patient="P-2") == ()
    assert store.plans()[0].fractions == 4
    with pytest.raises(InputError, match="no record 99 in plans"):
        store.open_fraction(plan_id=99, room="G1", operator="ana")
    with pytest.raises(InputError, match="operator"):
        store.open_fraction(plan_id=plan, room="G1", operator="")


def test_positioning_and_monitoring_belong_to_a_field_of_a_fraction(store: RecordStore) -> None:
    check = system_check(store)
    plan = store.record_plan(patient_id="P-1", points=TWO_FIELDS)
    fraction = store.open_fraction(plan_id=plan, room="G1", operator="ana")
    runs = {}
    for entry, who in (("E", None), ("E2", "bob")):
        runs[entry] = store.start_positioning(
            plan_id=plan,
            system_check_id=check,
            entry_point=entry,
            tolerance_mm=0.5,
            tolerance_deg=0.5,
            max_iterations=3,
            fraction_id=fraction,
            operator=who,
        )
    store.finish_positioning(run_id=runs["E"], outcome=PositioningOutcome.FAILED, reason="x")
    record = store.fraction(fraction)
    assert record.patient == "P-1" and record.number == 1
    assert [(d.field, d.operator, d.outcome) for d in record.deliveries] == [
        ("E", "ana", PositioningOutcome.FAILED),
        ("E2", "bob", None),
    ]
    where = store.provenance(runs["E2"])
    assert (where.patient, where.plan_id, where.field, where.fraction_id) == (
        "P-1",
        plan,
        "E2",
        fraction,
    )
    assert (where.fraction_number, where.room, where.operator) == (1, "G1", "bob")
    mid = store.start_monitoring(
        calibration_ids=[1], targets=["1"], tolerance_mm=2.0, positioning_run_id=None
    )
    listing = store.monitoring_runs()
    assert [(m.id, m.patient) for m in listing] == [(mid, None)]
    assert store.monitoring_runs(patient="P-1") == ()
    assert store.provenance(None).patient is None
    assert store.verify().ok


def test_a_fraction_of_another_plan_is_refused(store: RecordStore) -> None:
    check = system_check(store)
    plan = store.record_plan(patient_id="P-1", points=TWO_FIELDS)
    other = store.record_plan(patient_id="P-2", points=TWO_FIELDS)
    fraction = store.open_fraction(plan_id=other, room="G1", operator="ana")
    before = store.verify().entries
    with pytest.raises(InputError, match=f"fraction {fraction} belongs to plan {other}"):
        store.start_positioning(
            plan_id=plan,
            system_check_id=check,
            entry_point="E",
            tolerance_mm=0.5,
            tolerance_deg=0.5,
            max_iterations=3,
            fraction_id=fraction,
        )
    assert store.verify().entries == before  # the whole start was rolled back
