"""Stage 3: identification of the reference targets and positioning (§8.4), and its refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spg.errors import DeviceFault, InputError, StageRefused
from spg.geometry.iec61217 import motion_from_table_top
from spg.sim.chair import ChairFault
from spg.store import PositioningOutcome
from spg.workflow.context import WorkflowSettings
from spg.workflow.positioning import identify_and_position, position_patient
from spg.workflow.references import IdentificationMode, identify_references
from spg.workflow.session import Stage


def _naming(ident, swap=None, cameras=None):
    """The operator's naming from a proposal, optionally with two ids swapped."""
    out = {}
    for cam in ident.cameras:
        names = {}
        for target, detection in zip(ident.ids, ident.detections[cam], strict=True):
            if detection is None:
                continue
            if swap and (cameras is None or cam in cameras) and target in swap:
                target = swap[1] if target == swap[0] else swap[0]
            names[detection] = target
        out[cam] = names
    return out


def test_automatic_identification_and_alignment(make_bench):
    bench = make_bench(seed=2)
    bench.check_system()
    ctx, sim = bench.ctx, bench.sim
    ident = identify_references(ctx, sim.plan)
    assert ident.mode is IdentificationMode.AUTOMATIC and ident.ok
    assert set(ident.ids) == set(sim.plan.reference_ids)  # all eight seen at chair zero
    truth = sim.true_points_beam(sim.room.head.reference.subset(ident.ids).points)
    assert np.abs(ident.points_beam_mm - truth).max() < 0.5
    with pytest.raises(StageRefused, match="confirm the identification"):
        position_patient(ctx, sim.plan, ident)
    with pytest.raises(StageRefused, match="monitoring needs a positioning"):
        ctx.session.require(Stage.MONITORING)

    result = position_patient(ctx, sim.plan, ident.confirm())
    assert result.aligned and result.reason == ""
    assert 2 <= len(result.iterations) <= ctx.settings.max_positioning_moves + 1
    first, last = result.iterations[0], result.iterations[-1]
    assert first.move is not None and last.move is None
    assert last.tumour_error_mm <= ctx.settings.aim_fraction * ctx.settings.positioning_mm
    tumour_error, axis_error = sim.true_alignment_error(result.entry_id)
    assert tumour_error <= 0.5 and axis_error <= 0.5
    assert result.collimator_deg is not None and abs(result.collimator_deg) < 45
    assert result.image_px.shape == (3, len(last.ids), 2)
    ctx.session.require(Stage.MONITORING, str(result.plan_id))

    stored = bench.store.positioning(result.run_id)
    assert stored.result is not None and stored.result.outcome is PositioningOutcome.ALIGNED
    assert stored.result.iterations == len(result.iterations)
    assert stored.result.collimator_deg == pytest.approx(result.collimator_deg)
    assert [i.number for i in stored.iterations] == [it.number for it in result.iterations]
    move = stored.iterations[0]
    assert move.move_translation_mm is not None
    assert move.move_alpha_deg == pytest.approx(math.degrees(first.alignment.alpha))
    # the same move in IEC 61217 table-top terms is on record and inverts to the motion
    iec = move.move_iec61217
    assert iec is not None and iec["beam_line_gantry_deg"] == 90.0
    assert iec == pytest.approx({**first.iec61217.degrees(), "beam_line_gantry_deg": 90.0})
    M = motion_from_table_top(first.iec61217)
    np.testing.assert_allclose(M, first.alignment.motion.as_matrix(), atol=1e-9)
    assert stored.iterations[-1].move_iec61217 is None
    exchanges = bench.store.chair_exchanges(positioning_run_id=result.run_id)
    assert len(exchanges) == len(result.iterations) - 1
    assert all(e.sent.startswith("$MOVE ") and e.received.startswith("$DONE ") for e in exchanges)
    plan = bench.store.plan(stored.plan_id)
    assert {p.name for p in plan.points} >= {"T", "T2", "E1", *sim.plan.reference_ids}
    assert bench.store.verify().ok


def test_operator_naming_positions_the_patient(make_bench):
    bench = make_bench(seed=3)
    bench.check_system()
    ctx, plan = bench.ctx, bench.sim.plan
    proposal = identify_references(ctx, plan)
    ident = identify_references(ctx, plan, operator_ids=_naming(proposal))
    assert ident.mode is IdentificationMode.OPERATOR
    assert ident.ids == proposal.ids
    result = position_patient(ctx, plan, ident.confirm())
    assert result.aligned


