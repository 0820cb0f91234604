"""The fault matrix's bench: the rendered room monitored through the real loop, the permit on a
Modbus TCP relay module (issue 13's fault matrix; tests/workflow/test_fault_matrix.py).

The room is rendered once per test module (the thesis' 512 × 512 cameras: cheap); each run gets
a fresh relay module behind the same Modbus TCP server, a fresh heartbeat interlock on the real
Modbus driver, and records in a fresh store.  A fault is injected just before grab
:data:`FAULT_AT_GRAB`; the run then reports, besides the summary, when the faulty frame
arrived and when the relay's contact opened, both on ``time.monotonic`` (the module's clock).

Camera faults go in below the rig's frame guard, as the console's simulation panel puts them: a
wrapper of the simulated cameras (``source``: e.g. :class:`~spg.sim.camera_faults.FaultyCameras`
with the fault scheduled for that grab, or a driver that hangs or raises) whose frames the
bench's guard then checks.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from spg.devices.deadline import DEFAULT_GRAB_DEADLINE_S
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.protocols import Frame
from spg.devices.rig import FrameSource
from spg.geometry.dlt import DLTCamera
from spg.room.elements import THESIS_CAMERA
from spg.sim.cameras import SimulatedCameras
from spg.sim.relay import ModbusRelaySimulator, RelayModule
from spg.store import RecordStore
from spg.workflow.monitoring.run import (
    MonitoringRecords,
    MonitoringReference,
    MonitoringSettings,
    MonitoringSummary,
    run_monitoring,
)
from tests.workflow._sim_scene import positioned_scene

#: The 1-based grab before which the fault is injected (frame index FAULT_AT_GRAB - 1).
FAULT_AT_GRAB = 6
#: The relay's time: the Modbus driver's request timeout (one write opens the contact), s.
RELAY_S = 0.2
#: The relay module's own watchdog, s (generous: the machine running the tests is shared).
WATCHDOG_S = 0.8
#: The interlock's heartbeat timeout, s.
HEARTBEAT_S = 0.8


def calibrations(store: RecordStore, names: Sequence[str]) -> list[int]:
    """Stand-in accepted calibrations, one per camera (the runs' records need their ids)."""
    return [
        store.record_calibration(
            camera=name,
            station=str(k + 1),
            point_ids=["1", "2", "3", "4", "5", "6"],
            image_mm=np.zeros((6, 2)),
            residuals_mm=np.zeros((6, 2)),
            parameters={"b11": 1.0},
            std_devs={"b11": 0.0},
            sigma0_mm=0.001,
            dof=1,
            iterations=1,
            accepted=True,
        )
        for k, name in enumerate(names)
    ]


@dataclass
class FaultRun:
    """One monitored run with its fault: the summary, the relay module and the times."""

    summary: MonitoringSummary
    module: RelayModule
    interlock: HeartbeatInterlock
    store: RecordStore
    fault_arrived_s: float | None
    frame_interval_s: float
    #: When the frame before the faulty one arrived (module clock), s: the faulty grab was asked
    #: for after it (a hung grab never arrives; its deadline runs from the asking).
    previous_arrived_s: float | None = None
    #: Whether the store is this run's own (else the caller's, shared between runs).
    owns_store: bool = True

    @property
    def opened_s(self) -> float:
        """When the contact opened after the fault (module clock), s."""
        since = (
            self.fault_arrived_s if self.fault_arrived_s is not None else self.previous_arrived_s
        )
        after = [t for t in self.module.opened_at() if t >= (since or 0.0)]
        assert after, f"the relay never opened: {self.module.opened_at()}"
        return after[0]


class _Injecting:
    """The rig with a callable run just before one grab, and when that grab and the one before
    it arrived (returned or raised); with ``source``, the frames come from that wrapper of the
    rig's cameras, through the rig's guard."""

    def __init__(
        self, rig: object, inject: Callable[[], None], at: int, source: FrameSource | None = None
    ) -> None:
        self._rig = rig
        self._inject = inject
        self._at = at
        self._source = source
        self._count = 0
        self.cameras = tuple(rig.cameras)  # type: ignore[attr-defined]
        self.previous_arrived_s: float | None = None
        self.arrived_s: float | None = None

    def grab(self) -> tuple[Frame, ...]:
        self._count += 1
        faulty = self._count == self._at
        if faulty:
            self._inject()
        try:
            if self._source is None:
                return tuple(self._rig.grab())  # type: ignore[attr-defined]
            return tuple(self._rig.guard.validate(self._source.read()))  # type: ignore[attr-defined]
        finally:
            if faulty:
                self.arrived_s = time.monotonic()
            elif self._count == self._at - 1:
                self.previous_arrived_s = time.monotonic()

    def close(self) -> None:
        """The bench's rig stays open."""


@dataclass
class FaultBench:
    """The rendered room, its monitoring set-up and a Modbus TCP relay module server."""

    rig: object
    cameras: list[DLTCamera]
    reference: MonitoringReference
    thresholds: list[int]
    server: ModbusRelaySimulator
    directory: Path
    _runs: int = field(default=0)

    @property
    def sim(self) -> SimulatedCameras:
        source = self.rig.source  # type: ignore[attr-defined]
        assert isinstance(source, SimulatedCameras)
        return source

    def reset(self) -> None:
        """The healthy room back: lights on, no target fault, the guard reset."""
        self.sim.disturb()
        self.sim.set_contents(replace(self.sim.contents, ring_lights=True))
        self.rig.guard.reset()  # type: ignore[attr-defined]

    def interlock(self) -> tuple[HeartbeatInterlock, RelayModule]:
        """A fresh module behind the server and a heartbeat interlock on the Modbus driver."""
        module = RelayModule(WATCHDOG_S)
        self.server.module = module
        relay = ModbusRelay(self.server.host, self.server.port, timeout_s=RELAY_S)
        return HeartbeatInterlock(relay, heartbeat_timeout_s=HEARTBEAT_S), module

    def run(
        self,
        inject: Callable[[], None],
        *,
        max_frames: int = 40,
        at: int = FAULT_AT_GRAB,
        baseline_frames: int = 30,
        source: Callable[[SimulatedCameras], FrameSource] | None = None,
        grab_deadline_s: float = DEFAULT_GRAB_DEADLINE_S,
        store: RecordStore | None = None,
    ) -> FaultRun:
        """Monitor with ``inject`` called before grab ``at`` (1-based), recording; a short
        ray-consistency baseline (``baseline_frames``) lets a fault come after it cheaply.
        ``source`` wraps the simulated cameras below the guard (a camera fault); a grab that
        takes longer than ``grab_deadline_s`` is a fault (the loop's deadline).  The records go
        to ``store`` when given (runs sharing one store save its creation), else to a new one."""
        self._runs += 1
        self.reset()
        owned = store is None
        if store is None:
            store = RecordStore.open(self.directory / f"records-{self._runs}.sqlite")
        interlock, module = self.interlock()
        wrapped = None if source is None else source(self.sim)
        rig = _Injecting(self.rig, inject, at, wrapped)
        try:
            summary = run_monitoring(
                rig,
                interlock,
                self.cameras,
                self.reference,
                self.thresholds,
                permit_reason="fault matrix: no beam",
                settings=MonitoringSettings(
                    frame_interval_s=self.sim.frame_interval_s,
                    max_frames=max_frames,
                    batch_frames=4,
                    consistency_baseline_frames=baseline_frames,
                ),
                records=MonitoringRecords(store, calibrations(store, self.sim.cameras)),
                grab_deadline_s=grab_deadline_s,
            )
        finally:
            interlock.close()
            self.reset()
        interval = self.sim.frame_interval_s
        return FaultRun(
            summary,
            module,
            interlock,
            store,
            rig.arrived_s,
            interval,
            rig.previous_arrived_s,
            owned,
        )


def make_bench(directory: Path) -> FaultBench:
    """The NAC layout with thesis cameras, seed 0; still patient; the server started."""
    scene = positioned_scene(THESIS_CAMERA, 0)
    rig, sim = scene.rig, scene.sim
    cameras, reference, thresholds = scene.cameras, scene.reference, scene.thresholds
    # Prepare the lights-off backgrounds now: a first switch costs a few hundred milliseconds of
    # rendering, which would otherwise fall inside the run and stall the heartbeat.
    sim.set_contents(replace(sim.contents, ring_lights=False))
    sim.read()
    sim.set_contents(replace(sim.contents, ring_lights=True))
    server = ModbusRelaySimulator(RelayModule(WATCHDOG_S))
    server.start()
    return FaultBench(rig, cameras, reference, thresholds, server, directory)
