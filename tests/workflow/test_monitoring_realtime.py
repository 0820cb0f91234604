"""The monitoring loop under the real-time runner: its own thread, the scheduling asked for,
refusals logged and recorded (never fatal), the collector kept off its path."""

from __future__ import annotations

import gc
import logging
import os
import threading

from spg.devices.scheduling import SchedulingRequest
from spg.imaging import window_centring
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.run import MonitoringSettings, RealtimeSettings, run_monitoring
from tests.workflow.test_monitoring_scene import (
    INTERVAL_S,
    THRESHOLDS,
    SpyInterlock,
    make_cameras,
    reference,
    rig,
)

CAMERAS = make_cameras()


def run(realtime):
    r, source = rig(cameras=CAMERAS)
    return run_monitoring(
        r,
        SpyInterlock(),
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="test: operator confirmed",
        settings=MonitoringSettings(max_frames=8, frame_interval_s=INTERVAL_S, realtime=realtime),
        truth=source.truth,
    )


def spy_threads(monkeypatch):
    seen: list[tuple[str, bool, int]] = []
    original = window_centring.WindowCentring.compute

    def spy(self, images):
        seen.append(
            (threading.current_thread().name, gc.isenabled(), os.getpriority(os.PRIO_PROCESS, 0))
        )
        return original(self, images)

    monkeypatch.setattr(window_centring.WindowCentring, "compute", spy)
    return seen


def test_the_loop_runs_in_its_own_thread_with_the_scheduling_granted(monkeypatch):
    seen = spy_threads(monkeypatch)
    granted = []
    monkeypatch.setattr(os, "setpriority", lambda *a: granted.append(a))
    summary = run(RealtimeSettings(scheduling=SchedulingRequest("nice", nice=3)))
    assert summary.end is MonitoringEnd.DOSE_COMPLETE
    assert {name for name, _, _ in seen} == {"spg-monitoring"}
    assert not any(enabled for _, enabled, _ in seen)  # the collector is off inside the loop
    assert summary.realtime["thread"] is True and summary.realtime["policy"] == "nice 3"
    assert summary.realtime["notes"] == [] and granted  # applied (to every live thread)
    assert all(kind != "realtime" for kind in (e.kind for e in summary.events))


def test_a_refusal_is_logged_recorded_and_not_fatal(monkeypatch, caplog):
    def refuse(*_args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "setpriority", refuse)
    with caplog.at_level(logging.WARNING, logger="spg.workflow.monitoring.realtime"):
        summary = run(RealtimeSettings(scheduling=SchedulingRequest("fifo", 60)))
    assert summary.end is MonitoringEnd.DOSE_COMPLETE
    assert summary.realtime["policy"] == "unchanged"
    assert "SCHED_FIFO priority 60 not permitted" in summary.realtime["notes"][0]
    event = next(e for e in summary.events if e.kind == "realtime")
    assert event.frame is None and "not permitted" in event.message
    assert any("SCHED_FIFO" in r.getMessage() for r in caplog.records)
    assert summary.figures()["realtime"]["notes"]


def test_in_the_callers_thread_when_asked(monkeypatch):
    seen = spy_threads(monkeypatch)
    summary = run(RealtimeSettings(thread=False))
    assert {name for name, _, _ in seen} == {threading.current_thread().name}
    assert summary.realtime["thread"] is False and gc.isenabled()


def test_ctrl_c_in_the_callers_thread_stops_the_loop_and_is_raised_again():
    import _thread

    import pytest

    from spg.devices.protocols import PermitState

    r, source = rig(cameras=CAMERAS)
    il = SpyInterlock()
    timer = threading.Timer(1.0, _thread.interrupt_main)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_monitoring(
                r,
                il,
                CAMERAS,
                reference(),
                THRESHOLDS,
                permit_reason="test: operator confirmed",
                settings=MonitoringSettings(max_frames=100_000, frame_interval_s=INTERVAL_S),
                truth=source.truth,
            )
    finally:
        timer.cancel()
    assert il.state is not PermitState.ON
    assert "request" in il.calls  # the permit had been raised, and was dropped on the way out
    assert not any(t.name == "spg-monitoring" for t in threading.enumerate())
