import numpy as np
import pytest

from spg.errors import InputError
from spg.formats.plan import format_plan, parse_plan
from spg.room.head import PATIENT_FROM_SCAN, HeadModel, make_plan, standard_head


def test_standard_head_layout():
    head = standard_head()
    assert head.reference.frame == "scan"
    assert 6 <= len(head.reference) <= 8
    assert np.all((head.reference.diameters_mm >= 8) & (head.reference.diameters_mm <= 10))
    # Well spread: the targets span at least 60 mm in two directions.
    centred = head.reference.points - head.reference.points.mean(axis=0)
    spread = np.linalg.svd(centred, compute_uv=False)
    assert spread[1] / np.sqrt(len(head.reference)) > 15.0
    # Tumour and second tumour inside the head, entries on its surface.
    shape = head.shape
    for p in (head.tumour, head.tumour_2):
        q = ((p - shape.centre) @ shape.axes) / shape.semi_axes
        assert np.linalg.norm(q) < 0.8
    for e in head.entries.values():
        q = ((e - shape.centre) @ shape.axes) / shape.semi_axes
        assert np.linalg.norm(q) == pytest.approx(1.0)


def test_reference_targets_face_the_front():
    head = standard_head()
    anterior = np.array([0.0, -1.0, 0.0])  # scan frame is LPS
    assert np.all(head.reference.normals @ anterior > np.cos(np.radians(35)))


def test_patient_from_scan_places_the_face_towards_plus_z():
    head = standard_head()
    anterior_beam = PATIENT_FROM_SCAN.apply_vectors([[0.0, -1.0, 0.0]])[0]
    np.testing.assert_allclose(anterior_beam, [0.0, 0.0, 1.0], atol=1e-12)
    up = PATIENT_FROM_SCAN.apply_vectors([[0.0, 0.0, 1.0]])[0]
    np.testing.assert_allclose(up, [0.0, 1.0, 0.0], atol=1e-12)
    tumour = PATIENT_FROM_SCAN.apply(head.tumour[None])[0]
    assert 20.0 < np.linalg.norm(tumour) < 80.0  # positioning has work to do


def test_entry_e1_faces_the_beam_at_the_axis_origin():
    head = standard_head()
    t = PATIENT_FROM_SCAN.apply(head.tumour[None])[0]
    e = PATIENT_FROM_SCAN.apply(head.entries["E1"][None])[0]
    d = (e - t) / np.linalg.norm(e - t)
    assert d[2] > np.cos(np.radians(30))  # within 30° of +Z: small rotations


def test_plan_has_ct_noise_on_references_only_and_is_deterministic():
    head = standard_head()
    a = make_plan(head, np.random.default_rng(7), ct_noise_mm=0.5)
    b = make_plan(head, np.random.default_rng(7), ct_noise_mm=0.5)
    np.testing.assert_array_equal(a.references_scan, b.references_scan)
    err = a.references_scan - head.reference.points
    assert 0.1 < err.std() < 1.0
    np.testing.assert_array_equal(a.tumour_scan, head.tumour)
    assert a.second_tumour_scan is not None
    np.testing.assert_array_equal(a.second_tumour_scan, head.tumour_2)
    assert set(a.entries_scan) == set(head.entries)
    exact = make_plan(head, np.random.default_rng(7), ct_noise_mm=0.0)
    np.testing.assert_array_equal(exact.references_scan, head.reference.points)


def test_plan_round_trips_through_the_plan_file_format():
    plan = make_plan(standard_head(), np.random.default_rng(1))
    again = parse_plan(format_plan(plan))
    assert again.reference_ids == plan.reference_ids
    np.testing.assert_allclose(again.references_scan, plan.references_scan, atol=1e-3)
    assert again.second_tumour_id == "T2"


def test_plan_rejects_negative_noise():
    with pytest.raises(InputError, match="ct_noise_mm"):
        make_plan(standard_head(), np.random.default_rng(0), ct_noise_mm=-0.1)


def test_head_validation():
    with pytest.raises(InputError, match="8-10 mm"):
        standard_head(target_diameter_mm=5.0)
    head = standard_head()
    with pytest.raises(InputError, match="6-12 reference"):
        HeadModel(
            head.shape,
            head.reference.subset(["R1", "R2"]),
            head.tumour,
            head.tumour_2,
            head.entries,
        )
    with pytest.raises(InputError, match="entry"):
        HeadModel(head.shape, head.reference, head.tumour, head.tumour_2, {})
