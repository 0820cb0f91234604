"""RecordStore: every record round-trips, every refusal names its field, writes are atomic."""

from __future__ import annotations

import datetime as dt
import sqlite3
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError, ShapeError
from spg.store import (
    FrameFigures,
    MonitoringEnd,
    PermitState,
    PlanItemKind,
    PlanPoint,
    PositioningOutcome,
    RecordStore,
    StoreError,
)

from .conftest import PLAN_POINTS, T0, TickingClock, calibrate, record_treatment


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request: pytest.FixtureRequest, db_path: Path) -> Iterator[RecordStore]:
    """The record store of each test here, on SQLite and on PostgreSQL."""
    if request.param == "postgresql":
        target: str | Path = request.getfixturevalue("postgres_store_url")
    else:
        target = db_path
    with RecordStore.open(target, clock=TickingClock()) as opened:
        yield opened


def count(store: RecordStore, table: str) -> int:
    with store.read_connection() as connection:
        return int(connection.exec_driver_sql(f"SELECT count(*) FROM {table}").scalar_one())


# ------------------------------------------------------------------------------ round trips


def test_calibration_round_trip(store: RecordStore) -> None:
    rng = np.random.default_rng(1)
    image = rng.uniform(-4, 4, size=(5, 2))
    residuals = rng.normal(scale=0.002, size=(5, 2))
    at = T0 + dt.timedelta(hours=1)
    cid = store.record_calibration(
        camera="cam1",
        station="4",
        point_ids=["11", "12", "13", "14", "15"],
        image_mm=image,
        residuals_mm=residuals,
        parameters={"b11": 1.25, "b34": -0.5, "k1": np.float64(1e-5)},
        std_devs={"b11": 0.001},
        sigma0_mm=np.float32(0.004),
        dof=np.int64(3),
        iterations=5,
        accepted=True,
        channel=1,
        threshold=97,
        details={"aspect_ratio": 1.0012, "principal_point_mm": np.array([0.01, -0.02])},
        at=at,
    )
    rec = store.calibration(cid)
    assert (rec.camera, rec.station, rec.channel, rec.threshold) == ("cam1", "4", 1, 97)
    assert rec.point_ids == ("11", "12", "13", "14", "15")
    np.testing.assert_array_equal(rec.image_mm, image)  # bit-exact through JSON
    assert rec.residuals_mm is not None
    np.testing.assert_array_equal(rec.residuals_mm, residuals)
    assert rec.parameters == {"b11": 1.25, "b34": -0.5, "k1": 1e-5}
    assert rec.std_devs == {"b11": 0.001}
    assert rec.sigma0_mm == pytest.approx(0.004)
    assert (rec.dof, rec.iterations, rec.accepted, rec.reason) == (3, 5, True, None)
    assert rec.details == {"aspect_ratio": 1.0012, "principal_point_mm": [0.01, -0.02]}
    assert rec.created_at == at and rec.created_at.tzinfo is not None


def test_rejected_calibration_is_kept_with_its_reason(store: RecordStore) -> None:
    cid = store.record_calibration(
        camera="cam0",
        station="3",
        point_ids=["1", "2"],
        image_mm=[[0.0, 0.0], [1.0, 1.0]],
        residuals_mm=None,
        parameters={},
        std_devs={},
        sigma0_mm=None,
        dof=0,
        iterations=0,
        accepted=False,
        reason="singular normal matrix",
    )
    rec = store.calibration(cid)
    assert not rec.accepted and rec.reason == "singular normal matrix"
    assert rec.residuals_mm is None and rec.sigma0_mm is None
    assert store.latest_calibration("3") is None
    latest = store.latest_calibration("3", accepted_only=False)
    assert latest is not None and latest.id == cid


def test_latest_calibration_is_the_newest_accepted_at_the_station(store: RecordStore) -> None:
    rng = np.random.default_rng(2)
    first = calibrate(store, "cam0", "3", rng)
    other_station = calibrate(store, "cam1", "5", rng)
    second = calibrate(store, "cam0", "3", rng)
    by_cam2 = calibrate(store, "cam2", "3", rng)
    latest = store.latest_calibration("3")
    assert latest is not None and latest.id == by_cam2
    of_cam0 = store.latest_calibration("3", camera="cam0")
    assert of_cam0 is not None and of_cam0.id == second
    assert store.latest_calibration("8") is None
    assert [c.id for c in store.calibrations(station="3")] == [first, second, by_cam2]
    assert [c.id for c in store.calibrations(camera="cam1")] == [other_station]
    assert count(store, "stations") == 2
    assert count(store, "cameras") == 3


