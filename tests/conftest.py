"""Shared helpers for the tests, and the Hypothesis profile of the suite."""

from __future__ import annotations

import pytest
from hypothesis import settings

# Hypothesis' default 200 ms deadline per example measures the machine, not the code: on a shared
# 2-core machine a correct property test failed on it.  Timing belongs in the benchmarks.
settings.register_profile("spg", deadline=None)
settings.load_profile("spg")


class FakeClock:
    """A monotonic clock that only moves when told to."""

    def __init__(self, start: float = 1000.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()
