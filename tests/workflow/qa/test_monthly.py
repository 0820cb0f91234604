"""Monthly QA: dynamic localisation, beam-hold latency, camera stability, and their defects."""

from __future__ import annotations

from dataclasses import replace

from spg.config.qa import QATolerances
from spg.sim.qa import FRAME_LATENCY_S, SLOW_RELAY_S
from spg.workflow.qa.types import Frequency, QAResult

from .conftest import FAST, by_name

#: The suite shares its cores with other work, and the simulated cameras render on them in real
#: time: a loaded host lengthens the measured latency (late frames queue in the simulated
#: grabber).  The healthy room is held to a limit a loaded host still meets; the default 100 ms
#: and the measured figures are in docs/BENCHMARKS.md (benchmarks/bench_qa.py), and the defects
#: below are held to the default.
LOADED_HOST = replace(FAST, latency_ms=300.0)


def test_monthly_passes_in_the_healthy_room(qa_bench):
    run = qa_bench().run(Frequency.MONTHLY, tolerances=LOADED_HOST)
    results = by_name(run)
    assert run.passed, [r for r in run.results if not r.passed]
    latency = results["beam-hold-latency"]
    assert isinstance(latency, QAResult) and latency.value is not None
    assert 0.0 < latency.value < 300.0
    assert "true crossing → relay contact open" in latency.detail
    dynamic = results["dynamic-localisation"]
    assert isinstance(dynamic, QAResult) and dynamic.value is not None
    assert dynamic.value < 0.5 and "3 moves" in dynamic.detail
    assert results["camera-stability"].value < 0.3  # type: ignore[attr-defined]


def test_an_overshooting_chair_fails_dynamic_localisation(qa_bench):
    run = qa_bench(["chair-overshoot"]).run(Frequency.MONTHLY, "dynamic-localisation")
    (result,) = run.results
    assert not result.passed and result.value is not None and result.value > 1.0


def test_frame_latency_fails_the_beam_hold_latency(qa_bench):
    # One crossing: its latency is the worst; the 150 ms are added to every crossing.
    run = qa_bench(["frame-latency"]).run(Frequency.MONTHLY, "beam-hold-latency")
    (result,) = run.results
    assert result.name == "beam-hold-latency" and not result.passed
    assert result.value is not None and result.value > 1000.0 * FRAME_LATENCY_S


def test_a_slow_relay_fails_the_beam_hold_latency(qa_bench):
    slow = QATolerances(latency_speeds_mm_s=(20.0,), latency_repeats=1)
    run = qa_bench(["slow-relay"]).run(Frequency.MONTHLY, "beam-hold-latency", tolerances=slow)
    (result,) = run.results
    assert not result.passed
    assert result.value is not None and result.value > 1000.0 * SLOW_RELAY_S


def test_a_bumped_camera_fails_camera_stability(qa_bench):
    run = qa_bench(["camera-bump"]).run(Frequency.MONTHLY, "camera-stability", tolerances=FAST)
    (result,) = run.results
    assert not result.passed and result.value is not None and result.value > 5.0
    assert result.detail.startswith("worst cam1")
