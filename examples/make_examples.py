"""Regenerate the example files used by the README (``uv run python examples/make_examples.py``).

A synthetic but complete data set from the simulated room: the control frame in the beam system,
the pixel observations of its visible targets by the three treatment cameras (with 0.05 px of
centring noise), a patient plan, and the head's reference targets as the cameras would coordinate
them with the patient seated off the beam line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spg.formats.plan import write_plan
from spg.formats.points import write_points
from spg.geometry.frames import RigidTransform
from spg.room.head import make_plan
from spg.room.model import standard_room

HERE = Path(__file__).resolve().parent


def main() -> None:
    """Write the example files next to this script."""
    rng = np.random.default_rng(1991)
    room = standard_room()
    frame = room.control_frame.targets_beam()
    write_points(HERE / "control_frame_beam.txt", dict(zip(frame.ids, frame.points, strict=True)))
    for name, camera in room.nominal_cameras().items():
        assert camera.pixel is not None
        pixels = camera.project_pixel(frame.points)
        seen = camera.in_front(frame.points) & camera.pixel.contains(pixels, margin=3.0)
        facing = np.einsum("ij,ij->i", frame.normals, camera.exterior.centre - frame.points) > 0
        keep = seen & facing
        noisy = pixels[keep] + rng.normal(0.0, 0.05, size=(int(keep.sum()), 2))
        ids = [i for i, k in zip(frame.ids, keep, strict=True) if k]
        write_points(HERE / f"{name}_control_pixels.txt", dict(zip(ids, noisy, strict=True)))
    plan = make_plan(room.head, rng, ct_noise_mm=0.5, patient="EXAMPLE-01")
    write_plan(HERE / "plan.txt", plan)
    write_points(
        HERE / "references_scan.txt",
        dict(zip(plan.reference_ids, plan.references_scan, strict=True)),
    )
    beam_from_scan = (
        RigidTransform.from_beam_angles(
            "beam", "patient", translation=[12.0, -35.0, 48.0], alpha_deg=8.0, beta_deg=-4.0
        )
        @ room.patient_from_scan
    )
    refs_beam = beam_from_scan.apply(room.head.reference.points)
    refs_beam += rng.normal(0.0, 0.05, size=refs_beam.shape)
    write_points(
        HERE / "references_beam.txt", dict(zip(room.head.reference.ids, refs_beam, strict=True))
    )
    goal = {"T": plan.tumour_scan, "E1": plan.entries_scan["E1"]}
    if plan.second_tumour_scan is not None:
        goal["T2"] = plan.second_tumour_scan
    write_points(HERE / "tumour_entry_scan.txt", goal)


if __name__ == "__main__":
    main()
