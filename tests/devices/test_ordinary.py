"""Work at the ordinary scheduling for calls from a thread raised for real time."""

from __future__ import annotations

import os
import threading

from spg.devices.ordinary import OrdinaryWorker, Scheduling, thread_scheduling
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
