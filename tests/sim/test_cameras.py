"""Simulated cameras: the room rendered, calibrated back, moved, distracted and faulted."""

import numpy as np
import pytest

from spg.devices.frame_guard import FaultKind, FrameFaultError, GuardSettings
from spg.devices.protocols import CameraRig
from spg.devices.rig import GuardedRig
from spg.errors import DeviceFault, InputError
from spg.geometry.dlt_calibration import calibrate_dlt
from spg.geometry.frames import RigidTransform
from spg.identify.predicted import identify_by_prediction, predict_pixels
from spg.imaging.detect import DetectOptions, detect
from spg.imaging.search import SizeGate
from spg.room.elements import MACHINE_VISION_CAMERA, DistractorKind
from spg.room.model import MountingError, SceneContents, standard_room
from spg.room.presets import LayoutName, layout
from spg.sim.camera_faults import CameraFault, CameraFaultKind, FaultyCameras
from spg.sim.cameras import SimulatedCameras, simulated_rig
from spg.sim.patient_motion import PatientMotionModel, SuddenMovement
from tests.devices.test_ordinary import in_raised_thread

OPTIONS = DetectOptions(threshold=40, gate=SizeGate(2, 2, 20, 20))


@pytest.fixture(scope="module")
def room():
    return standard_room()


@pytest.fixture(scope="module")
def calibration_grab(room):
    rig = simulated_rig(room, seed=11, contents=SceneContents.calibration())
    frames = rig.grab()
    return rig.source, frames


def _named_detections(camera, frame, targets):
    """Detect and name the targets by their positions predicted from the rendering camera."""
    assert camera.pixel is not None
    found = detect(frame.image, OPTIONS).targets.xy
    pred = predict_pixels(camera, camera.pixel, targets.points, targets.ids)
    named = identify_by_prediction(found, pred.pixel, pred.ids, gate_px=3.0)
    ids = [a.target_id for a in named.assignments]
    xy = np.array([found[a.detection] for a in named.assignments])
    return ids, xy


def test_rig_satisfies_the_protocol(room):
    rig = simulated_rig(room, seed=0)
    assert isinstance(rig, CameraRig)
    frames = rig.grab()
    assert [f.camera for f in frames] == ["cam1", "cam2", "cam3"]
    assert all(f.image.shape == (512, 512) and f.image.dtype == np.uint8 for f in frames)
    assert {f.frame_number for f in frames} == {0}
    assert {f.timestamp_s for f in frames} == {0.0}
    rig.close()
    with pytest.raises(DeviceFault, match="closed"):
        rig.grab()


def test_control_frame_calibrates_back_to_the_rendering_camera(room, calibration_grab):
    """Issue 5, done-when: the DLT of the core issue recovers the rendering camera."""
    source, frames = calibration_grab
    targets = room.control_frame.targets_beam()
    probe = np.random.default_rng(0).uniform(-300.0, 300.0, (200, 3))
    for frame in frames:
        camera = source.true_cameras[frame.camera]
        ids, xy = _named_detections(camera, frame, targets)
        assert len(ids) >= 12, frame.camera  # §6.2: at least twelve from every station
        control = targets.subset(ids).points
        assert camera.pixel is not None
        result = calibrate_dlt(control, camera.pixel.to_image_mm(xy), ids, pixel=camera.pixel)
        assert result.accepted, result.reason
        # Centring noise is a few hundredths of a pixel: σ̂0 of that order (0.01 px ≈ 0.1 µm).
        assert result.sigma0 < 0.15 * camera.pixel.sh
        assert result.camera is not None
        err = np.linalg.norm(
            result.camera.project_pixel(probe) - camera.project_pixel(probe), axis=1
        )
        assert err.max() < 0.25, frame.camera


def test_rendering_is_deterministic_for_a_seed(room):
    a = simulated_rig(room, seed=5).grab()
    b = simulated_rig(room, seed=5).grab()
    c = simulated_rig(room, seed=6).grab()
    for fa, fb, fc in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(fa.image, fb.image)
        assert not np.array_equal(fa.image, fc.image)


def test_nominal_cameras_without_mounting_error(room):
    source = SimulatedCameras(room, mounting_error=MountingError.none())
    for name, cam in room.nominal_cameras().items():
        np.testing.assert_allclose(
            source.true_cameras[name].projection_matrix, cam.projection_matrix, atol=1e-9
        )


def test_honest_frames_never_trip_the_guard(room):
    rig = simulated_rig(room, seed=2, motion=PatientMotionModel.breathing(0.2))
    for k in range(60):
        frames = rig.grab()
        assert frames[0].frame_number == k
        assert frames[0].timestamp_s == pytest.approx(k / 25.0)


