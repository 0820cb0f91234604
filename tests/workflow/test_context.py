"""The workflow context and the session restored from the records (separate invocations)."""

from __future__ import annotations

import pytest

from spg.config import RoomConfig
from spg.config.room_model import room_for_config
from spg.errors import DeviceFault, InputError, StageRefused
from spg.room.chair import ChairAxes
from spg.workflow.calibration import calibrate_camera
from spg.workflow.context import (
    CameraSlot,
    WorkflowSettings,
    camera_from_record,
    configured_slots,
    restore_session,
)
from spg.workflow.session import Stage
from spg.workflow.system_check import run_system_check


def test_restored_session_follows_the_records(make_bench):
    bench = make_bench()
    slots = bench.ctx.cameras
    assert restore_session(bench.store, slots).missing_cameras() == ["cam1", "cam2", "cam3"]
    bench.calibrate()
    restored = restore_session(bench.store, slots)
    assert dict(restored.calibrations) == dict(bench.ctx.session.calibrations)
    restored.require(Stage.SYSTEM_CHECK)
    with pytest.raises(StageRefused, match="positioning needs a passed system check"):
        restored.require(Stage.POSITIONING)
    run_system_check(bench.ctx)
    again = bench.new_context()
    again.session.require(Stage.POSITIONING)
    # Positioning never carries over to a new invocation.
    with pytest.raises(StageRefused, match="monitoring needs a positioning"):
        again.session.require(Stage.MONITORING)


def test_failed_system_check_is_remembered(make_bench):
    bench = make_bench()
    bench.calibrate()
    bench.sim.chair_model.zero = ChairAxes(z_mm=4.0)
    assert not run_system_check(bench.ctx).passed
    restored = bench.new_context().session
    assert restored.needs_recalibration
    with pytest.raises(StageRefused, match="recalibration"):
        restored.require(Stage.POSITIONING)


def test_a_newer_calibration_lapses_the_recorded_checks(make_bench):
    bench = make_bench()
    bench.check_system()
    calibrate_camera(bench.ctx, 1, 2)
    restored = bench.new_context().session
    with pytest.raises(StageRefused, match="passed calibration check"):
        restored.require(Stage.SYSTEM_CHECK)


def test_camera_from_record_refuses_rejected_and_incomplete(make_bench):
    bench = make_bench()
    bench.calibrate()
    record = bench.ctx.calibration_record("cam1")
    camera = camera_from_record(record, bench.ctx.cameras[0].pixel)
    assert camera.pixel == bench.ctx.cameras[0].pixel
    rejected = bench.store.record_calibration(
        camera="cam1",
        station="1",
        point_ids=["1"],
        image_mm=[[0.0, 0.0]],
        residuals_mm=None,
        parameters={},
        std_devs={},
        sigma0_mm=None,
        dof=0,
        iterations=0,
        accepted=False,
        reason="test",
    )
    with pytest.raises(InputError, match="was rejected"):
        camera_from_record(bench.store.calibration(rejected), None)


def test_context_checks_its_cameras_and_settings(make_bench):
    bench = make_bench()
    ctx = bench.ctx
    with pytest.raises(InputError, match="no camera 'cam9'"):
        ctx.slot(name="cam9")
    with pytest.raises(InputError, match="distinct"):
        type(ctx)(
            cameras=[ctx.cameras[0], ctx.cameras[0]],
            rig=ctx.rig,
            chair=ctx.chair,
            store=ctx.store,
            survey=ctx.survey,
            nominal=ctx.nominal,
            calibration_dir=ctx.calibration_dir,
        )
    for bad in (
        {"positioning_mm": 0.0},
        {"aim_fraction": 1.5},
        {"min_control_points": 5},
        {"max_positioning_moves": 0},
        {"target_size_px": (5, 2)},
    ):
        with pytest.raises(InputError):
            WorkflowSettings(**bad)


def test_missing_camera_frame_is_a_device_fault(make_bench):
    bench = make_bench()
    real = bench.ctx.rig

    class OneCamera:
        cameras = ("cam1",)

        def grab(self):
            return (real.grab()[0],)

        def close(self):
            pass

    bench.ctx.rig = OneCamera()
    with pytest.raises(DeviceFault, match="no frame from cam2, cam3"):
        bench.ctx.grab()


def test_configured_slots_follow_the_configuration():
    config = RoomConfig()
    nominal = room_for_config(config).nominal_cameras()
    slots = configured_slots(config, nominal)
    assert slots == tuple(
        CameraSlot(c.name, c.channel, c.station, nominal[c.name].pixel) for c in config.cameras
    )
    assert [s.name for s in slots] == ["cam1", "cam2", "cam3"]
    assert [s.channel for s in slots] == [0, 1, 2]
