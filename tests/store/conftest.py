"""Fixtures of the record-store tests: a store on a temporary file with a deterministic clock,
and a helper that records one whole simulated treatment through the public API."""

from __future__ import annotations

import dataclasses
import datetime as dt
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from spg.store import (
    FrameFigures,
    MonitoringEnd,
    PermitState,
    PlanItemKind,
    PlanPoint,
    PositioningOutcome,
    RecordStore,
)

T0 = dt.datetime(2024, 5, 6, 8, 30, tzinfo=dt.UTC)


class TickingClock:
    """A clock that advances 1 ms per reading, from T0."""

    def __init__(self) -> None:
        self.now = T0

    def __call__(self) -> dt.datetime:
        self.now += dt.timedelta(milliseconds=1)
        return self.now


@pytest.fixture
def db_path(tmp_path: Path) -> Path:
    return tmp_path / "records.sqlite"


@pytest.fixture
def store(db_path: Path) -> Iterator[RecordStore]:
    with RecordStore.open(db_path, clock=TickingClock()) as opened:
        yield opened


@dataclasses.dataclass(frozen=True)
class Treatment:
    calibrations: tuple[int, ...]
    calibration_check: int
    system_check: int
    plan: int
    positioning: int
    monitoring: int
    frames: range
    fraction: int | None = None


PLAN_POINTS = (
    PlanPoint("1", PlanItemKind.REFERENCE, (10.0, 55.5, -20.25)),
    PlanPoint("2", PlanItemKind.REFERENCE, (-42.0, 30.0, 5.0)),
    PlanPoint("3", PlanItemKind.REFERENCE, (35.0, -12.0, 60.0)),
    PlanPoint("4", PlanItemKind.REFERENCE, (0.0, 80.0, 40.0)),
    PlanPoint("T", PlanItemKind.TUMOUR, (1.5, 2.5, 3.5)),
    PlanPoint("T2", PlanItemKind.TUMOUR_AXIS, (1.5, 12.5, 3.5)),
    PlanPoint("E", PlanItemKind.ENTRY, (1.5, 2.5, 83.5)),
)


def calibrate(store: RecordStore, camera: str, station: str, rng: np.random.Generator) -> int:
    ids = [f"C{i}" for i in range(12)]
    params = {
        f"b{r}{c}": float(v)
        for (r, c), v in zip(
            [
                (1, 1),
                (1, 2),
                (1, 3),
                (1, 4),
                (2, 1),
                (2, 2),
                (2, 3),
                (2, 4),
                (3, 1),
                (3, 2),
                (3, 3),
            ],
            rng.normal(size=11),
            strict=True,
        )
    }
    params |= {"k1": 1e-4, "k2": -2e-7, "p1": 3e-6, "p2": 0.0}
    return store.record_calibration(
        camera=camera,
        station=station,
        point_ids=ids,
        image_mm=rng.uniform(-4, 4, size=(12, 2)),
        residuals_mm=rng.normal(scale=0.003, size=(12, 2)),
        parameters=params,
        std_devs={k: abs(v) * 1e-3 for k, v in params.items()},
        sigma0_mm=0.0042,
        dof=9,
        iterations=4,
        accepted=True,
        channel=int(camera[-1]),
        threshold=120,
        details={"aspect_ratio": 1.0012},
    )


