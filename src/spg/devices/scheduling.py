"""Operating-system scheduling of the threads on the beam-permit path (docs/MONITORING.md).

The monitoring loop keeps the beam permit by a heartbeat after every healthy frame, so a loop
that the operating system does not run for a while drops the beam (safe, but a false hold: an
earlier run on a loaded machine stopped after a 1.05 s stall).  This module asks the operating
system for what the platform allows, per thread (Linux schedules threads, so a thread ID is a
valid ``pid`` for these calls):

1. the real-time policy ``SCHED_FIFO`` or ``SCHED_RR`` with a priority (1-99), which runs the
   thread before every normal process (``os.sched_setscheduler``; needs ``CAP_SYS_NICE`` or an
   ``RLIMIT_RTPRIO`` allowance);
2. when that is refused, or asked for instead, a lower nice value (``os.setpriority``; below 0
   needs ``CAP_SYS_NICE`` or ``RLIMIT_NICE``);
3. a CPU affinity (``os.sched_setaffinity``) when CPUs are named.

Nothing here ever raises for a refusal: each step that is not permitted, or not offered by the
platform (macOS and Windows have no ``sched_setscheduler``), is reported in the outcome's notes,
which the monitoring run logs and records.  Invalid requests are refused by the configuration
(:class:`~spg.config.monitoring.MonitoringConfig`) before anything runs.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from spg.errors import describe_exception

__all__ = ["SchedulingOutcome", "SchedulingRequest", "apply_scheduling", "restore", "snapshot"]

_POLICIES = {"fifo": "SCHED_FIFO", "rr": "SCHED_RR"}


@dataclass(frozen=True)
class SchedulingRequest:
    """What to ask the operating system for.

    Parameters
    ----------
    policy : str
        ``"fifo"`` or ``"rr"`` (a real-time policy, then ``nice`` if refused), ``"nice"`` (only
        the nice value) or ``"none"`` (leave the priority alone).
    priority : int
        Real-time priority 1-99 for ``fifo``/``rr``.
    nice : int
        Nice value −20..19 for ``nice``, and the fallback when a real-time policy is refused.
    cpus : tuple of int
        CPUs the threads may run on; empty leaves the affinity alone.
    realtime_cpus : tuple of int
        Where ``cpus`` is empty: CPUs for the threads only once the real-time policy is granted
        (the console's loop on a CPU of its own); a loop refused real time keeps any CPU, free
        to move off a busy one.
    """

    policy: str = "fifo"
    priority: int = 50
    nice: int = -10
    cpus: tuple[int, ...] = ()
    realtime_cpus: tuple[int, ...] = ()


@dataclass(frozen=True)
class SchedulingOutcome:
    """What the operating system granted, per request.

    Attributes
    ----------
    policy : str
        What the threads run under now: ``SCHED_FIFO``, ``SCHED_RR``, ``nice -10``, or
        ``unchanged``.
    cpus : tuple of int or None
        The affinity now in force (None: not changed).
    threads : int
        How many threads it was applied to.
    notes : tuple of str
        Every refusal and what was done instead ("SCHED_FIFO not permitted (…): nice -10").
    """

    policy: str
    cpus: tuple[int, ...] | None
    threads: int
    notes: tuple[str, ...] = field(default=())

    @property
    def degraded(self) -> bool:
        """True when something asked for was not granted."""
        return bool(self.notes)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, for the records."""
        return {
            "policy": self.policy,
            "cpus": None if self.cpus is None else list(self.cpus),
            "threads": self.threads,
            "notes": list(self.notes),
        }


def _realtime(tid: int, request: SchedulingRequest) -> str | None:
    """Set the real-time policy of one thread; the refusal's reason, or None."""
    name = _POLICIES[request.policy]
    setter = getattr(os, "sched_setscheduler", None)
    if setter is None or not hasattr(os, name):
        return f"{name} is not offered by this platform"
    try:
        setter(tid, getattr(os, name), os.sched_param(request.priority))
    except OSError as exc:
        return f"{name} priority {request.priority} not permitted ({describe_exception(exc)})"
    return None


def _nice(tid: int, value: int) -> str | None:
    """Set the nice value of one thread (Linux: per thread); the refusal's reason, or None."""
    setter = getattr(os, "setpriority", None)
    if setter is None:
        return "nice values are not offered by this platform"
    try:
        setter(os.PRIO_PROCESS, tid, value)
    except OSError as exc:
        return f"nice {value} not permitted ({describe_exception(exc)})"
    return None


def _affinity(tid: int, cpus: tuple[int, ...]) -> str | None:
    setter = getattr(os, "sched_setaffinity", None)
    if setter is None:
        return "CPU affinity is not offered by this platform"
    try:
        setter(tid, set(cpus))
    except OSError as exc:
        return f"CPU affinity {sorted(cpus)} not permitted ({describe_exception(exc)})"
    return None


def apply_scheduling(
    request: SchedulingRequest, threads: Sequence[int] = (0,)
) -> SchedulingOutcome:
    """Ask for ``request`` for each thread ID (0: the calling thread); never raises.

    When the real-time policy is refused for any thread, the nice fallback is asked for all of
    them (the threads on the permit path share the interpreter's lock, so none should wait
    behind the load while another holds it).
    """
    notes: list[str] = []
    policy = "unchanged"
    if request.policy in _POLICIES:
        refused = next((r for r in (_realtime(tid, request) for tid in threads) if r), None)
        if refused is None:
            policy = _POLICIES[request.policy]
        else:
            fallback = [_nice(tid, request.nice) for tid in threads]
            failed = next((f for f in fallback if f is not None), None)
            if failed is None:
                policy = f"nice {request.nice}"
                notes.append(f"{refused}: running at nice {request.nice} instead")
            else:
                notes.append(f"{refused}; {failed}: running at normal priority")
    elif request.policy == "nice":
        failed = next((f for f in (_nice(tid, request.nice) for tid in threads) if f), None)
        if failed is None:
            policy = f"nice {request.nice}"
        else:
            notes.append(f"{failed}: running at normal priority")
    cpus: tuple[int, ...] | None = None
    wanted = request.cpus
    if not wanted and policy in _POLICIES.values():
        wanted = request.realtime_cpus
    if wanted:
        failed = next((f for f in (_affinity(tid, wanted) for tid in threads) if f), None)
        if failed is None:
            cpus = tuple(sorted(wanted))
        else:
            notes.append(f"{failed}: running on any CPU")
    return SchedulingOutcome(policy, cpus, len(threads), tuple(notes))


@dataclass(frozen=True)
class _ThreadState:
    tid: int
    policy: int | None
    priority: int | None
    nice: int | None
    cpus: frozenset[int] | None


def snapshot(threads: Sequence[int]) -> tuple[_ThreadState, ...]:
    """The scheduling of each thread now, for :func:`restore` (what cannot be read is None)."""
    out = []
    for tid in threads:
        policy = priority = nice = None
        cpus: frozenset[int] | None = None
        with contextlib.suppress(AttributeError, OSError):
            policy = os.sched_getscheduler(tid)
            priority = os.sched_getparam(tid).sched_priority
        with contextlib.suppress(AttributeError, OSError):
            nice = os.getpriority(os.PRIO_PROCESS, tid)
        with contextlib.suppress(AttributeError, OSError):
            cpus = frozenset(os.sched_getaffinity(tid))
        out.append(_ThreadState(tid, policy, priority, nice, cpus))
    return tuple(out)


def restore(states: Sequence[_ThreadState]) -> None:
    """Give threads back the scheduling :func:`snapshot` saw (a thread that ended is skipped)."""
    for state in states:
        try:
            if state.policy is not None and state.priority is not None:
                os.sched_setscheduler(state.tid, state.policy, os.sched_param(state.priority))
            if state.nice is not None:
                os.setpriority(os.PRIO_PROCESS, state.tid, state.nice)
            if state.cpus is not None:
                os.sched_setaffinity(state.tid, state.cpus)
        except (AttributeError, OSError):
            continue
