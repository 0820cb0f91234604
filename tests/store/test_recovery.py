"""Honest records after any end: unfinished runs closed, the permit recorded off, the journal
reconciled."""

from __future__ import annotations

import datetime as dt
import json
import stat

from spg.store import MonitoringEnd, PermitState, PositioningOutcome, RecordStore
from spg.store.journal import journal_path_for, read_journal

from .conftest import PLAN_POINTS, T0, TickingClock, calibrate


def _monitoring_left_open(store: RecordStore) -> tuple[int, int]:
    """A positioning run that ended aligned and a monitoring run left open with the permit on."""
    import numpy as np

    rng = np.random.default_rng(0)
    cals = [calibrate(store, f"cam{i}", str(i), rng) for i in range(3)]
    system = store.record_system_check(
        calibration_ids=cals,
        targets=["S1"],
        discrepancies_mm=[[0.0, 0.0, 0.1]],
        max_mm=0.1,
        limit_mm=0.5,
        passed=True,
    )
    plan = store.record_plan(patient_id="P-1", points=PLAN_POINTS)
    run = store.start_positioning(
        plan_id=plan,
        system_check_id=system,
        entry_point="E",
        tolerance_mm=0.5,
        tolerance_deg=0.5,
        max_iterations=3,
    )
    store.record_iteration(
        run_id=run,
        number=1,
        transform_sigma0_mm=0.2,
        scale=1.0,
        tumour_beam_mm=[0.0, 0.0, 0.0],
        entry_beam_mm=[0.0, 0.0, 80.0],
        tumour_error_mm=0.1,
        entry_axis_error_deg=0.1,
        within_tolerance=True,
    )
    store.finish_positioning(run_id=run, outcome=PositioningOutcome.ALIGNED)
    mid = store.start_monitoring(calibration_ids=cals, targets=["1", "2", "3"], tolerance_mm=2.0)
    store.record_permit_change(state=PermitState.ON, reason="requested", monitoring_id=mid)
    second = store.start_positioning(
        plan_id=plan,
        system_check_id=system,
        entry_point="E",
        tolerance_mm=0.5,
        tolerance_deg=0.5,
        max_iterations=3,
    )
    return mid, second


def test_unfinished_runs_are_closed_at_the_last_records_time(db_path) -> None:
    clock = TickingClock()
    with RecordStore.open(db_path, clock=clock) as store:
        mid, second = _monitoring_left_open(store)
        last_time = clock.now
    # ... killed here; the next start, hours later:
    later = TickingClock()
    later.now = T0 + dt.timedelta(hours=3)
    with RecordStore.open(db_path, clock=later) as store:
        recovery = store.recover()
        assert recovery.monitoring_ids == (mid,) and recovery.positioning_ids == (second,)
        assert len(recovery.notes) == 2
        summary = store.monitoring(mid).summary
        assert summary is not None and summary.end is MonitoringEnd.ENDED_ABNORMALLY
        assert summary.created_at == last_time  # the best-known time, not the restart's
        result = store.positioning(second).result
        assert result is not None and result.outcome is PositioningOutcome.ABORTED
        assert "ended abnormally" in (result.reason or "")
        off = store.permit_changes()[-1]
        assert off.state is PermitState.OFF and off.monitoring_id == mid
        assert off.created_at == last_time
        assert store.verify().ok
        assert store.recover() == type(recovery)()


def test_a_permit_left_on_outside_monitoring_is_recorded_off(store: RecordStore) -> None:
    store.record_permit_change(state=PermitState.ON, reason="service mode")
    notes = store.recover().notes
    assert notes == (notes[0],) and "recorded on at the end" in notes[0]
    assert store.permit_changes()[-1].state is PermitState.OFF


def test_the_journal_is_reconciled_with_its_times(db_path) -> None:
    with RecordStore.open(db_path, clock=TickingClock()) as store:
        mid, _ = _monitoring_left_open(store)
        beam_off = "2024-05-06T08:31:00.500000+00:00"
        path = store.journal(
            {
                "kind": "permit",
                "state": "off",
                "reason": "fault: heartbeat missed by 2,010 ms",
                "monitoring_id": mid,
                "frame": 7,
                "at": beam_off,
            }
        )
        store.journal(
            {
                "kind": "finish",
                "monitoring_id": mid,
                "end": "fault",
                "reason": "heartbeat missed",
                "beam_off_frame": 7,
                "at": beam_off,
            }
        )
        with path.open("a") as handle:
            handle.write('{"kind": "perm')  # a line cut short by the crash
    assert path == journal_path_for(db_path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert len(read_journal(path)[0]) == 2
    with RecordStore.open(db_path) as store:
        recovery = store.recover()
        assert recovery.journal_entries == 2 and recovery.monitoring_ids == ()
        assert any("cut short" in n for n in recovery.notes)
        summary = store.monitoring(mid).summary
        assert summary is not None and summary.end is MonitoringEnd.FAULT
        assert summary.created_at.isoformat(timespec="microseconds") == beam_off
        off = [c for c in store.permit_changes() if "journal" in c.reason]
        assert len(off) == 1 and off[0].state is PermitState.OFF and off[0].frame == 7
        assert store.verify().ok
    assert not path.exists()
    done = path.with_name(path.name + ".reconciled")
    assert json.loads(done.read_text().splitlines()[0])["frame"] == 7
