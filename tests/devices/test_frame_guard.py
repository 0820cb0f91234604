"""Frame guard: every kind of stale or inconsistent frame is a fault (issue 5, §8.5)."""

import numpy as np
import pytest

from spg.devices.frame_guard import (
    FaultKind,
    FrameFaultError,
    FrameGuard,
    GuardSettings,
    image_fingerprint,
)
from spg.devices.protocols import Frame
from spg.errors import DeviceFault, InputError

CAMS = ("cam1", "cam2", "cam3")
DT = 0.04


class Stream:
    """Honest synchronised frames with fresh sensor noise."""

    def __init__(self, seed=0, shape=(64, 80)):
        self.rng = np.random.default_rng(seed)
        self.k = 0
        self.shape = shape

    def grab(self, cams=CAMS):
        frames = tuple(
            Frame(c, self.k, self.k * DT, self.rng.integers(10, 30, self.shape, dtype=np.uint8))
            for c in cams
        )
        self.k += 1
        return frames


def _guard(**kw):
    return FrameGuard(CAMS, GuardSettings(frame_interval_s=DT, **kw))


def _kinds(faults):
    return {f.kind for f in faults}


def test_honest_frames_pass():
    guard, s = _guard(), Stream()
    for _ in range(50):
        frames = s.grab()
        assert guard.validate(frames) == frames


def test_dropped_frame_counter_gap():
    guard, s = _guard(), Stream()
    guard.validate(s.grab())
    s.k += 2
    with pytest.raises(FrameFaultError, match="2 frame\\(s\\) dropped") as info:
        guard.validate(s.grab())
    assert info.value.kinds == {FaultKind.DROPPED}
    assert isinstance(info.value, DeviceFault)
    # The next honest grab is fine again: a drop is reported once.
    guard.validate(s.grab())


def test_dropped_frames_hidden_by_counter_show_in_time():
    guard, s = _guard(), Stream()
    guard.validate(s.grab())
    frames = s.grab()
    late = tuple(Frame(f.camera, f.frame_number, f.timestamp_s + 3 * DT, f.image) for f in frames)
    faults = guard.check(late)
    assert _kinds(faults) == {FaultKind.DROPPED}
    assert "about 3 frame(s) lost" in faults[0].message


def test_duplicated_frame():
    guard, s = _guard(), Stream()
    frames = s.grab()
    guard.validate(frames)
    with pytest.raises(FrameFaultError, match="delivered twice") as info:
        guard.validate(frames)
    assert FaultKind.DUPLICATED in info.value.kinds


def test_frozen_image():
    guard, s = _guard(), Stream()
    first = s.grab()
    guard.validate(first)
    second = s.grab()
    stuck = (Frame("cam1", second[0].frame_number, second[0].timestamp_s, first[0].image),)
    faults = guard.check(stuck + second[1:])
    assert [(f.kind, f.camera) for f in faults] == [(FaultKind.FROZEN, "cam1")]
    assert "repeats the image" in faults[0].message


def test_frozen_timestamp():
    guard, s = _guard(), Stream()
    first = s.grab()
    guard.validate(first)
    second = s.grab()
    same_time = tuple(
        Frame(f.camera, f.frame_number, first[0].timestamp_s, f.image) for f in second
    )
    assert _kinds(guard.check(same_time)) == {FaultKind.FROZEN}


def test_clock_going_back():
    guard, s = _guard(), Stream()
    s.k = 10
    guard.validate(s.grab())
    s.k -= 3
    assert FaultKind.CLOCK in _kinds(guard.check(s.grab()))


def test_out_of_sync():
    guard, s = _guard(sync_tolerance_s=0.005), Stream()
    frames = list(s.grab())
    frames[2] = Frame("cam3", frames[2].frame_number, frames[2].timestamp_s + 0.02, frames[2].image)
    faults = guard.check(frames)
    assert _kinds(faults) == {FaultKind.OUT_OF_SYNC}
    assert "20.0 ms apart" in faults[0].message


def test_missing_extra_and_reordered_cameras():
    guard, s = _guard(), Stream()
    assert _kinds(guard.check(s.grab(("cam1", "cam2")))) == {FaultKind.MISSING}
    assert "cam3 delivered no frame" in guard.check(s.grab(("cam1", "cam2")))[0].message
    assert "unknown camera" in guard.check(s.grab((*CAMS, "cam4")))[0].message
    assert "out of order" in guard.check(s.grab(("cam2", "cam1", "cam3")))[0].message


def test_image_size_change():
    guard, s = _guard(), Stream()
    guard.validate(s.grab())
    s.shape = (64, 81)
    assert FaultKind.MALFORMED in _kinds(guard.check(s.grab()))


def test_late_frame_against_the_clock():
    now = [0.0]
    guard = FrameGuard(CAMS, GuardSettings(max_age_s=0.05), clock=lambda: now[0])
    s = Stream()
    frames = s.grab()
    now[0] = frames[0].timestamp_s + 0.01
    guard.validate(frames)
    frames = s.grab()
    now[0] = frames[0].timestamp_s + 0.2
    with pytest.raises(FrameFaultError, match=r"200\.0 ms old"):
        guard.validate(frames)


def test_frames_ahead_of_a_stopped_clock_are_late():
    """A stopped rig clock must not make every later frame look fresh (fail closed)."""
    stopped = [0.0]
    guard = FrameGuard(CAMS, GuardSettings(max_age_s=0.05), clock=lambda: stopped[0])
    s = Stream()
    frames = s.grab()
    stopped[0] = frames[0].timestamp_s
    guard.validate(frames)
    with pytest.raises(FrameFaultError, match="ahead of the rig's clock"):
        for _ in range(10):
            guard.validate(s.grab())
    assert s.k * DT <= 0.05 + 3 * DT  # caught within a few frames of the limit


def test_fingerprint_sees_small_changes_and_shapes():
    rng = np.random.default_rng(1)
    a = rng.integers(0, 255, (512, 512), dtype=np.uint8)
    b = a.copy()
    b[3, 3] ^= 1  # a sampled pixel (stride 6, offset 3)
    assert image_fingerprint(a) != image_fingerprint(b)
    assert image_fingerprint(a) == image_fingerprint(a.copy())
    assert image_fingerprint(np.zeros((4, 8), np.uint8)) != image_fingerprint(
        np.zeros((8, 4), np.uint8)
    )


def test_reset_forgets_history():
    guard, s = _guard(), Stream()
    frames = s.grab()
    guard.validate(frames)
    guard.reset()
    assert guard.validate(frames) == frames


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sync_tolerance_s": -1.0},
        {"frame_interval_s": 0.0},
        {"max_frame_gap": 0},
        {"sample_stride": 0},
    ],
)
def test_settings_validation(kwargs):
    with pytest.raises(InputError):
        GuardSettings(**kwargs)


def test_guard_construction_errors():
    with pytest.raises(InputError, match="distinct"):
        FrameGuard(("a", "a"))
    with pytest.raises(InputError, match="clock"):
        FrameGuard(("a",), GuardSettings(max_age_s=1.0))


def test_error_message_counts_further_faults():
    guard, s = _guard(), Stream()
    frames = s.grab()
    guard.validate(frames)
    with pytest.raises(FrameFaultError, match="and 2 more"):
        guard.validate(frames)
