"""The daily-QA gate in the stages themselves: positioning is refused in a configured room."""

from __future__ import annotations

import pytest

from spg.errors import StageRefused
from spg.workflow.calibration_check import check_calibrations
from spg.workflow.positioning import position_patient
from spg.workflow.qa.types import Frequency
from spg.workflow.references import identify_references
from spg.workflow.system_check import run_system_check


def test_positioning_is_refused_after_a_failed_daily_qa_until_acknowledged(qa_bench):
    bench = qa_bench(["slow-relay"])
    failed = bench.run(Frequency.DAILY, "interlock")
    assert not failed.passed
    ctx = bench.ctx
    assert check_calibrations(ctx).passed and run_system_check(ctx).passed
    plan = bench.sim.plan
    ident = identify_references(ctx, plan).confirm()
    ctx.qa_required = True  # as in a configured room (ConfiguredRoom.context)
    with pytest.raises(StageRefused, match=f"positioning refused: daily QA run {failed.run_id}"):
        position_patient(ctx, plan, ident)
    bench.store.acknowledge_qa(failed.run_id, physicist="A. Physicist", reason="relay replaced")
    assert position_patient(ctx, plan, ident).aligned
