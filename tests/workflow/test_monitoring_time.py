"""The monitoring loop's own time checks (issue 13): a capture time set back, equal to the
previous one, ahead, invalid, or a frame counter that does not advance is held in the frame that
carries it, with its own reason — never one frame late by the check of the next, honest frame.

The rig here has no frame guard (the guard catches most of these first in a guarded rig,
tests/devices/test_frame_guard.py): these are the loop's checks behind it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

from spg.devices.protocols import Frame
from spg.workflow.monitoring.run import Fault, MonitoringSettings, run_monitoring
from tests.workflow.test_monitoring import assert_dropped
from tests.workflow.test_monitoring_scene import (
    INTERVAL_S,
    THRESHOLDS,
    SpyInterlock,
    SyntheticSource,
    make_cameras,
    reference,
)

CAMERAS = make_cameras()
AT = 6  # the grab (0-based) whose frames carry the fault: the loop's frame 6


@dataclass
class LooseFrame:
    """A frame as a driver might hand it over, without :class:`Frame`'s own validation (which
    refuses a non-finite capture time): the loop must not rely on it."""

    camera: str
    frame_number: int
    timestamp_s: float
    image: Any


class StampedRig:
    """The synthetic scene without a guard; grab :data:`AT` gets ``change(stamp, previous)`` as
    its capture time (and ``number`` as its counter, if given).  ``now`` is the honest time of
    the last grab plus 5 ms: a frame clock that keeps the true time."""

    def __init__(self, change: Callable[[float, float], float], number: int | None) -> None:
        self.source = SyntheticSource(CAMERAS)
        self.cameras = self.source.cameras
        self.change = change
        self.number = number
        self.grabs = 0
        self.now = 0.0
        self.previous = 0.0

    def grab(self) -> tuple[Frame | LooseFrame, ...]:
        frames = self.source.read()
        honest = frames[0].timestamp_s
        self.now = honest + 0.005
        if self.grabs == AT:
            stamp = self.change(honest, self.previous)
            number = frames[0].frame_number if self.number is None else self.number
            loose = tuple(LooseFrame(f.camera, number, stamp, f.image) for f in frames)
            self.grabs += 1
            self.previous = stamp
            return loose
        self.grabs += 1
        self.previous = honest
        return frames

    def clock(self) -> float:
        return self.now

    def close(self) -> None:
        pass


def monitor(change, *, clock: bool = False, number: int | None = None):
    rig = StampedRig(change, number)
    il = SpyInterlock()
    settings = MonitoringSettings(
        max_frames=12, frame_interval_s=INTERVAL_S, max_frame_age_s=0.1 if clock else None
    )
    summary = run_monitoring(
        rig,
        il,
        CAMERAS,
        reference(),
        THRESHOLDS,
        permit_reason="test: operator confirmed",
        settings=settings,
        frame_clock=rig.clock if clock else None,
    )
    return summary, il


CASES = {
    # (change of the capture time, frame clock?, counter) → (fault, words of the reason)
    "10 s in the past": (
        lambda t, p: t - 10.0,
        False,
        Fault.FRAME_FAULT,
        "was captured 9960.0 ms before frame 5: its capture time went back",
    ),
    "10 s in the past, frame clock": (
        lambda t, p: t - 10.0,
        True,
        Fault.LATE_FRAME,
        "frame 6 is 10005.0 ms old (limit 100.0 ms)",
    ),
    "1 ms before the previous": (
        lambda t, p: p - 0.001,
        False,
        Fault.FRAME_FAULT,
        "was captured 1.0 ms before frame 5",
    ),
    "equal to the previous": (
        lambda t, p: p,
        False,
        Fault.FRAME_FAULT,
        "has the capture time of frame 5 (0.200 s): the capture clock stopped",
    ),
    "10 s in the future": (
        lambda t, p: t + 10.0,
        False,
        Fault.LATE_FRAME,
        "came 10040.0 ms after the previous one",
    ),
    "10 s in the future, frame clock": (
        lambda t, p: t + 10.0,
        True,
        Fault.LATE_FRAME,
        "frame 6 was captured 9995.0 ms after the frame clock's present",
    ),
    "NaN": (lambda t, p: math.nan, False, Fault.FRAME_FAULT, "has no valid capture time (nan)"),
    "infinite, frame clock": (
        lambda t, p: math.inf,
        True,
        Fault.FRAME_FAULT,
        "has no valid capture time (inf)",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_capture_time_is_held_in_its_own_frame(case: str) -> None:
    change, clock, fault, words = CASES[case]
    summary, il = monitor(change, clock=clock)
    assert_dropped(summary, il, fault, AT)
    assert summary.beam_on_frames == AT  # frames 0-5 healthy, the permit on until frame 6
    assert words in summary.reason, summary.reason


def test_a_counter_that_does_not_advance_is_held_in_its_own_frame() -> None:
    summary, il = monitor(lambda t, p: t, number=AT - 1)
    assert_dropped(summary, il, Fault.FRAME_FAULT, AT)
    assert "frame 5 is not newer than frame 5" in summary.reason


@pytest.mark.parametrize("clock", [False, True], ids=["no clock", "frame clock"])
def test_honest_capture_times_are_not_held(clock: bool) -> None:
    summary, _ = monitor(lambda t, p: t, clock=clock)
    assert summary.fault is None and summary.beam_on_frames == 12
