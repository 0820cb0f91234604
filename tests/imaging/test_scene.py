"""The scene file of ``spg render``: parsing, validation and deterministic rendering."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from spg.errors import InputError
from spg.imaging.io import load_scene
from spg.imaging.scene import parse_scene, render_scene
from spg.imaging.synth import RenderQuality

EXAMPLE: dict[str, Any] = {
    "camera": {
        "interior": {"c": -13.0, "xp": 0.02, "yp": -0.01, "distortion": {"k1": 0.001}},
        "exterior": {"X": 0.0, "Y": 0.0, "Z": 3000.0, "omega": 0.0, "kappa": 0.0, "phi": 0.0},
        "pixel": {"sh": 0.0117, "sv": 0.0078, "width": 320, "height": 240},
    },
    "targets": [
        {"id": "1", "X": 0.0, "Y": 0.0, "Z": 0.0, "diameter": 8.0, "normal": [0, 0, 1]},
        {"id": 2, "X": 60.0, "Y": 30.0, "Z": 10.0},
        {"id": "3", "X": -70.0, "Y": -20.0, "Z": 0.0, "normal": "camera", "reflectance": 0.8},
    ],
    "options": {
        "seed": 7,
        "quality": "fast",
        "psf_sigma": 0.7,
        "target_level": 180,
        "distractors": [
            {"type": "diffuse", "polygon": [[0, 0], [100, 0], [100, 60]], "level": 20},
            {
                "type": "glossy",
                "centre": [250, 200],
                "length": 50,
                "width": 4,
                "angle": 30,
                "level": 150,
            },
            {"type": "sun", "polygon": [[200, 10], [300, 10], [300, 80], [200, 80]], "level": 350},
        ],
    },
}


def test_the_documented_example_parses() -> None:
    scene = parse_scene(EXAMPLE, "example.json")
    assert scene.camera.interior.distortion is not None
    assert scene.camera.interior.distortion.k1 == 0.001
    assert scene.camera.pixel is not None and scene.camera.pixel.cx == 160.0
    assert scene.discs.ids == ("1", "2", "3") and scene.discs.diameters.tolist() == [8.0] * 3
    towards = np.array([0.0, 0.0, 3000.0]) - [60.0, 30.0, 10.0]  # default: faces the camera
    np.testing.assert_allclose(scene.discs.normals[1], towards / np.linalg.norm(towards))
    assert scene.settings.quality is RenderQuality.FAST and scene.settings.supersample == 4
    assert scene.settings.optics.psf_sigma_px == 0.7 and len(scene.distractors) == 3
    assert scene.seed == 7 and not scene.random_distractors


def test_exterior_by_angles_in_degrees_or_look_at() -> None:
    s = copy.deepcopy(EXAMPLE)
    s["camera"]["exterior"] = {"X": 10, "Y": 20, "Z": 3000, "omega": 1.5, "kappa": -2, "phi": 90}
    ext = parse_scene(s).camera.exterior
    assert (ext.omega, ext.kappa, ext.phi) == pytest.approx(
        (math.radians(1.5), math.radians(-2), math.radians(90))
    )
    s["camera"]["exterior"] = {"centre": [0, 0, 3000], "look_at": [0, 0, 0], "up": [0, 1, 0]}
    cam = parse_scene(s).camera
    np.testing.assert_allclose(
        cam.project_pixel(np.zeros((1, 3))), [[160 + 0.02 / 0.0117, 120 + 0.01 / 0.0078]]
    )


def test_rendering_a_scene_is_deterministic(tmp_path: Path) -> None:
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(EXAMPLE))
    a = render_scene(load_scene(path))
    b = render_scene(load_scene(path))
    np.testing.assert_array_equal(a.image, b.image)
    assert a.image.shape == (240, 320) and a.truth.visible.all()
    s = copy.deepcopy(EXAMPLE)
    s["options"]["distractors"] = True
    s["options"]["noise"] = False
    r = render_scene(parse_scene(s))
    assert r.image.max() == 255  # a random sun patch saturates


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s.pop("camera"), "camera: is missing"),
        (lambda s: s["camera"]["interior"].update(f=1), "camera.interior.f: unknown key"),
        (lambda s: s["camera"]["interior"].update(c="x"), "camera.interior.c: must be a number"),
        (lambda s: s["camera"]["interior"].update(c=0.0), "principal distance"),
        (
            lambda s: s["camera"]["pixel"].update(width=10.5),
            "camera.pixel.width: must be an integer",
        ),
        (lambda s: s["camera"]["pixel"].update(sh=-1), "sh"),
        (lambda s: s["camera"]["exterior"].pop("Z"), "camera.exterior.Z: is missing"),
        (lambda s: s.update(targets=[]), "targets: must be a non-empty list"),
        (
            lambda s: s["targets"][0].update(normal=[0, 1]),
            r"targets\[0\].normal: must be a list of 3",
        ),
        (lambda s: s["targets"][0].update(normal=[0, 0, 0]), "normal"),
        (lambda s: s["targets"][1].update(id="1"), "duplicate target id '1'"),
        (lambda s: s["targets"][1].update(diameter=-8), "diameters"),
        (lambda s: s["targets"][2].update(colour="red"), r"targets\[2\].colour: unknown key"),
        (lambda s: s["options"].update(quality="best"), "options.quality: must be exact or fast"),
        (lambda s: s["options"].update(seed=-1), "options.seed"),
        (lambda s: s["options"].update(supersample=0), "supersample"),
        (lambda s: s["options"].update(distractors="many"), "options.distractors"),
        (lambda s: s["options"]["distractors"][0].update(type="fog"), r"distractors\[0\].type"),
        (
            lambda s: s["options"]["distractors"][1].pop("length"),
            r"distractors\[1\].length: is missing",
        ),
        (
            lambda s: s["options"]["distractors"][2].update(polygon=[[0, 0]]),
            r"distractors\[2\].polygon",
        ),
        (lambda s: s.update(extra=1), "extra: unknown key"),
    ],
)
def test_every_defect_names_the_file_and_key(edit, message: str) -> None:
    s = copy.deepcopy(EXAMPLE)
    edit(s)
    with pytest.raises(InputError, match=message) as info:
        parse_scene(s, "bad.json")
    assert "bad.json" in str(info.value)


def test_unreadable_and_invalid_json_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        load_scene(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"camera": \n  [1, 2,, 3]}')
    with pytest.raises(InputError, match=r"line 2.*not valid JSON"):
        load_scene(bad)
    arr = tmp_path / "list.json"
    arr.write_text("[1, 2]")
    with pytest.raises(InputError, match="must be a JSON object"):
        load_scene(arr)
