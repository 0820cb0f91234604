"""``spg devices check`` on the devices a configuration names (simulated or real)."""

from __future__ import annotations

from spg.assembly.devices import open_chair, open_interlock
from spg.assembly.rig import open_rig
from spg.config import RoomConfig
from spg.devices.check import DeviceOpeners, DevicesReport, check_devices

__all__ = ["OPENERS", "check_configured_devices"]

#: The composition root's device openers: simulators or real drivers, as the configuration says.
OPENERS = DeviceOpeners(chair=open_chair, interlock=open_interlock, rig=open_rig)


def check_configured_devices(config: RoomConfig) -> DevicesReport:
    """Exercise every device of ``config`` once (:func:`spg.devices.check.check_devices`)."""
    return check_devices(config, OPENERS)
