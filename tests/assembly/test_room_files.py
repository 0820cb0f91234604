"""The files room.toml names become the survey, rasters and lens cameras the stages use."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from spg.assembly.room_files import configured_survey, lens_cameras, sensor_pixel
from spg.config import SurveyConfig, load_config
from spg.config.room_model import room_for_config
from spg.errors import InputError, StageRefused
from spg.geometry.camera import Camera
from spg.geometry.dlt import DLTCamera

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def real():
    config = load_config(EXAMPLES / "room-real.toml")
    return config, room_for_config(config)


def test_the_example_survey_is_the_surveyed_room(real) -> None:
    config, room = real
    survey = configured_survey(config, room)
    design = room.control_frame.targets_beam()
    assert sorted(survey.control.ids) == sorted(design.ids) and survey.control.frame == "beam"
    design = design.subset(survey.control.ids)
    # spg survey's coordinates of the frame: within its σ (a few tenths of a mm) of the design
    assert np.abs(survey.control.points - design.points).max() < 1.0
    np.testing.assert_allclose(survey.control.normals, design.normals)
    assert survey.chair_zero.ids == ("C1", "C2", "C3", "C4", "C5", "C6")


def test_rasters_and_lenses_come_from_the_file(real) -> None:
    config, room = real
    pixels = {c.name: sensor_pixel(config, c) for c in config.cameras}
    assert (pixels["cam3"].width, pixels["cam3"].height) == (1280, 1024)
    assert (pixels["cam3"].sh, pixels["cam3"].cx) == (0.0055, 639.5)
    lenses = lens_cameras(config, room, pixels)
    assert set(lenses) == {1, 2}  # cam3 on station 9 has none: its first calibration is refused
    assert isinstance(lenses[1], DLTCamera) and lenses[1].pixel == pixels["cam1"]
    cam2 = lenses[2]
    assert isinstance(cam2, Camera)
    assert cam2.interior.c == pytest.approx(-12.0, abs=0.05)  # the bundle's adjusted lens
    assert cam2.exterior == room.layout.station(2).exterior()


def test_a_missing_survey_refuses_the_stage_naming_the_key(real) -> None:
    config, room = real
    survey = configured_survey(replace(config, survey=SurveyConfig()), room)
    with pytest.raises(StageRefused, match=r"room-real\.toml: survey\.control is not configured"):
        _ = survey.control
    with pytest.raises(StageRefused, match=r"survey\.chair is not configured"):
        _ = survey.chair_zero


def test_a_camera_without_sensor_is_refused_naming_the_key(real) -> None:
    config, _ = real
    camera = replace(config.cameras[1], sensor=None)
    config = replace(config, cameras=(config.cameras[0], camera, config.cameras[2]))
    with pytest.raises(InputError, match=r"cameras\[1\]\.sensor: is not configured for 'cam2'"):
        sensor_pixel(config, camera)


def test_bad_file_contents_name_the_key_and_the_file(real, tmp_path: Path) -> None:
    config, room = real
    bad = tmp_path / "control.txt"
    bad.write_text("1 0 0 0\n2 0 0\n")
    with pytest.raises(InputError, match=r"survey\.control: .*control\.txt, line 2"):
        configured_survey(replace(config, survey=SurveyConfig(control=bad)), room)
    bad.write_text("1 0 0 0\n99 0 0 0\n")
    with pytest.raises(InputError, match=r"survey\.control: .*99 is not control targets"):
        configured_survey(replace(config, survey=SurveyConfig(control=bad)), room)
    lens = tmp_path / "lens.json"
    lens.write_text('{"cameras": {"a": {"c": -12}, "b": {"c": -8}}, "images": {}}')
    cameras = (replace(config.cameras[0], lens=replace(config.cameras[0].lens, path=lens)),)
    one = replace(config, cameras=cameras)
    pixels = {"cam1": sensor_pixel(one, cameras[0])}
    with pytest.raises(InputError, match=r"cameras\[0\]\.lens: .*name one with lens_camera"):
        lens_cameras(one, room, pixels)


def test_a_simulated_room_takes_the_configured_survey(tmp_path: Path) -> None:
    """[survey] replaces the simulated room's own survey, part by part."""
    from spg.assembly.rooms import open_room
    from spg.sim.room import SimulatedRoom

    path = tmp_path / "room.toml"
    chair = EXAMPLES / "room-real" / "chair-zero.txt"
    path.write_text(f'[survey]\nchair = "{chair}"\n', encoding="utf-8")
    config = load_config(path)
    room = open_room(config)
    try:
        assert isinstance(room, SimulatedRoom)
        survey = room.survey()
        surveyed = configured_survey(config, room.room).chair_zero
        np.testing.assert_array_equal(survey.chair_zero.points, surveyed.points)
        own = room.room.control_frame.targets_beam()
        np.testing.assert_array_equal(survey.control.points, own.points)  # not configured
    finally:
        room.close()
