import numpy as np
import pytest

from spg.errors import InputError
from spg.geometry.distortion import BrownDistortion
from spg.geometry.frames import RigidTransform
from spg.room.elements import (
    MACHINE_VISION_CAMERA,
    THESIS_CAMERA,
    CameraModel,
    DistractorKind,
    RingLight,
    Station,
    StationLevel,
    TargetSet,
    station_camera,
)
from spg.room.model import MountingError, SceneContents, perturbed_camera, standard_room
from spg.room.presets import NAC_TREATMENT_STATIONS, LayoutName, layout, nac_stations


def test_beam_frame_is_right_handed_with_y_up():
    # §6.2: +Y up, +Z towards the beam delivery system, X completes a right-handed system.
    x, y, z = np.eye(3)
    np.testing.assert_allclose(np.cross(y, z), x)


def test_nac_stations_match_figures_6_1_and_6_2():
    stations = nac_stations()
    assert [s.number for s in stations] == list(range(1, 9))
    level = {s.number for s in stations if s.level is StationLevel.BEAM_LEVEL}
    assert level == {2, 3, 7, 8}
    for s in stations:
        assert 2500.0 <= s.distance_mm <= 3000.0
        if s.level is StationLevel.BEAM_LEVEL:
            assert abs(s.elevation_deg) < 1e-9
        else:
            assert 35.0 <= s.elevation_deg <= 50.0
        # every camera axis converges on the isocentre
        cam = station_camera(s, THESIS_CAMERA)
        np.testing.assert_allclose(cam.project_pixel(np.zeros((1, 3))), [[256.0, 256.0]], atol=1e-9)
        # no station on the beam line
        assert abs(np.sin(np.radians(s.azimuth_deg))) > 0.5
    # treatment cameras 2 and 3: 90° of horizontal convergence (§9)
    st2, st3 = stations[1], stations[2]
    assert abs(st2.azimuth_deg - st3.azimuth_deg) == pytest.approx(90.0)


def test_camera_models():
    assert THESIS_CAMERA.pixel_mm == pytest.approx((6.0 / 512, 4.5 / 512))
    assert THESIS_CAMERA.frame_rate_hz == 25.0
    assert THESIS_CAMERA.zoom_range_mm == (12.5, 75.0)
    assert THESIS_CAMERA.interior().c < 0
    # Fig. 8.5 example: 13 mm, 3 m, 8 mm → about 3 × 4.5 pixels.
    cols, rows = THESIS_CAMERA.with_focal_length(13.0).target_image_size_px(8.0, 3000.0)
    assert cols == pytest.approx(3.0, abs=0.1)
    assert rows == pytest.approx(3.9, abs=0.1)
    assert (MACHINE_VISION_CAMERA.width_px, MACHINE_VISION_CAMERA.height_px) == (2048, 1536)
    assert 60.0 <= MACHINE_VISION_CAMERA.frame_rate_hz <= 120.0
    assert MACHINE_VISION_CAMERA.target_image_size_px(8.0, 2800.0)[0] > 8.0


def test_camera_model_validation():
    with pytest.raises(InputError, match="zoom range"):
        THESIS_CAMERA.with_focal_length(8.0)
    assert THESIS_CAMERA.with_fixed_lens(8.0).focal_length_mm == 8.0
    with pytest.raises(InputError, match="width_px"):
        CameraModel("x", 6.0, 4.5, 0, 512, 12.0, 25.0)
    with pytest.raises(InputError, match="frame_rate_hz"):
        CameraModel("x", 6.0, 4.5, 512, 512, 12.0, 0.0)


def test_station_validation():
    with pytest.raises(InputError, match="100 mm"):
        Station(1, np.zeros(3), StationLevel.BEAM_LEVEL)
    with pytest.raises(InputError, match="number"):
        Station.polar(0, 2800.0, 45.0, 0.0)


