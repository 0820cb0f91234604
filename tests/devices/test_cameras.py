"""Recorded, video and live (OpenCV) camera rigs and the configuration factory."""

import tomllib

import cv2
import numpy as np
import pytest

from spg.config import CameraKind, RoomConfig, parse_config
from spg.devices.cameras import (
    CombinedSource,
    GuardedRig,
    ImageSequenceSource,
    RecordingSource,
    VideoCaptureSource,
    VideoFileSource,
    open_rig,
    room_for_config,
    write_recording,
)
from spg.devices.frame_guard import FaultKind, FrameFaultError, GuardSettings
from spg.devices.protocols import CameraRig, Frame
from spg.errors import DeviceFault, InputError
from spg.imaging.detect import DetectOptions, detect
from spg.imaging.io import write_grey
from spg.imaging.search import SizeGate
from spg.room.model import SceneContents, standard_room
from spg.room.presets import LayoutName
from spg.sim.cameras import SimulatedCameras


def _noise_frames(n, cams=("cam1", "cam2"), shape=(48, 64), seed=0):
    rng = np.random.default_rng(seed)
    return [
        tuple(Frame(c, k, 0.04 * k, rng.integers(0, 255, shape, dtype=np.uint8)) for c in cams)
        for k in range(n)
    ]


def _config(text, tmp_path=None):
    return parse_config(tomllib.loads(text), "room.toml", tmp_path)


# ---------------------------------------------------------------- recordings
def test_recording_round_trip(tmp_path):
    grabs = _noise_frames(4)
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
    write_recording(tmp_path, _noise_frames(3))
    rig = GuardedRig(RecordingSource(tmp_path, loop=True), GuardSettings(frame_interval_s=0.04))
    numbers = [rig.grab()[0].frame_number for _ in range(7)]
    assert numbers == list(range(7))


def test_recorded_frozen_camera_is_caught(tmp_path):
    grabs = _noise_frames(3)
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
    grabs = _noise_frames(3, cams=("a", "b"))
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
def _write_video(path, frames, fps=25.0):
    h, w = frames[0].shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h), False)
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()


def _video_frames(n, freeze_at=None, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        if freeze_at is not None and k == freeze_at:
            out.append(out[-1].copy())
            continue
        img = rng.integers(10, 40, (96, 128), dtype=np.uint8)
        cv2.circle(img, (20 + 5 * k, 48), 4, 220, -1)
        out.append(img)
    return out


def test_video_file_replay(tmp_path):
    _write_video(tmp_path / "a.avi", _video_frames(5))
    _write_video(tmp_path / "b.avi", _video_frames(5, seed=1))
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
    _write_video(tmp_path / "live.avi", _video_frames(6))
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
    _write_video(tmp_path / "stuck.avi", _video_frames(5, freeze_at=3))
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
def test_combined_source_orders_cameras(tmp_path):
    room = standard_room()
    sim = SimulatedCameras(room, seed=1)
    write_recording(tmp_path, _noise_frames(2, cams=("extra",), shape=(512, 512)))
    combined = CombinedSource([RecordingSource(tmp_path), sim], ("cam1", "extra", "cam2", "cam3"))
    frames = combined.read()
    assert [f.camera for f in frames] == ["cam1", "extra", "cam2", "cam3"]
    with pytest.raises(InputError, match="do not match"):
        CombinedSource([sim], ("cam1",))


def test_default_config_opens_the_simulated_room():
    config = RoomConfig()
    room = room_for_config(config)
    assert room.camera_names == ("cam1", "cam2", "cam3")
    assert room.layout.active == (1, 2, 3)
    rig = open_rig(config, contents=SceneContents.calibration())
    frames = rig.grab()
    assert [f.camera for f in frames] == ["cam1", "cam2", "cam3"]
    assert frames[0].image.shape == (1536, 2048)  # the configured machine-vision default
    found = detect(frames[1].image, DetectOptions(threshold=40, gate=SizeGate(3, 3, 40, 40)))
    assert len(found.targets.xy) >= 12  # the control frame, seen by cam2
    rig.close()


def test_configured_thesis_cameras_on_other_stations():
    config = _config(
        """
        [room]
        layout = "nac"
        [[stations]]
        number = 9
        distance_mm = 2900
        azimuth_deg = 45
        elevation_deg = 20
        [[cameras]]
        name = "left"
        station = 9
        channel = 0
        model = "thesis"
        [[cameras]]
        name = "right"
        station = 3
        channel = 1
        model = "thesis"
        """
    )
    room = room_for_config(config)
    assert room.camera_names == ("left", "right")
    assert room.layout.station(9).elevation_deg == pytest.approx(20.0)
    frames = open_rig(config, seed=3).grab()
    assert [f.camera for f in frames] == ["left", "right"]
    assert frames[0].image.shape == (512, 512)


def test_lab_layout_keeps_the_8mm_lens():
    config = _config(
        """
        [room]
        layout = "lab2"
        [[cameras]]
        name = "c1"
        station = 1
        channel = 0
        model = "thesis"
        """
    )
    assert room_for_config(config).layout.cameras[1].focal_length_mm == 8.0
    assert room_for_config(config).layout.name is LayoutName.LAB_2


def test_configured_files_and_opencv_cameras(tmp_path):
    for k in range(3):
        write_grey(tmp_path / f"img_{k}.png", np.full((32, 32), 10 + k, np.uint8))
    _write_video(tmp_path / "rec.avi", _video_frames(3))
    config = _config(
        """
        [[cameras]]
        name = "files"
        station = 1
        channel = 0
        kind = "files"
        paths = ["img_*.png"]
        [[cameras]]
        name = "video"
        station = 2
        channel = 1
        kind = "files"
        paths = ["rec.avi"]
        """,
        tmp_path,
    )
    assert {c.kind for c in config.cameras} == {CameraKind.FILES}
    rig = open_rig(config, guard=GuardSettings(frame_interval_s=0.04))
    frames = rig.grab()
    assert [f.camera for f in frames] == ["files", "video"]
    assert frames[1].image.shape == (96, 128)
    live = _config(
        f"""
        [[cameras]]
        name = "live"
        station = 1
        channel = 0
        kind = "opencv"
        url = "{tmp_path / "rec.avi"}"
        """
    )
    assert open_rig(live).grab()[0].image.shape == (96, 128)


def test_configured_files_that_do_not_exist(tmp_path):
    config = _config(
        """
        [[cameras]]
        name = "files"
        station = 1
        channel = 0
        kind = "files"
        paths = ["none_*.png"]
        """,
        tmp_path,
    )
    with pytest.raises(InputError, match="no file matches"):
        open_rig(config)


def test_two_cameras_on_one_station_rejected():
    config = _config(
        """
        [[cameras]]
        name = "a"
        station = 2
        channel = 0
        [[cameras]]
        name = "b"
        station = 2
        channel = 1
        """
    )
    with pytest.raises(InputError, match="one station"):
        room_for_config(config)