def test_the_patient_and_the_chair_move_the_targets(room):
    support = [RigidTransform.identity(source="patient", target="beam")]
    move = SuddenMovement(at_s=0.1, translation_mm=np.array([0.0, 5.0, 0.0]), duration_s=0.04)
    rig = simulated_rig(
        room,
        seed=3,
        patient_pose=lambda: support[0],
        motion=PatientMotionModel(sudden=(move,)),
        mounting_error=MountingError.none(),
    )
    source = rig.source
    rig.grab()
    before = source.last
    assert before is not None
    for _ in range(5):
        rig.grab()
    after = source.last
    assert after is not None
    head_shift = after.beam_from_scan.translation - before.beam_from_scan.translation
    np.testing.assert_allclose(head_shift, [0.0, 5.0, 0.0], atol=1e-9)
    # In the image: a 5 mm lift moves the reference targets up by 5·f/(d·sv) ≈ 2.5 pixels.
    r_before = dict(zip(before.renders["cam2"].ids, before.renders["cam2"].ellipse_px, strict=True))
    r_after = dict(zip(after.renders["cam2"].ids, after.renders["cam2"].ellipse_px, strict=True))
    dy = r_after["R1"][1] - r_before["R1"][1]
    assert -3.0 < dy < -2.0
    np.testing.assert_allclose(r_after["C5"], r_before["C5"], atol=1e-9)  # chair did not move
    support[0] = RigidTransform.from_parts(
        source="patient", target="beam", rotation=np.eye(3), translation=(10.0, 0.0, 0.0)
    )
    rig.grab()
    moved = source.last
    assert moved is not None
    c5 = dict(zip(moved.renders["cam2"].ids, moved.renders["cam2"].ellipse_px, strict=True))["C5"]
    assert np.linalg.norm(c5 - r_before["C5"]) > 2.0  # 10 mm across at 45°: ~2.7 px


def test_pose_source_may_return_a_matrix(room):
    M = np.eye(4)
    M[:3, 3] = (0.0, -3.0, 0.0)
    source = SimulatedCameras(room, patient_pose=lambda: M)
    assert source.support_pose().translation[1] == -3.0
    bad = SimulatedCameras(
        room, patient_pose=lambda: RigidTransform.identity(source="scan", target="beam")
    )
    with pytest.raises(InputError, match="beam_from_patient"):
        bad.read()


def test_contents_change_what_is_rendered(room):
    rig = simulated_rig(room, seed=4, contents=SceneContents.system_check())
    rig.grab()
    assert rig.source.last is not None
    ids = set(rig.source.last.renders["cam1"].ids)
    assert ids == set(room.chair_targets.ids)
    rig.source.set_contents(SceneContents.treatment())
    rig.grab()
    ids = set(rig.source.last.renders["cam1"].ids)
    assert set(room.head.reference.ids) <= ids


def test_distractors_and_ring_lights(room):
    plain = simulated_rig(room, seed=8).grab()
    lit = SceneContents(
        distractors=frozenset({DistractorKind.SUNLIGHT, DistractorKind.GLOSSY_WOOD})
    )
    sunny = simulated_rig(room, seed=8, contents=lit).grab()
    bright_plain = [(f.image > 100).sum() for f in plain]
    bright_sunny = [(f.image > 100).sum() for f in sunny]
    assert sum(bright_sunny) > sum(bright_plain) + 2000  # a sunlit wall patch somewhere
    dark = simulated_rig(room, seed=8, contents=SceneContents(ring_lights=False)).grab()
    assert max(int(f.image.max()) for f in dark) < 70  # targets barely above the surround
    assert min(int(f.image.max()) for f in plain) > 120


def test_machine_vision_camera_renders_its_raster(room):
    mv = standard_room(room_layout=layout(LayoutName.NAC).with_cameras((2,), MACHINE_VISION_CAMERA))
    rig = simulated_rig(mv, seed=1)
    (frame,) = rig.grab()
    assert frame.image.shape == (1536, 2048)
    assert rig.source.frame_interval_s == pytest.approx(0.01)
    found = detect(frame.image, OPTIONS).targets.xy
    assert len(found) >= 8


def test_paced_clock_reports_frames_a_slow_consumer_missed(room):
    now = [100.0]
    slept = []

    def sleep(dt):
        slept.append(dt)
        now[0] += dt

    rig = simulated_rig(room, seed=1, clock=lambda: now[0], sleep=sleep)
    rig.grab()
    rig.grab()
    assert slept and slept[-1] == pytest.approx(0.04)
    now[0] += 0.25  # the consumer was busy for six frame periods
    with pytest.raises(FrameFaultError) as info:
        rig.grab()
    assert info.value.kinds == {FaultKind.DROPPED}


