"""A configured room's QA capabilities (docs/QA.md: the tests of a configured room).

Part of the composition root.  A room with real devices offers its QA tests what it really has:
the permit relay (the daily interlock test, the latency test's relay read-back, the fault
check), the QA phantom of ``[qa] phantom_plan`` that the physicist places at the isocentre when
asked, and — with the chair's speeds in ``[qa]`` — the chair moving in real time (dynamic
localisation, and the latency test's crossings timed by its read-back).  The fault check injects
its software faults around the room's rig and prompts for the physical ones; the end-to-end test
takes the physicist's independent measurement (docs/QA.md, "A configured room").
"""

from __future__ import annotations

import functools
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from spg.assembly.devices import open_chair, open_interlock, open_relay
from spg.config import ModbusInterlockConfig, RoomConfig, SerialInterlockConfig
from spg.errors import InputError
from spg.formats.plan import read_plan, write_plan
from spg.room.chair import ChairGeometry
from spg.workflow.monitoring.realtime import RealtimeSettings
from spg.workflow.qa.environment import (
    ChairKinematics,
    PlacedPhantom,
    QAEnvironment,
    RealTimeClock,
    RoomRelay,
)

if TYPE_CHECKING:
    from spg.sim.room import SimulatedRoom

__all__ = [
    "configured_qa_environment",
    "configured_simulator_room",
    "phantom_plan_path",
    "room_relay",
]


def phantom_plan_path(config: RoomConfig) -> Path | None:
    """``[qa] phantom_plan``, relative to the directory of room.toml."""
    name = config.qa.phantom_plan
    if name is None:
        return None
    path = Path(name)
    if path.is_absolute() or config.source.startswith("<"):
        return path
    return Path(config.source).parent / path


def room_relay(config: RoomConfig) -> RoomRelay | None:
    """The room's relay as a monitoring process of its own opens it (None: an in-process
    simulated relay, which no other process can reach).
    """
    relay = config.interlock
    if isinstance(relay, ModbusInterlockConfig):
        where = f"modbus {relay.host}:{relay.port} unit {relay.unit} coil {relay.coil}"
    elif isinstance(relay, SerialInterlockConfig):
        where = f"the serial relay on {relay.port}"
    else:
        return None
    watchdog = config.qa.relay_watchdog_ms
    return RoomRelay(
        open_relay=functools.partial(open_relay, relay),
        description=where,
        heartbeat_timeout_s=relay.heartbeat_timeout_ms / 1000.0,
        timeout_s=relay.timeout_ms / 1000.0,
        shared=isinstance(relay, ModbusInterlockConfig),
        watchdog_s=None if watchdog is None else watchdog / 1000.0,
    )


def configured_qa_environment(config: RoomConfig, frame_interval_s: float | None) -> QAEnvironment:
    """What a room with real devices offers its QA tests.

    Raises
    ------
    InputError
        ``[qa] phantom_plan`` names a missing or invalid plan file.
    """
    path = phantom_plan_path(config)
    phantom = (
        None
        if path is None
        else PlacedPhantom(read_plan(path), config.qa.phantom_target_diameter_mm)
    )
    speeds = (config.qa.chair_speed_mm_s, config.qa.chair_speed_deg_s)
    chair = (
        ChairKinematics(ChairGeometry(), speeds[0], speeds[1])
        if speeds[0] is not None and speeds[1] is not None
        else None
    )
    return QAEnvironment(
        interlock=lambda: open_interlock(config.interlock),
        placed_phantom=phantom,
        room_relay=room_relay(config),
        chair_clock=RealTimeClock() if chair is not None else None,
        chair=chair,
        frame_interval_s=frame_interval_s if frame_interval_s is not None else 0.04,
        monitoring_tolerance_mm=config.tolerances.monitoring_mm,
        simulated=False,
        room_name=config.name,
        realtime=RealtimeSettings.from_config(config.monitoring),
    )


def configured_simulator_room(
    config: RoomConfig, *, seed: int = 0
) -> tuple[SimulatedRoom, QAEnvironment]:
    """The simulated cameras with the chair and the relay ``config`` names (``spg sim chair``,
    ``spg sim interlock`` or real ones, on their transports), and the QA capabilities a
    configured room has (:func:`configured_qa_environment`), its placed phantom the simulated
    room's patient: the plan written to ``[qa] phantom_plan``, its targets' diameter.

    The benchmark and the tests of a configured room's QA run on it; the caller closes the room.

    Raises
    ------
    InputError
        ``config`` has no ``[qa] phantom_plan``.
    DeviceFault
        The chair or the relay cannot be opened.
    """
    from spg.sim.room import SimulatedRoom  # the simulator: only for a simulator room

    path = phantom_plan_path(config)
    if path is None:
        raise InputError(
            "a configured simulator room needs [qa] phantom_plan: the file its phantom's plan "
            "is written to",
            source=config.source,
            field="qa.phantom_plan",
        )
    chair = open_chair(config.chair)
    try:
        sim = SimulatedRoom(
            config, seed=seed, chair=chair, interlock=lambda: open_interlock(config.interlock)
        )
    except BaseException:
        chair.close()
        raise
    try:
        write_plan(path, sim.plan)
        env = configured_qa_environment(config, sim.cameras.frame_interval_s)
        diameter = float(max(sim.room.head.reference.diameters_mm))  # the phantom's targets
        return sim, replace(env, placed_phantom=PlacedPhantom(sim.plan, diameter))
    except BaseException:
        sim.close()
        raise
