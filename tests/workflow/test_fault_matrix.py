"""Issue 13's fault matrix, one test per fault, over the real transports: the rendered room
monitored through the real loop with its permit on a Modbus TCP relay module, the chair and
relay simulators as processes, SPG itself stopped.  Each ends with the beam off within one frame
period plus the relay's time (or, where SPG cannot act, the module's watchdog), the right reason
recorded and shown, and nothing committed lost.  The other rows of the matrix have their tests
where their device lives (docs/RELIABILITY.md, "The faults, as tests")."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from spg.devices.interlock import HeartbeatInterlock
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.protocols import Frame, PermitState
from spg.devices.rig import FrameSource
from spg.devices.serial_chair import SerialChair
from spg.errors import DeviceFault
from spg.room.chair import PatientMotion
from spg.sim.camera_faults import (
    CameraFault,
    CameraFaultKind,
    FaultyCameras,
    TargetFault,
    TargetFaultKind,
)
from spg.sim.relay import ModbusRelaySimulator, RelayModule, SimulatedRelay
from spg.store import MonitoringEnd, RecordStore, StoreError
from spg.store import PermitState as StoredPermit
from spg.store.journal import read_journal
from spg.workflow.monitoring.run import (
    Fault,
    MonitoringRecords,
    MonitoringSettings,
    run_monitoring,
)
from tests.workflow.fault_bench import (
    FAULT_AT_GRAB,
    HEARTBEAT_S,
    RELAY_S,
    WATCHDOG_S,
    FaultBench,
    FaultRun,
    calibrations,
    make_bench,
)

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Spawned:
    """The processes of the matrix, started together first so that their start-up (imports)
    overlaps the in-process tests: the relay and chair simulators, and an SPG monitoring session
    on a relay module served here."""

    relay: subprocess.Popen[str]
    chair: subprocess.Popen[str]
    spg: subprocess.Popen[str]
    spg_module: RelayModule
    spg_server: ModbusRelaySimulator
    spg_records: Path


@pytest.fixture(scope="module")
def spawned(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Spawned]:
    module = RelayModule(WATCHDOG_S)
    server = ModbusRelaySimulator(module)
    host, port = server.start()
    records = tmp_path_factory.mktemp("sigstop") / "records.sqlite"
    made = Spawned(
        _spawn("-m", "spg", "sim", "interlock", "--port", "0", "--watchdog-ms", "800"),
        _spawn("-m", "spg", "sim", "chair", "--speed-mm-s", "20"),
        _spawn("-m", "tests.workflow._stop_driver", str(records), host, str(port)),
        module,
        server,
        records,
    )
    yield made
    for proc in (made.relay, made.chair, made.spg):
        _end(proc)
    server.stop()


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory, spawned: Spawned) -> Iterator[FaultBench]:
    made = make_bench(tmp_path_factory.mktemp("faults"))
    yield made
    made.server.stop()
    made.rig.close()  # type: ignore[attr-defined]


def assert_beam_off_in_the_faulty_frame(
    run: FaultRun,
    fault: Fault,
    reason: str,
    at: int = FAULT_AT_GRAB,
    *,
    known_s: float | None = None,
) -> None:
    """Off in the frame of the fault (injected before grab ``at``), the contact opened by
    command within the relay's time of the faulty frame's arrival (or of ``known_s``, when SPG
    could know of a fault that never arrives: a hung grab's deadline), the reason recorded as
    shown, and every frame decided recorded."""
    s = run.summary
    assert s.beam_on_frames >= at - 1, "the permit was on before the fault"
    assert run.interlock.state is not PermitState.ON and not run.module.contact()
    assert s.fault is fault and s.beam_off_frame == at - 1, s.reason
    assert reason in s.reason
    since = run.fault_arrived_s if known_s is None else known_s
    assert since is not None
    # One frame period (the frame carrying the fault is the one decided) plus the relay's time.
    latency = run.opened_s - since
    assert 0.0 <= latency <= run.frame_interval_s + RELAY_S, latency
    assert run.module.trips == 0  # opened by SPG's command, not by the module's watchdog
    stored = run.store.monitoring(s.monitoring_id)
    assert stored.summary is not None and stored.summary.reason == s.reason
    assert stored.summary.end is (
        MonitoringEnd.MOVEMENT if fault.is_movement else MonitoringEnd.FAULT
    )
    assert len(run.store.frames(stored.id).frame) == s.frames
    assert run.store.permit_changes(monitoring_id=stored.id)[-1].state is not StoredPermit.ON
    assert run.store.verify().ok
    if run.owns_store:
        run.store.close()


@pytest.fixture(scope="module")
def camera_records(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RecordStore]:
    """One store for the camera faults' runs (each run's records are found by its id)."""
    with RecordStore.open(tmp_path_factory.mktemp("camera") / "records.sqlite") as store:
        yield store


def test_lights_off(bench: FaultBench) -> None:
    sim = bench.sim
    run = bench.run(lambda: sim.set_contents(replace(sim.contents, ring_lights=False)))
    assert_beam_off_in_the_faulty_frame(run, Fault.TARGET_ABSENT, "no target in its window")
    assert "no light" in run.summary.reason


def test_one_target_occluded_in_one_camera(bench: FaultBench) -> None:
    target = "R3"  # one of the four targets with windows of their own in this room
    fault = TargetFault(TargetFaultKind.OCCLUDED, "cam1", target)
    run = bench.run(lambda: bench.sim.disturb(fault))
    assert target in run.summary.monitored
    assert_beam_off_in_the_faulty_frame(
        run, Fault.TARGET_ABSENT, f"target {target} in camera cam1: no target in its window"
    )


#: A ray-consistency baseline of a few frames, so that a fault after it costs few frames (the
#: 3-D checks alone during the baseline: tests/workflow/test_monitoring_consistency.py).
SHORT_BASELINE = 3


@pytest.mark.parametrize(
    ("size", "fault", "words"),
    [
        # A spot of 0.2 target radii (its 1-pixel floor) on R5's rim pulls its centroid in cam2
        # along the epipolar line of R5's two rays (cam1, cam2): the residual absorbs it, the 3-D
        # displacement stays within the tolerance; the window's mass does not.
        (0.2, Fault.RAY_INCONSISTENT, "window's brightness changed by +"),
        # The matrix's 0.8 radii: the centroid pulled beyond the tolerance, named as what it is.
        (0.8, Fault.RAY_INCONSISTENT, "window's brightness changed by +"),
        # The annual QA's 2 radii reaches the window's border.
        (2.0, Fault.TARGET_AT_EDGE, "reaches its window's border"),
    ],
)
def test_a_stray_reflection_touching_a_target(
    bench: FaultBench, size: float, fault: Fault, words: str
) -> None:
    """A saturated spot on R5's rim in one camera, after the ray-consistency baseline: held in
    its frame, naming the target and the camera."""
    reflection = TargetFault(TargetFaultKind.REFLECTION, "cam2", "R5", offset=1.0, size=size)
    at = SHORT_BASELINE + 2  # the second frame after the baseline
    run = bench.run(lambda: bench.sim.disturb(reflection), at=at, baseline_frames=SHORT_BASELINE)
    assert_beam_off_in_the_faulty_frame(run, fault, "target R5 in camera cam2", at)
    assert words in run.summary.reason


class FailingDriver:
    """A camera driver that fails from its ``at``-th read on (1-based), below the rig's guard:
    ``hang`` blocks (until the test releases it, then raises, never reading again), ``raise``
    raises an error of the driver's own kind, as a vendor library does."""

    def __init__(self, source: FrameSource, at: int, how: str) -> None:
        self.source = source
        self._at = at
        self._how = how
        self._reads = 0
        self.released = threading.Event()

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.source.cameras

    def read(self) -> tuple[Frame, ...]:
        self._reads += 1
        if self._reads >= self._at:
            if self._how == "hang":
                self.released.wait(10.0)
                raise OSError("cam1: the hung read was released after the test")
            raise OSError(5, "cam1: USB bulk transfer failed (LIBUSB_ERROR_IO)")
        return self.source.read()

    def close(self) -> None:
        pass