def test_swapped_ids_are_caught_by_the_transform(make_bench):
    """§8.4.2: "if an incorrect target identification occurred … very poor residuals"."""
    bench = make_bench(seed=4)
    bench.check_system()
    ctx, plan = bench.ctx, bench.sim.plan
    proposal = identify_references(ctx, plan)
    swapped = identify_references(ctx, plan, operator_ids=_naming(proposal, swap=("R1", "R5")))
    result = position_patient(ctx, plan, swapped.confirm())
    assert result.outcome is PositioningOutcome.FAILED
    assert "misidentification" in result.reason
    assert "R1" in result.reason or "R5" in result.reason
    assert result.iterations == ()
    stored = bench.store.positioning(result.run_id)
    assert stored.result is not None and stored.result.outcome is PositioningOutcome.FAILED
    assert bench.store.chair_exchanges(positioning_run_id=result.run_id) == ()
    with pytest.raises(StageRefused, match="monitoring needs a positioning within tolerance"):
        ctx.session.require(Stage.MONITORING)


def test_ids_swapped_in_one_camera_only_make_rays_miss(make_bench):
    bench = make_bench(seed=4)
    bench.check_system()
    ctx, plan = bench.ctx, bench.sim.plan
    proposal = identify_references(ctx, plan)
    naming = _naming(proposal, swap=("R2", "R4"), cameras={"cam2"})
    result = position_patient(
        ctx, plan, identify_references(ctx, plan, operator_ids=naming).confirm()
    )
    assert result.outcome is PositioningOutcome.FAILED
    assert "do not meet" in result.reason and ("R2" in result.reason or "R4" in result.reason)


def test_bad_operator_naming_is_refused(make_bench):
    bench = make_bench()
    bench.check_system()
    ctx, plan = bench.ctx, bench.sim.plan
    with pytest.raises(InputError, match="not a reference target"):
        identify_references(ctx, plan, operator_ids={"cam1": {0: "X9"}})
    with pytest.raises(InputError, match="no camera cam9"):
        identify_references(ctx, plan, operator_ids={"cam9": {0: "R1"}})
    with pytest.raises(InputError, match="has no detection 999"):
        identify_references(ctx, plan, operator_ids={"cam1": {999: "R1"}})
    with pytest.raises(InputError, match="is given to detections"):
        identify_references(ctx, plan, operator_ids={"cam1": {0: "R1", 1: "R1"}})
    with pytest.raises(InputError, match="no entry point 'E9'"):
        identify_and_position(ctx, plan, confirmed=True, entry_id="E9")


def test_positioning_refused_before_the_system_check(make_bench):
    bench = make_bench()
    bench.calibrate()
    ctx = bench.ctx
    ids = ", ".join(str(i) for i in sorted(ctx.session.current))
    with pytest.raises(
        StageRefused, match=f"positioning needs a passed system check for calibrations {ids}"
    ):
        identify_references(ctx, bench.sim.plan)


def test_unconfirmed_command_line_form_does_not_move_the_chair(make_bench):
    bench = make_bench()
    bench.check_system()
    before = bench.sim.chair_model.axes
    ident, result = identify_and_position(bench.ctx, bench.sim.plan, confirmed=False)
    assert ident.ok and result is None
    assert bench.sim.chair_model.axes == before


def test_gives_up_after_the_last_move(make_bench):
    settings = WorkflowSettings(
        positioning_mm=0.001, positioning_deg=0.001, max_positioning_moves=2
    )
    bench = make_bench(settings=settings)
    bench.check_system()
    ctx = bench.ctx
    result = position_patient(
        ctx, bench.sim.plan, identify_references(ctx, bench.sim.plan).confirm()
    )
    assert result.outcome is PositioningOutcome.MAX_ITERATIONS
    assert "after 2 moves" in result.reason and len(result.iterations) == 3
    assert (
        bench.store.positioning(result.run_id).result.outcome is PositioningOutcome.MAX_ITERATIONS
    )
    with pytest.raises(StageRefused, match="monitoring needs"):
        ctx.session.require(Stage.MONITORING)


def test_chair_fault_aborts_the_run(make_bench):
    bench = make_bench()
    bench.check_system()
    ctx = bench.ctx
    ident = identify_references(ctx, bench.sim.plan).confirm()
    bench.sim.chair_model.inject(ChairFault.DRIVE)
    with pytest.raises(DeviceFault, match="E_DRIVE"):
        position_patient(ctx, bench.sim.plan, ident)
    (run_id,) = {
        e.positioning_run_id for e in bench.store.chair_exchanges() if e.positioning_run_id
    }
    stored = bench.store.positioning(run_id)
    assert stored.result is not None and stored.result.outcome is PositioningOutcome.ABORTED
    (exchange,) = bench.store.chair_exchanges(positioning_run_id=run_id)
    assert exchange.status.startswith("refused") and "E_DRIVE" in exchange.received
    with pytest.raises(StageRefused, match="monitoring needs"):
        ctx.session.require(Stage.MONITORING)
    assert bench.store.verify().ok
