"""The annual fault check's injectors (spg.workflow.qa.fault_rig)."""

from __future__ import annotations

import time

import numpy as np

from spg.devices.protocols import Frame
from spg.workflow.qa.fault_rig import FaultyRig


class _InstantRig:
    """Frames as fast as the host makes them (a simulated room on a fast host)."""

    cameras = ("cam1",)

    def __init__(self) -> None:
        self.n = 0

    def grab(self) -> tuple[Frame, ...]:
        self.n += 1
        return (Frame("cam1", self.n, time.monotonic(), np.zeros((4, 4), np.uint8)),)


def _grab_times(pace_s: float) -> list[float]:
    rig = FaultyRig(_InstantRig(), "heartbeat-withheld", 4, pace_s=pace_s)  # type: ignore[arg-type]
    times = []
    for _ in range(10):
        rig.grab()
        times.append(time.monotonic())
    return times


def test_a_timed_fault_paces_the_grabs_after_it_at_the_room_frame_interval() -> None:
    # 60 simulated frames on a fast host took less than the keeper's 100 ms timeout, and the
    # check read "not detected": after a timed fault's grab, each grab takes its frame's period.
    times = _grab_times(0.02)
    gaps = np.diff(times)
    assert all(gap >= 0.019 for gap in gaps[3:])  # grabs 5 to 10 follow the fault's (the 4th)
    assert times[3] - times[0] < 0.05  # before the fault they come as they come
    unpaced = _grab_times(0.0)
    assert unpaced[-1] - unpaced[0] < 0.05
