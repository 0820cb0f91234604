"""Annual QA: the end-to-end hidden-target test and the interlock fault check."""

from __future__ import annotations

from spg.config import SimInterlockConfig
from spg.workflow.qa import annual, process_faults
from spg.workflow.qa.annual import FAULTS
from spg.workflow.qa.environment import QAEnvironment
from spg.workflow.qa.process_faults import PROCESS_FAULTS
from spg.workflow.qa.runner import run_qa
from spg.workflow.qa.types import Frequency, QAResult

from .conftest import FAST, by_name


def test_annual_passes_in_the_healthy_room(qa_bench, monkeypatch):
    bench = qa_bench()
    monkeypatch.setattr(annual, "PROCESS", ())  # their own test: they need a slower heartbeat
    # A heartbeat with room for a loaded test machine: a hold before the fault is injected makes
    # the check inconclusive (a failure), and a 100 ms heartbeat is missed under load.
    bench.sim.interlock_config = SimInterlockConfig(500.0, 500.0)
    run = bench.run(Frequency.ANNUAL)
    results = by_name(run)
    assert run.passed, results["interlock-faults"].detail
    faults = results["interlock-faults"]
    assert isinstance(faults, QAResult) and faults.value == 0.0
    assert f"{len(FAULTS)} of {len(FAULTS)} faults ended with the beam off" in faults.detail
    for fault in FAULTS:  # each one caught, in its frame or the next, and its reason shown
        assert f"{fault} pass (frame " in faults.detail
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
    assert "a QA phantom (room.toml [qa] phantom_plan" in run.results[1].detail


def test_a_fault_that_is_not_caught_fails_the_check_naming_it(qa_bench, monkeypatch):
    bench = qa_bench()
    bench.sim.interlock_config = SimInterlockConfig(500.0, 500.0)
    monkeypatch.setattr(annual, "FAULTS", ("lights-off", "camera-exception"))
    monkeypatch.setattr(annual, "PROCESS", ())
    faults = bench.env.faults_for("interlock-faults")
    monkeypatch.setattr(faults, "lights", lambda on: None)  # a bench whose lights never go off
    result = by_name(bench.run(Frequency.ANNUAL, "interlock-faults"))["interlock-faults"]
    assert isinstance(result, QAResult) and not result.passed and result.value == 1.0
    assert "1 of 2 faults ended with the beam off" in result.detail
    assert "FAILED: lights-off: not detected" in result.detail
    assert "camera-exception pass (frame 3: camera rig: QA fault bench" in result.detail


def test_the_process_level_faults_end_with_the_beam_off(qa_bench, monkeypatch):
    bench = qa_bench()
    # The monitoring processes start on a shared, loaded host: a heartbeat with room for it.
    bench.sim.interlock_config = SimInterlockConfig(1500.0, 1500.0)
    monkeypatch.setattr(annual, "FAULTS", ())
    result = by_name(bench.run(Frequency.ANNUAL, "interlock-faults"))["interlock-faults"]
    assert isinstance(result, QAResult) and result.passed, result.detail
    assert f"{len(PROCESS_FAULTS)} of {len(PROCESS_FAULTS)} faults ended" in result.detail
    for fault in PROCESS_FAULTS:
        assert f"{fault} pass" in result.detail
    assert bench.store.verify().ok  # the room's own records untouched and sound


def test_a_failed_write_that_goes_unnoticed_fails_the_check(qa_bench, monkeypatch):
    bench = qa_bench()
    bench.sim.interlock_config = SimInterlockConfig(500.0, 500.0)
    monkeypatch.setattr(annual, "FAULTS", ())
    monkeypatch.setattr(annual, "PROCESS", ("disk-full",))
    monkeypatch.setattr(process_faults, "_full_disk", lambda store, after: lambda: None)
    result = by_name(bench.run(Frequency.ANNUAL, "interlock-faults"))["interlock-faults"]
    assert isinstance(result, QAResult) and not result.passed and result.value == 1.0
    assert "FAILED: disk-full: the failed write went unnoticed" in result.detail
