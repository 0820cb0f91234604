"""The console's treatment controller without a browser or a child process (fakes for both)."""

from __future__ import annotations

import threading
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from spg.console.treatment import BeamPermit, Treatment
from spg.store import MonitoringEnd, PermitState, RecordStore
from spg.workflow.monitoring.run import MonitoringSettings
from tests.store.conftest import calibrate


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


class _Ending(_Process):
    """A process whose run ends as ``final`` (then its pipe closes), once launched."""

    def __init__(self, on_message: Any, final: tuple[Any, ...]) -> None:
        super().__init__()
        self.on_message, self.final = on_message, final

    def finish(self) -> None:
        self.on_message(("permit", "on", 0.0))
        self.on_message(self.final)
        self.alive = False
        self.on_message(("closed", 0))


def test_an_abnormal_end_leaves_the_records_as_after_a_kill(tmp_path: Path) -> None:
    # The run's process started its record and raised the permit, then ended without a summary
    # (its run refused, raised, or the process was killed): the console closes the record as
    # ended abnormally and records the permit off, as the next stage after a kill -9 would
    # (RecordStore.recover).  Before, only the killed process's record was closed.
    ends = [
        ("failed", "refused", "store: the records are locked"),
        ("failed", "error", "KeyboardInterrupt"),
        ("died", -9),
    ]
    with RecordStore.open(tmp_path / "records.sqlite") as store:
        rng = np.random.default_rng(0)
        cals = [calibrate(store, f"cam{i}", str(i), rng) for i in range(3)]
        launched: list[_Ending] = []
        runs: list[int] = []

        def launch(positioned: Any, settings: Any, reason: str, on_message: Any, _: bool) -> Any:
            mid = store.start_monitoring(calibration_ids=cals, targets=["1"], tolerance_mm=2.0)
            store.record_permit_change(state=PermitState.ON, reason=reason, monitoring_id=mid)
            runs.append(mid)
            launched.append(_Ending(on_message, ends[len(launched)]))
            return launched[-1]

        ctx = SimpleNamespace(session=SimpleNamespace(require=lambda *_: None))
        owner = threading.Lock()
        treatment = Treatment(ctx, owner, store, launch)  # type: ignore[arg-type]
        positioned = SimpleNamespace(run_id=1, plan_id=2, entry_id=3)
        for final in ends:
            treatment.start(positioned, MonitoringSettings(), "therapist")  # type: ignore[arg-type]
            launched[-1].finish()
            assert not treatment.running and not owner.locked()
            assert treatment.permit() is BeamPermit.HELD
            summary = store.monitoring(runs[-1]).summary
            assert summary is not None and summary.end is MonitoringEnd.ENDED_ABNORMALLY, final
            assert store.permit_changes()[-1].state is PermitState.OFF
            assert "closed as ended abnormally" in treatment.events[-1].text
        assert store.recover().notes == ()  # nothing left open


def test_a_stop_pressed_while_the_run_is_recorded_reaches_its_process() -> None:
    # Between taking the cameras and the launch the run is recorded and its stream made; a Stop
    # pressed then was logged with "running": False and lost, and the run began.
    process = _Process()
    ctx = SimpleNamespace(session=SimpleNamespace(require=lambda *_: None))
    store = _Store()
    treatment = Treatment(ctx, threading.Lock(), store, lambda *_: process, kill_after_s=60.0)  # type: ignore[arg-type]

    def stream(_: Any) -> None:
        treatment.stop("therapist")  # while the run is being set up, before the launch
        return None

    positioned = SimpleNamespace(run_id=1, plan_id=2, entry_id=3)
    treatment.start(positioned, MonitoringSettings(), "therapist", stream=stream)  # type: ignore[arg-type]
    assert process.stopped == ["Stop pressed"]
    assert store.actions[-1]["detail"]["running"] is True


def test_an_abnormal_end_is_reconciled_by_the_console_reconcile() -> None:
    # The console's reconcile holds the room's locks (a live spg session's run is never closed);
    # the controller calls it, not the store's recovery bare.
    calls: list[str] = []
    process = _Ending(lambda m: treatment._message(m), ("died", -9))
    ctx = SimpleNamespace(session=SimpleNamespace(require=lambda *_: None))
    store = _Store()

    def reconcile() -> list[str]:
        calls.append("reconcile")
        return ["the records were not reconciled: a live session holds the room"]

    treatment = Treatment(ctx, threading.Lock(), store, lambda *_: process, reconcile=reconcile)  # type: ignore[arg-type]
    positioned = SimpleNamespace(run_id=1, plan_id=2, entry_id=3)
    treatment.start(positioned, MonitoringSettings(), "therapist")  # type: ignore[arg-type]
    process.finish()
    assert calls == ["reconcile"] and not treatment.running
    assert treatment.events[-1].text.startswith("the records were not reconciled")