def test_checks_round_trip(store: RecordStore) -> None:
    t = record_treatment(store)
    check = store.calibration_check(t.calibration_check)
    assert check.calibration_ids == t.calibrations and check.targets == ("C0", "C1", "C2")
    assert check.discrepancies_mm.shape == (3, 3) and check.passed
    latest = store.latest_calibration_check()
    assert latest is not None and latest.id == t.calibration_check
    # Another room's later check (other calibrations) does not hide this room's own.
    other = store.record_calibration_check(
        calibration_ids=t.calibrations[:2],
        targets=["C0"],
        discrepancies_mm=[[0.0, 0.0, 0.1]],
        rmse_mm=0.1,
        max_mm=0.1,
        limit_mm=0.5,
        passed=True,
    )
    assert store.latest_calibration_check().id == other  # type: ignore[union-attr]
    mine = store.latest_calibration_check(list(reversed(t.calibrations)))
    assert mine is not None and mine.id == t.calibration_check
    assert store.latest_calibration_check([t.calibrations[0]]) is None
    system = store.system_check(t.system_check)
    assert system.targets == ("S1", "S2", "S3", "S4", "S5", "S6")
    assert system.discrepancies_mm.shape == (6, 3)
    assert (system.max_mm, system.limit_mm, system.passed) == (0.2, 0.5, True)


def test_latest_system_check_for_a_set_of_calibrations(store: RecordStore) -> None:
    rng = np.random.default_rng(3)
    a, b, c = (calibrate(store, f"cam{i}", str(i), rng) for i in range(3))
    args = {"targets": ["S1"], "discrepancies_mm": [[0.0, 0.1, 0.0]], "limit_mm": 0.5}
    old = store.record_system_check(calibration_ids=[a, b], max_mm=0.1, passed=True, **args)
    failed = store.record_system_check(
        calibration_ids=[c, b, a], max_mm=0.9, passed=False, reason="chair not at zero", **args
    )
    latest = store.latest_system_check([b, a])
    assert latest is not None and latest.id == old
    latest = store.latest_system_check([a, b, c])
    assert latest is not None and latest.id == failed and not latest.passed
    assert latest.reason == "chair not at zero"
    assert store.latest_system_check([a]) is None
    newest = store.latest_system_check()
    assert newest is not None and newest.id == failed


def test_plan_round_trip_keeps_file_order(store: RecordStore) -> None:
    pid = store.record_plan(patient_id="P-7", points=PLAN_POINTS, source="p7.txt")
    plan = store.plan(pid)
    assert plan.points == PLAN_POINTS
    assert plan.patient_id == "P-7" and plan.source == "p7.txt"
    assert plan.point("E").kind is PlanItemKind.ENTRY
    with pytest.raises(KeyError):
        plan.point("nope")


def test_positioning_round_trip(store: RecordStore) -> None:
    t = record_treatment(store)
    run = store.positioning(t.positioning)
    assert (run.plan_id, run.system_check_id, run.entry_point) == (t.plan, t.system_check, "E")
    assert [i.number for i in run.iterations] == [1, 2]
    first, second = run.iterations
    np.testing.assert_array_equal(first.tumour_beam_mm, [4.0, -3.0, 2.0])
    assert first.move_translation_mm is not None
    np.testing.assert_array_equal(first.move_translation_mm, [-4.0, 3.0, -2.0])
    assert (first.move_alpha_deg, first.move_beta_deg) == (-4.1, 1.2)
    np.testing.assert_array_equal(first.reference_residuals_mm["1"], [0.1, -0.2, 0.05])
    assert second.move_translation_mm is None and second.within_tolerance
    assert run.result is not None
    assert run.result.outcome is PositioningOutcome.ALIGNED
    assert (run.result.iterations, run.result.tumour_error_mm) == (2, 0.12)
    assert run.result.collimator_deg == -12.5
    (exchange,) = store.chair_exchanges(positioning_run_id=t.positioning)
    assert exchange.sent == "MOVE -4.000 3.000 -2.000 -4.100 1.200\r\n"  # verbatim
    assert exchange.received == "OK 1\r\n" and exchange.status == "ok"


