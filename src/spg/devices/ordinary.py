"""Threads at the process's ordinary scheduling, for work that must not run at the monitoring
loop's real-time priority (docs/CONSOLE.md, "Where the monitoring process's core went").

The loop's threads are raised for real time (:mod:`spg.devices.scheduling`: ``SCHED_FIFO`` at a
high priority, a lower nice value, pinned CPUs), and a thread inherits its creator's scheduling.
Work the loop does not wait on, or waits on as on a device, must not inherit it: on two cores a
``SCHED_FIFO`` thread that computes runs ahead of every ordinary process, and the console, the
browsers and the rest of the machine share the one core it leaves.  Two such pieces of work:

* the simulated cameras' render in the console's monitoring process
  (:meth:`~spg.sim.cameras.SimulatedCameras.render_at_ordinary_priority`): a real camera
  exposes and digitises in its own hardware while the grab waits; the simulator renders on the
  grabbing thread — 83-87 % of the console's monitoring process on the simulated room
  (docs/BENCHMARKS.md, "Operator console", run 6);
* the live view's images in the monitoring process (:mod:`spg.workflow.monitoring.process`).

:func:`become_ordinary` gives the calling thread a home scheduling back (policy
``SCHED_OTHER``, the home's nice value and CPUs).  :class:`OrdinaryWorker` runs a call from a
thread raised above its home (a real-time policy, or fewer CPUs; not a lower nice value, which
only weighs a fair share: :meth:`Scheduling.raised_above`) on a worker thread at the home's
scheduling while the caller waits for the result; a call from any other thread runs where it is
called.  Its calls are serialised, so what they compute does not depend on where they ran.  With
``follow`` (the simulated render) each call runs on the CPU its caller is on
(:func:`current_cpu`): the CPU a pinned loop leaves idle while it waits, not the others, which
the console and the browsers use; :func:`become_ordinary`'s ``avoid`` keeps the live view's
threads off the loop's CPUs (docs/CONSOLE.md, "The loop on a CPU of its own").
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from spg.devices.scheduling import snapshot

__all__ = [
    "OrdinaryWorker",
    "Scheduling",
    "become_ordinary",
    "current_cpu",
    "thread_scheduling",
]

_T = TypeVar("_T")

_REALTIME = frozenset(getattr(os, name) for name in ("SCHED_FIFO", "SCHED_RR") if hasattr(os, name))


@dataclass(frozen=True)
class Scheduling:
    """A thread's scheduling, as far as the platform tells it (None: not offered).

    Attributes
    ----------
    policy : int or None
        ``os.SCHED_*``.
    nice : int or None
    cpus : frozenset of int or None
        The CPUs it may run on.
    """

    policy: int | None
    nice: int | None
    cpus: frozenset[int] | None

    def raised_above(self, home: Scheduling) -> bool:
        """Whether work on this thread would take the processor from ``home``'s: a real-time
        policy (it runs before every ordinary thread, for as long as it computes) or fewer CPUs
        (pinned to the loop's).  A lower nice value is not: it only weighs the thread's fair
        share, and an ordinary thread that wakes still gets the processor soon.
        """
        if self.policy in _REALTIME and home.policy not in _REALTIME:
            return True
        return self.cpus is not None and home.cpus is not None and self.cpus < home.cpus


def thread_scheduling(tid: int | None = None) -> Scheduling:
    """The scheduling of thread ``tid`` (default the calling thread; Linux thread ids)."""
    (state,) = snapshot([threading.get_native_id() if tid is None else tid])
    return Scheduling(state.policy, state.nice, state.cpus)


def become_ordinary(home: Scheduling, avoid: frozenset[int] | None = None) -> None:
    """Give the calling thread ``home``'s nice value and CPUs, with the ordinary policy
    ``SCHED_OTHER`` (best effort: lowering a thread's priority needs no privilege; what the
    platform does not offer is left as it is).

    ``avoid``: CPUs to keep off — the loop's, where it is pinned to some of the home's — as long
    as that leaves the thread a CPU of its home.
    """
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    tid = threading.get_native_id()
    if home.nice is not None:
        with contextlib.suppress(AttributeError, OSError):
            os.setpriority(os.PRIO_PROCESS, tid, home.nice)
    if home.cpus is not None:
        cpus = home.cpus - avoid if avoid else home.cpus
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setaffinity(0, cpus or home.cpus)


class OrdinaryWorker:
    """Runs calls from raised threads on a thread of the process's ordinary scheduling (see the
    module notes).

    Parameters
    ----------
    name : str
        The worker thread's name.
    home : Scheduling, optional
        The ordinary scheduling (default the creating thread's, which should be an ordinary one:
        the simulated cameras are made before a monitoring run raises its threads).
    follow : bool
        Run each call on the CPU its caller is on at the call (at the home's policy and nice
        value), instead of on the home's CPUs: work the caller waits for, done on the CPU the
        caller leaves idle while it waits — never on the other CPUs, which the console and the
        browsers use.  Where the platform does not tell the caller's CPU, on the caller's CPUs.
    """

    def __init__(self, name: str, home: Scheduling | None = None, *, follow: bool = False) -> None:
        self.name = name
        self.home = thread_scheduling() if home is None else home
        self.follow = follow
        self._lock = threading.Lock()
        self._requests: queue.SimpleQueue[
            tuple[Callable[[], Any], frozenset[int] | None] | None
        ] = queue.SimpleQueue()
        self._results: queue.SimpleQueue[tuple[bool, Any]] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self.native_id: int | None = None
        """The worker thread's id, once it runs."""

    def call(self, fn: Callable[[], _T]) -> _T:
        """``fn()`` — on the worker when the calling thread is raised, else right here."""
        with self._lock:
            caller = thread_scheduling()
            if not caller.raised_above(self.home):
                return fn()
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name=self.name, daemon=True)
                self._thread.start()
            cpus = None
            if self.follow:
                cpu = current_cpu()
                cpus = frozenset({cpu}) if cpu is not None else caller.cpus
            self._requests.put((fn, cpus))
            ok, value = self._results.get()
        if ok:
            return value
        raise value

    def _work(self) -> None:
        become_ordinary(self.home)
        self.native_id = threading.get_native_id()
        on = self.home.cpus
        while (request := self._requests.get()) is not None:
            fn, cpus = request
            if cpus is not None and cpus != on:
                with contextlib.suppress(AttributeError, OSError):  # best effort, as above
                    os.sched_setaffinity(0, cpus)
                    on = cpus
            try:
                self._results.put((True, fn()))
            except BaseException as exc:  # handed to the caller
                self._results.put((False, exc))

    def close(self) -> None:
        """End the worker thread (a later raised call starts a new one)."""
        with self._lock:
            if self._thread is not None:
                self._requests.put(None)
                self._thread = None


@functools.cache
def _sched_getcpu() -> Callable[[], int] | None:
    try:
        fn = ctypes.CDLL(None, use_errno=True).sched_getcpu
    except (AttributeError, OSError, TypeError):  # not glibc/musl, or not Linux
        return None
    fn.restype = ctypes.c_int
    fn.argtypes = []
    return fn


def current_cpu() -> int | None:
    """The CPU the calling thread runs on now (``sched_getcpu``), or None where not told."""
    fn = _sched_getcpu()
    if fn is None:
        return None
    cpu = int(fn())
    return cpu if cpu >= 0 else None
