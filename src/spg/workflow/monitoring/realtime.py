"""Running the monitoring loop in real time on a busy machine (docs/MONITORING.md, "Real time").

The loop keeps the beam permit by a heartbeat after every healthy frame, so time the operating
system or the interpreter takes from it shows up as late frames and, at worst, as a false hold.
:func:`run_in_loop_thread` runs the loop's whole body (the grab worker, the records, the loop)
in its own thread, ``spg-monitoring``, set up as follows before the first frame:

* **Scheduling** (:mod:`spg.devices.scheduling`, from ``room.toml`` ``[monitoring]``): the
  real-time policy (``SCHED_FIFO``/``SCHED_RR``), else a lower nice value, and a CPU affinity —
  what the platform permits.  It is applied to the loop's thread (the camera-grab worker it
  starts inherits it) and to every other thread alive in the process at the start (the permit
  keeper, publishers): they share the interpreter's lock, and a thread preempted by the load
  while it holds the lock would stall the loop however high its priority.  Their previous
  scheduling is restored afterwards.  A refusal is never fatal and never silent: it is logged
  (logger ``spg.workflow.monitoring.realtime``), recorded with the run's settings and as a
  ``realtime`` event, and is in the summary's ``realtime``.
* **Garbage collector**: :func:`gc.freeze` (everything set up so far moves to the permanent
  generation, so later collections do not walk it) and automatic
  collection off while the loop runs; the loop collects the young generations between frames,
  after each recorded batch.  The collector's state is restored on the way out.
* **BLAS threads** pinned (threadpoolctl; 1 by default): a multi-threaded BLAS on a loaded machine
  turned a 0.6 ms frame into 30 ms.
* **Interpreter switch interval** when asked (``room.toml`` ``switch_interval_ms``; Python's
  5 ms by default): a thread that holds the interpreter's lock must hand it over within that
  when the loop waits for it.  0.5 ms served the loop under load (bench_realtime) but slowed
  the simulated cameras, which render in a Python thread, enough to drop frames.

The caller's thread waits; Ctrl-C there (``KeyboardInterrupt``) stops the loop before its next
grab (the permit is dropped on the loop's way out) and is raised again once the loop has ended.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TypeVar

from threadpoolctl import ThreadpoolController

from spg.config.monitoring import MonitoringConfig
from spg.devices.scheduling import (
    SchedulingOutcome,
    SchedulingRequest,
    apply_scheduling,
    restore,
    snapshot,
)
from spg.errors import InputError

__all__ = ["RealtimeSettings", "run_in_loop_thread"]

_log = logging.getLogger(__name__)
_T = TypeVar("_T")

#: How long the caller waits for the loop to end after Ctrl-C, beyond the grab deadline, s.
_STOP_GRACE_S = 2.0

_CONTROLLER: list[ThreadpoolController] = []


def _controller() -> ThreadpoolController:
    """One threadpool controller per process (finding the BLAS libraries takes milliseconds)."""
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


@dataclass(frozen=True)
class RealtimeSettings:
    """How the loop is run (see the module notes).

    Parameters
    ----------
    thread : bool
        Run the loop in its own thread (else in the caller's).
    scheduling : SchedulingRequest, optional
        What to ask the operating system for; None leaves every thread as it is.
    blas_threads : int, optional
        BLAS threads while the loop runs; None leaves them.
    switch_interval_s : float, optional
        The interpreter's switch interval while the loop runs; None leaves it (default).
    """

    thread: bool = True
    scheduling: SchedulingRequest | None = None
    blas_threads: int | None = 1
    switch_interval_s: float | None = None

    def __post_init__(self) -> None:
        s = self.scheduling
        if s is not None:
            if s.policy not in ("fifo", "rr", "nice", "none"):
                raise InputError(f"unknown policy {s.policy!r}", field="scheduling")
            if not 1 <= s.priority <= 99:
                raise InputError(f"must be 1-99, got {s.priority}", field="priority")
            if not -20 <= s.nice <= 19:
                raise InputError(f"must be -20..19, got {s.nice}", field="nice")
        if self.blas_threads is not None and not 1 <= self.blas_threads <= 64:
            raise InputError(f"must be 1-64, got {self.blas_threads}", field="blas_threads")
        if self.switch_interval_s is not None and not 1e-5 <= self.switch_interval_s <= 0.1:
            raise InputError(
                f"must be within 1e-5..0.1 s, got {self.switch_interval_s}",
                field="switch_interval_s",
            )

    @classmethod
    def from_config(cls, config: MonitoringConfig) -> RealtimeSettings:
        """The settings of ``room.toml``'s ``[monitoring]`` table."""
        return cls(
            thread=config.thread,
            scheduling=SchedulingRequest(
                config.scheduling, config.priority, config.nice, tuple(config.cpus)
            ),
            blas_threads=config.blas_threads,
            switch_interval_s=config.switch_interval_ms / 1000.0,
        )


@contextlib.contextmanager
def _realtime(settings: RealtimeSettings) -> Iterator[SchedulingOutcome]:
    """The calling thread (and the others alive) set up for the loop; restored on exit."""
    me = threading.current_thread()
    others = [t.native_id for t in threading.enumerate() if t is not me and t.native_id]
    own = me.native_id
    states = snapshot([own, *others]) if own is not None else snapshot(others)
    request = settings.scheduling
    if request is None or (request.policy == "none" and not request.cpus):
        outcome = SchedulingOutcome("unchanged", None, 0)
    else:
        outcome = apply_scheduling(request, [0, *others])
    for note in outcome.notes:
        _log.warning("monitoring loop scheduling: %s", note)
    previous_interval = sys.getswitchinterval()
    collecting = gc.isenabled()
    # No full collection here: in a large process it can take longer than a camera's pre-roll
    # (the monthly latency QA starts its phantom 0.4 s after asking); freezing is immediate.
    gc.freeze()
    gc.disable()
    blas = (
        _controller().limit(limits=settings.blas_threads, user_api="blas")
        if settings.blas_threads is not None
        else contextlib.nullcontext()
    )
    try:
        with blas:
            if settings.switch_interval_s is not None:
                sys.setswitchinterval(settings.switch_interval_s)
            yield outcome
    finally:
        sys.setswitchinterval(previous_interval)
        gc.unfreeze()
        if collecting:
            gc.enable()
        restore(states)


def run_in_loop_thread(
    body: Callable[[SchedulingOutcome], _T],
    settings: RealtimeSettings,
    abort: threading.Event,
    wait_s: float,
    abandon: Callable[[str], object],
) -> _T:
    """Run ``body`` (the loop's whole run) set up for real time (see the module notes).

    Parameters
    ----------
    body : callable
        Given the scheduling outcome; returns the run's result.  It must stop before its next
        grab once ``abort`` is set.
    settings : RealtimeSettings
    abort : threading.Event
        Set here when the caller's thread is interrupted (Ctrl-C).
    wait_s : float
        After an interrupt, how long to wait for the loop to end (its grab deadline).
    abandon : callable
        Called with a reason when the loop has not ended by then (the interlock's ``drop``):
        the permit never outlives the caller's return.

    Returns
    -------
    Whatever ``body`` returned; whatever it raised is raised here.
    """
    if not settings.thread:
        with _realtime(settings) as outcome:
            return body(outcome)
    box: dict[str, object] = {}
    # Its own end signal: a Thread.join interrupted by Ctrl-C may later return at once although
    # the thread still runs (CPython before 3.13), so the caller waits on this event instead.
    done = threading.Event()

    def target() -> None:
        try:
            with _realtime(settings) as outcome:
                box["value"] = body(outcome)
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc
        finally:
            done.set()

    thread = threading.Thread(target=target, name="spg-monitoring", daemon=True)
    try:
        thread.start()
        # Short waits, not one long one: the main thread must wake to receive Ctrl-C/SIGTERM.
        while not done.wait(0.25):
            continue
    except BaseException:  # Ctrl-C (or anything) in the caller's thread: stop the loop first
        abort.set()
        if not done.wait(wait_s + _STOP_GRACE_S):
            abandon("the monitoring loop did not stop after an interrupt")
        raise
    thread.join()
    if "error" in box:
        error = box["error"]
        assert isinstance(error, BaseException)
        raise error
    return box["value"]  # type: ignore[return-value]
