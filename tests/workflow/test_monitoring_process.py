"""A monitoring run in its own process (spg.workflow.monitoring.process): Stop, the console's pipe
closing, the child killed, commands, live images and a build that fails.

The child runs a stand-in for the loop on the real heartbeat interlock and simulated relay
module: it raises the permit, heartbeats and publishes a frame at 30 Hz until stopped (the
console's tests run the real loop in the simulated room).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import Frame, PermitState
from spg.errors import InputError, SPGError
from spg.sim.relay import RelayModule, SimulatedRelay
from spg.workflow.monitoring.process import ChildRun, MonitoringProcess, Preview
from spg.workflow.monitoring.types import FramePublication

PRELOAD = ("tests.workflow.test_monitoring_process",)


def build(spec: dict[str, Any]) -> ChildRun:
    """The child's run (module level: the child imports it by name)."""
    if spec.get("refuse"):
        raise InputError("no room here", field="room")
    interlock = HeartbeatInterlock(SimulatedRelay(RelayModule(0.5)), heartbeat_timeout_s=0.5)
    frames = [0]

    def run(stop: Callable[[], bool], publish: Any, publisher: Any) -> tuple[Any, Any]:
        interlock.heartbeat()  # the loop is running before it asks for the permit
        interlock.request_permit("test")
        while not stop() and interlock.heartbeat() is PermitState.ON:
            frames[0] += 1
            n = frames[0]
            now = time.monotonic()
            zero = np.zeros(1)
            publish(FramePublication(n, n, now, 0.1, 0.0, 0.0, 0.0, zero, ("T1",), True, None))
            time.sleep(1 / 30)
        interlock.drop("stopped")
        return {"frames": frames[0]}, "session after"

    def latest() -> tuple[list[Frame], float]:
        image = np.full((96, 128), 7, dtype=np.uint8)
        return [Frame("cam1", frames[0], time.monotonic(), image)], time.time()

    def command(name: str, args: dict[str, Any]) -> str:
        if name == "refuse":
            raise InputError("refused here", field="x")
        if name == "block":  # a command that takes long (a camera slow to set its gain)
            time.sleep(float(args["s"]))
        if name == "pin":  # a command that leaves its thread on one CPU
            os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
        if name == "cpus":
            return repr(sorted(os.sched_getaffinity(0)))
        return f"did {name} {args}"

    return ChildRun(interlock, run, latest, command, close=lambda: None)


class Run:
    """A started process and the messages it sent."""

    def __init__(self, **spec: Any) -> None:
        self.messages: list[tuple[Any, ...]] = []
        self.changed = threading.Condition()
        self.process = MonitoringProcess(
            build, spec, self._on, preload=PRELOAD, preview_width=64, stop_grace_s=0.2
        )

    def _on(self, message: tuple[Any, ...]) -> None:
        with self.changed:
            self.messages.append((time.monotonic(), *message))
            self.changed.notify_all()

    def wait(self, kind: str, *values: Any, timeout: float = 30.0) -> tuple[Any, ...]:
        deadline = time.monotonic() + timeout
        with self.changed:
            while True:
                for m in self.messages:
                    if m[1] == kind and tuple(m[2 : 2 + len(values)]) == values:
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    pytest.fail(f"no {kind} {values} in {[m[1:3] for m in self.messages]}")
                self.changed.wait(left)

    def kinds(self) -> list[str]:
        return [m[1] for m in self.messages]


@pytest.fixture
def run() -> Iterator[Run]:
    r = Run()
    yield r
    r.process.kill()
    r.process.join(10.0)


def test_stop_holds_within_frames_and_the_run_ends(run: Run) -> None:
    run.wait("permit", "on")
    run.wait("frame")
    pressed = time.monotonic()
    assert run.process.stop("Stop pressed")
    off = run.wait("permit", "off")
    assert off[0] - pressed < 0.5  # a frame period (33 ms) and the pipe, on a busy machine
    end = run.wait("end")
    assert end[2]["frames"] >= 1 and end[3] == "session after"
    assert run.process.join(10.0) and run.process.process.exitcode == 0
    assert run.kinds()[-1] == "closed" and "died" not in run.kinds()