def record_treatment(
    store: RecordStore, seed: int = 0, n_frames: int = 120, room: str | None = None
) -> Treatment:
    """Record one whole treatment; with ``room``, its positioning is a field of a fraction."""
    rng = np.random.default_rng(seed)
    cals = tuple(calibrate(store, f"cam{i}", str(i + 3), rng) for i in range(3))
    check = store.record_calibration_check(
        calibration_ids=cals,
        targets=["C0", "C1", "C2"],
        discrepancies_mm=rng.normal(scale=0.05, size=(3, 3)),
        rmse_mm=0.05,
        max_mm=0.11,
        limit_mm=0.5,
        passed=True,
    )
    system = store.record_system_check(
        calibration_ids=cals,
        targets=["S1", "S2", "S3", "S4", "S5", "S6"],
        discrepancies_mm=rng.normal(scale=0.05, size=(6, 3)),
        max_mm=0.2,
        limit_mm=0.5,
        passed=True,
    )
    plan = store.record_plan(patient_id="P-0001", points=PLAN_POINTS, source="plan.txt")
    fraction = (
        None if room is None else store.open_fraction(plan_id=plan, room=room, operator="ana")
    )
    run = store.start_positioning(
        plan_id=plan,
        system_check_id=system,
        entry_point="E",
        tolerance_mm=0.5,
        tolerance_deg=0.5,
        max_iterations=5,
        fraction_id=fraction,
    )
    store.record_iteration(
        run_id=run,
        number=1,
        transform_sigma0_mm=0.31,
        scale=1.0004,
        tumour_beam_mm=[4.0, -3.0, 2.0],
        entry_beam_mm=[10.0, -1.0, 81.0],
        tumour_error_mm=5.39,
        entry_axis_error_deg=4.2,
        within_tolerance=False,
        reference_residuals_mm={"1": [0.1, -0.2, 0.05], "2": [0.0, 0.1, -0.1]},
        move_translation_mm=[-4.0, 3.0, -2.0],
        move_alpha_deg=-4.1,
        move_beta_deg=1.2,
    )
    store.record_chair_exchange(
        sequence=1,
        sent="MOVE -4.000 3.000 -2.000 -4.100 1.200\r\n",
        received="OK 1\r\n",
        status="ok",
        positioning_run_id=run,
    )
    store.record_iteration(
        run_id=run,
        number=2,
        transform_sigma0_mm=0.29,
        scale=1.0003,
        tumour_beam_mm=[0.1, -0.05, 0.02],
        entry_beam_mm=[0.2, 0.1, 80.0],
        tumour_error_mm=0.12,
        entry_axis_error_deg=0.2,
        within_tolerance=True,
    )
    store.finish_positioning(run_id=run, outcome=PositioningOutcome.ALIGNED, collimator_deg=-12.5)
    store.record_permit_change(state=PermitState.ON, reason="positioned")
    monitoring = store.start_monitoring(
        calibration_ids=cals,
        targets=["1", "2", "3", "4"],
        tolerance_mm=2.0,
        positioning_run_id=run,
        settings={"window_px": [7, 5], "rate_hz": 50.0},
    )
    frames = [
        FrameFigures(
            frame=i,
            timestamp_s=i / 50.0,
            processing_ms=float(rng.uniform(0.1, 0.3)),
            permit=PermitState.ON if i < n_frames - 1 else PermitState.OFF,
            max_displacement_mm=float(rng.uniform(0, 0.5)),
            tumour_displacement_mm=float(rng.uniform(0, 0.3)),
            entry_displacement_mm=float(rng.uniform(0, 0.3)),
            fault=None if i < n_frames - 1 else "moved",
        )
        for i in range(n_frames)
    ]
    first = store.record_frames(monitoring, frames[: n_frames // 2])
    second = store.record_frames(monitoring, frames[n_frames // 2 :])
    store.record_monitoring_event(
        monitoring_id=monitoring, kind="moved", frame=n_frames - 1, detail={"target": "1"}
    )
    store.record_permit_change(
        state=PermitState.OFF,
        reason="target 1 moved",
        monitoring_id=monitoring,
        frame=n_frames - 1,
    )
    store.finish_monitoring(
        monitoring_id=monitoring, end=MonitoringEnd.MOVEMENT, beam_off_frame=n_frames - 1
    )
    store.record_operator_action(operator="op", action="end treatment", detail={"why": "moved"})
    return Treatment(
        cals, check, system, plan, run, monitoring, range(first.start, second.stop), fraction
    )


def tamper(path: Path, *statements: str) -> None:
    """Edit the file behind the store's back: drop every trigger, then run ``statements``."""
    raw = sqlite3.connect(path)
    try:
        triggers = raw.execute("SELECT name FROM sqlite_master WHERE type = 'trigger'").fetchall()
        for (name,) in triggers:
            raw.execute(f"DROP TRIGGER {name}")
        for statement in statements:
            raw.execute(statement)
        raw.commit()
    finally:
        raw.close()
