"""Regenerate the files that ``examples/room-real.toml`` names.

Run ``uv run python examples/make_room_files.py``.  They describe the NAC room of the simulated
room model, as a physicist would bring them in:

* ``room-real/control-survey.json`` — the control frame on its mounts surveyed by theodolite from
  six pillars around the isocentre: the ``spg survey --json`` result (beam frame, mm, with σ);
* ``room-real/chair-zero.txt`` — the chair (backrest) targets at chair zero, ``id X Y Z sX sY
  sZ`` (mm);
* ``room-real/cam1-lens.json`` — station 1's camera as a calibration file (``spg calibrate
  --save``);
* ``room-real/cam2-lens.json`` — a 12 mm lens calibrated in a bundle adjustment of four
  images of a test field: the ``spg bundle --json`` result, whose camera ``lens12`` is cam2's
  lens.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from spg.cli._render import to_jsonable
from spg.formats.calibration import save_calibration
from spg.formats.points import format_points
from spg.geometry.bundle.adjust import adjust_bundle
from spg.geometry.bundle.synthesis import synthetic_network
from spg.geometry.dlt import DLTCamera
from spg.geometry.frames import RigidTransform
from spg.geometry.survey_synth import ring_of_stations, simulate_survey
from spg.report.bundle import result_to_json
from spg.report.survey import survey_to_json
from spg.room.chair import ChairAxes, ChairGeometry, beam_from_patient
from spg.room.model import standard_room
from spg.workflow.core_tasks import survey_files

HERE = Path(__file__).resolve().parent / "room-real"


def _write_json(path: Path, obj: object) -> None:
    path.write_text(json.dumps(to_jsonable(obj), indent=1) + "\n", encoding="utf-8")


def _control_survey(rng: np.random.Generator) -> None:
    frame = standard_room().control_frame.targets_beam()
    stations = ring_of_stations(
        frame.points.mean(axis=0), 3000.0, 6, [1300, 1500, 1400, 1600, 1350, 1450], start=0.5
    )
    obs = simulate_survey(frame.ids, frame.points, stations, rng, normals=frame.normals)
    st, ob = HERE / "stations.txt", HERE / "observations.txt"
    st.write_text(
        "# pillar X Y Z (mm, beam frame)\n"
        + "".join(f"{s.name} {s.position[0]:.3f} {s.position[1]:.3f} {s.position[2]:.3f}\n"
                  for s in stations),
        encoding="utf-8",
    )  # fmt: skip
    ob.write_text(
        "# station target Hz V (degrees, zenith angles)\n"
        + "".join(
            f"{s} {t} {math.degrees(h):.5f} {math.degrees(v):.5f}\n"
            for s, t, h, v in zip(
                obs.station, obs.target, obs.horizontal, obs.vertical, strict=True
            )
        ),
        encoding="utf-8",
    )
    result = survey_files(st, ob)
    assert result.bundle.converged, result.bundle.reason
    _write_json(HERE / "control-survey.json", survey_to_json(result))


def _chair_zero(rng: np.random.Generator) -> None:
    room = standard_room()
    zero = RigidTransform(
        source="patient", target="beam", matrix=beam_from_patient(ChairAxes(), ChairGeometry())
    )
    chair = room.chair_targets.transformed(zero)
    sigma = np.full(chair.points.shape, 0.05)
    values = np.hstack([chair.points + rng.normal(0.0, 0.05, chair.points.shape), sigma])
    (HERE / "chair-zero.txt").write_text(
        "# chair targets at chair zero: id X Y Z sX sY sZ (mm, beam frame)\n"
        + format_points(dict(zip(chair.ids, values, strict=True)), digits=3),
        encoding="utf-8",
    )


def _lenses(rng: np.random.Generator) -> None:
    room = standard_room()
    cam1 = room.nominal_cameras()["cam1"]
    save_calibration(HERE / "cam1-lens.json", DLTCamera(cam1.dlt_parameters(), None, cam1.pixel))
    net = synthetic_network(
        rng, n_points=16, n_images=4, noise=0.0005, n_control=6, c=-12.0,
        free_interior=("c", "xp", "yp"),
    )  # fmt: skip
    result = adjust_bundle(net.problem)
    assert result.converged, result.reason
    out = result_to_json(result)
    out["cameras"] = {"lens12": out["cameras"].pop(next(iter(out["cameras"])))}
    _write_json(HERE / "cam2-lens.json", out)


def main() -> None:
    """Write the files into ``examples/room-real/``."""
    HERE.mkdir(exist_ok=True)
    rng = np.random.default_rng(1991)
    _control_survey(rng)
    _chair_zero(rng)
    _lenses(rng)


if __name__ == "__main__":
    main()
