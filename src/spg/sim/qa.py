"""The simulated room's side of the QA programme: its capabilities and its defects (docs/QA.md).

:func:`qa_environment` hands the QA tests (:mod:`spg.workflow.qa`) what only a simulator can
give: a phantom with known truth (the standard head, whose CT is the room's plan), the chair's
clock held and stepped frame by frame, the phantom moved at a known speed in real time with the
true instant it crossed a tolerance, the permit relay served over its real transport (Modbus TCP
on 127.0.0.1) with the relay's own record of when its contact opened, and a fault bench.

:class:`SimDefect` names the defects a QA test must catch; :func:`apply_defects` builds them into
a :class:`~spg.sim.room.SimulatedRoom` after its cameras were calibrated (in the records of an
earlier invocation, or of a test's fixture): a defect put in before the calibration would be
calibrated away, as it would in a real room.
"""

from __future__ import annotations

import enum
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Protocol

import numpy as np

from spg.config import (
    RoomConfig,
    SimChairConfig,
    SimInterlockConfig,
)
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.protocols import Interlock
from spg.devices.rig import GuardedRig
from spg.errors import DeviceFault, InputError
from spg.geometry.camera import Camera, Exterior
from spg.geometry.frames import RigidTransform
from spg.geometry.rotation import matrix_from_axis_angle
from spg.geometry.validate import FloatArray, as_array
from spg.room.chair import ChairGeometry
from spg.room.control_frame import ControlFrame
from spg.room.elements import TargetSet
from spg.room.model import Room, SceneContents
from spg.room.plan import Plan
from spg.sim.camera_faults import (
    CameraFault,
    CameraFaultKind,
    FaultyCameras,
    TargetFault,
    TargetFaultKind,
)
from spg.sim.cameras import SimulatedCameras
from spg.sim.chair import ChairModel
from spg.sim.patient_motion import PatientMotionModel
from spg.sim.relay import ModbusRelaySimulator, RelayModule
from spg.workflow.context import SceneKind
from spg.workflow.monitoring.realtime import RealtimeSettings
from spg.workflow.qa.environment import (
    ChairKinematics,
    CheckedInterlock,
    QAEnvironment,
    SteppedClock,
)

__all__ = [
    "CAMERA_BUMP_DEG",
    "CHAIR_OVERSHOOT",
    "CONTROL_FRAME_SCALE",
    "FRAME_LATENCY_S",
    "REFLECTION_SIZE",
    "SLOW_RELAY_S",
    "QARoom",
    "SimDefect",
    "apply_defects",
    "parse_defects",
    "qa_environment",
]

#: The camera bump: the first camera turned about its vertical axis, degrees.
CAMERA_BUMP_DEG = 0.2
#: The control frame's targets scaled about their centroid by this factor (0.3 %: 1.5 mm at
#: 0.5 mm from the centre — a frame surveyed at the wrong temperature, or a wrong survey).
CONTROL_FRAME_SCALE = 1.003
#: The slow relay: its contact opens this long after the open command, s.
SLOW_RELAY_S = 0.150
#: The overshooting chair: every move runs past its target by this fraction of the move.
CHAIR_OVERSHOOT = 0.30
#: Frames the simulated frame grabber queues for a late consumer in real-time mode.
_GRABBER_BUFFER = 4
#: The stray reflection of the annual fault check: a saturated spot this many target radii
#: across, centred on the target's rim in one camera.
REFLECTION_SIZE = 2.0
#: The latency added in the frame path: frames show the room this long before their stamp, s.
FRAME_LATENCY_S = 0.150