def _scheduled(
    kind: CameraFaultKind, count: int = 1, offset_s: float = 0.02
) -> Callable[[FrameSource], FrameSource]:
    """The console's simulation-panel fault on cam2 for the faulty grab and two after it."""
    fault = CameraFault(kind, "cam2", FAULT_AT_GRAB - 1, 3, count, offset_s)
    return lambda sim: FaultyCameras(sim, [fault])


@pytest.mark.parametrize(
    ("source", "words"),
    [
        # The camera returns nothing for the grab (the simulation panel's "drop").
        (_scheduled(CameraFaultKind.MISSING), "camera cam2 delivered no frame"),
        # Frames lost on the way: the counter and the capture time jump ahead.
        (_scheduled(CameraFaultKind.DROP, count=2), "dropped"),
        # A stuck image buffer (the panel's "freeze"); the same image and stamp repeated.
        (_scheduled(CameraFaultKind.FREEZE), "repeats the image"),
        (_scheduled(CameraFaultKind.DUPLICATE), "delivered twice"),
        # The cameras' capture times disagree by 15 ms (the guard allows 5 ms; the panel's 20 ms
        # at this room's 40 ms period also reads as a frame lost, which the guard names first).
        (_scheduled(CameraFaultKind.DESYNC, offset_s=0.015), "out of sync"),
    ],
    ids=["drop", "frames-lost", "freeze", "duplicate", "desync"],
)
def test_a_camera_frame_fault(
    bench: FaultBench,
    camera_records: RecordStore,
    source: Callable[[FrameSource], FrameSource],
    words: str,
) -> None:
    run = bench.run(lambda: None, source=source, store=camera_records)
    assert_beam_off_in_the_faulty_frame(run, Fault.FRAME_FAULT, words)


