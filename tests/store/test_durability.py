"""A crash loses nothing that was reported as done: a writer killed with SIGKILL mid-run."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from spg.store import RecordStore

WRITER = textwrap.dedent(
    """
    import sys
    from spg.store import FrameFigures, PermitState, RecordStore

    def say(*words):
        sys.stdout.write(" ".join(str(w) for w in words) + "\\n")
        sys.stdout.flush()

    store = RecordStore.open(sys.argv[1])
    cal = store.record_calibration(
        camera="cam0", station="3", point_ids=["1"], image_mm=[[0.0, 0.0]],
        residuals_mm=[[0.0, 0.0]], parameters={"b11": 1.0}, std_devs={}, sigma0_mm=0.004,
        dof=1, iterations=1, accepted=True,
    )
    say("calibrations", cal)
    mid = store.start_monitoring(calibration_ids=[cal], targets=["1"], tolerance_mm=2.0)
    say("monitoring_runs", mid)
    frame = 0
    for step in range(100000):
        batch = [
            FrameFigures(frame + i, (frame + i) / 50, 0.2, PermitState.ON, 0.1, 0.05, 0.05)
            for i in range(25)
        ]
        frame += 25
        rows = store.record_frames(mid, batch)
        say("monitoring_frames", rows.start, rows.stop - 1)
        say("operator_actions", store.record_operator_action(operator="op", action=f"s{step}"))
        state = PermitState.OFF if step % 2 else PermitState.ON
        say("permit_changes", store.record_permit_change(state=state, reason=f"s{step}"))
    """
)


def run_and_kill(path: Path, after_lines: int) -> list[list[str]]:
    """Start the writer, SIGKILL it after ``after_lines`` reports; return every full report."""
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    assert proc.stdout is not None
    lines: list[str] = []
    try:
        while len(lines) < after_lines:
            line = proc.stdout.readline()
            if not line:
                raise AssertionError(f"writer stopped early: {proc.communicate()[1]}")
            lines.append(line)
        os.kill(proc.pid, signal.SIGKILL)
        rest, _err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    lines += rest.splitlines(keepends=True)
    return [line.split() for line in lines if line.endswith("\n")]


@pytest.mark.parametrize("after_lines", [9, 61])
def test_every_reported_record_survives_a_kill(tmp_path: Path, after_lines: int) -> None:
    path = tmp_path / "records.sqlite"
    # Created here, so the writer's time goes to the writes the kill interrupts, not to the
    # migration (a fresh store's creation is test_migrate.py's business).
    RecordStore.open(path).close()
    reports = run_and_kill(path, after_lines)
    assert len(reports) >= after_lines
    raw = sqlite3.connect(path)
    try:
        for table, *ids in reports:
            first, last = int(ids[0]), int(ids[-1])
            (found,) = raw.execute(
                f"SELECT count(*) FROM {table} WHERE id BETWEEN ? AND ?", (first, last)
            ).fetchone()
            assert found == last - first + 1, f"{table} {first}-{last} lost"
    finally:
        raw.close()
    with RecordStore.open(path, create=False, migrate=False) as store:
        report = store.verify()
        assert report.ok, report.reason
        # Everything the writer reported is in the log; at most the write in flight is extra.
        assert report.entries >= 1 + len(reports)
        assert report.entries <= 1 + len(reports) + 1
        store.record_operator_action(operator="op", action="resumed after crash")
        assert store.verify().ok
