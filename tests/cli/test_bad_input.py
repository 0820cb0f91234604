"""Bad input through the ``spg`` command: one line naming the file, line or field, exit 2.

Regression tests for the holes found by driving every command with broken files and options.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from spg.cli import main

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _error(capsys: pytest.CaptureFixture[str], args: list[str]) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.strip().startswith("spg: error: ") and "Traceback" not in err
    return err


def test_calibrate_infinite_pixel_origin_names_the_option(capsys, tmp_path):
    err = _error(
        capsys,
        [
            "calibrate",
            "--control", str(EXAMPLES / "control_frame_beam.txt"),
            "--observations", str(EXAMPLES / "cam1_control_pixels.txt"),
            "--pixel-scale", "0.01", "0.01",
            "--pixel-origin", "inf", "256",
            "--out", str(tmp_path / "cal.json"),
        ],
    )  # fmt: skip
    assert "--pixel-origin: must be finite" in err
    assert not (tmp_path / "cal.json").exists()


def _scene(width: int) -> dict[str, object]:
    return {
        "camera": {
            "interior": {"c": -13.0},
            "exterior": {"X": 0.0, "Y": 0.0, "Z": 3000.0, "omega": 0.0, "kappa": 0.0, "phi": 0.0},
            "pixel": {"sh": 0.0117, "sv": 0.0078, "width": width, "height": 64},
        },
        "targets": [{"id": "1", "X": 0.0, "Y": 0.0, "Z": 0.0, "diameter": 20.0}],
    }


def test_render_refuses_an_image_too_large_for_memory(capsys, tmp_path):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(_scene(10**9)))
    err = _error(capsys, ["render", str(scene), "--out", str(tmp_path / "x.png")])
    assert "scene.json: camera.pixel.width: must be at most 8192 pixels" in err
    assert not (tmp_path / "x.png").exists()


def test_detect_size_gate_errors_name_the_option(capsys, tmp_path):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(_scene(64)))
    image = tmp_path / "x.png"
    assert main(["render", str(scene), "--out", str(image)]) == 0
    capsys.readouterr()
    err = _error(capsys, ["detect", str(image), "-t", "60", "--min-size", "-1", "2"])
    assert "--min-size: min_width" in err
    err = _error(capsys, ["detect", str(image), "-t", "60", "--max-size", "0", "2"])
    assert "--max-size:" in err


def test_bundle_project_that_is_not_an_object(capsys, tmp_path):
    project = tmp_path / "PROJECT.json"
    project.write_text("[1, 2]")
    err = _error(capsys, ["bundle", str(project)])
    assert "PROJECT.json: must be an object, got list" in err


def test_survey_observation_from_an_unknown_station_names_the_line(capsys, tmp_path):
    stations = tmp_path / "stations.txt"
    stations.write_text("S1 0 0 0\nS2 1000 0 0\n")
    observations = tmp_path / "obs.txt"
    observations.write_text("S1 S2 90 90\nS9 S1 10 90\n")
    err = _error(capsys, ["survey", str(stations), str(observations)])
    assert "obs.txt, line 2: unknown station 'S9'" in err


@pytest.mark.parametrize("command", [["devices", "check"], ["system-check"], ["demo"]])
def test_binary_room_configuration(capsys, tmp_path, command):
    room = tmp_path / "room.toml"
    room.write_bytes(bytes([0xF8, 0x00, 0xFF, 0x10]) * 20)
    extra = ["--db", str(tmp_path / "r.sqlite")] if command == ["system-check"] else []
    err = _error(capsys, [*command, "--config", str(room), *extra])
    assert "room.toml: not a UTF-8 text file" in err
    assert not (tmp_path / "r.sqlite").exists()


def test_demo_keep_directory_that_cannot_be_created(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory\n")
    err = _error(capsys, ["demo", "--keep", str(blocker / "sub")])
    assert "--keep: cannot create the directory" in err and str(blocker / "sub") in err
    assert blocker.read_text() == "not a directory\n"


@pytest.mark.parametrize(
    ("option", "value"),
    [("--beam-on", "-1"), ("--beam-on", "nan"), ("--max-frames", "0"), ("--tolerance", "0")],
)
def test_monitor_settings_errors_name_the_option(capsys, tmp_path, option, value):
    db = tmp_path / "r.sqlite"
    err = _error(capsys, ["monitor", "--db", str(db), option, value])
    assert f"spg: error: {option}: must be" in err
