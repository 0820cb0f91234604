"""``spg intersect`` end to end: JSON keys, the control check, report and every bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from spg.cli import main
from spg.formats.calibration import save_calibration
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.dlt import DLTCamera
from spg.geometry.pixel import PixelGeometry

PIXEL = PixelGeometry.centred(0.01096, 0.0076, 512, 512)
POINT_KEYS = {"id", "X", "Y", "Z", "sX", "sY", "sZ", "rays", "sigma0"}
STATIONS = (
    ([0.0, 2121.0, 2121.0], (0.0, 0.0, -1.0)),
    ([3000.0, 0.0, 0.0], (0.0, 1.0, 0.0)),
    ([0.0, 100.0, -3000.0], (0.0, 1.0, 0.0)),
)


def _targets() -> tuple[list[str], np.ndarray]:
    pts = np.random.default_rng(0).uniform(-150.0, 150.0, (8, 3))
    return [f"T{k}" for k in range(8)], pts


def _write_points(path: Path, ids: list[str], values: np.ndarray) -> Path:
    path.write_text("".join(f"{i} " + " ".join(f"{v:.6f}" for v in row) + "\n"
                            for i, row in zip(ids, values, strict=True)))  # fmt: skip
    return path


@pytest.fixture
def scene(tmp_path: Path) -> dict[str, object]:
    """Three calibration files, their pixel observations (camera 0 misses T7) and the control."""
    ids, pts = _targets()
    rng = np.random.default_rng(1)
    args: list[str] = []
    for k, (centre, up) in enumerate(STATIONS):
        cam = Camera(Interior(-13.0), Exterior.look_at(centre, [0.0, 0.0, 0.0], up), PIXEL)
        cal = tmp_path / f"cam{k}.json"
        save_calibration(cal, DLTCamera.from_camera(cam))
        px = cam.project_pixel(pts) + rng.normal(0.0, 0.05, (8, 2))
        keep = slice(0, 7) if k == 0 else slice(0, 8)
        obs = _write_points(tmp_path / f"obs{k}.txt", ids[keep], px[keep])
        args += ["--camera", str(cal), str(obs)]
    control = _write_points(tmp_path / "control.txt", ids, pts)
    return {"args": args, "ids": ids, "pts": pts, "control": control, "dir": tmp_path}


def _run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_json_points_and_check(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(
        capsys, ["intersect", *scene["args"], "--check", str(scene["control"]), "--json"]
    )
    assert code == 0, err
    data = json.loads(out)
    assert set(data) == {"points", "check", "rmse"}
    assert [p["id"] for p in data["points"]] == scene["ids"]
    for p, truth in zip(data["points"], scene["pts"], strict=True):
        assert set(p) == POINT_KEYS
        assert p["rays"] == (2 if p["id"] == "T7" else 3)
        np.testing.assert_allclose([p["X"], p["Y"], p["Z"]], truth, atol=0.5)
        assert 0 < p["sX"] < 0.2 and p["sigma0"] > 0
    assert [c["id"] for c in data["check"]] == scene["ids"]
    for c in data["check"]:
        assert set(c) == {"id", "dX", "dY", "dZ", "vector"}
        assert c["vector"] == pytest.approx(np.hypot(np.hypot(c["dX"], c["dY"]), c["dZ"]))
    d = np.array([[c["dX"], c["dY"], c["dZ"]] for c in data["check"]])
    assert set(data["rmse"]) == {"dX", "dY", "dZ", "vector"}
    np.testing.assert_allclose(
        [data["rmse"][k] for k in ("dX", "dY", "dZ")], np.sqrt((d**2).mean(axis=0))
    )
    assert data["rmse"]["vector"] == pytest.approx(np.sqrt((d**2).sum(axis=1).mean()))
    # intersected − surveyed, as the workflow's checks and the records
    surveyed_x = scene["pts"][0, 0]  # written with 6 decimals
    assert data["check"][0]["dX"] == pytest.approx(data["points"][0]["X"] - surveyed_x, abs=1e-6)


def test_one_ray_targets_are_reported_not_intersected(
    scene: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _run(capsys, ["intersect", *scene["args"][:6], "--json"])  # cameras 0 and 1
    assert code == 0
    t7 = json.loads(out)["points"][-1]
    assert t7["id"] == "T7" and t7["rays"] == 1
    assert t7["X"] is None and t7["sX"] is None and t7["sigma0"] is None


def test_without_check_there_are_no_check_keys(
    scene: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _run(capsys, ["intersect", *scene["args"], "--json"])
    assert code == 0
    assert set(json.loads(out)) == {"points"}


def test_readable_report(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, ["intersect", *scene["args"][:6], "--check", str(scene["control"])])
    assert code == 0
    assert "Intersected targets" in out
    assert "one ray" in out
    assert "RMSE" in out and "intersected − surveyed" in out


# --- bad input ----------------------------------------------------------------------------------


def _assert_error(code: int, err: str, *fragments: str) -> None:
    assert code != 0
    assert "Traceback" not in err
    for f in fragments:
        assert f in err, err


def test_missing_calibration_file(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    args = list(scene["args"])
    args[1] = str(scene["dir"] / "nope.json")
    _assert_error(*_run(capsys, ["intersect", *args])[::2], "nope.json", "no such file")


def test_broken_calibration_file(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    bad = scene["dir"] / "bad.json"
    bad.write_text("{not json")
    args = list(scene["args"])
    args[1] = str(bad)
    _assert_error(*_run(capsys, ["intersect", *args])[::2], "bad.json", "line 1")


def test_calibration_without_pixel_geometry(
    scene: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    cal = scene["dir"] / "nopixel.json"
    cam = Camera(Interior(-13.0), Exterior.look_at([3000.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    save_calibration(cal, DLTCamera.from_camera(cam))
    args = list(scene["args"])
    args[1] = str(cal)
    _assert_error(*_run(capsys, ["intersect", *args])[::2], "nopixel.json", "pixel")


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("T0 10 20\nT0 11 21\n", "line 2: duplicate id 'T0'"),
        ("T0 10 x\n", "line 1: field 3 ('x') is not a number"),
        ("T0 10 nan\n", "line 1: field 3 ('nan') is not finite"),
        ("T0 10\n", "line 1: expected an id and 2 numbers"),
        ("# nothing\n", "no points"),
    ],
)
def test_bad_observation_file(
    scene: dict, capsys: pytest.CaptureFixture[str], text: str, fragment: str
) -> None:
    obs = scene["dir"] / "obs_bad.txt"
    obs.write_text(text)
    args = list(scene["args"])
    args[2] = str(obs)
    _assert_error(*_run(capsys, ["intersect", *args])[::2], "obs_bad.txt", fragment)


def test_missing_observation_file(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    args = list(scene["args"])
    args[2] = str(scene["dir"] / "gone.txt")
    _assert_error(*_run(capsys, ["intersect", *args])[::2], "gone.txt", "no such file")


def test_a_single_camera_cannot_intersect(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(capsys, ["intersect", *scene["args"][:3]])
    _assert_error(code, err, "at least 2 cameras")


def test_camera_without_its_observation_file(
    scene: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _run(
        capsys, ["intersect", *scene["args"], "--camera", str(scene["dir"] / "cam0.json")]
    )
    _assert_error(code, err, "--camera")


def test_check_with_an_unknown_target(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    ids, pts = _targets()
    control = _write_points(scene["dir"] / "partial.txt", ids[1:], pts[1:])
    code, _, err = _run(capsys, ["intersect", *scene["args"], "--check", str(control)])
    _assert_error(code, err, "obs0.txt, line 1", "'T0' has no partner in", "partial.txt")


def test_bad_control_file(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    control = scene["dir"] / "ctl.txt"
    control.write_text("T0 1 2 3\nT1 1 2\n")
    code, _, err = _run(capsys, ["intersect", *scene["args"], "--check", str(control)])
    _assert_error(code, err, "ctl.txt, line 2")


def test_no_arguments_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(capsys, ["intersect"])
    _assert_error(code, err, "Usage: spg intersect", "Missing")


def test_nothing_intersected_exits_1(scene: dict, capsys: pytest.CaptureFixture[str]) -> None:
    """The same camera twice gives only degenerate targets: the report, then exit 1."""
    one = scene["args"][:3]
    code, out, err = _run(capsys, ["intersect", *one, *one, "--json"])
    assert code == 1
    assert all(p["X"] is None for p in json.loads(out)["points"])
    assert "no target could be intersected" in err