class QARoom(Protocol):
    """What the QA capabilities use of :class:`spg.sim.room.SimulatedRoom` (which builds them:
    this module does not import it).
    """

    config: RoomConfig
    room: Room
    plan: Plan
    chair_model: ChairModel
    chair_geometry: ChairGeometry
    rig: GuardedRig
    interlock_config: SimInterlockConfig
    relay_open_delay_s: float
    relay_module: RelayModule | None

    @property
    def cameras(self) -> SimulatedCameras:
        """The camera simulator."""
        ...

    @property
    def chair_clock(self) -> SteppedClock:
        """The chair controller's clock."""
        ...

    def prepare(self, scene: SceneKind) -> None:
        """Set the scene."""
        ...

    def interlock(self) -> CheckedInterlock:
        """A permit on a simulated relay module."""
        ...

    def true_beam_from_scan(self) -> RigidTransform:
        """The head's true pose."""
        ...


class SimDefect(enum.Enum):
    """Defects of the simulated room that the QA tests must catch (``--sim-defect NAME``)."""

    CAMERA_BUMP = "camera-bump"
    SCALED_CONTROL_FRAME = "scaled-control-frame"
    SLOW_RELAY = "slow-relay"
    CHAIR_OVERSHOOT = "chair-overshoot"
    FRAME_LATENCY = "frame-latency"


def parse_defects(names: Iterable[str]) -> tuple[SimDefect, ...]:
    """The defects named (``camera-bump`` …); an unknown name is an :class:`InputError`."""
    out = []
    for name in names:
        try:
            out.append(SimDefect(name))
        except ValueError:
            known = ", ".join(d.value for d in SimDefect)
            raise InputError(
                f"unknown defect {name!r} (known: {known})", field="--sim-defect"
            ) from None
    return tuple(out)


def _bumped(camera: Camera, degrees: float) -> Camera:
    """The camera turned by ``degrees`` about its own image y axis (through its centre)."""
    R = camera.exterior.rotation
    turn = matrix_from_axis_angle(R[1] * math.radians(degrees))
    exterior = Exterior.from_matrix(camera.exterior.centre, R @ turn.T)
    return replace(camera, exterior=exterior)


def _scaled(frame: ControlFrame, factor: float) -> ControlFrame:
    t = frame.targets
    centre = t.points.mean(axis=0)
    targets = TargetSet(
        t.frame, t.ids, centre + factor * (t.points - centre), t.normals, t.diameters_mm
    )
    return ControlFrame(targets, frame.beam_from_frame)


def apply_defects(sim: QARoom, defects: Iterable[SimDefect]) -> None:
    """Build ``defects`` into the simulated room (after its calibration; see the module notes)."""
    cameras = sim.cameras
    for defect in defects:
        if defect is SimDefect.CAMERA_BUMP:
            name = cameras.cameras[0]
            cameras.true_cameras[name] = _bumped(cameras.true_cameras[name], CAMERA_BUMP_DEG)
            cameras.close()  # the prepared backgrounds belong to the old pose
        elif defect is SimDefect.SCALED_CONTROL_FRAME:
            cameras.room = replace(
                cameras.room, control_frame=_scaled(cameras.room.control_frame, CONTROL_FRAME_SCALE)
            )
        elif defect is SimDefect.SLOW_RELAY:
            sim.relay_open_delay_s = SLOW_RELAY_S
        elif defect is SimDefect.CHAIR_OVERSHOOT:
            sim.chair_model.overshoot = CHAIR_OVERSHOOT
        elif defect is SimDefect.FRAME_LATENCY:
            cameras.latency_s = FRAME_LATENCY_S


class _Phantom:
    """The standard head as the QA phantom: its plan is its CT, the simulator knows its pose."""

    def __init__(self, sim: QARoom) -> None:
        self._sim = sim

    @property
    def plan(self) -> Plan:
        return self._sim.plan

    @property
    def target_diameter_mm(self) -> float:
        return float(np.max(self._sim.room.head.reference.diameters_mm))

    def seat(self) -> None:
        self._sim.prepare(SceneKind.TREATMENT)

    def true_beam_from_scan(self) -> RigidTransform:
        return self._sim.true_beam_from_scan()


class _ChairClock:
    def __init__(self, sim: QARoom) -> None:
        self._clock = sim.chair_clock

    def hold(self) -> float:
        return self._clock.hold()

    def step(self, dt_s: float) -> float:
        return self._clock.step(dt_s)

    def release(self) -> None:
        self._clock.release()


