"""What a QA test may need of the room beyond the workflow context: the injected capabilities.

The QA stages never import the simulator.  A room hands them a :class:`QAEnvironment` whose
members are small protocols; the simulated room (:mod:`spg.sim.qa`) provides all of them, with
the truth a real room hides, and a configured room provides only what it really has: its relay,
a :class:`PlacedPhantom` that the physicist places at the isocentre when asked, and the chair
moving in real time (:class:`RealTimeClock`).  A test whose capability is missing raises
:class:`QAUnavailable` naming it; a test whose question the operator answers "no" raises
:class:`QANotRun` and is recorded as not run.

Frames: every pose is ``beam_from_scan`` (mm); times are seconds on the clock the capability
names.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, TypeVar

import numpy as np

from spg.devices.protocols import Interlock, Relay
from spg.errors import StageRefused
from spg.geometry.frames import RigidTransform
from spg.geometry.validate import FloatArray
from spg.room.chair import ChairGeometry
from spg.room.plan import Plan
from spg.workflow.monitoring.realtime import RealtimeSettings

__all__ = [
    "ChairKinematics",
    "CheckedInterlock",
    "FaultBench",
    "HoldWitness",
    "MotionDrive",
    "PhantomTruth",
    "PlacedPhantom",
    "QAEnvironment",
    "QANotRun",
    "QAUnavailable",
    "RealTimeClock",
    "RoomRelay",
    "ServedRelay",
    "SteppedClock",
]


class QAUnavailable(StageRefused):
    """A QA test needs a capability this room does not offer."""


class QANotRun(Exception):
    """The operator declined a step of a QA test: the test ends as not run (never passed).

    Deliberately not an :class:`~spg.errors.SPGError`: the tests' own handlers of device and
    measurement errors (which fail the test) let it through to the runner.
    """


class CheckedInterlock(Interlock, Protocol):
    """A beam permit whose relay can be read back on demand (the daily interlock test)."""

    def read_back(self) -> bool:
        """The relay contact as read back now (True = closed)."""
        ...


class PhantomTruth(Protocol):
    """The QA phantom in the chair and where it really is.

    ``plan`` is the phantom's CT: its reference targets, its hidden target (the plan's tumour)
    and entry points, in the scan frame, mm.
    """

    @property
    def plan(self) -> Plan:
        """The phantom's plan (CT coordinates, scan frame, mm)."""
        ...

    @property
    def target_diameter_mm(self) -> float:
        """Diameter of its reference targets, mm."""
        ...

    def seat(self) -> None:
        """Put the phantom in the chair (the operator's job in a real room)."""
        ...

    def true_beam_from_scan(self) -> RigidTransform:
        """Where the phantom really is now (``beam_from_scan``, mm)."""
        ...


class SteppedClock(Protocol):
    """The clock of the chair's motion, held and stepped by the dynamic test.

    While held, the chair moves only when the test steps the clock, so every frame is taken at
    a known instant of the commanded trajectory; each step is one camera frame interval.
    """

    def hold(self) -> float:
        """Stop the clock; returns its time, s."""
        ...

    def step(self, dt_s: float) -> float:
        """Advance the held clock by ``dt_s``; returns its time, s."""
        ...

    def release(self) -> None:
        """Let the clock run again."""
        ...


class MotionDrive(Protocol):
    """Moves the phantom through the tolerance at a known speed, in real time (latency test)."""

    clock: Callable[[], float]
    """The clock of the cameras' time stamps and of :meth:`crossing_s`, s."""

    def realtime(self, on: bool) -> None:
        """Trigger the cameras on :attr:`clock` (True) or return to their own timing (False)."""
        ...

    def start(self, velocity_mm_s: FloatArray, at_s: float) -> None:
        """Translate the phantom at ``velocity_mm_s`` (beam frame) from ``at_s`` on."""
        ...

    def stop(self) -> None:
        """Stop the phantom's motion (it stays where it is put back: at rest)."""
        ...

    def crossing_s(self, points_scan_mm: FloatArray, tolerance_mm: float) -> float:
        """The true time at which the first of the points moved ``tolerance_mm``, s."""
        ...


