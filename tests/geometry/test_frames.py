import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spg.errors import InputError, ShapeError
from spg.geometry.frames import RigidTransform

angles = st.floats(-179.0, 179.0)
coords = st.floats(-1000.0, 1000.0)


def _transform(rv, t, target="beam", source="scan"):
    return RigidTransform.from_rotation_vector(
        source=source, target=target, rotvec_deg=rv, translation=t
    )


@settings(max_examples=40, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(coords, coords, coords))
def test_inverse_round_trip(rv, t):
    T = _transform(np.array(rv) / 2.0, t)
    p = np.random.default_rng(1).uniform(-500, 500, (5, 3))
    back = T.inverse().apply(T.apply(p))
    np.testing.assert_allclose(back, p, atol=1e-9)
    assert T.inverse().name == "scan_from_beam"
    np.testing.assert_allclose((T @ T.inverse()).matrix, np.eye(4), atol=1e-12)


def test_compose_checks_frames():
    a = _transform((0, 10, 0), (1, 2, 3), "beam", "patient")
    b = _transform((5, 0, 0), (4, 5, 6), "patient", "scan")
    c = a @ b
    assert c.name == "beam_from_scan"
    p = np.array([[10.0, 20.0, 30.0]])
    np.testing.assert_allclose(c.apply(p), a.apply(b.apply(p)))
    with pytest.raises(InputError, match="cannot compose"):
        b @ a


def test_beam_angles_match_patient_motion_order():
    from spg.geometry.motion import PatientMotion

    T = RigidTransform.from_beam_angles(
        source="beam", target="beam", alpha_deg=20.0, beta_deg=-10.0, gamma_deg=5.0
    )
    m = PatientMotion(np.zeros(3), np.radians(20.0), np.radians(-10.0), np.radians(5.0))
    np.testing.assert_allclose(T.rotation, m.rotation, atol=1e-12)


def test_vectors_rotate_without_translation():
    T = _transform((0, 90, 0), (100, 0, 0))
    np.testing.assert_allclose(T.apply_vectors([[0.0, 0.0, 1.0]]), [[1.0, 0.0, 0.0]], atol=1e-12)


@pytest.mark.parametrize(
    "matrix, message",
    [
        (np.diag([1.0, 1.0, -1.0, 1.0]), "proper rotation"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "proper rotation"),
        (np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]]), "last row"),
    ],
)
def test_rejects_non_rigid(matrix, message):
    with pytest.raises(InputError, match=message):
        RigidTransform(source="scan", target="beam", matrix=matrix)


def test_rejects_bad_shape_and_names():
    with pytest.raises(ShapeError):
        RigidTransform(source="scan", target="beam", matrix=np.eye(3))
    with pytest.raises(InputError, match="frame name"):
        RigidTransform(source="scan", target="", matrix=np.eye(4))


def test_matrix_is_read_only():
    T = RigidTransform.identity(source="beam", target="beam")
    with pytest.raises(ValueError):
        T.matrix[0, 3] = 1.0
