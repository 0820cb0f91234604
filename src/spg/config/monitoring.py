"""The ``[monitoring]`` table of ``room.toml``: how the monitoring loop is run (docs/MONITORING.md).

Every key is optional::

    [monitoring]
    thread = true                  # the loop in its own thread (false: in the caller's)
    scheduling = "fifo"            # "fifo" | "rr" (real time, then nice) | "nice" | "none"
    priority = 50                  # real-time priority 1-99 ("fifo", "rr")
    nice = -10                     # -20..19: "nice", and the fallback when real time is refused
    cpus = [1]                     # CPU affinity of the loop's threads; empty: any CPU
    blas_threads = 1               # BLAS threads while the loop runs (1-64)
    switch_interval_ms = 5.0       # the interpreter's thread switch interval while it runs

Parsed by :func:`parse_monitoring` from the configuration's table reader: an unknown key, a
wrong type or a value out of range is an error naming the file and the key
(``monitoring.priority``).  What the operating system refuses is not an error: it is logged and
recorded with the run (:mod:`spg.devices.scheduling`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["SCHEDULING_POLICIES", "MonitoringConfig", "parse_monitoring"]

SCHEDULING_POLICIES = ("fifo", "rr", "nice", "none")


@dataclass(frozen=True)
class MonitoringConfig:
    """How the monitoring loop runs (``[monitoring]``; see the module notes for the keys)."""

    thread: bool = True
    scheduling: str = "fifo"
    priority: int = 50
    nice: int = -10
    cpus: tuple[int, ...] = ()
    blas_threads: int = 1
    switch_interval_ms: float = 5.0


class _Table(Protocol):
    """What :func:`parse_monitoring` needs of the configuration's table reader."""

    def has(self, name: str) -> bool: ...

    def boolean(self, name: str, default: bool) -> bool: ...

    def string(self, name: str, default: str | None = None) -> str: ...

    def integer(self, name: str, default: int, lo: int, hi: int) -> int: ...

    def number(self, name: str, default: float, lo: float, hi: float) -> float: ...

    def _take(self, name: str, default: Any) -> Any: ...

    def error(self, name: str, message: str) -> Exception: ...

    def done(self, context: str = "") -> None: ...


def parse_monitoring(t: _Table) -> MonitoringConfig:
    """The ``[monitoring]`` table (every key optional; see :class:`MonitoringConfig`)."""
    d = MonitoringConfig()
    scheduling = t.string("scheduling", d.scheduling)
    if scheduling not in SCHEDULING_POLICIES:
        allowed = ", ".join(repr(p) for p in SCHEDULING_POLICIES)
        raise t.error("scheduling", f"must be one of {allowed}, got {scheduling!r}")
    cpus = t._take("cpus", [])
    if not isinstance(cpus, list) or not all(
        isinstance(c, int) and not isinstance(c, bool) and 0 <= c < 4096 for c in cpus
    ):
        raise t.error("cpus", f"must be a list of CPU numbers 0-4095, got {cpus!r}")
    config = MonitoringConfig(
        thread=t.boolean("thread", d.thread),
        scheduling=scheduling,
        priority=t.integer("priority", d.priority, 1, 99),
        nice=t.integer("nice", d.nice, -20, 19),
        cpus=tuple(sorted(set(cpus))),
        blas_threads=t.integer("blas_threads", d.blas_threads, 1, 64),
        switch_interval_ms=t.number("switch_interval_ms", d.switch_interval_ms, 0.05, 100.0),
    )
    t.done("monitoring")
    return config