class HoldWitness(Protocol):
    """The beam permit over the relay's real transport, and the relay's own record of openings."""

    def open_interlock(self) -> Interlock:
        """A fail-safe permit (off) on the relay module over its transport."""
        ...

    def openings(self) -> list[float]:
        """Times at which the relay contact opened, on :attr:`MotionDrive.clock`, s."""
        ...

    def close(self) -> None:
        """Stop the transport."""
        ...


class FaultBench(Protocol):
    """The faults of the interlock check that need the devices' insides (annual test).

    Camera faults (an exception, a hang, a frozen or stale frame) are injected by the QA code
    itself, around the rig; the relay and the scene need the room.
    """

    def relay_reads(self, contact: bool | None) -> None:
        """Make the relay read back ``contact`` whatever is commanded (``None``: healthy)."""
        ...

    def occlude(self, on: bool) -> None:
        """Hide the phantom's targets from the cameras (an occlusion, the lights off)."""
        ...

    def relay_open(self) -> bool:
        """Whether the relay contact is really open now (the relay's own state)."""
        ...

    def prepare(self) -> None:
        """Prepare what the faults need ahead, so that injecting one costs no time (the
        lights-off backgrounds of the simulated cameras).
        """
        ...

    def relay_deaf(self, on: bool) -> None:
        """Make the relay module deaf to refreshes (its own watchdog then expires)."""
        ...

    def lights(self, on: bool) -> None:
        """Switch the ring lights on or off."""
        ...

    def disturb_target(self, kind: str | None, target: str) -> None:
        """Disturb ``target`` in one camera only: ``"occluded"``, ``"reflection"`` (None: heal)."""
        ...

    def camera_fault(self, kind: str | None) -> None:
        """A frame fault in one camera, below the rig's guard, from the next grab for three
        grabs: ``"drop"``, ``"desync"``, ``"missing"`` (None: healthy).
        """
        ...

    def spawn_relay(self) -> SpawnedRelay:
        """The relay module simulator started as its own process (a few seconds)."""
        ...

    def serve_relay(self) -> ServedRelay:
        """A fresh relay module served over Modbus TCP, for a monitoring process to drive."""
        ...


class ServedRelay(Protocol):
    """A relay module served over its real transport by this process; another drives it."""

    @property
    def address(self) -> tuple[str, int]:
        """Host and port of its Modbus TCP server."""
        ...

    @property
    def heartbeat_timeout_s(self) -> float:
        """The heartbeat timeout a permit on it uses, s."""
        ...

    @property
    def watchdog_s(self) -> float:
        """The module's own watchdog: it opens the contact when not refreshed for this long, s."""
        ...

    @property
    def trips(self) -> int:
        """How often its watchdog opened the contact."""
        ...

    def contact(self) -> bool:
        """Whether the contact is closed now (the module's own state)."""
        ...

    def opened_at(self) -> list[float]:
        """When the contact opened, ``time.monotonic`` s."""
        ...

    def close(self) -> None:
        """Stop the server."""
        ...


@dataclass(frozen=True)
class RoomRelay:
    """The room's own permit relay as a monitoring process of its own opens it (the annual
    check's SIGTERM and SIGSTOP cases in a configured room, docs/QA.md).

    Parameters
    ----------
    open_relay : callable
        Opens the relay's driver; opening sends no command.  It must pickle (a module-level
        function with the room's relay configuration): the monitoring process opens the relay
        with it, and the check opens its own read-back with it.
    description : str
        Where the relay is, for messages.
    heartbeat_timeout_s : float
        The heartbeat timeout of a permit on it (room.toml), s.
    timeout_s : float
        The driver's request timeout (one write opens the contact), s.
    shared : bool
        Its link takes a second client while the monitoring process holds it (Modbus TCP): the
        check reads the relay back through its own connection during the fault.  A serial port
        cannot be shared: the check reads it back only after the hand-over (the monitoring
        process ended or killed, the port closed and reopened by the check).
    watchdog_s : float, optional
        The module's own watchdog time as room.toml states it (``[qa] relay_watchdog_ms``), s.
    """

    open_relay: Callable[[], Relay]
    description: str
    heartbeat_timeout_s: float
    timeout_s: float
    shared: bool
    watchdog_s: float | None = None


