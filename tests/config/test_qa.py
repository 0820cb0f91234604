"""The ``[qa]`` table of room.toml."""

from __future__ import annotations

import pytest

from spg.config import parse_config
from spg.config.qa import QATolerances
from spg.errors import InputError


def test_defaults_and_overrides():
    assert parse_config({}).qa == QATolerances()
    qa = parse_config({"qa": {"static_mm": 0.8, "latency_speeds_mm_s": [5, 12.5]}}).qa
    assert qa.static_mm == 0.8 and qa.latency_speeds_mm_s == (5.0, 12.5)
    assert qa.relay_watchdog_ms is None  # unknown unless room.toml states the module's own
    assert parse_config({"qa": {"relay_watchdog_ms": 250}}).qa.relay_watchdog_ms == 250.0


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"bogus": 1}, "room.toml: qa.bogus: unknown key for qa"),
        ({"static_mm": "1"}, "qa.static_mm: must be a number"),
        ({"latency_ms": 0.0}, "qa.latency_ms: must be within"),
        ({"latency_speeds_mm_s": []}, "qa.latency_speeds_mm_s: must be a non-empty list"),
        ({"latency_speeds_mm_s": [1e9]}, "qa.latency_speeds_mm_s: every value must be within"),
        ({"latency_repeats": 0}, "qa.latency_repeats: must be within 1..100"),
        ({"relay_watchdog_ms": 0}, "qa.relay_watchdog_ms: must be within"),
    ],
)
def test_bad_keys_name_the_file_and_key(table, message):
    with pytest.raises(InputError, match=message.replace(".", r"\.")):
        parse_config({"qa": table}, source="room.toml")