def test_monitoring_round_trip_and_summary_from_stored_frames(store: RecordStore) -> None:
    t = record_treatment(store, n_frames=200)
    frames = store.frames(t.monitoring)
    assert len(frames) == 200 and list(t.frames) == list(range(t.frames.start, t.frames.stop))
    np.testing.assert_array_equal(frames.frame, np.arange(200))
    assert frames.permit_on[:-1].all() and not frames.permit_on[-1]
    assert frames.fault[-1] == "moved" and frames.fault[0] is None
    run = store.monitoring(t.monitoring)
    assert run.targets == ("1", "2", "3", "4") and run.tolerance_mm == 2.0
    assert run.settings == {"window_px": [7, 5], "rate_hz": 50.0}
    assert [e.kind for e in run.events] == ["moved"]
    summary = run.summary
    assert summary is not None and summary.end is MonitoringEnd.MOVEMENT
    assert summary.frames == 200 and summary.beam_off_frame == 199
    assert summary.processing_ms_p50 == pytest.approx(np.percentile(frames.processing_ms, 50))
    assert summary.processing_ms_p99 == pytest.approx(np.percentile(frames.processing_ms, 99))
    assert summary.max_displacement_mm == pytest.approx(frames.max_displacement_mm.max())
    changes = store.permit_changes()
    assert [c.state for c in changes] == [PermitState.ON, PermitState.OFF]
    assert [c.frame for c in store.permit_changes(monitoring_id=t.monitoring)] == [199]
    (action,) = store.operator_actions()
    assert (action.operator, action.action, action.detail) == (
        "op",
        "end treatment",
        {"why": "moved"},
    )


def test_frames_not_computed_are_stored_as_missing(store: RecordStore) -> None:
    t = record_treatment(store, n_frames=4)
    mid = store.start_monitoring(calibration_ids=t.calibrations, targets=["1"], tolerance_mm=2.0)
    store.record_frames(
        mid,
        [
            FrameFigures(0, 0.0, 0.1, PermitState.ON, float("nan"), None, np.float64(0.2)),
            FrameFigures(1, 0.02, 0.05, PermitState.OFF, None, None, None, fault="no_target"),
        ],
    )
    frames = store.frames(mid)
    assert np.isnan(frames.max_displacement_mm).all()
    assert np.isnan(frames.tumour_displacement_mm).all()
    assert frames.entry_displacement_mm[0] == 0.2 and np.isnan(frames.entry_displacement_mm[1])
    store.finish_monitoring(monitoring_id=mid, end=MonitoringEnd.FAULT, reason="no target")
    summary = store.monitoring(mid).summary
    assert summary is not None and summary.max_displacement_mm is None and summary.frames == 2


def test_empty_monitoring_summary(store: RecordStore) -> None:
    t = record_treatment(store, n_frames=4)
    mid = store.start_monitoring(calibration_ids=t.calibrations, targets=["1"], tolerance_mm=2.0)
    assert store.record_frames(mid, []) == range(0)
    store.finish_monitoring(monitoring_id=mid, end=MonitoringEnd.OPERATOR_STOP)
    summary = store.monitoring(mid).summary
    assert summary is not None and summary.frames == 0 and summary.processing_ms_p99 is None


def test_unfinished_runs_have_no_result(store: RecordStore) -> None:
    t = record_treatment(store, n_frames=4)
    run = store.start_positioning(
        plan_id=t.plan, system_check_id=t.system_check, entry_point="E",
        tolerance_mm=0.5, tolerance_deg=0.5, max_iterations=3,
    )  # fmt: skip
    assert store.positioning(run).result is None and store.positioning(run).iterations == ()
    mid = store.start_monitoring(calibration_ids=t.calibrations, targets=["1"], tolerance_mm=2.0)
    assert store.monitoring(mid).summary is None and store.monitoring(mid).events == ()


def test_injected_clock_stamps_records_and_audit(db_path: Path) -> None:
    clock = TickingClock()
    with RecordStore.open(db_path, clock=clock) as store:
        aid = store.record_operator_action(operator="a", action="b")
        assert store.operator_actions()[0].created_at == clock.now - dt.timedelta(milliseconds=1)
        assert aid == 1
    raw = sqlite3.connect(db_path)
    try:
        stamps = [s for (s,) in raw.execute("SELECT timestamp FROM audit_entries")]
    finally:
        raw.close()
    assert all(s.startswith("2024-05-06T08:30:00.") and s.endswith("+00:00") for s in stamps)


