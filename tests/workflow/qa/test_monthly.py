"""Monthly QA: dynamic localisation, beam-hold latency, camera stability, and their defects."""

from __future__ import annotations

from dataclasses import replace

import pytest

from spg.config.qa import QATolerances
from spg.sim.qa import FRAME_LATENCY_S, SLOW_RELAY_S
from spg.workflow.qa._measure import HOST_TOO_SLOW, ended_on_host, judge_latency
from spg.workflow.qa.types import Frequency, QAResult

from .conftest import FAST, by_name, not_judged, watch_host

#: The suite shares its cores with other work, and the simulated cameras render on them in real
#: time: a loaded host lengthens the measured latency (late frames queue in the simulated
#: grabber).  The healthy room is held to a limit a loaded host still meets; the default 100 ms
#: and the measured figures are in docs/BENCHMARKS.md (benchmarks/bench_qa.py), and the defects
#: below are held to the default.
LOADED_HOST = replace(FAST, latency_ms=300.0)


def test_monthly_passes_in_the_healthy_room(qa_bench):
    bench = qa_bench()
    host = watch_host(bench)
    run = bench.run(Frequency.MONTHLY, tolerances=LOADED_HOST)
    results = by_name(run)
    latency = results["beam-hold-latency"]
    assert isinstance(latency, QAResult)
    assert all(r.passed for r in run.results if r is not latency), run.results
    if not not_judged(latency, host):
        assert latency.passed and latency.value is not None, latency.detail
        assert 0.0 < latency.value < 300.0
        assert "true crossing → relay contact open" in latency.detail
    dynamic = results["dynamic-localisation"]
    assert isinstance(dynamic, QAResult) and dynamic.value is not None
    assert dynamic.value < 0.5 and "3 moves" in dynamic.detail
    assert results["camera-stability"].value < 0.3  # type: ignore[attr-defined]


def test_the_simulated_room_runs_the_qa_loop_with_its_scheduling(qa_bench):
    bench = qa_bench()
    request = bench.env.realtime.scheduling
    monitoring = bench.config.monitoring
    assert request is not None and request.policy == monitoring.scheduling
    assert request.priority == monitoring.priority


def test_an_overshooting_chair_fails_dynamic_localisation(qa_bench):
    run = qa_bench(["chair-overshoot"]).run(Frequency.MONTHLY, "dynamic-localisation")
    (result,) = run.results
    assert not result.passed and result.value is not None and result.value > 1.0


def test_frame_latency_fails_the_beam_hold_latency(qa_bench):
    # One crossing: its latency is the worst; the 150 ms are added to every crossing.
    bench = qa_bench(["frame-latency"])
    host = watch_host(bench)
    (result,) = bench.run(Frequency.MONTHLY, "beam-hold-latency").results
    assert result.name == "beam-hold-latency" and not result.passed
    if not not_judged(result, host):
        assert result.status == "failed", result.detail
        assert result.value is not None and result.value > 1000.0 * FRAME_LATENCY_S


def test_a_slow_relay_fails_the_beam_hold_latency(qa_bench):
    slow = QATolerances(latency_speeds_mm_s=(20.0,), latency_repeats=1)
    bench = qa_bench(["slow-relay"])
    host = watch_host(bench)
    (result,) = bench.run(Frequency.MONTHLY, "beam-hold-latency", tolerances=slow).results
    assert not result.passed
    if not not_judged(result, host):
        assert result.status == "failed", result.detail
        if result.value is None:  # the hold came first (the host): the relay still seen slow
            assert "still reads CLOSED after the OFF command" in result.detail, result.detail
        else:
            assert result.value > 1000.0 * SLOW_RELAY_S, result.detail


def test_a_bumped_camera_fails_camera_stability(qa_bench):
    run = qa_bench(["camera-bump"]).run(Frequency.MONTHLY, "camera-stability", tolerances=FAST)
    (result,) = run.results
    assert not result.passed and result.value is not None and result.value > 5.0
    assert result.detail.startswith("worst cam1")


# The decision on measured figures the test controls (the live tests above depend on the host).
@pytest.mark.parametrize(
    ("latencies", "faults", "host", "status", "value"),
    [
        ([40.0, 60.0], [], [], "passed", 60.0),
        ([40.0, 160.0], [], [], "failed", 160.0),
        ([40.0, 160.0], [], ["crossing 3: host too slow: 5 frame(s) dropped"], "failed", 160.0),
        ([40.0], ["crossing 2: the relay never opened"], ["crossing 3: …"], "failed", 40.0),
        ([40.0], [], ["crossing 2: host too slow: frame 3 is 278 ms old"], "not run", 40.0),
        ([], [], ["crossing 1: host too slow: heartbeat missed by 20 ms"], "not run", None),
        ([], [], [], "failed", None),
    ],
)
def test_the_latency_decision(latencies, faults, host, status, value):
    result = judge_latency("beam-hold-latency", latencies, faults, host, 100.0, "measured")
    assert (result.status, result.value) == (status, value), result.detail
    assert (HOST_TOO_SLOW in result.detail) is (status == "not run")
    for note in (*faults, *host):
        assert note in result.detail


def test_a_relay_fault_is_never_the_hosts_load():
    assert ended_on_host("camera rig: camera cam1: 5 frame(s) dropped between 10 and 16")
    assert ended_on_host("heartbeat missed by 12 ms (last beat 112 ms ago, limit 100 ms)")
    assert ended_on_host("the permit was refused: no heartbeat within 100 ms (last 133 ms ago)")
    assert not ended_on_host("the phantom moved 2.1 mm")
    assert not ended_on_host(
        "frame 3 is 278.4 ms old (limit 250.0 ms); relay modbus 127.0.0.1:1 unit 1 coil 0 still "
        "reads CLOSED after the OFF command — open the interlock chain by hand"
    )
