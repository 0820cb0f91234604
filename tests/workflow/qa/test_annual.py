"""Annual QA: the end-to-end hidden-target test and the interlock fault check."""

from __future__ import annotations

from spg.workflow.qa.annual import FAULTS
from spg.workflow.qa.environment import QAEnvironment
from spg.workflow.qa.runner import run_qa
from spg.workflow.qa.types import Frequency, QAResult

from .conftest import FAST, by_name


def test_annual_passes_in_the_healthy_room(qa_bench):
    bench = qa_bench()
    run = bench.run(Frequency.ANNUAL)
    results = by_name(run)
    assert run.passed, run.results
    faults = results["interlock-faults"]
    assert isinstance(faults, QAResult) and faults.value == 0.0
    assert f"{len(FAULTS)} of {len(FAULTS)} faults ended with the beam off" in faults.detail
    e2e = results["end-to-end"]
    assert isinstance(e2e, QAResult) and e2e.value is not None and e2e.value < 1.0
    assert "aligned" in e2e.detail
    # The full chain recorded itself: a positioning run, checks, and the audit verifies.
    record = bench.store.positioning(1)
    assert record.result is not None and record.result.outcome.value == "aligned"
    assert bench.store.verify().ok


def test_a_room_without_the_capabilities_says_what_is_missing(qa_bench):
    bench = qa_bench()
    run = run_qa(bench.ctx, QAEnvironment(), Frequency.ANNUAL, tolerances=FAST)
    for result in run.results:
        assert not result.passed and result.value is None
        assert "which this room does not offer" in result.detail
    assert "a fault-injection bench" in run.results[0].detail
    assert "a QA phantom with known truth" in run.results[1].detail
