"""``spg calibrate`` end to end: JSON keys, report, exit status and every bad-input case."""

from __future__ import annotations

import json
from importlib.resources import files

import numpy as np
import pytest

from spg.cli import main
from spg.formats.calibration import load_calibration
from spg.formats.points import parse_points
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.pixel import PixelGeometry

CONTROL_TEXT = files("spg.data").joinpath("control_frame_40.txt").read_text()
FRAME = parse_points(CONTROL_TEXT, 3)
PIXEL = PixelGeometry.centred(0.01096, 0.0076, 512, 512)
PIXEL_ARGS = ["--pixel-scale", "0.01096", "0.0076", "--pixel-origin", "256", "256"]
JSON_KEYS = {
    "accepted",
    "reason",
    "sigma0",
    "dof",
    "iterations",
    "parameters",
    "std",
    "residuals",
    "suspects",
    "gross_errors",
    "removed",
    "pixel",
}


def _camera() -> Camera:
    centre = FRAME.values.mean(axis=0)
    return Camera(
        Interior(-16.0), Exterior.look_at(centre + np.array([-900, 500, 2600]), centre), PIXEL
    )


def _write_obs(path, ids, noise=0.15, seed=0, blunder=None):
    cam = _camera()
    rng = np.random.default_rng(seed)
    px = cam.project_pixel(FRAME.subset(ids).values) + rng.normal(0, noise, (len(ids), 2))
    if blunder is not None:
        px[ids.index(blunder), 1] += 5.0
    path.write_text(
        "# id column row\n"
        + "".join(f"{i} {c:.4f} {r:.4f}\n" for i, (c, r) in zip(ids, px, strict=True))
    )
    return path


@pytest.fixture
def files_ok(tmp_path):
    control = tmp_path / "control.txt"
    control.write_text(CONTROL_TEXT)
    obs = _write_obs(tmp_path / "obs.txt", [str(i) for i in range(1, 17)])
    return control, obs, tmp_path


def _run(capsys, *args):
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_json_has_the_issue_keys_and_out_file_is_loadable(files_ok, capsys):
    control, obs, tmp = files_ok
    out = tmp / "cal.json"
    code, stdout, err = _run(
        capsys,
        "calibrate",
        "--control",
        str(control),
        "--observations",
        str(obs),
        *PIXEL_ARGS,
        "--out",
        str(out),
        "--json",
    )
    assert code == 0, err
    data = json.loads(stdout)
    assert JSON_KEYS <= set(data)
    assert data["accepted"] is True and data["reason"] == ""
    assert list(data["parameters"]) == [f"b{r}{c}" for r in (1, 2, 3) for c in (1, 2, 3, 4)][:11]
    assert set(data["std"]) == set(data["parameters"])
    assert data["dof"] == 32 - 11
    assert data["pixel"] == {"sh": 0.01096, "sv": 0.0076, "cx": 256.0, "cy": 256.0}
    assert [r["id"] for r in data["residuals"]] == [str(i) for i in range(1, 17)]
    assert set(data["residuals"][0]) == {"id", "vx", "vy"}
    assert 0.0005 < data["sigma0"] < 0.003
    camera = load_calibration(out)
    np.testing.assert_allclose(
        camera.b, [data["parameters"][k] for k in data["parameters"]], rtol=0
    )
    assert camera.pixel == PIXEL


def test_readable_report(files_ok, capsys):
    control, obs, _ = files_ok
    code, stdout, _ = _run(
        capsys, "calibrate", "--control", str(control), "--observations", str(obs), *PIXEL_ARGS
    )
    assert code == 0
    for text in ("b11", "b33", "sigma0", "degrees of freedom", "vx", "ACCEPTED", "interior"):
        assert text in stdout


def test_distortion_and_initial_options(files_ok, capsys):
    control, obs, tmp = files_ok
    out = tmp / "cal.json"
    base = ["calibrate", "--control", str(control), "--observations", str(obs), *PIXEL_ARGS]
    assert _run(capsys, *base, "--out", str(out))[0] == 0
    code, stdout, _ = _run(
        capsys,
        *base,
        "--distortion",
        "k1",
        "--initial",
        str(out),
        "--image-size",
        "512",
        "512",
        "--json",
    )
    assert code == 0
    data = json.loads(stdout)
    assert "k1" in data["parameters"] and "k1" in data["std"]
    assert data["distortion"] == "k1"


