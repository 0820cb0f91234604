"""A full disk during monitoring: the beam goes off, the beam-off is journalled, and the next
start writes it into the records (issue 13: honest records after any end)."""

from __future__ import annotations

from typing import Any

import pytest

from spg.devices.protocols import PermitState
from spg.store import MonitoringEnd, RecordStore, StoreError
from spg.store import PermitState as StoredPermit
from spg.store.journal import read_journal
from spg.workflow.monitoring.run import MonitoringRecords, MonitoringSettings
from tests.workflow.test_monitoring import INTERVAL_S, SpyInterlock, _calibrations, run

WRITES = ("record_frames", "record_permit_change", "record_monitoring_event", "finish_monitoring")


def _fill_the_disk_after(store: RecordStore, batches: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every write fails once ``batches`` frame batches were committed."""
    state = {"batches": 0, "full": False}
    originals = {name: getattr(store, name) for name in WRITES}

    def wrap(name: str) -> Any:
        def write(*args: Any, **kwargs: Any) -> Any:
            if name == "record_frames" and not state["full"]:
                state["batches"] += 1
                state["full"] = state["batches"] > batches
            if state["full"]:
                raise StoreError(f"{store.source}: cannot record {name}: database or disk is full")
            return originals[name](*args, **kwargs)

        return write

    for name in WRITES:
        monkeypatch.setattr(store, name, wrap(name))


def test_a_full_disk_drops_the_beam_and_journals_its_record(tmp_path, monkeypatch):
    path = tmp_path / "records.sqlite"
    with RecordStore.open(path) as store:
        records = MonitoringRecords(store, _calibrations(store))
        _fill_the_disk_after(store, 1, monkeypatch)
        interlock = SpyInterlock()
        cfg = MonitoringSettings(max_frames=200, frame_interval_s=INTERVAL_S, batch_frames=10)
        with pytest.raises(StoreError, match=r"beam-off journal .*records\.sqlite\.journal"):
            run(settings=cfg, records=records, interlock=interlock)
        assert interlock.state is not PermitState.ON  # the beam went off first
    entries, _ = read_journal(path.with_name("records.sqlite.journal"))
    kinds = [(e["kind"], e.get("state")) for e in entries]
    assert ("permit", "off") in kinds and kinds[-1] == ("finish", None)
    assert entries[-1]["end"] == "fault" and "disk is full" in entries[-1]["reason"]

    with RecordStore.open(path) as again:  # the next start
        recovery = again.recover()
        assert recovery.journal_entries == len(entries)
        mid = entries[-1]["monitoring_id"]
        summary = again.monitoring(mid).summary
        assert summary is not None and summary.end is MonitoringEnd.FAULT
        assert "disk is full" in (summary.reason or "")
        assert again.permit_changes()[-1].state is StoredPermit.OFF
        assert len(again.frames(mid).frame) == 10  # the batch committed before the disk filled
        assert again.verify().ok


def test_a_camera_read_that_hangs_is_a_recorded_fault_and_a_clean_end(tmp_path, monkeypatch):
    """The issue's hang: the process used to stall silently for 30 s with nothing recorded."""
    import threading

    from spg.workflow.monitoring import run as run_module
    from spg.workflow.monitoring.run import Fault
    from tests.workflow import test_monitoring as helpers

    made = helpers.rig

    def hanging_rig(*args, **kwargs):
        r, source = made(*args, **kwargs)
        original = r.grab
        count = {"n": 0}
        never = threading.Event()

        def grab():
            count["n"] += 1
            if count["n"] > 12:
                never.wait()
            return original()

        r.grab = grab
        return r, source

    monkeypatch.setattr(helpers, "rig", hanging_rig)
    real = run_module.run_monitoring
    monkeypatch.setattr(
        helpers, "run_monitoring", lambda *a, **k: real(*a, grab_deadline_s=0.3, **k)
    )
    with RecordStore.open(tmp_path / "records.sqlite") as store:
        records = MonitoringRecords(store, _calibrations(store))
        cfg = MonitoringSettings(max_frames=200, frame_interval_s=INTERVAL_S, batch_frames=5)
        summary, interlock, _ = run(settings=cfg, records=records)
        assert interlock.state is not PermitState.ON
        assert summary.fault is Fault.FRAME_FAULT and summary.beam_off_frame == 12
        assert "no frame within 300 ms: the camera read hangs" in summary.reason
        stored = store.monitoring(summary.monitoring_id)
        assert stored.summary is not None and stored.summary.end is MonitoringEnd.FAULT
        assert "the camera read hangs" in (stored.summary.reason or "")
        assert store.permit_changes(monitoring_id=stored.id)[-1].state is StoredPermit.OFF