def test_the_console_gone_holds_and_ends_the_run(run: Run) -> None:
    run.wait("permit", "on")
    run.process.close()  # the command pipe closes, as when the console's process dies
    run.wait("log", "the console's pipe closed: beam held, monitoring ends")
    run.wait("permit", "off")
    run.wait("end")
    assert run.process.process.exitcode == 0


def test_a_killed_child_is_reported_died(run: Run) -> None:
    run.wait("permit", "on")
    assert run.process.process.pid != os.getpid()
    os.kill(run.process.process.pid, signal.SIGKILL)
    died = run.wait("died")
    assert died[2] == -signal.SIGKILL
    assert run.process.join(10.0) and not run.process.alive
    assert not run.process.stop("after the end")  # nobody listens any more


def test_commands_and_live_images(run: Run) -> None:
    run.wait("permit", "on")
    assert run.process.command("motion", {"mm": 4}) == "did motion {'mm': 4}"
    with pytest.raises(SPGError, match="refused here"):
        run.process.command("refuse", {})
    run.process.watch(True)
    preview = run.wait("preview")
    (shown,) = preview[2]
    assert isinstance(shown, Preview) and shown.camera == "cam1"
    assert shown.image.shape == (48, 64) and shown.full_size == (128, 96)
    assert run.process.stop("done")
    run.wait("end")


def test_a_blocking_command_does_not_delay_stop(run: Run) -> None:
    run.wait("permit", "on")

    def slow() -> None:
        with contextlib.suppress(SPGError):  # answered "the monitoring run has ended"
            run.process.command("block", {"s": 3.0}, timeout_s=10.0)

    blocked = threading.Thread(target=slow)
    blocked.start()
    time.sleep(0.3)  # the child is running the command
    pressed = time.monotonic()
    assert run.process.stop("Stop pressed")
    off = run.wait("permit", "off")
    end = run.wait("end")
    # Before, the listener ran the command itself and read the Stop only after it: 3 s.
    assert off[0] - pressed < 0.5 and end[0] - pressed < 1.5
    assert run.process.join(10.0) and run.process.process.exitcode == 0
    blocked.join(10.0)


def test_each_command_runs_at_the_process_own_scheduling(run: Run) -> None:
    # The worker inherits the loop's pinned CPU in a real run; every command gets the process's
    # own CPUs back before it runs (here a command pins the worker and the next must not see it).
    run.wait("permit", "on")
    everywhere = repr(sorted(os.sched_getaffinity(0)))
    run.process.command("pin", {})
    assert run.process.command("cpus", {}) == everywhere
    assert run.process.stop("done")
    run.wait("end")


def test_a_build_that_fails_is_reported() -> None:
    r = Run(refuse=True)
    failed = r.wait("failed")
    assert failed[2:] == ("refused", "room: no room here")
    assert r.process.join(10.0) and "died" not in r.kinds()


def test_an_unreadable_result_ends_the_child_before_closed() -> None:
    # A message that cannot be read stops the reader while the child still runs with the permit
    # on: the child is ended before "closed" lets the console reopen its devices, never left
    # running unread.
    seen: list[str] = []
    closed = threading.Event()

    def on(message: tuple[Any, ...]) -> None:
        seen.append(message[0])
        if message[0] == "closed":
            closed.set()

    process = MonitoringProcess(build, {}, on, preload=PRELOAD, preview_width=64)
    receive = process._res.recv

    def garbled() -> Any:
        message = receive()
        if message[0] == "permit" and message[1] == "on":
            raise pickle.UnpicklingError("a garbled message")
        return message

    process._res.recv = garbled  # type: ignore[method-assign]
    try:
        assert closed.wait(30.0)
        assert not process.process.is_alive()
        assert process.process.exitcode == -signal.SIGKILL
        assert seen[-2:] == ["died", "closed"]
    finally:
        process.kill()
        process.join(10.0)