def test_gross_error_suspected_and_removed(files_ok, capsys):
    control, _, tmp = files_ok
    ids = [str(i) for i in range(1, 21)]
    obs = _write_obs(tmp / "blunder.txt", ids, blunder="12")
    base = [
        "calibrate",
        "--control",
        str(control),
        "--observations",
        str(obs),
        *PIXEL_ARGS,
        "--json",
    ]
    data = json.loads(_run(capsys, *base)[1])
    assert data["suspects"][0]["id"] == "12" and data["suspects"][0]["axis"] == "y"
    assert data["gross_errors"] == ["12"] and data["removed"] == []
    code, stdout, _ = _run(capsys, *base, "--remove-gross-errors")
    data = json.loads(stdout)
    assert code == 0
    assert data["removed"] == ["12"] and data["suspects"] == []
    assert "12" not in [r["id"] for r in data["residuals"]]


def test_rejected_calibration_prints_result_exits_1_and_writes_nothing(files_ok, capsys):
    control, _, tmp = files_ok
    obs = _write_obs(tmp / "noisy.txt", [str(i) for i in range(1, 17)], noise=3.0)
    out = tmp / "cal.json"
    args = ["calibrate", "--control", str(control), "--observations", str(obs), *PIXEL_ARGS]
    code, stdout, err = _run(capsys, *args, "--out", str(out), "--json")
    assert code == 1
    data = json.loads(stdout)
    assert data["accepted"] is False and "sigma0" in data["reason"]
    assert not out.exists()
    assert "not written" in err
    code, stdout, _ = _run(capsys, *args, "--sigma0-limit", "0.001")
    assert code == 1 and "REJECTED" in stdout


def test_too_few_points_rejected(files_ok, capsys):
    control, _, tmp = files_ok
    obs = _write_obs(tmp / "five.txt", ["1", "2", "3", "11", "31"])
    code, stdout, _ = _run(
        capsys,
        "calibrate",
        "--control",
        str(control),
        "--observations",
        str(obs),
        *PIXEL_ARGS,
        "--json",
    )
    assert code == 1
    data = json.loads(stdout)
    assert data["accepted"] is False and "at least 6" in data["reason"]
    assert data["sigma0"] is None  # NaN becomes null


@pytest.mark.parametrize(
    ("which", "text", "line", "message"),
    [
        ("obs", "1 10 20\n2 30 40\n1 50 60\n", 3, "duplicate id"),
        ("obs", "1 10 20\n2 abc 40\n", 2, "not a number"),
        ("obs", "1 10 20\n2 nan 40\n", 2, "not finite"),
        ("obs", "1 10 20\n2 30\n", 2, "expected an id and 2 numbers"),
        ("obs", "1 10 20\n999 30 40\n", 2, "no partner"),
        ("obs", "# nothing here\n", None, "no points"),
        ("control", "1 1 2 3\n2 1 2\n", 2, "expected an id and 3 numbers"),
        ("control", "1 1 2 inf\n", 1, "not finite"),
        ("control", "", None, "no points"),
    ],
)
def test_bad_input_names_file_and_line_without_traceback(
    files_ok, capsys, which, text, line, message
):
    control, obs, tmp = files_ok
    bad = tmp / f"bad_{which}.txt"
    bad.write_text(text)
    if which == "obs":
        obs = bad
    else:
        control = bad
    code, stdout, err = _run(
        capsys, "calibrate", "--control", str(control), "--observations", str(obs), *PIXEL_ARGS
    )
    assert code == 2
    assert str(bad) in err
    if line is not None:
        assert f"line {line}" in err
    assert message in err
    assert "Traceback" not in err and stdout == ""


def test_missing_file_bad_pixel_geometry_and_bad_initial(files_ok, capsys):
    control, obs, tmp = files_ok
    base = ["calibrate", "--control", str(control), "--observations", str(obs)]
    code, _, err = _run(capsys, *base[:3], "--observations", str(tmp / "none.txt"), *PIXEL_ARGS)
    assert code == 2 and "none.txt" in err and "no such file" in err
    code, _, err = _run(
        capsys, *base, "--pixel-scale", "0", "0.0076", "--pixel-origin", "256", "256"
    )
    assert code == 2 and "--pixel-scale" in err
    code, _, err = _run(capsys, *base, "--pixel-scale", "0.01", "0.01", "--pixel-origin", "0", "0")
    assert code == 2 and "--image-size" in err
    bad = tmp / "bad.json"
    bad.write_text(
        json.dumps({"format": "spg-calibration", "version": 1, "parameters": {"b11": 1}})
    )
    code, _, err = _run(capsys, *base, *PIXEL_ARGS, "--initial", str(bad))
    assert code == 2 and str(bad) in err and "parameters.b12" in err
    assert "Traceback" not in err
    code, _, err = _run(capsys, *base, *PIXEL_ARGS, "--distortion", "k9")
    assert code == 2