#: The loop's grab deadline in the hang test: well inside the heartbeat timeout, so that SPG's
#: own fault (not the keeper's missed heartbeat, nor the module's watchdog) opens the relay.
HANG_DEADLINE_S = 0.3


def test_a_camera_read_that_hangs(bench: FaultBench, camera_records: RecordStore) -> None:
    """The grab blocks past the deadline: a recorded frame fault, the relay opened within one
    frame period plus the relay's time of the deadline (counted from the previous frame)."""
    drivers: list[FailingDriver] = []

    def source(sim: FrameSource) -> FrameSource:
        drivers.append(FailingDriver(sim, FAULT_AT_GRAB, "hang"))
        return drivers[-1]

    try:
        run = bench.run(
            lambda: None, source=source, grab_deadline_s=HANG_DEADLINE_S, store=camera_records
        )
        assert run.fault_arrived_s is None  # still hung
        assert run.previous_arrived_s is not None
        assert_beam_off_in_the_faulty_frame(
            run,
            Fault.FRAME_FAULT,
            "no frame within 300 ms: the camera read hangs",
            known_s=run.previous_arrived_s + HANG_DEADLINE_S,
        )
    finally:
        for driver in drivers:
            driver.released.set()


def test_a_camera_driver_that_raises(bench: FaultBench, camera_records: RecordStore) -> None:
    driver = lambda sim: FailingDriver(sim, FAULT_AT_GRAB, "raise")  # noqa: E731
    run = bench.run(lambda: None, source=driver, store=camera_records)
    assert_beam_off_in_the_faulty_frame(
        run, Fault.EXCEPTION, "OSError: [Errno 5] cam1: USB bulk transfer failed"
    )


def test_a_healthy_run_on_the_bench_holds_nothing(bench: FaultBench) -> None:
    # The short baseline of the reflection tests: its gates hold nothing on a healthy room.
    run = bench.run(lambda: None, max_frames=8, baseline_frames=SHORT_BASELINE)
    assert run.summary.end is MonitoringEnd.DOSE_COMPLETE and run.summary.false_holds == 0
    assert run.module.trips == 0
    run.store.close()


def _end(proc: subprocess.Popen[str]) -> None:
    """Kill the process if it still runs, reap it, close its pipe."""
    proc.kill()
    proc.wait(timeout=10)
    if proc.stdout is not None:
        proc.stdout.close()


def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )


