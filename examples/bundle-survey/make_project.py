"""Regenerate the example: ``uv run --frozen python examples/bundle-survey/make_project.py``.

Two synthetic data sets with known truth, seeded so that every run writes the same files:

* ``stations.txt``, ``angles.txt`` — a theodolite survey of SPG's 40-target development control
  frame (``spg/data/control_frame_40.txt``) from six pillars 3 m away, angles with 1-3″ noise
  read to 1″, the pillars sighting each other to orient their circles (thesis §6.2);
* ``network.json`` — a self-calibrating bundle project (§2.2): one camera of unknown principal
  distance, principal point and radial distortion (Brown ``k1``) takes six convergent images of
  40 targets, four of them control; the images are resected and the other points intersected by
  SPG itself (no provisional values are given).

``truth.txt`` holds the frame's true target positions (``id X Y Z``, mm) to compare the survey's
result with.
"""

from __future__ import annotations

import json
import math
import sys
from importlib import resources
from pathlib import Path

import numpy as np

from spg.formats.points import parse_points
from spg.geometry.bundle.model import AdditionalParameters
from spg.geometry.bundle.synthesis import synthetic_network
from spg.geometry.survey_synth import ring_of_stations, simulate_survey

HERE = Path(__file__).resolve().parent


def _frame() -> tuple[list[str], np.ndarray, np.ndarray]:
    text = (resources.files("spg.data") / "control_frame_40.txt").read_text(encoding="utf-8")
    table = parse_points(text, 3, "control_frame_40.txt")
    ids = [int(i) for i in table.ids]
    # Targets 1-10 face +Z, 11-20 -X, 21-30 -Z, 31-40 +X.
    normals = np.array(
        [[0, 0, 1] if i <= 10 else [-1, 0, 0] if i <= 20 else [0, 0, -1] if i <= 30 else [1, 0, 0]
         for i in ids], dtype=float,
    )  # fmt: skip
    return list(table.ids), np.asarray(table.values), normals


def write_survey(out: Path) -> None:
    """``stations.txt``, ``angles.txt`` and ``truth.txt``."""
    names, X, normals = _frame()
    stations = ring_of_stations(
        X.mean(axis=0), 3000.0, 6, [1300, 1500, 1400, 1600, 1350, 1450], start=math.radians(30)
    )
    obs = simulate_survey(names, X, stations, np.random.default_rng(62), normals=normals)
    lines = ["# pillar  X (mm)      Y (mm)      Z (mm): instrument centres, Y up"]
    lines += [f"{s.name:<8}  {s.position[0]:10.3f}  {s.position[1]:10.3f}  {s.position[2]:10.3f}"
              for s in stations]  # fmt: skip
    (out / "stations.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    lines = ["# station  target  Hz (deg)      V (zenith, deg)"]
    for st, tg, hz, v in zip(obs.station, obs.target, obs.horizontal, obs.vertical, strict=True):
        lines.append(f"{st:<8}  {tg:<6}  {math.degrees(hz):12.6f}  {math.degrees(v):12.6f}")
    (out / "angles.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    lines = ["# target  X (mm)  Y (mm)  Z (mm): the truth the survey should reproduce"]
    rows = zip(names, X, strict=True)
    lines += [f"{n:<6}  {x:10.3f}  {y:10.3f}  {z:10.3f}" for n, (x, y, z) in rows]
    (out / "truth.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_network(out: Path) -> None:
    """``network.json``: the self-calibrating bundle project."""
    net = synthetic_network(
        np.random.default_rng(2), n_points=40, n_images=6, c=-25.0,
        model=AdditionalParameters.BROWN, truth={"xp": 0.05, "yp": -0.03, "k1": 1e-4},
        free_interior=("c", "xp", "yp", "k1"), noise=0.001, visibility=0.9, n_control=4,
    )  # fmt: skip
    p = net.problem
    camera = p.cameras[0]
    interior = {"c": -24.0, "xp": 0.0, "yp": 0.0}  # rough provisional values
    project = {
        "units": "mm, degrees",
        "cameras": {camera.name: interior | {"distortion": "brown",
                                              "fixed": ["k2", "k3", "p1", "p2"]}},
        "images": {im.name: {"camera": im.camera} for im in p.images},
        "points": {
            name: {"X": round(float(x), 3), "Y": round(float(y), 3), "Z": round(float(z), 3),
                   "fixed": True}
            for name, (x, y, z), fixed in zip(p.points.names, net.points, p.points.fixed,
                                              strict=True)
            if fixed.all()
        },
        "observations": [
            {"image": p.images[i].name, "point": p.points.names[j],
             "x": round(float(xy[0]), 5), "y": round(float(xy[1]), 5)}
            for i, j, xy in zip(p.observations.image, p.observations.point, p.observations.xy,
                                strict=True)
        ],
        "options": {"image_std": 0.001},
    }  # fmt: skip
    (out / "network.json").write_text(json.dumps(project, indent=1) + "\n", encoding="utf-8")


def main(out: Path = HERE) -> None:
    """Write the project's files into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_survey(out)
    write_network(out)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
