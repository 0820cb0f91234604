"""``[monitoring]`` of room.toml: how the monitoring loop runs (validated, every key optional)."""

from __future__ import annotations

import pytest

from spg.config import parse_config
from spg.config.monitoring import MonitoringConfig
from spg.errors import InputError
from spg.workflow.monitoring.realtime import RealtimeSettings


def test_defaults_and_every_key():
    assert parse_config({}).monitoring == MonitoringConfig()
    config = parse_config(
        {
            "monitoring": {
                "thread": False,
                "scheduling": "rr",
                "priority": 70,
                "nice": -5,
                "cpus": [1, 0, 1],
                "blas_threads": 2,
                "switch_interval_ms": 1.0,
            }
        }
    ).monitoring
    assert config == MonitoringConfig(False, "rr", 70, -5, (0, 1), 2, 1.0)
    realtime = RealtimeSettings.from_config(config)
    assert realtime.thread is False and realtime.switch_interval_s == pytest.approx(0.001)
    assert realtime.scheduling is not None and realtime.scheduling.cpus == (0, 1)


@pytest.mark.parametrize(
    ("table", "field", "text"),
    [
        ({"scheduling": "realtime"}, "monitoring.scheduling", "must be one of"),
        ({"priority": 0}, "monitoring.priority", "1..99"),
        ({"nice": -21}, "monitoring.nice", "-20..19"),
        ({"cpus": [-1]}, "monitoring.cpus", "CPU numbers"),
        ({"cpus": "0"}, "monitoring.cpus", "CPU numbers"),
        ({"thread": 1}, "monitoring.thread", "true or false"),
        ({"switch_interval_ms": 0.0}, "monitoring.switch_interval_ms", "within"),
        ({"sched": "fifo"}, "monitoring.sched", "unknown key"),
    ],
)
def test_bad_keys_are_named(table, field, text):
    with pytest.raises(InputError, match=text) as info:
        parse_config({"monitoring": table}, source="room.toml")
    assert info.value.field == field
    assert "room.toml" in str(info.value)
