"""A session killed in the middle loses nothing it reported as done (issue 6, §8 records)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from spg.store import MonitoringEnd, PermitState, PositioningOutcome, RecordStore

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_kill_during_monitoring_loses_no_committed_record(tmp_path):
    errors = tmp_path / "driver.err"
    reported: list[list[str]] = []
    deadline = time.monotonic() + 120
    # The store exists before the session starts (as in a room in service): the driver's time
    # goes to the stages and the monitoring the kill interrupts, not to the migration.
    RecordStore.open(tmp_path / "spg-records.sqlite").close()
    with (
        errors.open("w") as err,
        subprocess.Popen(
            [sys.executable, "-m", "tests.workflow._crash_driver", str(tmp_path)],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
        ) as process,
    ):
        try:
            assert process.stdout is not None
            for line in process.stdout:
                reported.append(line.split())
                if line.startswith("frames") and int(line.split()[1]) >= 100:
                    break
                assert time.monotonic() < deadline, "the driver took too long"
            else:
                pytest.fail(f"the driver ended early: {errors.read_text()}")
            os.kill(process.pid, signal.SIGKILL)  # mid-run: the monitoring loop writes frames
        finally:
            process.kill()
            process.wait(timeout=30)
    assert process.returncode == -signal.SIGKILL

    by_kind: dict[str, list[list[str]]] = {}
    for words in reported:
        by_kind.setdefault(words[0], []).append(words[1:])
    with RecordStore.open(tmp_path / "spg-records.sqlite", create=False) as store:
        assert store.verify().ok
        for (cal_id,) in by_kind["calibration"]:
            assert store.calibration(int(cal_id)).accepted
        assert store.calibration_check(int(by_kind["calibration_check"][0][0])).passed
        assert store.system_check(int(by_kind["system_check"][0][0])).passed
        run_id, outcome = by_kind["positioning"][0]
        run = store.positioning(int(run_id))
        assert run.result is not None and run.result.outcome is PositioningOutcome(outcome)
        assert len(store.chair_exchanges(positioning_run_id=int(run_id))) >= 1
        frames_reported = max(int(words[0]) for words in by_kind["frames"])
        monitoring = [store.monitoring(i) for i in range(1, 3) if _exists(store, i)]
        assert len(monitoring) == 1 and monitoring[0].summary is None  # killed, not finished
        assert len(store.frames(monitoring[0].id)) >= frames_reported
        assert store.permit_changes()[-1].state is PermitState.ON  # the record still says on
        # The next start closes the run and records the permit off, at the last record's time.
        recovery = store.recover()
        assert recovery.monitoring_ids == (monitoring[0].id,)
        assert "closed as ended abnormally" in recovery.notes[0]
        closed = store.monitoring(monitoring[0].id)
        assert closed.summary is not None
        assert closed.summary.end is MonitoringEnd.ENDED_ABNORMALLY
        assert closed.summary.frames >= frames_reported
        last = store.permit_changes()[-1]
        assert last.state is PermitState.OFF and "ended abnormally" in last.reason
        assert store.verify().ok
        assert store.recover().notes == ()  # nothing left to close


def _exists(store: RecordStore, monitoring_id: int) -> bool:
    try:
        store.monitoring(monitoring_id)
    except Exception:
        return False
    return True
