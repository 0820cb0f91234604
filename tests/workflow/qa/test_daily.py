"""Daily QA: each test passes in the healthy simulated room and fails on its defect."""

from __future__ import annotations

from spg.sim.qa import SLOW_RELAY_S
from spg.workflow.qa.types import Frequency, QAResult

from .conftest import by_name


def test_daily_passes_in_the_healthy_room(qa_bench):
    run = qa_bench().run(Frequency.DAILY)
    results = by_name(run)
    assert run.passed, run.results
    assert list(results) == [
        "calibration-rmse",
        "calibration-worst",
        "static-position",
        "static-rotation",
        "interlock",
    ]
    static = results["static-position"]
    assert isinstance(static, QAResult)
    assert static.unit == "mm" and static.value is not None and static.value < 0.5
    interlock = results["interlock"]
    assert isinstance(interlock, QAResult) and interlock.value is not None
    assert interlock.value < 50.0


def test_a_bumped_camera_fails_the_calibration_check(qa_bench):
    run = qa_bench(["camera-bump"]).run(
        Frequency.DAILY, "calibration-rmse", "calibration-worst", "interlock"
    )
    results = by_name(run)
    assert not results["calibration-rmse"].passed  # type: ignore[attr-defined]
    worst = results["calibration-worst"]
    assert isinstance(worst, QAResult) and not worst.passed
    assert worst.value is not None and worst.value > 2.0  # 0.2° at ~3 m: millimetres
    assert results["interlock"].passed  # type: ignore[attr-defined]
    assert run.failed == ("calibration-rmse", "calibration-worst")


def test_a_scaled_control_frame_fails_the_calibration_check(qa_bench):
    run = qa_bench(["scaled-control-frame"]).run(
        Frequency.DAILY, "calibration-rmse", "calibration-worst", "static-position"
    )
    assert run.failed == ("calibration-rmse", "calibration-worst")
    rmse = by_name(run)["calibration-rmse"]
    assert isinstance(rmse, QAResult) and rmse.value is not None and rmse.value > 0.5


def test_a_slow_relay_fails_the_interlock_test(qa_bench):
    run = qa_bench(["slow-relay"]).run(Frequency.DAILY, "interlock")
    (result,) = run.results
    assert result.name == "interlock" and not result.passed
    assert result.value is not None and result.value >= 1000.0 * SLOW_RELAY_S
    assert "still reads CLOSED" in result.detail


def test_without_calibrations_every_camera_test_fails_and_says_why(qa_bench):
    run = qa_bench(fresh=True).run(Frequency.DAILY)
    results = by_name(run)
    for name in ("calibration-rmse", "static-position"):
        result = results[name]
        assert isinstance(result, QAResult) and not result.passed and result.value is None
        assert "accepted calibration" in result.detail
    assert results["interlock"].passed  # type: ignore[attr-defined]
