"""Monitoring in the simulated treatment room: rendered frames from the room's cameras, the rig's
frame guard, the heartbeat interlock on a simulated relay, and the patient's breathing sway and
sudden movement.  The issue's figures: no false holds, and the beam off no later than one frame
after the true displacement exceeds the tolerance (and never before tolerance − noise)."""

from __future__ import annotations

import numpy as np
import pytest

from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import PermitState
from spg.room.elements import MACHINE_VISION_CAMERA, THESIS_CAMERA, CameraModel
from spg.sim.patient_motion import PatientMotionModel, SuddenMovement
from spg.sim.relay import RelayModule, SimulatedRelay
from spg.sim.truth import SimulatorTruth
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.run import MonitoringSettings, run_monitoring
from tests.workflow._sim_scene import positioned_scene


def monitor(model: CameraModel, seed: int, motion: PatientMotionModel, beam_on_s: float):
    scene = positioned_scene(model, seed)
    rig, sim, cameras, pose = scene.rig, scene.sim, scene.cameras, scene.pose
    reference, thresholds, head = scene.reference, scene.thresholds, scene.room.head
    sim.set_motion(motion)
    rig.guard.reset()
    truth = SimulatorTruth(
        sim, np.vstack([head.reference.points, head.tumour, head.entries["E1"]]), pose
    )
    interlock = HeartbeatInterlock(SimulatedRelay(RelayModule(0.5)), heartbeat_timeout_s=0.5)
    try:
        summary = run_monitoring(
            rig,
            interlock,
            cameras,
            reference,
            thresholds,
            permit_reason="simulated treatment",
            settings=MonitoringSettings(frame_interval_s=sim.frame_interval_s, beam_on_s=beam_on_s),
            truth=truth,
        )
        assert interlock.state is not PermitState.ON
    finally:
        interlock.close()
    return summary


def sudden(seed: int, after_s: tuple[float, float] = (1.0, 2.5)) -> PatientMotionModel:
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    move = SuddenMovement(
        at_s=float(rng.uniform(*after_s)),
        translation_mm=3.5 * direction,
        rotation_deg=rng.normal(0.0, 1.0, 3),
        duration_s=0.3,
    )
    return PatientMotionModel.breathing(0.2, phase_rad=float(rng.uniform(0, 6.28))).with_sudden(
        move
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sudden_movement_is_caught_within_one_frame(seed):
    s = monitor(THESIS_CAMERA, seed, sudden(seed), beam_on_s=6.0)
    assert s.end is MonitoringEnd.MOVEMENT
    assert s.false_holds == 0
    assert s.movement_frame is not None and s.beam_off_frame is not None
    assert s.reaction_frames <= 1
    assert len(s.monitored) >= 3
    # With the 512-pixel thesis cameras neighbouring targets are a few pixels apart and only
    # three to five targets have windows of their own; the tumour and entry points, ~100 mm
    # from them, are then extrapolated with up to ~1 mm of noise (0.1 mm with six targets and
    # the machine-vision cameras, below).
    assert s.max_true_error_mm is not None
    assert s.max_true_error_mm < (0.3 if len(s.monitored) >= 5 else 1.2)


def test_breathing_sway_gives_no_hold():
    s = monitor(THESIS_CAMERA, 5, PatientMotionModel.breathing(0.3), beam_on_s=3.0)
    assert s.end is MonitoringEnd.DOSE_COMPLETE
    assert s.false_holds == 0 and s.fault is None
    assert s.frames == 76  # 25 fps for 3 s, both ends


@pytest.mark.slow
def test_machine_vision_cameras_monitor_more_targets():
    # 2048 × 1536 at 100 frames/s: the movement within the first second keeps the test short.
    s = monitor(MACHINE_VISION_CAMERA, 3, sudden(3, (0.3, 0.6)), beam_on_s=2.0)
    assert s.end is MonitoringEnd.MOVEMENT and s.false_holds == 0
    assert s.reaction_frames <= 1
    assert len(s.monitored) >= 6
    assert s.max_true_error_mm < 0.1