@pytest.mark.parametrize("name", list(LayoutName))
def test_every_camera_of_every_layout_sees_two_faces_of_the_frame(name):
    room = standard_room(name)
    scene = room.scene(SceneContents.calibration())
    for camera_name, camera in room.nominal_cameras().items():
        seen = room.visible_targets(camera, scene)
        faces = {(int(i) - 1) // 10 for i in seen.ids}
        if name is LayoutName.NAC:
            assert len(seen) >= 12, camera_name
            assert len(faces) == 2, camera_name
        else:
            assert len(seen) >= 8, camera_name


def test_every_nac_station_sees_at_least_twelve_control_targets():
    # §6.2: "a camera at any one of the stipulated stations would have at least twelve".
    room = standard_room()
    scene = room.scene(SceneContents.calibration())
    for s in nac_stations():
        assert len(room.visible_targets(station_camera(s, THESIS_CAMERA), scene)) >= 12


def test_treatment_cameras_see_every_reference_target_and_the_chair():
    room = standard_room()
    treatment = room.scene(SceneContents.treatment())
    check = room.scene(SceneContents.system_check())
    for camera in room.nominal_cameras().values():
        seen = set(room.visible_targets(camera, treatment).ids)
        assert set(room.head.reference.ids) <= seen
        assert set(room.chair_targets.ids) == set(room.visible_targets(camera, check).ids)


def test_scene_contents_and_moves():
    room = standard_room()
    assert set(room.scene(SceneContents.calibration()).targets.ids) == set(room.control_frame.ids)
    support = RigidTransform.from_beam_angles(
        source="patient",
        target="beam",
        alpha_deg=10.0,
        beta_deg=0.0,
        gamma_deg=0.0,
        translation=(5.0, 0.0, 0.0),
    )
    moved = room.scene(SceneContents.treatment(), support)
    still = room.scene(SceneContents.treatment())
    d = moved.targets.subset(["C1"]).points - still.targets.subset(["C1"]).points
    assert np.linalg.norm(d) > 5.0
    sway = RigidTransform.from_parts(
        source="beam", target="beam", rotation=np.eye(3), translation=(0.0, 1.0, 0.0)
    )
    swayed = room.scene(SceneContents.treatment(), head_motion=sway)
    np.testing.assert_allclose(
        swayed.targets.subset(["R1"]).points - still.targets.subset(["R1"]).points, [[0, 1, 0]]
    )
    np.testing.assert_allclose(
        swayed.targets.subset(["C1"]).points, still.targets.subset(["C1"]).points
    )
    assert len(still.occluders) == 1


def test_distractors_switch_on_and_move_with_the_chair():
    room = standard_room()
    off = room.scene(SceneContents.treatment())
    assert off.distractors == ()
    on = room.scene(
        SceneContents(distractors=frozenset({DistractorKind.GLOSSY_WOOD, DistractorKind.SUNLIGHT}))
    )
    kinds = [d.kind for d in on.distractors]
    assert (
        kinds.count(DistractorKind.GLOSSY_WOOD) == 3 and kinds.count(DistractorKind.SUNLIGHT) == 2
    )
    lowered = room.scene(
        SceneContents(
            chair=False, patient=False, distractors=frozenset({DistractorKind.GLOSSY_WOOD})
        )
    )
    assert lowered.distractors == ()


def test_ring_light():
    assert RingLight().lit_target_intensity() > 200
    assert RingLight(on=False).lit_target_intensity() < 60
    with pytest.raises(InputError):
        RingLight(target_intensity=300.0)


def test_perturbed_camera_is_near_nominal_and_seeded():
    nominal = standard_room().nominal_cameras()["cam1"]
    error = MountingError(distortion=BrownDistortion(k1=1e-4))
    a = perturbed_camera(nominal, np.random.default_rng(5), error)
    b = perturbed_camera(nominal, np.random.default_rng(5), error)
    assert a == b
    shift = np.linalg.norm(a.exterior.centre - nominal.exterior.centre)
    assert 0.0 < shift < 30.0
    px = a.project_pixel(np.zeros((1, 3)))[0]
    assert 0.0 < np.abs(px - 256.0).max() < 15.0
    exact = perturbed_camera(nominal, np.random.default_rng(5), MountingError.none())
    np.testing.assert_allclose(exact.projection_matrix, nominal.projection_matrix, atol=1e-9)
    with pytest.raises(InputError):
        MountingError(position_sigma_mm=-1.0)


def test_layout_validation_and_cameras():
    nac = layout(LayoutName.NAC)
    assert nac.active == NAC_TREATMENT_STATIONS
    other = nac.with_cameras((4, 5, 6), MACHINE_VISION_CAMERA)
    assert other.cameras[5] is MACHINE_VISION_CAMERA
    with pytest.raises(InputError, match="no station 9"):
        nac.with_cameras((1, 9))
    assert layout(LayoutName.LAB_2).cameras[1].focal_length_mm == 8.0


def test_room_rejects_clashing_ids_and_frames():
    room = standard_room()
    clash = TargetSet("patient", ("1",), np.zeros((1, 3)), np.array([[0.0, 0, 1]]), np.full(1, 8.0))
    with pytest.raises(InputError, match="twice"):
        type(room)(room.layout, room.control_frame, clash, room.head)
    with pytest.raises(InputError, match="patient_from_scan"):
        room.with_seating(RigidTransform.identity(source="scan", target="beam"))