def _faulty(room, *faults):
    source = FaultyCameras(SimulatedCameras(room, seed=9), faults)
    return GuardedRig(source, GuardSettings(frame_interval_s=0.04))


@pytest.mark.parametrize(
    "fault, kinds",
    [
        (
            CameraFault(CameraFaultKind.DROP, "cam2", 2, count=2),
            {FaultKind.DROPPED, FaultKind.OUT_OF_SYNC},
        ),
        (
            CameraFault(CameraFaultKind.DUPLICATE, "cam1", 2),
            {FaultKind.DUPLICATED, FaultKind.OUT_OF_SYNC},
        ),
        (CameraFault(CameraFaultKind.FREEZE, "cam3", 2), {FaultKind.FROZEN}),
        (
            CameraFault(CameraFaultKind.FREEZE_CLOCK, "cam3", 2),
            {FaultKind.FROZEN, FaultKind.OUT_OF_SYNC},
        ),
        (CameraFault(CameraFaultKind.DESYNC, "cam1", 2, offset_s=0.015), {FaultKind.OUT_OF_SYNC}),
        (CameraFault(CameraFaultKind.MISSING, "cam2", 2), {FaultKind.MISSING}),
    ],
)
def test_injected_faults_are_reported_not_passed_on(room, fault, kinds):
    rig = _faulty(room, fault)
    rig.grab()
    rig.grab()
    with pytest.raises(FrameFaultError) as info:
        rig.grab()
    assert info.value.kinds == kinds
    assert fault.camera in str(info.value) or fault.kind is CameraFaultKind.MISSING


def test_camera_that_stops_raises_a_device_fault(room):
    rig = _faulty(room, CameraFault(CameraFaultKind.STOP, "cam3", 1))
    rig.grab()
    for _ in range(2):
        with pytest.raises(DeviceFault, match="cam3: no frame"):
            rig.grab()


def test_fault_schedule_validation(room):
    with pytest.raises(InputError, match="no camera"):
        FaultyCameras(SimulatedCameras(room), [CameraFault(CameraFaultKind.DROP, "cam9", 0)])
    with pytest.raises(InputError):
        CameraFault(CameraFaultKind.DROP, "cam1", -1)


def test_simulator_validation(room):
    with pytest.raises(InputError, match="cameras must be"):
        SimulatedCameras(room, true_cameras={"cam1": room.nominal_cameras()["cam1"]})
    with pytest.raises(InputError, match="frame_rate_hz"):
        SimulatedCameras(room, frame_rate_hz=0.0)
    with pytest.raises(InputError, match="camera_seeds"):
        SimulatedCameras(room, camera_seeds={"cam7": 1})


def test_lens_distortion_is_rendered_and_calibrated(room):
    """A lens with k1 bends the control frame's image; the DLT with k1 takes it out again."""
    from spg.geometry.distortion import BrownDistortion
    from spg.geometry.dlt import DistortionModel

    error = MountingError(distortion=BrownDistortion(k1=2e-3))
    rig = simulated_rig(room, seed=12, contents=SceneContents.calibration(), mounting_error=error)
    frame = rig.grab()[1]
    camera = rig.source.true_cameras["cam2"]
    assert camera.pixel is not None
    targets = room.control_frame.targets_beam()
    ids, xy = _named_detections(camera, frame, targets)
    control = targets.subset(ids).points
    image_mm = camera.pixel.to_image_mm(xy)
    plain = calibrate_dlt(control, image_mm, ids, pixel=camera.pixel)
    bent = calibrate_dlt(control, image_mm, ids, pixel=camera.pixel, distortion=DistortionModel.K1)
    assert bent.accepted, bent.reason
    assert bent.sigma0 < 0.3 * plain.sigma0
    assert bent.parameters["k1"] == pytest.approx(2e-3, rel=0.15)


def test_frames_are_the_same_wherever_they_render(room) -> None:
    # In the console's monitoring process a grab from a thread raised for real time renders on
    # the sensor's ordinary thread; without that, on the grabbing thread.
    a = SimulatedCameras(room, seed=11)
    b = SimulatedCameras(room, seed=11)
    b.render_at_ordinary_priority()
    inline = [a.read() for _ in range(2)]
    raised = in_raised_thread(lambda: [b.read() for _ in range(2)])
    assert b._sensor is not None and b._sensor.native_id is not None  # on the sensor's thread
    for fa, fb in zip(inline, raised, strict=True):
        for x, y in zip(fa, fb, strict=True):
            assert (x.camera, x.frame_number) == (y.camera, y.frame_number)
            np.testing.assert_array_equal(x.image, y.image)
    assert not np.array_equal(inline[0][0].image, inline[1][0].image)  # its own noise each
    a.close()
    b.close()
