"""The operator in the loop: the stages ask through one interface; a "no" stops the stage."""

from __future__ import annotations

import pytest

from spg.errors import StageRefused
from spg.store import PositioningOutcome
from spg.workflow.calibration import calibrate_room
from spg.workflow.operator import Ask, Unattended
from spg.workflow.positioning import identify_and_position, position_patient
from spg.workflow.references import identify_references


class Recording:
    """An operator who answers from a script and remembers what they were asked."""

    def __init__(self, refuse: Ask | None = None) -> None:
        self.refuse = refuse
        self.asked: list[Ask] = []

    def ask(self, question: Ask, detail: str) -> bool:
        assert detail  # every question says what it is about
        self.asked.append(question)
        return question is not self.refuse


def test_unattended_answers_yes() -> None:
    assert all(Unattended().ask(q, "x") for q in Ask)
    assert {q for q in Ask if q.is_confirmation} == {
        Ask.CONFIRM_IDENTIFICATION,
        Ask.CONFIRM_MOVE,
        Ask.CONFIRM_QA_TRAJECTORY,
        Ask.CONFIRM_QA_CROSSINGS,
    }


def test_the_stages_ask_in_the_order_of_the_procedure(make_bench):
    bench = make_bench()
    operator = Recording()
    bench.ctx.asks = operator
    assert calibrate_room(bench.ctx).ok
    assert operator.asked == [Ask.MOUNT_CONTROL_FRAME, Ask.REMOVE_CONTROL_FRAME]
    bench.check_system()
    operator.asked.clear()
    _ident, result = identify_and_position(bench.ctx, bench.sim.plan, confirmed=False)
    assert result is not None and result.aligned
    moves = len(result.iterations) - 1
    assert (
        operator.asked
        == [Ask.SEAT_PATIENT, Ask.CONFIRM_IDENTIFICATION] + [Ask.CONFIRM_MOVE] * moves
    )
    answers = [a for a in bench.store.operator_actions() if a.action.startswith("asked: ")]
    # two calibrations (each: mount, remove), then seat, identification and the moves
    assert len(answers) == 2 * 2 + 2 + moves and all(a.detail["answer"] == "yes" for a in answers)


def test_declining_the_control_frame_stops_the_calibration(make_bench):
    bench = make_bench()
    bench.ctx.asks = Recording(refuse=Ask.MOUNT_CONTROL_FRAME)
    with pytest.raises(StageRefused, match="the operator declined to mount the control frame"):
        calibrate_room(bench.ctx)
    assert bench.store.calibrations() == ()
    (answer,) = bench.store.operator_actions()
    assert answer.detail["answer"] == "no"


def test_declining_a_chair_move_aborts_the_positioning(make_bench):
    bench = make_bench()
    bench.check_system()
    before = bench.sim.chair_model.axes
    bench.ctx.asks = Recording(refuse=Ask.CONFIRM_MOVE)
    ident = identify_references(bench.ctx, bench.sim.plan).confirm()
    with pytest.raises(StageRefused, match="declined to confirm the chair move: determination 1"):
        position_patient(bench.ctx, bench.sim.plan, ident)
    assert bench.sim.chair_model.axes == before  # nothing moved
    (run,) = bench.store.fractions()[0].deliveries
    stored = bench.store.positioning(run.positioning_run_id)
    assert stored.result is not None and stored.result.outcome is PositioningOutcome.ABORTED
    assert "declined" in (stored.result.reason or "")
    assert bench.store.verify().ok


def test_an_unconfirmed_identification_is_shown_not_positioned(make_bench):
    bench = make_bench()
    bench.check_system()
    bench.ctx.asks = Recording(refuse=Ask.CONFIRM_IDENTIFICATION)
    ident, result = identify_and_position(bench.ctx, bench.sim.plan, confirmed=False)
    assert ident.ok and result is None
