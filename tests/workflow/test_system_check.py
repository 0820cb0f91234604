"""Stage 2: the system check at chair zero (§8.3) and the lock it puts on positioning."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from spg.errors import StageRefused
from spg.geometry.camera import Exterior
from spg.geometry.frames import RigidTransform
from spg.room.chair import ChairAxes
from spg.workflow.context import Survey
from spg.workflow.references import identify_references
from spg.workflow.session import Stage
from spg.workflow.system_check import run_system_check


def test_passes_and_records_the_chair_exchange(make_bench):
    bench = make_bench()
    bench.calibrate()
    check = run_system_check(bench.ctx)
    assert check.passed and check.reason == ""
    assert check.targets == bench.ctx.survey.chair_zero.ids
    assert check.max_discrepancy_mm < 0.5
    assert check.chair_axes == bench.sim.chair_model.zero
    for ident in check.identifications.values():
        assert ident.missing == ()
    stored = bench.store.system_check(check.check_id)
    assert stored.passed and stored.reason is None
    assert stored.targets == check.targets
    (exchange,) = bench.store.chair_exchanges()
    assert exchange.sent.startswith("$ZERO ") and exchange.received.startswith("$DONE ")
    assert exchange.status == "ok"
    bench.ctx.session.require(Stage.POSITIONING)


def test_refused_without_a_passed_calibration_check(make_bench):
    bench = make_bench()
    with pytest.raises(StageRefused, match="accepted calibration of camera"):
        run_system_check(bench.ctx)
    assert bench.store.chair_exchanges() == ()


def test_chair_not_at_its_zero_fails_and_demands_recalibration(make_bench):
    """§8.3 (viii): the chair computer lost track of its position."""
    bench = make_bench()
    bench.calibrate()
    bench.sim.chair_model.zero = ChairAxes(x_mm=3.0)  # the controller's zero has drifted
    check = run_system_check(bench.ctx)
    assert not check.passed
    assert "recalibrate the cameras and re-initialise the chair" in check.reason
    assert check.max_discrepancy_mm > check.limit_mm
    stored = bench.store.system_check(check.check_id)
    assert not stored.passed and stored.reason == check.reason
    ctx = bench.ctx
    with pytest.raises(StageRefused, match="positioning needs a recalibration"):
        identify_references(ctx, bench.sim.plan)
    with pytest.raises(StageRefused, match="recalibration"):
        ctx.session.require(Stage.MONITORING)
    # Recalibrating lifts the lock (the check must then be repeated).
    bench.sim.chair_model.zero = ChairAxes()
    bench.calibrate()
    assert run_system_check(ctx).passed


def test_a_moved_camera_fails_the_check(make_bench):
    """§8.3 (i): the DLT parameters no longer reflect the camera's true position."""
    bench = make_bench()
    bench.calibrate()
    cameras = bench.sim.cameras
    name = bench.ctx.camera_names[0]
    true = cameras.true_cameras[name]
    knocked = Exterior.from_matrix(
        true.exterior.centre + np.array([3.0, -2.0, 0.0]), true.exterior.rotation
    )
    cameras.true_cameras[name] = replace(true, exterior=knocked)
    cameras.close()  # drop the prepared backgrounds of the old camera
    check = run_system_check(bench.ctx)
    assert not check.passed


def test_chair_targets_not_found_fail_with_a_reason(make_bench):
    """Nothing where the survey says: no target found; the record says why (no discrepancy)."""
    bench = make_bench()
    bench.calibrate()
    ctx = bench.ctx
    shift = RigidTransform.from_parts(
        source="beam", target="beam", rotation=np.eye(3), translation=[200.0, 0.0, 0.0]
    )
    ctx.survey = Survey(ctx.survey.control, ctx.survey.chair_zero.transformed(shift))
    check = run_system_check(ctx)
    assert not check.passed and check.targets == ()
    assert "only 0 of 6 chair targets were found" in check.reason
    stored = bench.store.system_check(check.check_id)
    assert not stored.passed and stored.max_mm == 0.0 and "only 0 of 6" in stored.reason