class _Motion:
    """The phantom translated at a known speed on the cameras' real-time clock."""

    def __init__(self, sim: QARoom) -> None:
        self._sim = sim
        self.clock: Callable[[], float] = time.monotonic
        self._model: PatientMotionModel | None = None
        self._start = 0.0

    def realtime(self, on: bool) -> None:
        # A frame grabber's ring buffer of a few frames: on a loaded host a late frame arrives
        # late (and counts in the latency) instead of being dropped.
        self._sim.cameras.set_clock(self.clock if on else None, buffer_frames=_GRABBER_BUFFER)
        self._sim.rig.guard.reset()

    def start(self, velocity_mm_s: FloatArray, at_s: float) -> None:
        v = as_array(velocity_mm_s, (3,), "velocity_mm_s")
        self._model = PatientMotionModel(drift_mm_per_s=v)
        self._start = float(at_s)
        self._sim.cameras.set_motion(self._model, start_s=self._start)

    def stop(self) -> None:
        self._sim.cameras.set_motion(None)
        self._model = None

    def crossing_s(self, points_scan_mm: FloatArray, tolerance_mm: float) -> float:
        """Bisection on the true motion of the points (the simulator's truth), s."""
        if self._model is None:
            raise InputError("the phantom is not moving", field="motion")
        rest = self._sim.true_beam_from_scan().apply(points_scan_mm)
        model = self._model

        def moved(t: float) -> float:
            now = model.at(t).apply(rest)
            return float(np.sqrt(((now - rest) ** 2).sum(axis=1)).max())

        lo, hi = 0.0, 1.0
        while moved(hi) < tolerance_mm:
            lo, hi = hi, 2.0 * hi
            if hi > 3600.0:
                raise InputError("the phantom never crosses the tolerance", field="motion")
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if moved(mid) < tolerance_mm else (lo, mid)
        return self._start + hi


class _Witness:
    """The permit relay as a Modbus TCP server; its module records when its contact opened."""

    def __init__(self, sim: QARoom) -> None:
        cfg = sim.interlock_config
        self._module = RelayModule(
            cfg.watchdog_ms / 1000.0, clock=time.monotonic, open_delay_s=sim.relay_open_delay_s
        )
        self._server = ModbusRelaySimulator(self._module)
        self._host, self._port = self._server.start()
        self._timeout_s = cfg.heartbeat_timeout_ms / 1000.0

    def open_interlock(self) -> Interlock:
        relay = ModbusRelay(self._host, self._port, timeout_s=0.5)
        return HeartbeatInterlock(relay, heartbeat_timeout_s=self._timeout_s)

    def openings(self) -> list[float]:
        return self._module.opened_at()

    def close(self) -> None:
        self._server.stop()


_SIM_INTERLOCK = (sys.executable, "-m", "spg", "sim", "interlock", "--port", "0")


class _SpawnedRelay:
    """The relay module simulator as its own process (``spg sim interlock``), to be killed."""

    def __init__(self, sim: QARoom) -> None:
        cfg = sim.interlock_config
        self._process = subprocess.Popen(
            [*_SIM_INTERLOCK, "--watchdog-ms", str(cfg.watchdog_ms)],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=os.environ | {"PYTHONUNBUFFERED": "1"},
        )
        assert self._process.stdout is not None
        address = self._process.stdout.readline().strip()
        host, _, port = address.rpartition(":")
        if not port.isdigit():
            self.close()
            raise DeviceFault("the relay module simulator process did not start")
        self._relay = ModbusRelay(host, int(port), timeout_s=0.2)
        self._timeout_s = cfg.heartbeat_timeout_ms / 1000.0

    def open_interlock(self) -> CheckedInterlock:
        return HeartbeatInterlock(self._relay, heartbeat_timeout_s=self._timeout_s)

    def kill(self) -> None:
        self._process.kill()
        self._process.wait(timeout=10)

    def relay_open(self) -> bool:
        # A dead module holds no relay closed: its contact is open once the process is gone.
        return self._process.poll() is not None

    def close(self) -> None:
        self._process.kill()
        self._process.wait(timeout=10)
        if self._process.stdout is not None:
            self._process.stdout.close()


