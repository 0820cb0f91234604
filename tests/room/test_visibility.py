import numpy as np
import pytest

from spg.errors import InputError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.frames import RigidTransform
from spg.geometry.pixel import PixelGeometry
from spg.room.elements import TargetSet
from spg.room.visibility import Ellipsoid, incidence_deg, visible


def _camera(centre=(0.0, 0.0, 2000.0)):
    return Camera(
        Interior(c=-12.5),
        Exterior.look_at(centre, (0.0, 0.0, 0.0)),
        PixelGeometry.from_chip(6.0, 4.5, 512, 512),
    )


def _targets(points, normals):
    n = len(points)
    return TargetSet(
        "beam",
        tuple(str(i) for i in range(n)),
        np.array(points, float),
        np.array(normals, float),
        np.full(n, 8.0),
    )


def test_facing_and_oblique_targets():
    cam = _camera()
    t = _targets(
        [[0, 0, 0], [50, 0, 0], [0, 50, 0], [0, 0, 10]],
        [[0, 0, 1], [1, 0, 0.1], [0, 0, -1], [0, 1, 1]],
    )
    inc = incidence_deg(cam, t)
    assert inc[0] == pytest.approx(0.0, abs=1e-9)
    assert inc[3] == pytest.approx(45.0, abs=0.5)
    np.testing.assert_array_equal(visible(cam, t), [True, False, False, True])
    np.testing.assert_array_equal(
        visible(cam, t, max_incidence_deg=89.5), [True, True, False, True]
    )


def test_outside_the_image_and_behind_the_camera():
    cam = _camera()
    t = _targets([[2000, 0, 0], [0, 0, 3000]], [[0, 0, 1], [0, 0, -1]])
    np.testing.assert_array_equal(visible(cam, t), [False, False])


def test_ellipsoid_occludes_what_is_behind_it():
    cam = _camera()
    head = Ellipsoid("beam", (0.0, 0.0, 100.0), (80.0, 100.0, 90.0), np.eye(3))
    t = _targets([[0, 0, 0], [0, 0, 190], [200, 0, 0]], [[0, 0, 1], [0, 0, 1], [0, 0, 1]])
    np.testing.assert_array_equal(visible(cam, t, occluders=[head]), [False, True, True])


def test_surface_target_does_not_hide_itself():
    head = Ellipsoid("beam", (0.0, 0.0, 0.0), (80.0, 100.0, 90.0), np.eye(3))
    p, n = head.surface_point((0.0, 0.0, 1.0))
    np.testing.assert_allclose(p, [0, 0, 90])
    np.testing.assert_allclose(n, [0, 0, 1])
    assert not head.blocks(p[None], (0.0, 0.0, 2000.0))[0]
    assert head.blocks(p[None], (0.0, 0.0, -2000.0))[0]


def test_exit_point_and_transform():
    head = Ellipsoid("scan", (10.0, 0.0, 0.0), (80.0, 100.0, 90.0), np.eye(3))
    e = head.exit_point((10.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    np.testing.assert_allclose(e, [90.0, 0, 0])
    with pytest.raises(InputError, match="inside"):
        head.exit_point((500.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    T = RigidTransform.from_rotation_vector(
        source="scan", target="beam", rotvec_deg=(0, 90, 0), translation=(0, 0, 0)
    )
    moved = head.transformed(T)
    assert moved.frame == "beam"
    np.testing.assert_allclose(moved.centre, [0, 0, -10], atol=1e-12)
    with pytest.raises(InputError, match="cannot map"):
        moved.transformed(T)


def test_frames_must_match():
    cam = _camera()
    head = Ellipsoid("scan", (0.0, 0.0, 0.0), (80.0, 100.0, 90.0), np.eye(3))
    with pytest.raises(InputError, match="frame"):
        visible(cam, _targets([[0, 0, 0]], [[0, 0, 1]]), occluders=[head])


def test_bad_ellipsoid_rejected():
    with pytest.raises(InputError):
        Ellipsoid("beam", (0, 0, 0), (0.0, 1.0, 1.0), np.eye(3))
    with pytest.raises(InputError):
        Ellipsoid("beam", (0, 0, 0), (1.0, 1.0, 1.0), 2 * np.eye(3))
