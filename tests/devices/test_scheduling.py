"""OS scheduling of the permit path's threads: granted, refused (never raised), restored."""

from __future__ import annotations

import os
import threading

from spg.devices import scheduling
from spg.devices.scheduling import SchedulingRequest, apply_scheduling, restore, snapshot


def _refuse(*_args):
    raise PermissionError(1, "Operation not permitted")


def test_nothing_asked_changes_nothing():
    outcome = apply_scheduling(SchedulingRequest("none"))
    assert outcome.policy == "unchanged" and outcome.cpus is None and not outcome.degraded


def test_refused_real_time_falls_back_to_nice_then_says_so(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", _refuse, raising=False)
    calls = []
    monkeypatch.setattr(os, "setpriority", lambda *a: calls.append(a), raising=False)
    outcome = apply_scheduling(SchedulingRequest("fifo", 50, -7), [0, 123])
    assert outcome.policy == "nice -7" and outcome.degraded
    assert "SCHED_FIFO priority 50 not permitted" in outcome.notes[0]
    assert "running at nice -7 instead" in outcome.notes[0]
    assert [c[1:] for c in calls] == [(0, -7), (123, -7)]
    monkeypatch.setattr(os, "setpriority", _refuse, raising=False)
    outcome = apply_scheduling(SchedulingRequest("rr", 10, -3))
    assert outcome.policy == "unchanged"
    assert "SCHED_RR" in outcome.notes[0] and "running at normal priority" in outcome.notes[0]
    assert outcome.as_dict()["notes"] == list(outcome.notes)


def test_a_platform_without_the_calls_is_reported(monkeypatch):
    for name in ("sched_setscheduler", "setpriority", "sched_setaffinity"):
        monkeypatch.delattr(os, name, raising=False)
    outcome = apply_scheduling(SchedulingRequest("fifo", cpus=(0,)))
    assert outcome.policy == "unchanged" and len(outcome.notes) == 2
    assert "not offered by this platform" in outcome.notes[0]
    assert "CPU affinity is not offered" in outcome.notes[1]


def test_affinity_and_nice_are_per_thread_and_restored():
    result: dict[str, object] = {}

    def worker() -> None:
        me = threading.get_native_id()
        before = snapshot([me])
        cpu = min(os.sched_getaffinity(0))
        outcome = apply_scheduling(SchedulingRequest("nice", nice=5, cpus=(cpu,)))
        result["granted"] = (outcome.policy, outcome.cpus, outcome.notes)
        result["inside"] = (os.getpriority(os.PRIO_PROCESS, me), os.sched_getaffinity(0))
        restore(before)
        result["after"] = (os.getpriority(os.PRIO_PROCESS, me), os.sched_getaffinity(0))
        result["before"] = (before[0].nice, set(before[0].cpus or ()))

    main_affinity = os.sched_getaffinity(0)
    t = threading.Thread(target=worker)
    t.start()
    t.join()
    policy, cpus, notes = result["granted"]  # type: ignore[misc]
    assert policy == "nice 5" and notes == () and len(cpus) == 1
    assert result["inside"][0] == 5 and len(result["inside"][1]) == 1  # type: ignore[index]
    assert result["after"] == result["before"]
    assert os.sched_getaffinity(0) == main_affinity  # the other threads were not touched


def test_an_impossible_cpu_is_a_note_not_an_error():
    outcome = apply_scheduling(SchedulingRequest("none", cpus=(4095,)))
    if hasattr(os, "sched_setaffinity"):
        assert outcome.cpus is None and "4095" in outcome.notes[0]
    assert scheduling.SchedulingOutcome("x", None, 0).degraded is False


def test_realtime_cpus_only_once_real_time_is_granted(monkeypatch):
    # The console's own-CPU default: a loop refused real time stays free to move off a busy CPU.
    cpu = min(os.sched_getaffinity(0))
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: None, raising=False)
    pinned = []
    monkeypatch.setattr(os, "sched_setaffinity", lambda tid, c: pinned.append(c), raising=False)
    granted = apply_scheduling(SchedulingRequest("fifo", realtime_cpus=(cpu,)), [0, 7])
    assert granted.policy == "SCHED_FIFO" and granted.cpus == (cpu,) and not granted.degraded
    assert pinned == [{cpu}, {cpu}]
    pinned.clear()
    monkeypatch.setattr(os, "sched_setscheduler", _refuse, raising=False)
    monkeypatch.setattr(os, "setpriority", lambda *a: None, raising=False)
    refused = apply_scheduling(SchedulingRequest("fifo", realtime_cpus=(cpu,)))
    assert refused.policy == "nice -10" and refused.cpus is None and pinned == []
    nice = apply_scheduling(SchedulingRequest("nice", realtime_cpus=(cpu,)))
    assert nice.cpus is None and pinned == []
    named = apply_scheduling(SchedulingRequest("nice", cpus=(cpu,), realtime_cpus=(cpu + 1,)))
    assert named.cpus == (cpu,) and pinned == [{cpu}]  # the room's own CPUs win
