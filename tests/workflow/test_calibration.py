"""Stage 1: camera calibration and the calibration check (§8.1, §9.1) in the simulated room."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import CalibrationRejected, InputError, StageRefused
from spg.formats.calibration import read_calibration
from spg.formats.stations import station_file
from spg.workflow.calibration import (
    PredictionSource,
    calibrate_camera,
    calibrate_from_capture,
    capture_control,
    check_calibrations,
    preview_calibration,
)
from spg.workflow.context import Survey, WorkflowSettings
from spg.workflow.session import Stage
from spg.workflow.system_check import run_system_check


def test_first_calibration_from_nominal_geometry_then_check(make_bench):
    """§8.1: each camera calibrated (first use: predicted from the nominal station), the
    parameter file written, the full result recorded; the check re-intersects the control."""
    bench = make_bench()
    ctx = bench.ctx
    for slot in ctx.cameras:
        preview = preview_calibration(ctx, slot.channel, slot.station)
        assert preview.source is PredictionSource.NOMINAL
        assert len(preview.prediction.ids) >= 12
        result = calibrate_camera(ctx, slot.channel, slot.station)
        assert result.accepted, result.reason
        assert result.points >= 12
        assert result.sigma0_mm < ctx.settings.sigma0_limit_mm
        assert result.parameter_file == station_file(ctx.calibration_dir, slot.station)
        assert read_calibration(result.parameter_file).camera.pixel == slot.pixel
        record = bench.store.calibration(result.calibration_id)
        assert (
            record.accepted and record.camera == slot.name and record.station == str(slot.station)
        )
        assert record.threshold == result.threshold and record.channel == slot.channel
        assert record.residuals_mm is not None and len(record.point_ids) == result.points
        assert ctx.session.calibrations[slot.name] == result.calibration_id
    check = check_calibrations(ctx)
    assert check.passed and len(check.targets) >= 12
    assert check.rmse_mm < 0.3 and check.max_mm <= check.limit_mm
    stored = bench.store.calibration_check(check.check_id)
    assert stored.passed and set(stored.calibration_ids) == set(ctx.session.current)
    np.testing.assert_allclose(stored.discrepancies_mm, check.discrepancies_mm)
    ctx.session.require(Stage.SYSTEM_CHECK)


def test_recalibration_predicts_from_the_parameter_file_and_keeps_the_threshold(make_bench):
    bench = make_bench()
    first = bench.calibrate().calibrations
    ctx = bench.ctx
    slot = ctx.cameras[1]
    preview = preview_calibration(ctx, slot.channel, slot.station)
    assert preview.source is PredictionSource.PREVIOUS
    assert preview.source_file == station_file(ctx.calibration_dir, slot.station)
    again = calibrate_camera(ctx, slot.channel, slot.station)
    assert again.accepted
    assert again.threshold == first[1].threshold  # §9.5: the camera's threshold is kept
    assert again.identification.missing == ()
    # A new calibration lapses the check made with the old one.
    with pytest.raises(StageRefused, match="passed calibration check"):
        ctx.session.require(Stage.SYSTEM_CHECK)


def test_wrong_station_is_obvious_and_rejected(make_bench):
    """§8.1.2: predictions from the wrong station do not fit; nothing is overwritten."""
    bench = make_bench()
    bench.calibrate()
    ctx = bench.ctx
    path = station_file(ctx.calibration_dir, 2)
    before = path.read_bytes()
    current = dict(ctx.session.calibrations)
    preview = preview_calibration(ctx, channel=0, station=2)  # cam1 sits on station 1
    captured = capture_control(ctx, preview)
    assert "wrong channel or station" in captured.warning
    ident = captured.identification
    assert len(ident.assignments) < 6
    for k, target in enumerate(("1", "2", "3")):  # the operator names a few by hand
        ident = ident.rename(k, target)
    result = calibrate_from_capture(ctx, captured, ident.confirm())
    assert not result.accepted
    assert "repeat the capture and identification" in result.reason
    record = bench.store.calibration(result.calibration_id)
    assert not record.accepted and record.reason == result.reason
    assert path.read_bytes() == before
    assert dict(ctx.session.calibrations) == current


def test_unconfirmed_identification_is_refused(make_bench):
    ctx = make_bench().ctx
    preview = preview_calibration(ctx, 0, 1)
    captured = capture_control(ctx, preview)
    with pytest.raises(StageRefused, match="confirm the identification"):
        calibrate_from_capture(ctx, captured)


def test_operator_swap_is_rejected_by_the_adjustment(make_bench):
    """§9.6 (i): an incorrect identification is picked up by the failure of the DLT."""
    bench = make_bench()
    ctx = bench.ctx
    preview = preview_calibration(ctx, 0, 1)
    captured = capture_control(ctx, preview)
    ident = captured.identification
    a, b = ident.assignments[0], ident.assignments[5]
    swapped = ident.rename(a.detection, b.target_id).rename(b.detection, a.target_id).confirm()
    result = calibrate_from_capture(ctx, captured, swapped)
    assert not result.accepted
    assert "sigma0" in result.reason and "exceeds the limit" in result.reason
    assert result.reason.count("repeat the image capture") == 1
    assert ctx.session.missing_cameras() == list(ctx.camera_names)
    actions = [a.action for a in bench.store.operator_actions()]
    assert "calibration: identification edited" in actions


def test_operator_eliminates_and_renames(make_bench):
    bench = make_bench()
    ctx = bench.ctx
    captured = capture_control(ctx, preview_calibration(ctx, 0, 1))
    ident = captured.identification
    dropped = ident.assignments[0]
    edited = ident.eliminate(dropped.detection).confirm()
    result = calibrate_from_capture(ctx, captured, edited)
    assert result.accepted
    assert dropped.target_id not in bench.store.calibration(result.calibration_id).point_ids
    # A name that is no control target is reported, not used.
    other = captured.identification.rename(dropped.detection, "NOT-A-TARGET").confirm()
    result = calibrate_from_capture(ctx, captured, other)
    assert result.accepted
    assert "NOT-A-TARGET" not in bench.store.calibration(result.calibration_id).point_ids


def test_too_few_targets_is_rejected_and_recorded(make_bench):
    bench = make_bench()
    ctx = bench.ctx
    captured = capture_control(ctx, preview_calibration(ctx, 0, 1))
    ident = captured.identification
    for a in ident.assignments[5:]:
        ident = ident.eliminate(a.detection)
    result = calibrate_from_capture(ctx, captured, ident.confirm())
    assert not result.accepted and "only 5 control targets" in result.reason
    assert not bench.store.calibration(result.calibration_id).accepted


def test_failed_calibration_check_blocks_the_system_check(make_bench):
    bench = make_bench(settings=WorkflowSettings(calibration_check_mm=1e-4))
    ctx = bench.ctx
    for slot in ctx.cameras:
        assert calibrate_camera(ctx, slot.channel, slot.station).accepted
    check = check_calibrations(ctx)
    assert not check.passed and check.max_mm > check.limit_mm
    assert not bench.store.calibration_check(check.check_id).passed
    with pytest.raises(StageRefused, match="system check needs a passed calibration check"):
        run_system_check(ctx)


def test_check_refused_before_every_camera_is_calibrated(make_bench):
    ctx = make_bench().ctx
    assert calibrate_camera(ctx, 0, 1).accepted
    with pytest.raises(StageRefused, match=r"camera\(s\) cam2, cam3"):
        check_calibrations(ctx)


def test_check_needs_common_targets(make_bench):
    bench = make_bench()
    bench.calibrate()
    ctx = bench.ctx
    far = Survey(ctx.survey.control.subset(ctx.survey.control.ids[:3]), ctx.survey.chair_zero)
    ctx.survey = far
    with pytest.raises(CalibrationRejected, match="at least 6 control targets"):
        check_calibrations(ctx)


def test_unknown_channel_and_station(make_bench):
    ctx = make_bench().ctx
    with pytest.raises(InputError, match="no channel 7"):
        preview_calibration(ctx, 7, 1)
    with pytest.raises(InputError, match="station 8 has no parameter file"):
        preview_calibration(ctx, 0, 8)
