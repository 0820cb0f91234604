"""A lens for room.toml: a calibration file, or a camera of an spg bundle --json result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.calibration import save_calibration
from spg.formats.lens import read_lens
from spg.geometry.dlt import DLTCamera
from spg.room.model import standard_room

EXAMPLE_BUNDLE = Path(__file__).resolve().parents[2] / "examples" / "room-real" / "cam2-lens.json"


def test_a_calibration_file_is_a_whole_camera(tmp_path: Path) -> None:
    camera = standard_room().nominal_cameras()["cam1"]
    path = tmp_path / "cal.json"
    save_calibration(path, DLTCamera(camera.dlt_parameters(), None, camera.pixel))
    lens = read_lens(path)
    assert lens.interior is None and lens.dlt is not None
    np.testing.assert_allclose(lens.dlt.b, camera.dlt_parameters(), rtol=1e-9)
    with pytest.raises(InputError, match="lens_camera applies to a bundle result"):
        read_lens(path, "cam")


def test_a_bundle_result_gives_its_cameras_interior_orientation() -> None:
    lens = read_lens(EXAMPLE_BUNDLE, "lens12")
    assert lens.dlt is None and lens.interior is not None
    assert lens.interior.c == pytest.approx(-12.0, abs=0.05)
    assert read_lens(EXAMPLE_BUNDLE).interior == lens.interior  # its only camera


def test_brown_coefficients_and_defects(tmp_path: Path) -> None:
    path = tmp_path / "b.json"
    cams = {"a": {"c": -8.0, "xp": 0.1, "distortion": "brown", "k1": 1e-3}, "b": {"c": -6.0}}
    path.write_text(json.dumps({"cameras": cams, "images": {}}))
    lens = read_lens(path, "a")
    assert lens.interior is not None and lens.interior.distortion is not None
    assert lens.interior.distortion.k1 == 1e-3 and lens.interior.xp == 0.1
    with pytest.raises(InputError, match="name one with lens_camera"):
        read_lens(path)
    with pytest.raises(InputError, match=r"no camera 'z' \(cameras: a, b\)"):
        read_lens(path, "z")
    path.write_text(json.dumps({"cameras": {"a": {"c": "long"}}, "images": {}}))
    with pytest.raises(InputError, match=r"b\.json: cameras\.a\.c: must be a finite number"):
        read_lens(path)
