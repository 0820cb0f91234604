"""Video-file and live (OpenCV) camera rigs."""

import numpy as np
import pytest

from spg.devices.frame_guard import FaultKind, FrameFaultError, GuardSettings
from spg.devices.opencv_camera import VideoCaptureSource, VideoFileSource
from spg.devices.rig import GuardedRig
from spg.errors import DeviceFault, InputError

from .frames import video_frames, write_video


def test_video_file_replay(tmp_path):
    write_video(tmp_path / "a.avi", video_frames(5))
    write_video(tmp_path / "b.avi", video_frames(5, seed=1))
    rig = GuardedRig(
        VideoFileSource([("cam1", tmp_path / "a.avi"), ("cam2", tmp_path / "b.avi")]),
        GuardSettings(frame_interval_s=0.04),
    )
    for k in range(5):
        frames = rig.grab()
        assert [f.frame_number for f in frames] == [k, k]
        assert frames[0].timestamp_s == pytest.approx(0.04 * k, abs=1e-6)
        assert frames[0].image.shape == (96, 128) and frames[0].image.dtype == np.uint8
    with pytest.raises(DeviceFault, match="video ended"):
        rig.grab()
    rig.close()


def test_video_file_errors(tmp_path):
    with pytest.raises(InputError, match="no such video file"):
        VideoFileSource([("cam1", tmp_path / "missing.avi")])
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(DeviceFault, match="cannot open"):
        VideoFileSource([("cam1", tmp_path / "junk.avi")])


def test_live_capture_through_video_capture(tmp_path):
    """A live camera, here a video file opened by VideoCapture like a device or stream."""
    write_video(tmp_path / "live.avi", video_frames(6))
    now = [0.0]

    def clock():
        now[0] += 0.04
        return now[0]

    source = VideoCaptureSource([("cam1", str(tmp_path / "live.avi"))], clock=clock)
    rig = GuardedRig(source, GuardSettings(frame_interval_s=0.04))
    frames = [rig.grab()[0] for _ in range(6)]
    assert [f.frame_number for f in frames] == list(range(6))
    assert frames[0].image.ndim == 2
    # the bright disc moves 5 px per frame: the images are the recorded ones, in order
    cols = [int(np.argmax(f.image[48])) for f in frames]
    assert cols == sorted(cols)
    with pytest.raises(DeviceFault, match="stopped delivering"):
        rig.grab()


def test_live_camera_freeze_is_caught(tmp_path):
    write_video(tmp_path / "stuck.avi", video_frames(5, freeze_at=3))
    rig = GuardedRig(VideoCaptureSource([("cam1", str(tmp_path / "stuck.avi"))]))
    for _ in range(3):
        rig.grab()
    with pytest.raises(FrameFaultError, match="repeats the image") as info:
        rig.grab()
    assert info.value.kinds == {FaultKind.FROZEN}


def test_live_camera_that_cannot_open():
    with pytest.raises(DeviceFault, match="cannot open"):
        VideoCaptureSource([("cam1", "/nonexistent/stream.avi")])


# ---------------------------------------------------------------- combined and configured
