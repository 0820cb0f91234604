"""Open the chair and the beam permit that a :class:`~spg.config.RoomConfig` asks for.

Part of the composition root (it picks the simulators or the real drivers).

Simulated devices are the in-process simulators (no wire): :class:`SimulatedChair` on a
:class:`ChairModel` and a :class:`HeartbeatInterlock` on a :class:`SimulatedRelay`.  Real devices
are the serial chair, the Modbus TCP relay and the DCON serial relay.  The cameras are opened by
:func:`spg.assembly.rig.open_rig`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from spg.config import (
    ChairConfig,
    InterlockConfig,
    ModbusInterlockConfig,
    SerialChairConfig,
    SerialInterlockConfig,
    SimChairConfig,
    SimInterlockConfig,
)
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.protocols import Chair, PermitChange, Relay
from spg.devices.serial_chair import SerialChair
from spg.devices.serial_relay import DconRelay
from spg.room.chair import ChairGeometry
from spg.sim.chair import ChairModel, SimulatedChair
from spg.sim.relay import RelayModule, SimulatedRelay

__all__ = ["open_chair", "open_interlock", "open_relay", "sim_chair_model"]


def sim_chair_model(config: SimChairConfig) -> ChairModel:
    """The simulated chair controller a configuration describes (seeded, deterministic)."""
    return ChairModel(
        ChairGeometry(has_roll_axis=config.roll_axis),
        rng=np.random.default_rng(config.seed),
        load_kg=config.load_kg,
        zero=config.zero,
        speed_mm_s=config.speed_mm_s,
        speed_deg_s=config.speed_deg_s,
    )


def open_chair(config: ChairConfig) -> Chair:
    """Open the configured chair.

    Raises
    ------
    DeviceFault
        A real chair cannot be reached.
    """
    if isinstance(config, SerialChairConfig):
        return SerialChair.open(
            config.port,
            baud=config.baud,
            ack_timeout_s=config.ack_timeout_s,
            move_timeout_s=config.move_timeout_s,
        )
    return SimulatedChair(sim_chair_model(config))


def open_relay(config: InterlockConfig) -> Relay:
    """Open the configured permit relay."""
    if isinstance(config, ModbusInterlockConfig):
        return ModbusRelay(
            config.host,
            config.port,
            coil=config.coil,
            unit=config.unit,
            timeout_s=config.timeout_ms / 1000.0,
        )
    if isinstance(config, SerialInterlockConfig):
        return DconRelay.open(
            config.port,
            baud=config.baud,
            address=config.address,
            channel=config.channel,
            timeout_s=config.timeout_ms / 1000.0,
        )
    assert isinstance(config, SimInterlockConfig)
    return SimulatedRelay(RelayModule(config.watchdog_ms / 1000.0))


def open_interlock(
    config: InterlockConfig, *, on_change: Callable[[PermitChange], None] | None = None
) -> HeartbeatInterlock:
    """Open the configured beam permit (OFF, relay verified open)."""
    return HeartbeatInterlock(
        open_relay(config),
        heartbeat_timeout_s=config.heartbeat_timeout_ms / 1000.0,
        on_change=on_change,
    )