# ---------------------------------------------------------------------------- refusals


def _calibration_args(**changes: object) -> dict[str, object]:
    args: dict[str, object] = {
        "camera": "cam0",
        "station": "3",
        "point_ids": ["1", "2"],
        "image_mm": [[0.0, 0.0], [1.0, 1.0]],
        "residuals_mm": [[0.0, 0.0], [0.0, 0.0]],
        "parameters": {"b11": 1.0},
        "std_devs": {"b11": 0.1},
        "sigma0_mm": 0.004,
        "dof": 1,
        "iterations": 2,
        "accepted": True,
    }
    return args | changes


@pytest.mark.parametrize(
    ("changes", "error", "message"),
    [
        ({"camera": ""}, InputError, "camera: must not be empty"),
        ({"camera": 3}, InputError, "camera: expected text"),
        ({"station": "x" * 65}, InputError, "station: longer than 64"),
        ({"point_ids": ["1", "1"]}, InputError, "point_ids: name '1' appears twice"),
        ({"point_ids": "12"}, InputError, "point_ids: expected a sequence"),
        ({"image_mm": [[0.0, 0.0]]}, ShapeError, r"image_mm: expected shape \(2, 2\)"),
        ({"image_mm": [[0.0, np.nan], [1.0, 1.0]]}, ShapeError, "image_mm: contains non-finite"),
        ({"residuals_mm": [[0.0], [0.0]]}, ShapeError, "residuals_mm: expected shape"),
        ({"parameters": {"b11": np.inf}}, InputError, "parameters.b11: must be finite"),
        ({"parameters": {"b11": "one"}}, InputError, "parameters.b11: expected a number"),
        ({"std_devs": {"b11": -1.0}}, InputError, "std_devs.b11: must be ≥ 0"),
        ({"std_devs": {"k9": 1.0}}, InputError, "std_devs: standard deviations of unknown"),
        ({"sigma0_mm": None}, InputError, "accepted: an accepted calibration needs"),
        ({"residuals_mm": None}, InputError, "accepted: an accepted calibration needs"),
        ({"parameters": {}, "std_devs": {}}, InputError, "accepted: an accepted calibration"),
        ({"accepted": False}, InputError, "reason: a rejected calibration needs a reason"),
        ({"dof": 1.5}, InputError, "dof: expected an integer"),
        ({"dof": True}, InputError, "dof: expected an integer"),
        ({"iterations": -1}, InputError, "iterations: must be ≥ 0"),
        ({"channel": -2}, InputError, "channel: must be ≥ 0"),
        ({"details": {1: "x"}}, InputError, "details: mapping keys must be text"),
        ({"details": {"x": object()}}, InputError, "details.x: cannot store a object"),
        ({"at": dt.datetime(2024, 1, 1)}, InputError, "at: must be timezone-aware"),
    ],
)
def test_calibration_refusals(
    store: RecordStore, changes: dict[str, object], error: type[Exception], message: str
) -> None:
    with pytest.raises(error, match=message):
        store.record_calibration(**_calibration_args(**changes))
    assert store.calibrations() == ()
    assert store.verify().entries == 1  # nothing but the creation entry


def test_check_refusals(store: RecordStore) -> None:
    cid = calibrate(store, "cam0", "3", np.random.default_rng(4))
    ok = {"targets": ["S1"], "discrepancies_mm": [[0.1, 0.0, 0.0]], "max_mm": 0.1, "limit_mm": 0.5}
    with pytest.raises(InputError, match="calibration_ids: no record 99 in calibrations"):
        store.record_system_check(calibration_ids=[cid, 99], passed=True, **ok)
    with pytest.raises(InputError, match="calibration_ids: expected one or more"):
        store.record_system_check(calibration_ids=[], passed=True, **ok)
    with pytest.raises(InputError, match="calibration_ids: a calibration id appears twice"):
        store.record_system_check(calibration_ids=[cid, cid], passed=True, **ok)
    with pytest.raises(InputError, match="calibration_ids: expected a record id"):
        store.record_system_check(calibration_ids=["1"], passed=True, **ok)
    with pytest.raises(InputError, match=r"passed: check passed but max_mm 0\.9"):
        store.record_system_check(calibration_ids=[cid], passed=True, **(ok | {"max_mm": 0.9}))
    with pytest.raises(InputError, match="passed: check failed but"):
        store.record_calibration_check(calibration_ids=[cid], rmse_mm=0.1, passed=False, **ok)
    with pytest.raises(ShapeError, match="discrepancies_mm: expected shape"):
        store.record_calibration_check(
            calibration_ids=[cid], rmse_mm=0.1, passed=True, **(ok | {"discrepancies_mm": [1, 2]})
        )
    with pytest.raises(InputError, match="rmse_mm: must be ≥ 0"):
        store.record_calibration_check(calibration_ids=[cid], rmse_mm=-0.1, passed=True, **ok)
    assert store.latest_system_check() is None and store.latest_calibration_check() is None


