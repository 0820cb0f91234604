"""Fail-open paths of the monitoring loop (safety review): a NaN compares False with every
tolerance, and a frozen frame clock makes every frame look young — both must hold the beam."""

from __future__ import annotations

import math

import pytest

from spg.devices.protocols import PermitState
from spg.geometry import monitoring as monitoring_geometry
from spg.workflow.monitoring.run import Fault, MonitoringSettings
from tests.workflow.test_monitoring import assert_dropped, run
from tests.workflow.test_monitoring_scene import INTERVAL_S


def test_nan_target_displacement_is_a_movement(monkeypatch):
    original = monitoring_geometry.LinearisedIntersections.solve
    calls = {"n": 0}

    def corrupt(self, uv):
        original(self, uv)
        calls["n"] += 1
        if calls["n"] > 10:  # from frame 10 on (one solve a frame): one target's x is NaN
            self.displacement[3, 0] = math.nan
            self.distance_sq[3] = math.nan

    monkeypatch.setattr(monitoring_geometry.LinearisedIntersections, "solve", corrupt)
    summary, il, _ = run()
    assert_dropped(summary, il, Fault.TARGET_MOVED, 10)


@pytest.mark.parametrize(
    ("values", "fault"),
    [((math.nan, 0.0), Fault.TUMOUR_MOVED), ((0.0, math.nan), Fault.ENTRY_MOVED)],
    ids=["tumour", "entry"],
)
def test_nan_point_displacement_is_a_movement(monkeypatch, values, fault):
    original = monitoring_geometry.PointTransfer.update
    calls = {"n": 0}

    def corrupt(self, *args):
        calls["n"] += 1
        out = original(self, *args)
        return list(values) if calls["n"] > 10 else out

    monkeypatch.setattr(monitoring_geometry.PointTransfer, "update", corrupt)
    summary, il, _ = run()
    assert_dropped(summary, il, fault, 10)


def test_a_frozen_frame_clock_is_a_late_frame():
    """A frame clock that stops makes every frame look younger and younger: after at most
    ``max_frame_age_s`` of frames "from the future" the loop holds."""
    calls = {"n": 0}

    def frame_clock() -> float:  # the capture clock for 10 frames, then stopped
        calls["n"] += 1
        return min(calls["n"] - 1, 10) * INTERVAL_S

    cfg = MonitoringSettings(max_frames=60, max_frame_age_s=0.1)
    summary, il, _ = run(settings=cfg, frame_clock=frame_clock)
    assert il.state is not PermitState.ON
    assert summary.fault is Fault.LATE_FRAME
    assert "frame clock stopped" in summary.reason
    assert summary.beam_on_frames >= 10
    assert summary.beam_off_frame <= 10 + 0.1 / INTERVAL_S + 1
