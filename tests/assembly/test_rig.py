"""The configuration factory: the rig and the room model a room.toml describes."""

import tomllib

import numpy as np
import pytest

from spg.assembly.rig import open_rig
from spg.config import CameraKind, RoomConfig, parse_config
from spg.config.room_model import room_for_config
from spg.devices.frame_guard import GuardSettings
from spg.errors import InputError
from spg.imaging.detect import DetectOptions, detect
from spg.imaging.io import write_grey
from spg.imaging.search import SizeGate
from spg.room.model import SceneContents
from spg.room.presets import LayoutName
from tests.devices.frames import video_frames, write_video


def _config(text, tmp_path=None):
    return parse_config(tomllib.loads(text), "room.toml", tmp_path)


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
    write_video(tmp_path / "rec.avi", video_frames(3))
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