def test_plan_refusals(store: RecordStore) -> None:
    with pytest.raises(InputError, match="points: a plan needs at least one point"):
        store.record_plan(patient_id="P", points=[])
    with pytest.raises(InputError, match="points: name '1' appears twice"):
        store.record_plan(patient_id="P", points=[PLAN_POINTS[0], PLAN_POINTS[0]])
    with pytest.raises(InputError, match=r"points\[0\]: expected PlanPoint"):
        store.record_plan(patient_id="P", points=[("1", "reference", (0, 0, 0))])
    with pytest.raises(InputError, match=r"points\[0\].kind: 'nose' is not one of"):
        store.record_plan(patient_id="P", points=[PlanPoint("1", "nose", (0, 0, 0))])
    with pytest.raises(ShapeError, match=r"points\[0\].scan_mm: expected shape \(3,\)"):
        store.record_plan(patient_id="P", points=[PlanPoint("1", PlanItemKind.TUMOUR, (0, 0))])
    with pytest.raises(InputError, match="patient_id: must not be empty"):
        store.record_plan(patient_id=" ", points=PLAN_POINTS)
    with pytest.raises(InputError, match="plan_id: no record 5 in plans"):
        store.plan(5)


def test_positioning_refusals(store: RecordStore) -> None:
    t = record_treatment(store, n_frames=4)
    failed = store.record_system_check(
        calibration_ids=t.calibrations, targets=["S1"], discrepancies_mm=[[1.0, 0, 0]],
        max_mm=1.0, limit_mm=0.5, passed=False,
    )  # fmt: skip
    start = {"tolerance_mm": 0.5, "tolerance_deg": 0.5, "max_iterations": 4}
    with pytest.raises(InputError, match=f"system_check_id: system check {failed} did not pass"):
        store.start_positioning(plan_id=t.plan, system_check_id=failed, entry_point="E", **start)
    with pytest.raises(InputError, match="entry_point: plan 1 has no entry point 'T'"):
        store.start_positioning(
            plan_id=t.plan, system_check_id=t.system_check, entry_point="T", **start
        )
    with pytest.raises(InputError, match="plan_id: no record 9 in plans"):
        store.start_positioning(plan_id=9, system_check_id=t.system_check, entry_point="E", **start)
    with pytest.raises(InputError, match="max_iterations: must be ≥ 1"):
        store.start_positioning(
            plan_id=t.plan, system_check_id=t.system_check, entry_point="E",
            **(start | {"max_iterations": 0}),
        )  # fmt: skip
    run = store.start_positioning(
        plan_id=t.plan, system_check_id=t.system_check, entry_point="E", **start
    )
    it = {
        "transform_sigma0_mm": 0.3, "scale": 1.0, "tumour_beam_mm": [0, 0, 0],
        "entry_beam_mm": [0, 0, 80], "tumour_error_mm": 0.1, "entry_axis_error_deg": 0.1,
        "within_tolerance": False,
    }  # fmt: skip
    with pytest.raises(InputError, match=f"number: run {run} expects iteration 1, got 2"):
        store.record_iteration(run_id=run, number=2, **it)
    with pytest.raises(InputError, match="move: give the translation and both rotations"):
        store.record_iteration(run_id=run, number=1, move_alpha_deg=1.0, **it)
    with pytest.raises(ShapeError, match="tumour_beam_mm: expected shape"):
        store.record_iteration(run_id=run, number=1, **(it | {"tumour_beam_mm": [0, 0]}))
    with pytest.raises(InputError, match=r"outcome: .* cannot be aligned"):
        store.finish_positioning(run_id=run, outcome=PositioningOutcome.ALIGNED)
    store.record_iteration(run_id=run, number=1, **it)
    with pytest.raises(InputError, match=r"outcome: .* cannot be aligned"):
        store.finish_positioning(run_id=run, outcome=PositioningOutcome.ALIGNED)
    with pytest.raises(InputError, match="outcome: 'done' is not one of"):
        store.finish_positioning(run_id=run, outcome="done")
    store.finish_positioning(
        run_id=run, outcome=PositioningOutcome.MAX_ITERATIONS, reason="5 tries"
    )
    with pytest.raises(InputError, match=f"run_id: positioning run {run} is already finished"):
        store.record_iteration(run_id=run, number=2, **it)
    with pytest.raises(InputError, match="already finished"):
        store.finish_positioning(run_id=run, outcome=PositioningOutcome.ABORTED)
    with pytest.raises(
        InputError, match=f"positioning_run_id: positioning run {run} did not end aligned"
    ):
        store.start_monitoring(
            calibration_ids=t.calibrations, targets=["1"], tolerance_mm=2.0, positioning_run_id=run
        )
    with pytest.raises(InputError, match="positioning_run_id: no record 77"):
        store.record_chair_exchange(
            sequence=1, sent="X", received=None, status="timeout", positioning_run_id=77
        )
    with pytest.raises(InputError, match="sent: must not be empty"):
        store.record_chair_exchange(sequence=1, sent="", received=None, status="timeout")
    assert store.verify().ok