def test_relay_simulator_killed(bench: FaultBench, spawned: Spawned, tmp_path: Path) -> None:
    """The relay module's process dies (kill -9) with the beam on: a dead module holds no relay
    closed, and SPG drops the permit within its keeper's period plus the relay's time."""
    proc = spawned.relay
    try:
        assert proc.stdout is not None
        host, port = proc.stdout.readline().strip().rsplit(":", 1)
        interlock = HeartbeatInterlock(
            ModbusRelay(host, int(port), timeout_s=RELAY_S), heartbeat_timeout_s=HEARTBEAT_S
        )
        killed: dict[str, float] = {}

        def kill() -> None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
            killed["at"] = time.time()  # the permit changes carry wall-clock times

        with RecordStore.open(tmp_path / "records.sqlite") as store:
            bench.reset()
            grabs = {"n": 0}
            real = bench.rig.grab  # type: ignore[attr-defined]

            class Rig:
                cameras = bench.sim.cameras

                def grab(self):  # type: ignore[no-untyped-def]
                    grabs["n"] += 1
                    if grabs["n"] == FAULT_AT_GRAB:
                        kill()
                    time.sleep(bench.sim.frame_interval_s)  # real time: the keeper must notice
                    return real()

                def close(self) -> None:
                    pass

            summary = run_monitoring(
                Rig(),
                interlock,
                bench.cameras,
                bench.reference,
                bench.thresholds,
                permit_reason="fault matrix: relay simulator killed (no beam)",
                settings=MonitoringSettings(
                    frame_interval_s=bench.sim.frame_interval_s, max_frames=60, batch_frames=4
                ),
                records=MonitoringRecords(store, calibrations(store, bench.sim.cameras)),
            )
            interlock.close()
            assert interlock.state is not PermitState.ON
            assert summary.end is MonitoringEnd.FAULT and summary.beam_on_frames >= 4
            assert f"modbus {host}:{port}" in summary.reason and "failed" in summary.reason
            faults = [c for c in interlock.changes if c.state is PermitState.FAULT]
            assert faults and faults[0].reason.startswith(
                f"relay link failed: modbus {host}:{port}"
            )
            assert summary.reason.startswith("the interlock dropped the permit: relay modbus")
            # SPG knew within its keeper's period plus the relay's time, and the loop in a frame.
            keeper_s = interlock.heartbeat_timeout_s / 4
            budget = keeper_s + RELAY_S + bench.sim.frame_interval_s
            assert faults[0].time_s - killed["at"] <= budget, faults[0].time_s - killed["at"]
            stored = store.monitoring(summary.monitoring_id)
            assert stored.summary is not None and stored.summary.reason == summary.reason
            assert len(store.frames(stored.id).frame) == summary.frames
            assert store.permit_changes(monitoring_id=stored.id)[-1].state is not StoredPermit.ON
            assert store.verify().ok
    finally:
        _end(proc)
        bench.reset()


def test_chair_simulator_killed_mid_move(spawned: Spawned) -> None:
    """The chair controller's process dies during a move (kill -9): the move fails with the link
    lost and the position unknown; the beam permit, never raised while positioning, stays off."""
    proc = spawned.chair
    module = RelayModule(WATCHDOG_S)
    interlock = HeartbeatInterlock(SimulatedRelay(module), heartbeat_timeout_s=HEARTBEAT_S)
    try:
        assert proc.stdout is not None
        chair = SerialChair.open(proc.stdout.readline().strip(), ack_timeout_s=2.0)
        threading.Timer(0.3, lambda: os.kill(proc.pid, signal.SIGKILL)).start()
        started = time.monotonic()
        with pytest.raises(DeviceFault, match=r"link lost during MOVE .*position is unknown"):
            chair.move(PatientMotion(np.array([20.0, 0.0, 0.0])))  # 1 s at 20 mm/s
        assert time.monotonic() - started < 1.0 + 2.0  # noticed, not waited out
        with pytest.raises(DeviceFault, match="link is down"):
            chair.position()
        chair.close()
        assert interlock.state is PermitState.OFF and not module.contact()
    finally:
        interlock.close()
        _end(proc)


