"""The calibration file: round trips and a named error for every defect."""

from __future__ import annotations

import json
from importlib.resources import files

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import CalibrationRejected, InputError
from spg.formats.calibration import (
    calibration_to_dict,
    load_calibration,
    parse_calibration,
    read_calibration,
    save_calibration,
)
from spg.formats.points import parse_points
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import DistortionModel, DLTCamera
from spg.geometry.dlt_calibration import calibrate_dlt
from spg.geometry.pixel import PixelGeometry

FRAME = parse_points(files("spg.data").joinpath("control_frame_40.txt").read_text(), 3)
CENTRE = FRAME.values.mean(axis=0)
PIXEL = PixelGeometry.centred(0.01096, 0.0076, 512, 512)


def _camera(distortion=None) -> Camera:
    exterior = Exterior.look_at(CENTRE + np.array([-900.0, 500.0, 2600.0]), CENTRE)
    return Camera(Interior(-16.0, 0.02, -0.01, distortion), exterior, PIXEL)


def _calibration(model=DistortionModel.K1, noise=0.002):
    cam = _camera(BrownDistortion(k1=2e-4))
    rng = np.random.default_rng(0)
    x = cam.project(FRAME.values) + rng.normal(0, noise, (40, 2))
    return calibrate_dlt(FRAME.values, x, FRAME.ids, distortion=model, pixel=PIXEL)


def test_accepted_calibration_round_trips(tmp_path):
    cal = _calibration()
    path = tmp_path / "cal.json"
    save_calibration(path, cal)
    data = json.loads(path.read_text())
    assert data["format"] == "spg-calibration" and data["version"] == 1
    assert data["units"] == "mm" and data["distortion"] == "k1"
    assert set(data["pixel"]) == {"sh", "sv", "cx", "cy", "width", "height"}
    read = read_calibration(path)
    assert cal.camera is not None
    np.testing.assert_array_equal(read.camera.b, cal.camera.b)
    assert read.camera.distortion == cal.camera.distortion
    assert read.camera.pixel == PIXEL
    assert read.distortion is DistortionModel.K1
    assert read.sigma0 == cal.sigma0 and read.dof == cal.dof
    assert read.std == cal.std
    np.testing.assert_array_equal(
        load_calibration(path).projection_matrix, cal.camera.projection_matrix
    )


@settings(max_examples=25, deadline=None)
@given(
    k1=st.floats(-1e-3, 1e-3),
    p2=st.floats(-1e-4, 1e-4),
    k3=st.floats(-1e-7, 1e-7),
    pixel=st.booleans(),
)
def test_bare_camera_round_trips_exactly(tmp_path_factory, k1, p2, k3, pixel):
    cam = _camera(BrownDistortion(k1=k1, k3=k3, p2=p2))
    dlt = DLTCamera(cam.dlt_parameters(), cam.interior.distortion, PIXEL if pixel else None)
    path = tmp_path_factory.mktemp("cal") / "cam.json"
    save_calibration(path, dlt)
    back = load_calibration(path)
    np.testing.assert_array_equal(back.b, dlt.b)
    assert back.distortion == dlt.distortion
    assert back.pixel == dlt.pixel


def test_rejected_calibration_is_not_saved(tmp_path):
    cal = _calibration(DistortionModel.NONE, noise=0.05)
    assert not cal.accepted
    path = tmp_path / "cal.json"
    with pytest.raises(CalibrationRejected, match="rejected"):
        save_calibration(path, cal)
    assert not path.exists()


def _valid() -> dict:
    return calibration_to_dict(_calibration())


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(version=2), "version"),
        (lambda d: d.update(version=True), "version"),
        (lambda d: d.update(units="m"), "units"),
        (lambda d: d.update(model="collinearity"), "model"),
        (lambda d: d.update(accepted=False), "accepted"),
        (lambda d: d.pop("parameters"), "parameters"),
        (lambda d: d.pop("format"), "format"),
        (lambda d: d.update(colour="blue"), "colour"),
        (lambda d: d["parameters"].pop("b23"), "parameters.b23"),
        (lambda d: d["parameters"].update(b23="x"), "parameters.b23"),
        (lambda d: d["parameters"].update(b23=True), "parameters.b23"),
        (lambda d: d["parameters"].update(b23=float("inf")), "parameters.b23"),
        (lambda d: d["parameters"].update(q1=1.0), "parameters.q1"),
        (lambda d: d["parameters"].pop("k1"), "parameters.k1"),
        (lambda d: d.update(distortion="k7"), "distortion"),
        (lambda d: d.update(parameters=[1, 2]), "parameters"),
        (lambda d: d["pixel"].pop("sv"), "pixel.sv"),
        (lambda d: d["pixel"].update(sh=-1.0), "pixel.sh"),
        (lambda d: d["pixel"].update(width=511.5), "pixel.width"),
        (lambda d: d["pixel"].update(depth=3), "pixel.depth"),
        (lambda d: d.update(pixel="big"), "pixel"),
        (lambda d: d.update(sigma0="small"), "sigma0"),
        (lambda d: d.update(dof=1.5), "dof"),
        (lambda d: d.update(std=[1]), "std"),
    ],
)
def test_every_defect_names_the_file_and_key(tmp_path, mutate, field):
    data = _valid()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError) as info:
        load_calibration(path)
    assert str(path) in str(info.value)
    assert info.value.field == field


def test_degenerate_parameters_are_an_input_error():
    data = _valid()
    for k in ("b31", "b32", "b33"):
        data["parameters"][k] = 0.0
    with pytest.raises(InputError, match="perspective") as info:
        parse_calibration(data, "x.json")
    assert info.value.field == "parameters"


def test_file_level_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_calibration(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text('{\n  "format": "spg-calibration",\n  oops\n}\n')
    with pytest.raises(InputError, match="line 3"):
        load_calibration(broken)
    array = tmp_path / "array.json"
    array.write_text("[1, 2]")
    with pytest.raises(InputError, match="one JSON object"):
        load_calibration(array)
    with pytest.raises(InputError, match="cannot write"):
        save_calibration(tmp_path / "no" / "such" / "dir.json", _calibration())


def test_optional_keys_may_be_absent_and_null_pixel():
    data = {
        "format": "spg-calibration",
        "version": 1,
        "parameters": calibration_to_dict(DLTCamera.from_camera(_camera()))["parameters"],
        "pixel": None,
    }
    read = parse_calibration(data)
    assert read.camera.pixel is None and read.camera.distortion is None
    assert read.distortion is DistortionModel.NONE and read.sigma0 is None and read.std == {}
