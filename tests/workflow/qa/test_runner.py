"""The QA registry, the recorded run and the result's own rules."""

from __future__ import annotations

import pytest

from spg.errors import InputError
from spg.workflow.qa.runner import TESTS, find_test, select_tests
from spg.workflow.qa.types import Frequency, QAResult


def test_every_frequency_has_its_tests_and_names_are_unique():
    names = [t.name for t in TESTS]
    assert len(set(names)) == len(names)
    assert [t.name for t in select_tests(Frequency.MONTHLY)] == [
        "dynamic-localisation",
        "beam-hold-latency",
        "camera-stability",
    ]
    assert {t.frequency for t in TESTS} == set(Frequency)


def test_unknown_or_misfiled_tests_are_refused_by_name():
    with pytest.raises(InputError, match=r"no QA test 'bogus'.*calibration-rmse"):
        find_test("bogus")
    with pytest.raises(InputError, match="'end-to-end' is one of the annual tests, not daily"):
        select_tests(Frequency.DAILY, ["end-to-end"])


def test_a_result_passes_only_within_its_tolerance():
    assert QAResult.judge("x", 0.4, 0.5, "mm", "").passed
    assert not QAResult.judge("x", 0.6, 0.5, "mm", "").passed
    nan = QAResult.judge("x", float("nan"), 0.5, "mm", "")
    assert not nan.passed and nan.value is None
    with pytest.raises(InputError, match="within its tolerance"):
        QAResult("x", True, 0.6, 0.5, "mm", "")
    assert QAResult.failed("x", 0.5, "mm", "why").to_json() == {
        "name": "x", "passed": False, "status": "failed", "value": None, "tolerance": 0.5,
        "unit": "mm", "detail": "why",
    }  # fmt: skip
    not_run = QAResult.not_run("x", "the operator declined to place the QA phantom")
    assert not not_run.passed and not_run.status == "not run" and not_run.value is None


def test_a_run_is_recorded_with_its_results_and_audited(qa_bench):
    bench = qa_bench()
    run = bench.run(Frequency.DAILY, "interlock")
    stored = bench.store.qa_run(run.run_id)
    assert stored.frequency == "daily" and stored.operator == "qa tester"
    assert stored.simulated and stored.passed == run.passed
    assert [r.name for r in stored.results] == ["interlock"]
    assert stored.results[0].value == pytest.approx(run.results[0].value)
    assert bench.store.verify().ok
    assert run.to_json()["tests"][0]["name"] == "interlock"