def test_sigstop_of_spg(spawned: Spawned) -> None:
    """SPG stopped (SIGSTOP) with the beam on: nothing in SPG runs, so the relay module's own
    watchdog opens the contact; on SIGCONT SPG finds the heartbeat missed, records the fault and
    ends cleanly, with every committed frame kept."""
    module, proc, path = spawned.spg_module, spawned.spg, spawned.spg_records
    try:
        assert proc.stdout is not None
        reported = 0
        for line in proc.stdout:
            if line.startswith("frames"):
                reported = int(line.split()[1])
                if reported >= 20:
                    break
        assert reported >= 20 and module.contact(), "the permit was not on before the stop"
        os.kill(proc.pid, signal.SIGSTOP)
        stopped = time.monotonic()
        while module.contact() and time.monotonic() - stopped < 5.0:
            time.sleep(0.01)
        opened = module.opened_at()[-1]
        assert module.trips == 1 and not module.contact()  # the module's watchdog opened it
        assert opened - stopped <= WATCHDOG_S + 0.05, opened - stopped
        os.kill(proc.pid, signal.SIGCONT)
        rest, _ = proc.communicate(timeout=60)
    finally:
        _end(proc)
    assert proc.returncode == 0
    lines = rest.splitlines()
    end = [line for line in lines if line.startswith("end")]
    reported = max([reported, *(int(w.split()[1]) for w in lines if w.startswith("frames"))])
    assert end and end[0].startswith("end fault")
    with RecordStore.open(path) as store:
        stored = store.monitoring(1)
        assert stored.summary is not None and stored.summary.end is MonitoringEnd.FAULT
        reason = stored.summary.reason or ""
        assert reason in end[0]  # the reason shown is the one recorded
        assert "heartbeat missed by" in reason or "reads OPEN" in reason, reason
        assert len(store.frames(stored.id).frame) >= reported
        assert store.permit_changes(monitoring_id=stored.id)[-1].state is not StoredPermit.ON
        assert store.verify().ok


def test_database_locked(
    bench: FaultBench, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Another process holds the records database locked during monitoring: the write waits,
    the loop stalls, the keeper drops the permit on the missed heartbeat; the failed write ends
    the run and its beam-off goes to the journal, which the next start writes in."""
    from spg.store import engine

    monkeypatch.setattr(engine, "BUSY_TIMEOUT_S", 1.5)  # not the 10 s of the clinic
    path = tmp_path / "records.sqlite"
    store = RecordStore.open(path)
    interlock, module = bench.interlock()
    locker = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    grabs = {"n": 0}
    real = bench.rig.grab  # type: ignore[attr-defined]
    locked: dict[str, float] = {}

    class Rig:
        cameras = bench.sim.cameras

        def grab(self):  # type: ignore[no-untyped-def]
            grabs["n"] += 1
            if grabs["n"] == FAULT_AT_GRAB:
                locker.execute("BEGIN EXCLUSIVE")
                locked["at"] = time.monotonic()
            return real()

        def close(self) -> None:
            pass

    bench.reset()
    try:
        with pytest.raises(StoreError, match=r"beam-off journal"):
            run_monitoring(
                Rig(),
                interlock,
                bench.cameras,
                bench.reference,
                bench.thresholds,
                permit_reason="fault matrix: database locked (no beam)",
                settings=MonitoringSettings(
                    frame_interval_s=bench.sim.frame_interval_s, max_frames=60, batch_frames=4
                ),
                records=MonitoringRecords(store, calibrations(store, bench.sim.cameras)),
            )
        assert interlock.state is not PermitState.ON and not module.contact()
        opened = next(t for t in module.opened_at() if t >= locked["at"])
        # The stalled loop's heartbeat was missed: the keeper's period, the heartbeat timeout and
        # the relay's time — long before the write gave up.
        assert opened - locked["at"] <= interlock.heartbeat_timeout_s * 1.25 + RELAY_S + 0.1
        assert any("heartbeat missed by" in c.reason for c in interlock.changes)
    finally:
        locker.execute("ROLLBACK") if locker.in_transaction else None
        locker.close()
        interlock.close()
        store.close()
        bench.reset()
    entries, _ = read_journal(path.with_name("records.sqlite.journal"))
    assert entries and entries[-1]["kind"] == "finish" and "locked" in entries[-1]["reason"]
    with RecordStore.open(path) as again:  # the next start
        recovery = again.recover()
        assert recovery.journal_entries == len(entries)
        summary = again.monitoring(entries[-1]["monitoring_id"]).summary
        assert summary is not None and summary.end is MonitoringEnd.FAULT
        assert "locked" in (summary.reason or "")
        assert again.permit_changes()[-1].state is not StoredPermit.ON
        assert len(again.frames(entries[-1]["monitoring_id"]).frame) >= FAULT_AT_GRAB - 2
        assert again.verify().ok
