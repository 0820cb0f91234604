"""Work at the ordinary scheduling for calls from a thread raised for real time."""

from __future__ import annotations

import os
import threading

from spg.devices.ordinary import (
    OrdinaryWorker,
    Scheduling,
    become_ordinary,
    current_cpu,
    thread_scheduling,
)
from spg.errors import InputError


def _raise_me() -> None:
    """Raise the calling thread above the process: real time where permitted, else fewer CPUs
    (narrowing a thread's CPUs needs no privilege)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        cpus = sorted(os.sched_getaffinity(0))
        assert len(cpus) > 1, "needs real-time permission or two CPUs"
        os.sched_setaffinity(0, {cpus[0]})


def in_raised_thread(fn):  # type: ignore[no-untyped-def]
    box: list[object] = []

    def body() -> None:
        _raise_me()
        try:
            box.append(fn())
        except BaseException as exc:
            box.append(exc)

    t = threading.Thread(target=body)
    t.start()
    t.join(30)
    return box[0]


def test_raised_above() -> None:
    home = Scheduling(os.SCHED_OTHER, 0, frozenset({0, 1}))
    assert Scheduling(os.SCHED_FIFO, 0, frozenset({0, 1})).raised_above(home)
    assert not Scheduling(os.SCHED_OTHER, -5, frozenset({0, 1})).raised_above(home)  # a share
    assert Scheduling(os.SCHED_OTHER, 0, frozenset({1})).raised_above(home)
    assert not Scheduling(os.SCHED_OTHER, 5, frozenset({0, 1})).raised_above(home)
    assert not home.raised_above(home)


def test_worker_runs_raised_calls_at_the_home_scheduling() -> None:
    worker = OrdinaryWorker("test sensor")
    here = threading.get_native_id()
    assert worker.call(threading.get_native_id) == here  # ordinary caller: right here
    seen = in_raised_thread(lambda: worker.call(thread_scheduling))
    assert isinstance(seen, Scheduling)
    assert seen == Scheduling(os.SCHED_OTHER, worker.home.nice, worker.home.cpus)
    assert worker.native_id not in (None, here)

    def refuse() -> None:
        raise InputError("refused on the worker")

    err = in_raised_thread(lambda: worker.call(refuse))
    assert isinstance(err, InputError)  # the worker's exception reaches the caller
    worker.close()


def test_a_following_worker_runs_on_the_callers_cpu() -> None:
    # The simulated cameras' render: at the ordinary policy, on the CPU the loop leaves idle
    # while it waits for the frame — not on the other CPUs, which the console and browsers use.
    cpus = sorted(os.sched_getaffinity(0))
    worker = OrdinaryWorker("test sensor", follow=True)

    def pinned_call(cpu: int) -> tuple[int | None, Scheduling, int | None]:
        os.sched_setaffinity(0, {cpu})
        here = current_cpu()
        return here, *worker.call(lambda: (thread_scheduling(), current_cpu()))

    for cpu in (cpus[-1], cpus[0]):  # it moves with its caller
        seen = in_raised_thread(lambda cpu=cpu: pinned_call(cpu))
        assert not isinstance(seen, BaseException), seen
        caller_cpu, scheduling, worker_cpu = seen
        assert caller_cpu == cpu
        assert scheduling.cpus == frozenset({cpu})
        assert worker_cpu == cpu
        assert scheduling.policy == os.SCHED_OTHER
        assert scheduling.nice == worker.home.nice
    assert worker.native_id is not None
    worker.close()


def test_a_worker_not_following_keeps_the_home_cpus() -> None:
    worker = OrdinaryWorker("test sensor")
    cpus = sorted(os.sched_getaffinity(0))

    def pinned_call() -> Scheduling:
        os.sched_setaffinity(0, {cpus[-1]})
        return worker.call(thread_scheduling)

    seen = in_raised_thread(pinned_call)
    assert isinstance(seen, Scheduling)
    assert seen.cpus == worker.home.cpus
    worker.close()


def test_becoming_ordinary_keeps_off_the_loops_cpus() -> None:
    # The live view's thread, started from the loop's pinned thread, goes to the other CPUs;
    # with nothing else left (the loop not pinned), to all of its home's.
    home = thread_scheduling()
    cpus = sorted(home.cpus or ())
    box: list[frozenset[int] | None] = []

    def body(avoid: frozenset[int]) -> None:
        os.sched_setaffinity(0, {cpus[-1]})
        become_ordinary(home, avoid=avoid)
        box.append(thread_scheduling().cpus)

    for avoid in (frozenset({cpus[-1]}), frozenset(cpus)):
        t = threading.Thread(target=body, args=(avoid,))
        t.start()
        t.join(10)
    if len(cpus) > 1:
        assert box[0] == frozenset(cpus[:-1])
    assert box[-1] == home.cpus