def test_monitoring_refusals(store: RecordStore) -> None:
    t = record_treatment(store, n_frames=4)
    frame = FrameFigures(10, 0.2, 0.2, PermitState.ON, 0.1, 0.1, 0.1)
    with pytest.raises(
        InputError, match=f"monitoring_id: monitoring run {t.monitoring} is already finished"
    ):
        store.record_frames(t.monitoring, [frame])
    with pytest.raises(InputError, match="already finished"):
        store.record_monitoring_event(monitoring_id=t.monitoring, kind="late")
    with pytest.raises(InputError, match="already finished"):
        store.finish_monitoring(monitoring_id=t.monitoring, end=MonitoringEnd.FAULT)
    mid = store.start_monitoring(calibration_ids=t.calibrations, targets=["1"], tolerance_mm=2.0)
    store.record_frames(mid, [frame])
    with pytest.raises(InputError, match="frames: frame 10 is not after stored frame 10"):
        store.record_frames(mid, [frame])
    later = FrameFigures(12, 0.24, 0.2, PermitState.ON)
    with pytest.raises(InputError, match="frames: frame numbers must increase strictly"):
        store.record_frames(mid, [later, FrameFigures(11, 0.22, 0.2, PermitState.ON)])
    with pytest.raises(InputError, match=r"frames\[0\]: expected FrameFigures"):
        store.record_frames(mid, [(12, 0.24, 0.2, "on")])
    with pytest.raises(InputError, match=r"frames\[0\].processing_ms: must be ≥ 0"):
        store.record_frames(mid, [FrameFigures(12, 0.24, -0.2, PermitState.ON)])
    with pytest.raises(InputError, match=r"frames\[0\].max_displacement_mm: must be finite"):
        store.record_frames(mid, [FrameFigures(12, 0.24, 0.2, PermitState.ON, np.inf)])
    with pytest.raises(InputError, match=r"frames\[0\].permit: 'maybe' is not one of"):
        store.record_frames(mid, [FrameFigures(12, 0.24, 0.2, "maybe")])
    with pytest.raises(InputError, match="monitoring_id: no record 42 in monitoring runs"):
        store.record_frames(42, [later])
    with pytest.raises(InputError, match="state: 'half' is not one of"):
        store.record_permit_change(state="half", reason="x")
    with pytest.raises(InputError, match="reason: must not be empty"):
        store.record_permit_change(state=PermitState.OFF, reason="")
    with pytest.raises(InputError, match="targets: name '1' appears twice"):
        store.start_monitoring(calibration_ids=t.calibrations, targets=["1", "1"], tolerance_mm=2.0)
    assert len(store.frames(mid)) == 1
    assert store.verify().ok


def test_permit_state_may_be_given_by_value(store: RecordStore) -> None:
    pid = store.record_permit_change(state="off", reason="fault")
    assert store.permit_changes()[0].state is PermitState.OFF and pid == 1


