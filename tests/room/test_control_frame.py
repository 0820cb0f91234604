from pathlib import Path

import numpy as np
import pytest

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.frames import RigidTransform
from spg.room.control_frame import (
    fit_beam_from_frame,
    nominal_mount,
    survey_common_points,
    thesis_control_frame,
)

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "control_frame_40.txt"


def test_packaged_frame_has_forty_targets_centred_on_the_isocentre():
    frame = thesis_control_frame()
    assert len(frame.ids) == 40
    beam = frame.targets_beam()
    assert beam.frame == "beam"
    centre = 0.5 * (beam.points.min(axis=0) + beam.points.max(axis=0))
    np.testing.assert_allclose(centre, 0.0, atol=1e-9)
    # A cube of about 60 cm sides (§6.2).
    extent = beam.points.max(axis=0) - beam.points.min(axis=0)
    assert np.all((extent > 550) & (extent < 650))
    assert np.all(beam.diameters_mm == 8.0)


def test_normals_face_outwards():
    beam = thesis_control_frame().targets_beam()
    outward = np.einsum("ij,ij->i", beam.points, beam.normals)
    assert np.all(outward > 0)


def test_packaged_copy_matches_shared_data():
    if not SHARED.is_file():
        pytest.skip("shared data not present")
    from spg.formats.points import read_points

    table = read_points(SHARED, 3)
    frame = thesis_control_frame()
    assert table.ids == frame.ids
    np.testing.assert_array_equal(table.values, frame.targets.points)


def test_fit_through_common_points_recovers_the_mount():
    rng = np.random.default_rng(3)
    tilt = RigidTransform.from_rotation_vector("beam", "beam", (0.3, 12.0, -0.2), (1.0, -2.0, 3.0))
    frame = thesis_control_frame(
        beam_from_frame=tilt @ nominal_mount(thesis_control_frame().targets.points)
    )
    ids = ("1", "4", "12", "23", "35", "40")
    beam = survey_common_points(frame, ids, rng, sigma_mm=0.1)
    fitted = fit_beam_from_frame(frame.targets.subset(ids).points, beam)
    truth = frame.targets_beam().points
    placed = frame.placed(fitted).targets_beam().points
    err = np.linalg.norm(placed - truth, axis=1)
    assert err.max() < 0.3  # 0.1 mm survey noise, six well-spread points


def test_fit_exact_without_noise():
    frame = thesis_control_frame(
        beam_from_frame=nominal_mount(thesis_control_frame().targets.points, 30)
    )
    ids = frame.ids[:5]
    fitted = fit_beam_from_frame(
        frame.targets.subset(ids).points, frame.targets_beam().subset(ids).points
    )
    np.testing.assert_allclose(fitted.matrix, frame.beam_from_frame.matrix, atol=1e-9)


def test_fit_rejects_too_few_or_collinear_points():
    p = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    with pytest.raises(DegenerateGeometry, match="collinear"):
        fit_beam_from_frame(p, p)
    with pytest.raises(DegenerateGeometry, match="at least 3"):
        fit_beam_from_frame(p[:2], p[:2])


def test_placement_must_be_beam_from_frame():
    frame = thesis_control_frame()
    with pytest.raises(InputError, match="beam_from_frame"):
        frame.placed(RigidTransform.identity("beam", "scan"))


def test_negative_survey_noise_rejected():
    with pytest.raises(InputError):
        survey_common_points(thesis_control_frame(), ("1",), np.random.default_rng(0), -1.0)
