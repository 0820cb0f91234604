"""``spg detect`` and ``spg render`` end to end through :func:`spg.cli.main`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from spg.cli import main
from spg.formats.points import read_points
from spg.imaging.io import read_grey

SCENE = {
    "camera": {
        "interior": {"c": -13.0},
        "exterior": {"centre": [0, 0, 3000], "look_at": [0, 0, 0]},
        "pixel": {"sh": 0.0117, "sv": 0.0078, "width": 256, "height": 200},
    },
    "targets": [
        {"id": f"p{i}", "X": x, "Y": y, "Z": 0.0}
        for i, (x, y) in enumerate(
            [(-150, -100), (0, -90), (160, -80), (-140, 60), (20, 70), (150, 90)]
        )
    ],
    "options": {"seed": 3, "distractors": True},
}


@pytest.fixture
def rendered(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[Path, dict]:
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    out, truth = tmp_path / "frame.png", tmp_path / "truth.txt"
    assert main(["render", str(scene), "--out", str(out), "--truth", str(truth), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    return out, report


def test_render_writes_the_image_truth_and_report(
    rendered: tuple[Path, dict], tmp_path: Path
) -> None:
    out, report = rendered
    image = read_grey(out)
    assert image.shape == (200, 256) and report["width"] == 256 and report["seed"] == 3
    assert [t["id"] for t in report["targets"]] == [f"p{i}" for i in range(6)]
    assert all(t["visible"] for t in report["targets"])
    truth = read_points(tmp_path / "truth.txt", 2)
    assert truth.ids == tuple(f"p{i}" for i in range(6))
    np.testing.assert_allclose(
        truth.values[0], [report["targets"][0]["x"], report["targets"][0]["y"]], atol=1e-4
    )


def test_detect_json_finds_the_rendered_targets(
    rendered: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, report = rendered
    overlay, binary = tmp_path / "overlay.png", tmp_path / "binary.png"
    args = [
        "detect",
        str(out),
        "--threshold",
        "60",
        "--min-size",
        "2",
        "2",
        "--max-size",
        "12",
        "12",
    ]
    assert main([*args, "--json", "--overlay", str(overlay), "--binary", str(binary)]) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["threshold"] == 60 and found["refine"] == "none"
    assert found["method"] == "components"
    xy = np.array([[t["x"], t["y"]] for t in found["targets"]])
    truth = np.array([[t["x"], t["y"]] for t in report["targets"]])
    assert len(xy) == 6
    assert np.linalg.norm(xy[:, None] - truth[None], axis=2).min(axis=1).max() < 0.2
    for record in found["targets"]:
        assert set(record) >= {"x", "y", "width", "height", "area", "sum", "peak", "flags"}
    with Image.open(overlay) as img:
        assert img.mode == "RGB" and img.size == (256, 200)
    assert set(np.unique(read_grey(binary)).tolist()) <= {0, 255}
    # The thesis' chain-code search and the labelling give the same targets and centres.
    for method in ("chaincode", "components"):
        assert main([*args, "--json", "--method", method]) == 0
        other = json.loads(capsys.readouterr().out)
        assert other["method"] == method
        assert [(t["x"], t["y"]) for t in other["targets"]] == [
            (t["x"], t["y"]) for t in found["targets"]
        ]
    assert main([*args, "--json", "--refine", "gaussian"]) == 0
    refined = json.loads(capsys.readouterr().out)
    assert refined["refine"] == "gaussian" and all(t["refined"] for t in refined["targets"])


def test_detect_report_and_auto_threshold(
    rendered: tuple[Path, dict], capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = rendered
    assert (
        main(
            [
                "detect",
                str(out),
                "--auto-threshold",
                "--min-size",
                "2",
                "2",
                "--max-size",
                "12",
                "12",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "6 targets at threshold" in text and "(plateau)" in text


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--threshold", "300"], "threshold: must be a grey level in 0-255"),
        (["--threshold", "-1"], "threshold"),
        (["--threshold", "50", "--auto-threshold"], "not both"),
        (["--min-size", "0", "2"], "min_width"),
        (["--min-size", "5", "5", "--max-size", "3", "3"], "max_width"),
    ],
)
def test_detect_rejects_bad_options(
    rendered: tuple[Path, dict], capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    out, _ = rendered
    assert main(["detect", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("spg: error:") and message in err and "Traceback" not in err


def test_detect_rejects_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    rgb = tmp_path / "colour.png"
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(rgb)
    deep = tmp_path / "deep.png"
    Image.fromarray(np.zeros((4, 4), np.uint16)).save(deep)
    for path, message in [
        (tmp_path / "missing.png", "no such file"),
        (text, "not an image file"),
        (rgb, "not a grey image"),
        (deep, "wrong bit depth"),
    ]:
        assert main(["detect", str(path), "--threshold", "10"]) == 2
        err = capsys.readouterr().err
        assert str(path) in err and message in err


def test_render_rejects_bad_scenes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = dict(SCENE, options={"seed": 1, "wobble": 2})
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    assert main(["render", str(path), "--out", str(tmp_path / "x.png")]) == 2
    assert "options.wobble: unknown key" in capsys.readouterr().err
    good = tmp_path / "good.json"
    good.write_text(json.dumps(SCENE))
    assert main(["render", str(good), "--out", str(tmp_path / "no" / "x.png")]) == 2
    assert "cannot write" in capsys.readouterr().err
    assert main(["render", str(good), "--out", str(tmp_path / "y.png")]) == 0
    assert "6 of 6 targets visible" in capsys.readouterr().out