class SpawnedRelay(Protocol):
    """A relay module served by another process, which the check kills."""

    def open_interlock(self) -> CheckedInterlock:
        """A permit on that relay, over its transport."""
        ...

    def kill(self) -> None:
        """Kill the module's process (SIGKILL)."""
        ...

    def relay_open(self) -> bool:
        """Whether the module holds its relay open (a dead one does)."""
        ...

    def close(self) -> None:
        """End the process, if it still runs."""
        ...


class PlacedPhantom:
    """The QA phantom of a configured room: placed by the physicist at its nominal pose.

    Its plan is the phantom's CT (reference targets, the hidden target as the plan's tumour,
    an entry point; scan frame, mm).  The physicist places it, when asked, with its hidden target
    at the isocentre and its CT axes along the room's beam axes (the lasers); where it "really"
    is, is that nominal pose — the daily static-localisation test measures SPG against it, as
    TG-142/TG-147 prescribe for a phantom aligned to the lasers.  It knows nothing of where it
    is after a chair move (the end-to-end test needs an independent measurement for that).

    Parameters
    ----------
    plan : Plan
        The phantom's CT.
    target_diameter_mm : float
        Diameter of its reference targets, mm.
    placement : RigidTransform, optional
        Its nominal ``beam_from_scan`` (default: hidden target at the isocentre, CT axes along
        the beam axes).
    """

    def __init__(
        self, plan: Plan, target_diameter_mm: float, placement: RigidTransform | None = None
    ) -> None:
        self._plan = plan
        self._diameter = float(target_diameter_mm)
        if placement is None:
            matrix = np.eye(4)
            matrix[:3, 3] = -np.asarray(plan.tumour_scan, dtype=np.float64)
            placement = RigidTransform(source="scan", target="beam", matrix=matrix)
        self._placement = placement

    @property
    def plan(self) -> Plan:
        """The phantom's CT (scan frame, mm)."""
        return self._plan

    @property
    def target_diameter_mm(self) -> float:
        """Diameter of its reference targets, mm."""
        return self._diameter

    def seat(self) -> None:
        """Nothing: the physicist placed it when the test asked (``Ask.PLACE_QA_PHANTOM``)."""

    def true_beam_from_scan(self) -> RigidTransform:
        """Its nominal placement (``beam_from_scan``, mm)."""
        return self._placement


class RealTimeClock:
    """A :class:`SteppedClock` for a real chair: it cannot be held, so each step waits out the
    frame interval in real time and returns the time then (monotonic, s).
    """

    def __init__(self) -> None:
        self._now = time.monotonic()

    def hold(self) -> float:
        """The time now (a real chair keeps moving)."""
        self._now = time.monotonic()
        return self._now

    def step(self, dt_s: float) -> float:
        """Wait until ``dt_s`` after the last step (at once when late); the time then."""
        target = self._now + dt_s
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        self._now = max(target, time.monotonic())
        return self._now

    def release(self) -> None:
        """Nothing to release."""


@dataclass(frozen=True)
class ChairKinematics:
    """What the dynamic test needs to know of the chair to predict its trajectory.

    Parameters
    ----------
    geometry : ChairGeometry
        Its kinematics (``spg.room.chair``).
    speed_mm_s, speed_deg_s : float
        Its axis speeds: every axis moves together and all arrive together.
    """

    geometry: ChairGeometry
    speed_mm_s: float
    speed_deg_s: float


