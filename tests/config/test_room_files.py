"""room.toml's survey, sensor and lens keys: parsed with units, every defect names key and file."""

from __future__ import annotations

from pathlib import Path

import pytest

from spg.config import CameraKind, LensConfig, SensorConfig, load_config
from spg.errors import InputError

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

CAMERA = """
[[cameras]]
name = "cam1"
station = 1
channel = 0
kind = "opencv"
index = 0
{extra}
"""

SENSOR = """
[cameras.sensor]
pixel_mm = [0.00345, 0.0035]
resolution_px = [2048, 1536]
principal_point_px = [1023.5, 767.0]
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "room.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_survey_sensor_and_lens_are_parsed(tmp_path: Path) -> None:
    (tmp_path / "survey").mkdir()
    (tmp_path / "survey" / "control.txt").write_text("1 0 0 0\n")
    (tmp_path / "chair.txt").write_text("C1 0 0 0 0.1 0.1 0.1\n")
    (tmp_path / "lens.json").write_text("{}")
    path = _write(
        tmp_path,
        '[survey]\ncontrol = "survey/control.txt"\nchair = "chair.txt"\n'
        + CAMERA.format(extra='lens = "lens.json"\nlens_camera = "L"\n' + SENSOR),
    )
    config = load_config(path)
    assert config.survey.control == tmp_path / "survey" / "control.txt"
    assert config.survey.chair == tmp_path / "chair.txt"
    camera = config.cameras[0]
    assert camera.sensor == SensorConfig((0.00345, 0.0035), (2048, 1536), (1023.5, 767.0))
    assert camera.lens == LensConfig(tmp_path / "lens.json", "L")
    assert not config.simulated and not config.simulated_scene


def test_the_real_example_sets_every_key() -> None:
    """examples/room-real.toml names a survey, and a sensor (and lenses) for each real camera."""
    config = load_config(EXAMPLES / "room-real.toml")
    assert config.survey.control is not None and config.survey.control.is_file()
    assert config.survey.chair is not None and config.survey.chair.is_file()
    assert all(c.kind is not CameraKind.SIM and c.sensor is not None for c in config.cameras)
    assert [c.lens is not None for c in config.cameras] == [True, True, False]
    assert config.cameras[1].lens is not None and config.cameras[1].lens.camera == "lens12"
    assert config.igtl is not None


@pytest.mark.parametrize(
    ("text", "key", "message"),
    [
        ('[survey]\ncontrol = "nope.txt"\n', "survey.control", "nope.txt: no such file"),
        ('[survey]\nchair = "."\n', "survey.chair", "it is a directory"),
        ("[survey]\nchair = 3\n", "survey.chair", "must be a non-empty string"),
        ('[survey]\ncontrl = "x"\n', "survey.contrl", "unknown key for \\[survey\\]"),
        (CAMERA.format(extra='lens = "missing.json"'), r"cameras\[0\]\.lens", "no such file"),
        (CAMERA.format(extra='lens_camera = "L"'), r"cameras\[0\]\.lens_camera", "needs lens"),
        (
            CAMERA.format(extra=SENSOR.replace("[2048, 1536]", "[2048.5, 1536]")),
            r"cameras\[0\]\.sensor\.resolution_px",
            "two integers",
        ),
        (
            CAMERA.format(extra=SENSOR.replace("[0.00345, 0.0035]", "[0.00345]")),
            r"cameras\[0\]\.sensor\.pixel_mm",
            "two numbers",
        ),
        (
            CAMERA.format(extra=SENSOR.replace("[0.00345, 0.0035]", "[0, 0.0035]")),
            r"cameras\[0\]\.sensor\.pixel_mm",
            "within",
        ),
        (
            CAMERA.format(extra=SENSOR.replace("principal_point_px", "principal_px")),
            r"cameras\[0\]\.sensor\.principal_point_px",
            "is required",
        ),
        (
            CAMERA.format(extra=SENSOR + "gain = 2\n"),
            r"cameras\[0\]\.sensor\.gain",
            "unknown key",
        ),
        (
            '[[cameras]]\nname = "s"\nstation = 1\nchannel = 0\nkind = "sim"\n[cameras.sensor]\n',
            r"cameras\[0\]\.sensor",
            'unknown key for a camera of kind = "sim"',
        ),
    ],
)
def test_defects_name_the_key_and_the_file(
    tmp_path: Path, text: str, key: str, message: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError, match=rf"room\.toml: {key}: .*{message}"):
        load_config(path)