class _Faults:
    def __init__(self, sim: QARoom) -> None:
        self._sim = sim
        self._rig_source = sim.rig.source

    def _module(self) -> RelayModule:
        module = self._sim.relay_module
        if module is None:
            raise InputError("no permit has been opened", field="interlock")
        return module

    def relay_reads(self, contact: bool | None) -> None:
        self._module().stick(contact)

    def occlude(self, on: bool) -> None:
        contents = SceneContents.system_check() if on else SceneContents.treatment()
        current = self._sim.cameras.contents
        self._sim.cameras.set_contents(replace(contents, distractors=current.distractors))

    def relay_open(self) -> bool:
        return not self._module().contact()  # the contact, not its (maybe stuck) read-back

    def prepare(self) -> None:
        self.lights(False)
        self._sim.cameras.read()  # the simulator's own read: the rig's guard does not see it
        self.lights(True)

    def relay_deaf(self, on: bool) -> None:
        module = self._sim.relay_module
        if module is not None:
            module.deaf = on

    def lights(self, on: bool) -> None:
        cameras = self._sim.cameras
        cameras.set_contents(replace(cameras.contents, ring_lights=on))

    def disturb_target(self, kind: str | None, target: str) -> None:
        cameras = self._sim.cameras
        if kind is None:
            cameras.disturb()
            return
        fault = TargetFault(TargetFaultKind(kind), cameras.cameras[0], target, size=REFLECTION_SIZE)
        cameras.disturb(fault)

    def camera_fault(self, kind: str | None) -> None:
        rig = self._sim.rig
        if kind is None:
            rig.source = self._rig_source
            return
        fault = CameraFault(CameraFaultKind(kind), self._rig_source.cameras[0], at_grab=0, grabs=3)
        rig.source = FaultyCameras(self._rig_source, [fault])

    def spawn_relay(self) -> _SpawnedRelay:
        return _SpawnedRelay(self._sim)

    def serve_relay(self) -> _ServedRelay:
        return _ServedRelay(self._sim)


class _ServedRelay:
    """A fresh relay module behind a Modbus TCP server of this process (another drives it)."""

    def __init__(self, sim: QARoom) -> None:
        cfg = sim.interlock_config
        self.watchdog_s = cfg.watchdog_ms / 1000.0
        self.heartbeat_timeout_s = cfg.heartbeat_timeout_ms / 1000.0
        self._module = RelayModule(self.watchdog_s, clock=time.monotonic)
        self._server = ModbusRelaySimulator(self._module)
        self.address = self._server.start()

    @property
    def trips(self) -> int:
        return self._module.trips

    def contact(self) -> bool:
        return self._module.contact()

    def opened_at(self) -> list[float]:
        return self._module.opened_at()

    def close(self) -> None:
        self._server.stop()


def qa_environment(sim: QARoom) -> QAEnvironment:
    """Every QA capability of the simulated room."""
    chair = sim.config.chair
    assert isinstance(chair, SimChairConfig)
    return QAEnvironment(
        interlock=sim.interlock,
        phantom=_Phantom(sim),
        chair_clock=_ChairClock(sim),
        motion=_Motion(sim),
        witness=lambda: _Witness(sim),
        faults=_Faults(sim),
        chair=ChairKinematics(sim.chair_geometry, chair.speed_mm_s, chair.speed_deg_s),
        frame_interval_s=sim.cameras.frame_interval_s,
        monitoring_tolerance_mm=sim.config.tolerances.monitoring_mm,
        simulated=True,
        room_name=sim.config.name,
        realtime=RealtimeSettings.from_config(sim.config.monitoring),
    )
