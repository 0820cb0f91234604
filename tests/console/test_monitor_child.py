"""The console's monitoring process: the loop's real-time settings (monitor_child.loop_realtime)."""

from __future__ import annotations

import os
from dataclasses import replace

import pytest

from spg.config.monitoring import MonitoringConfig
from spg.console.monitor_child import loop_realtime

MINE = sorted(os.sched_getaffinity(0))


@pytest.mark.skipif(len(MINE) < 2, reason="needs two CPUs")
@pytest.mark.parametrize("policy", ["fifo", "rr"])
def test_a_real_time_loop_gets_a_cpu_of_its_own(policy: str) -> None:
    settings = loop_realtime(MonitoringConfig(scheduling=policy))
    assert settings.scheduling is not None
    # Applied only once real time is granted (devices.scheduling.apply_scheduling).
    assert settings.scheduling.realtime_cpus == (MINE[-1],)
    assert settings.scheduling.cpus == ()
    assert settings.scheduling.policy == policy


def test_the_rooms_cpus_and_other_policies_are_kept() -> None:
    named = loop_realtime(MonitoringConfig(cpus=(MINE[0],)))
    assert named.scheduling is not None and named.scheduling.cpus == (MINE[0],)
    assert named.scheduling.realtime_cpus == ()
    for policy in ("nice", "none"):
        config = replace(MonitoringConfig(), scheduling=policy)
        settings = loop_realtime(config)
        assert settings.scheduling is not None
        assert (settings.scheduling.cpus, settings.scheduling.realtime_cpus) == ((), ())
    # Everything else is the room's [monitoring], as spg monitor takes it.
    config = MonitoringConfig(priority=70, nice=-5, blas_threads=2, switch_interval_ms=1.0)
    settings = loop_realtime(config)
    assert settings.scheduling is not None
    assert (settings.scheduling.priority, settings.scheduling.nice) == (70, -5)
    assert (settings.blas_threads, settings.switch_interval_s) == (2, 0.001)