@dataclass(frozen=True)
class QAEnvironment:
    """The capabilities a room offers its QA tests (``None``: not available there).

    Parameters
    ----------
    interlock : callable, optional
        Opens the room's beam permit (off).
    phantom : PhantomTruth, optional
        A phantom whose true pose is known at every moment (the simulated room).
    placed_phantom : PhantomTruth, optional
        A phantom known only at its nominal placement (a configured room's
        :class:`PlacedPhantom`): enough for the static and dynamic tests.
    chair_clock : SteppedClock, optional
    motion : MotionDrive, optional
    witness : callable, optional
        Opens a :class:`HoldWitness` (the relay on its real transport).
    faults : FaultBench, optional
    room_relay : RoomRelay, optional
        The room's own relay as another process opens it (a configured room's process-level
        faults).
    chair : ChairKinematics, optional
        The chair's kinematics and speeds (the known trajectory of the dynamic test).
    frame_interval_s : float
        The cameras' frame interval.
    monitoring_tolerance_mm : float
        The treatment tolerance the beam-hold latency test moves the phantom through (§8.5).
    simulated : bool
        The room is simulated (QA refusal of patient stages applies to configured rooms).
    room_name : str
    realtime : RealtimeSettings
        How the room runs its monitoring loop (``[monitoring]`` of ``room.toml``: thread,
        scheduling, affinity). The beam-hold latency tests run the loop as a treatment does, so
        the latency they measure is the treatment's, not that of an unscheduled loop (the fault
        checks judge the outcome, not the time, and their timed faults need the 60 frames to
        outlast the heartbeat timeout: they keep the plain loop).
    """

    interlock: Callable[[], CheckedInterlock] | None = None
    phantom: PhantomTruth | None = None
    placed_phantom: PhantomTruth | None = None
    chair_clock: SteppedClock | None = None
    motion: MotionDrive | None = None
    witness: Callable[[], HoldWitness] | None = None
    faults: FaultBench | None = None
    room_relay: RoomRelay | None = None
    chair: ChairKinematics | None = None
    frame_interval_s: float = 0.04
    monitoring_tolerance_mm: float = 2.0
    simulated: bool = False
    room_name: str = "room"
    realtime: RealtimeSettings = field(default_factory=RealtimeSettings)

    def phantom_for(self, test: str) -> PhantomTruth:
        """The phantom, or :class:`QAUnavailable` naming the test."""
        return _need(self.phantom, "phantom", test)

    def placed_phantom_for(self, test: str) -> PhantomTruth:
        """The phantom with known truth, else the placed one, else :class:`QAUnavailable`."""
        if self.phantom is not None:
            return self.phantom
        return _need(self.placed_phantom, "placed_phantom", test)

    def interlock_for(self, test: str) -> Callable[[], CheckedInterlock]:
        """The permit opener, or :class:`QAUnavailable`."""
        return _need(self.interlock, "interlock", test)

    def chair_clock_for(self, test: str) -> SteppedClock:
        """The stepped chair clock, or :class:`QAUnavailable`."""
        return _need(self.chair_clock, "chair_clock", test)

    def motion_for(self, test: str) -> MotionDrive:
        """The phantom's motion drive, or :class:`QAUnavailable`."""
        return _need(self.motion, "motion", test)

    def witness_for(self, test: str) -> Callable[[], HoldWitness]:
        """The relay witness opener, or :class:`QAUnavailable`."""
        return _need(self.witness, "witness", test)

    def chair_for(self, test: str) -> ChairKinematics:
        """The chair's kinematics, or :class:`QAUnavailable`."""
        return _need(self.chair, "chair", test)

    def faults_for(self, test: str) -> FaultBench:
        """The fault bench, or :class:`QAUnavailable`."""
        return _need(self.faults, "faults", test)


_T = TypeVar("_T")


def _need(value: _T | None, capability: str, test: str) -> _T:
    if value is None:
        raise QAUnavailable(
            f"QA test {test} needs {_WHAT[capability]}, which this room does not offer "
            "(docs/QA.md: the tests of a configured room)"
        )
    return value


_WHAT = {
    "interlock": "the beam permit relay",
    "phantom": "a QA phantom with known truth (its position after the chair moved it, measured "
    "independently)",
    "placed_phantom": "a QA phantom (room.toml [qa] phantom_plan: the phantom's CT)",
    "chair_clock": "a chair whose motion can be clocked frame by frame",
    "motion": "a phantom moved at a known speed with known truth",
    "witness": "the relay's own record of its openings over its real transport",
    "faults": "a fault-injection bench",
    "chair": "the chair's kinematics and speeds (room.toml [qa] chair_speed_mm_s and "
    "chair_speed_deg_s)",
}
