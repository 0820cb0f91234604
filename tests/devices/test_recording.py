"""Recorded rigs: the recording directory and image sequences."""

import numpy as np
import pytest

from spg.devices.frame_guard import FaultKind, FrameFaultError, GuardSettings
from spg.devices.protocols import CameraRig, Frame
from spg.devices.recording import ImageSequenceSource, RecordingSource, write_recording
from spg.devices.rig import GuardedRig
from spg.errors import DeviceFault, InputError
from spg.imaging.io import write_grey

from .frames import noise_frames


# ---------------------------------------------------------------- recordings
def test_recording_round_trip(tmp_path):
    grabs = noise_frames(4)
    assert write_recording(tmp_path / "rec", grabs) == 4
    rig = GuardedRig(RecordingSource(tmp_path / "rec"), GuardSettings(frame_interval_s=0.04))
    assert isinstance(rig, CameraRig)
    for original in grabs:
        replay = rig.grab()
        for a, b in zip(original, replay, strict=True):
            assert (a.camera, a.frame_number) == (b.camera, b.frame_number)
            assert a.timestamp_s == pytest.approx(b.timestamp_s)
            np.testing.assert_array_equal(a.image, b.image)
    with pytest.raises(DeviceFault, match="ended after 4 grabs"):
        rig.grab()
    with pytest.raises(InputError, match="exists"):
        write_recording(tmp_path / "rec", grabs)


def test_looping_recording_keeps_counters_running(tmp_path):
    write_recording(tmp_path, noise_frames(3))
    rig = GuardedRig(RecordingSource(tmp_path, loop=True), GuardSettings(frame_interval_s=0.04))
    numbers = [rig.grab()[0].frame_number for _ in range(7)]
    assert numbers == list(range(7))


def test_recorded_frozen_camera_is_caught(tmp_path):
    grabs = noise_frames(3)
    stuck = grabs[2][0]
    grabs[2] = (Frame("cam1", 2, 0.08, grabs[1][0].image), grabs[2][1])
    assert stuck.frame_number == 2
    write_recording(tmp_path, grabs)
    rig = GuardedRig(RecordingSource(tmp_path))
    rig.grab()
    rig.grab()
    with pytest.raises(FrameFaultError, match="cam1: frame 2 repeats the image") as info:
        rig.grab()
    assert info.value.kinds == {FaultKind.FROZEN}


@pytest.mark.parametrize(
    "index, message",
    [
        ("camera,frame\n", "header"),
        ("camera,frame_number,timestamp_s,file\ncam1,x,0,a.png\n", "line 2"),
        ("camera,frame_number,timestamp_s,file\ncam1,0,0\n", "4 fields"),
        ("camera,frame_number,timestamp_s,file\n", "no frames"),
        (
            "camera,frame_number,timestamp_s,file\ncam1,0,0,a.png\ncam1,1,0.04,b.png\n"
            "cam2,0,0,c.png\n",
            "same number",
        ),
    ],
)
def test_bad_recording_index(tmp_path, index, message):
    (tmp_path / "frames.csv").write_text(index)
    with pytest.raises(InputError, match=message):
        RecordingSource(tmp_path)


def test_missing_recording_and_image(tmp_path):
    with pytest.raises(InputError, match="no recording index"):
        RecordingSource(tmp_path)
    (tmp_path / "frames.csv").write_text(
        "camera,frame_number,timestamp_s,file\ncam1,0,0,gone.png\n"
    )
    with pytest.raises(DeviceFault, match=r"cam1: .*no such file"):
        RecordingSource(tmp_path).read()


# ---------------------------------------------------------------- image files
def test_image_sequence(tmp_path):
    grabs = noise_frames(3, cams=("a", "b"))
    files = {"a": [], "b": []}
    for k, grab in enumerate(grabs):
        for f in grab:
            path = tmp_path / f"{f.camera}_{k}.png"
            write_grey(path, np.asarray(f.image))
            files[f.camera].append(path)
    rig = GuardedRig(ImageSequenceSource(list(files.items())), GuardSettings(frame_interval_s=0.04))
    for k in range(3):
        frames = rig.grab()
        assert [f.frame_number for f in frames] == [k, k]
        np.testing.assert_array_equal(frames[1].image, grabs[k][1].image)
    with pytest.raises(DeviceFault, match="ended"):
        rig.grab()
    with pytest.raises(InputError, match="same number"):
        ImageSequenceSource([("a", files["a"]), ("b", files["b"][:2])])
    with pytest.raises(InputError, match="no image files"):
        ImageSequenceSource([("a", [])])


# ---------------------------------------------------------------- video and live
