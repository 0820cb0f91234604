"""The console's treatment controller without a browser or a child process (fakes for both)."""

from __future__ import annotations

import threading
from types import SimpleNamespace
from typing import Any

from spg.console.treatment import Treatment
from spg.workflow.monitoring.run import MonitoringSettings


class _Process:
    """What the controller asks of a monitoring process."""

    def __init__(self) -> None:
        self.stopped: list[str] = []
        self.alive = True

    def stop(self, why: str) -> None:
        self.stopped.append(why)

    def watch(self, on: bool) -> None:
        pass

    def kill(self) -> None:
        self.alive = False


class _Store:
    def __init__(self) -> None:
        self.actions: list[dict[str, Any]] = []

    def record_operator_action(self, **entry: Any) -> None:
        self.actions.append(entry)


def test_a_stop_pressed_while_the_process_is_launched_reaches_it() -> None:
    launching, release = threading.Event(), threading.Event()
    process = _Process()

    def launch(*_: Any) -> _Process:
        launching.set()
        release.wait(10.0)  # the hand-over and the fork take this long
        return process

    ctx = SimpleNamespace(session=SimpleNamespace(require=lambda *_: None))
    store = _Store()
    treatment = Treatment(ctx, threading.Lock(), store, launch, kill_after_s=60.0)  # type: ignore[arg-type]
    positioned = SimpleNamespace(run_id=1, plan_id=2, entry_id=3)
    starter = threading.Thread(
        target=treatment.start, args=(positioned, MonitoringSettings(), "therapist")
    )
    starter.start()
    assert launching.wait(10.0)
    treatment.stop("therapist")  # before the process exists
    assert process.stopped == []
    release.set()
    starter.join(10.0)
    assert process.stopped == ["Stop pressed"]  # sent the moment it existed
    assert store.actions[-1]["action"] == "monitoring: stop pressed"
    assert store.actions[-1]["detail"]["running"] is True