def test_a_failed_write_leaves_no_trace(store: RecordStore) -> None:
    """A constraint violation after rows were flushed rolls the whole transaction back."""
    from spg.store import db

    before = store.verify()
    with pytest.raises(InputError, match=r"cannot record test: .*(UNIQUE|unique) constraint"):
        with store._write("test") as session:
            session.add(db.StationRow(name="3", created_at=T0))
            session.flush()
            session.add(db.StationRow(name="3", created_at=T0))
            session.flush()
    assert store.calibrations() == ()
    assert count(store, "stations") == 0
    after = store.verify()
    assert after.ok and after.entries == before.entries and after.head_hash == before.head_hash


def test_closed_store_refuses(db_path: Path) -> None:
    store = RecordStore.open(db_path)
    store.close()
    store.close()  # idempotent
    with pytest.raises(StoreError, match="record store is closed"):
        store.record_operator_action(operator="a", action="b")
    with pytest.raises(StoreError, match="closed"):
        store.operator_actions()
    assert repr(store) == f"RecordStore({str(db_path)!r})"


def test_two_stores_writing_at_once_keep_one_chain(db_path: Path) -> None:
    RecordStore.open(db_path).close()
    errors: list[BaseException] = []

    def writer(name: str) -> None:
        try:
            with RecordStore.open(db_path) as mine:
                for i in range(25):
                    mine.record_operator_action(operator=name, action="tick", detail={"i": i})
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(f"op{k}",)) for k in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    with RecordStore.open(db_path) as store:
        report = store.verify()
        assert report.ok, report.reason
        assert report.entries == 1 + 75
        assert len(store.operator_actions()) == 75


def test_a_reader_sees_a_snapshot_and_never_blocks_a_writer(db_path: Path) -> None:
    from sqlalchemy import func, select

    from spg.store import db

    with RecordStore.open(db_path) as reader, RecordStore.open(db_path) as writer:
        writer.record_operator_action(operator="a", action="first")
        with reader.read_connection() as snapshot:
            query = select(func.count()).select_from(db.OperatorAction)
            assert snapshot.execute(query).scalar_one() == 1
            writer.record_operator_action(operator="a", action="second")  # not blocked
            assert snapshot.execute(query).scalar_one() == 1  # still the snapshot
        assert len(reader.operator_actions()) == 2


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def shared(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[RecordStore, int]]:
    if request.param == "postgresql":
        target: str | Path = request.getfixturevalue("postgres").create_database(migrated=True)
    else:
        target = tmp_path_factory.mktemp("shared") / "records.sqlite"
    with RecordStore.open(target) as store:
        yield store, calibrate(store, "cam0", "3", np.random.default_rng(5))


finite_mm = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
frame_figures = st.tuples(
    st.floats(min_value=0, max_value=1e9, allow_nan=False),
    st.floats(min_value=0, max_value=1e3, allow_nan=False),
    st.sampled_from(PermitState),
    st.none() | finite_mm,
    st.none() | finite_mm,
    st.none() | finite_mm,
    st.none() | st.sampled_from(["no_target", "moved", "late_frame", "exception"]),
)


@settings(max_examples=30, deadline=None)
@given(st.lists(frame_figures, min_size=1, max_size=40), st.integers(0, 10**6))
def test_frames_round_trip_exactly(
    shared: tuple[RecordStore, int], rows: list[tuple[object, ...]], first: int
) -> None:
    store, cal = shared
    mid = store.start_monitoring(calibration_ids=[cal], targets=["1"], tolerance_mm=2.0)
    figures = [FrameFigures(first + i, *row) for i, row in enumerate(rows)]  # type: ignore[arg-type]
    ids = store.record_frames(mid, figures)
    assert len(ids) == len(figures)
    table = store.frames(mid)
    np.testing.assert_array_equal(table.frame, [f.frame for f in figures])
    np.testing.assert_array_equal(table.timestamp_s, [f.timestamp_s for f in figures])
    np.testing.assert_array_equal(table.processing_ms, [f.processing_ms for f in figures])
    for column in ("max_displacement_mm", "tumour_displacement_mm", "entry_displacement_mm"):
        expected = [np.nan if getattr(f, column) is None else getattr(f, column) for f in figures]
        np.testing.assert_array_equal(getattr(table, column), expected)
    assert list(table.permit_on) == [f.permit is PermitState.ON for f in figures]
    assert table.fault == tuple(f.fault for f in figures)
