"""Device reads under a deadline: a hang becomes a DeviceFault, never a silent stall."""

from __future__ import annotations

import threading
import time

import pytest

from spg.devices.deadline import DeadlineRig, call_within
from spg.errors import DeviceFault, InputError


class HangingRig:
    cameras = ("cam1",)

    def __init__(self, good: int) -> None:
        self.good = good
        self.calls = 0
        self.closed = False
        self.release = threading.Event()

    def grab(self) -> tuple[int, ...]:
        self.calls += 1
        if self.calls > self.good:
            self.release.wait()  # the driver never returns
        return (self.calls,)

    def close(self) -> None:
        self.closed = True


def test_a_grab_that_hangs_is_a_fault_within_the_deadline() -> None:
    rig = HangingRig(good=3)
    timed = DeadlineRig(rig, 0.2)
    assert [timed.grab() for _ in range(3)] == [(1,), (2,), (3,)]
    assert timed.cameras == ("cam1",)
    start = time.monotonic()
    with pytest.raises(DeviceFault, match="no frame within 200 ms: the camera read hangs"):
        timed.grab()
    assert time.monotonic() - start < 1.0
    with pytest.raises(DeviceFault, match="has not returned since"):
        timed.grab()
    timed.close()
    assert not rig.closed  # a hung driver is not touched again
    rig.release.set()


def test_errors_of_the_rig_pass_through() -> None:
    class Broken:
        def grab(self) -> tuple[int, ...]:
            raise DeviceFault("camera cam2 dropped a frame")

        def close(self) -> None:
            pass

    timed = DeadlineRig(Broken(), 0.5)  # type: ignore[arg-type]
    with pytest.raises(DeviceFault, match="cam2 dropped"):
        timed.grab()
    timed.close()


def test_call_within() -> None:
    assert call_within("chair", 0.5, lambda: 42) == 42
    block = threading.Event()
    with pytest.raises(DeviceFault, match="chair: no answer within 100 ms: the read hangs"):
        call_within("chair", 0.1, block.wait)
    block.set()
    with pytest.raises(ZeroDivisionError):
        call_within("chair", 0.5, lambda: 1 / 0)
    with pytest.raises(InputError, match="deadline_s"):
        call_within("chair", 0.0, lambda: 1)
