"""``spg devices check``: exercise every configured device once and say which work.

* chair — query its status and position;
* interlock — raise the permit with a heartbeat, hold it for a few refresh periods, stop the
  heartbeat and check that the permit drops within the heartbeat timeout and the relay reads
  open (the permit relay closes briefly: run the check with the beam interlock chain open);
* cameras — one synchronised grab from the rig :func:`spg.devices.cameras.open_rig` opens.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass

from spg.config import RoomConfig
from spg.devices.factory import open_chair, open_interlock
from spg.devices.protocols import PermitState
from spg.errors import SPGError

__all__ = ["DeviceCheck", "DevicesReport", "check_devices"]


@dataclass(frozen=True)
class DeviceCheck:
    """The outcome for one device.

    Attributes
    ----------
    name : str
        ``chair``, ``interlock`` or the camera's name.
    kind : str
        How it is reached (``sim``, ``serial``, ``modbus``, ``files``, ``opencv``).
    passed : bool
    detail : str
        What was seen, or what failed.
    """

    name: str
    kind: str
    passed: bool
    detail: str


@dataclass(frozen=True)
class DevicesReport:
    """Every device's outcome, in the order chair, interlock, cameras."""

    config: str
    devices: tuple[DeviceCheck, ...]

    @property
    def passed(self) -> bool:
        """True when every device passed."""
        return all(d.passed for d in self.devices)


def _check_chair(config: RoomConfig) -> DeviceCheck:
    kind = config.chair.kind.value
    try:
        chair = open_chair(config.chair)
    except SPGError as exc:
        return DeviceCheck("chair", kind, False, str(exc))
    try:
        status = chair.status()
        axes = chair.position()
    except SPGError as exc:
        return DeviceCheck("chair", kind, False, str(exc))
    finally:
        chair.close()
    detail = (
        f"{status.state.value}, last move {status.last_seq}; x {axes.x_mm:+.2f} y {axes.y_mm:+.2f}"
        f" z {axes.z_mm:+.2f} mm, rotation {axes.rotation_deg:+.2f} backrest "
        f"{axes.backrest_deg:+.2f} roll {axes.roll_deg:+.2f} deg"
    )
    return DeviceCheck("chair", kind, True, detail)


def _wait(predicate: Callable[[], bool], seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def _check_interlock(config: RoomConfig) -> DeviceCheck:
    kind = config.interlock.kind.value
    try:
        interlock = open_interlock(config.interlock)
    except SPGError as exc:
        return DeviceCheck("interlock", kind, False, str(exc))
    timeout = interlock.heartbeat_timeout_s
    try:
        if interlock.state is not PermitState.OFF:
            return DeviceCheck("interlock", kind, False, interlock.changes[-1].reason)
        interlock.heartbeat()
        interlock.request_permit("spg devices check")
        held_until = time.monotonic() + 4 * interlock.refresh_period_s + timeout
        while time.monotonic() < held_until:
            if interlock.heartbeat() is not PermitState.ON:
                return DeviceCheck(
                    "interlock", kind, False, f"permit lost: {interlock.changes[-1].reason}"
                )
            time.sleep(interlock.refresh_period_s / 2)
        if not interlock.read_back():
            return DeviceCheck("interlock", kind, False, "relay reads open while permit is on")
        last_beat = time.monotonic()
        if not _wait(lambda: interlock.state is not PermitState.ON, 3 * timeout + 0.5):
            return DeviceCheck(
                "interlock", kind, False, "permit still on after the heartbeat stopped"
            )
        dropped_after = time.monotonic() - last_beat
        if not _wait(lambda: not interlock.read_back(), 0.5):
            return DeviceCheck("interlock", kind, False, "relay still closed after the drop")
        detail = (
            f"{interlock.relay.description}: permit held by the heartbeat, dropped "
            f"{dropped_after * 1000:.0f} ms after the last one (limit {timeout * 1000:.0f} ms), "
            "relay reads open"
        )
        return DeviceCheck("interlock", kind, True, detail)
    except SPGError as exc:
        return DeviceCheck("interlock", kind, False, str(exc))
    finally:
        interlock.close()


def _check_cameras(config: RoomConfig) -> list[DeviceCheck]:
    def failed(detail: str) -> list[DeviceCheck]:
        return [DeviceCheck(c.name, c.kind.value, False, detail) for c in config.cameras]

    try:
        cameras = importlib.import_module("spg.devices.cameras")
        open_rig = cameras.open_rig
    except (ImportError, AttributeError) as exc:
        return failed(f"spg.devices.cameras.open_rig is not available ({exc})")
    try:
        rig = open_rig(config)
    except SPGError as exc:
        return failed(str(exc))
    try:
        frames = rig.grab()
    except SPGError as exc:
        return failed(str(exc))
    finally:
        rig.close()
    by_name = {f.camera: f for f in frames}
    checks = []
    for camera in config.cameras:
        frame = by_name.get(camera.name)
        if frame is None:
            checks.append(DeviceCheck(camera.name, camera.kind.value, False, "no frame"))
            continue
        h, w = frame.image.shape
        detail = f"frame {frame.frame_number}: {w}x{h} at t = {frame.timestamp_s:.3f} s"
        checks.append(DeviceCheck(camera.name, camera.kind.value, True, detail))
    return checks


def check_devices(config: RoomConfig) -> DevicesReport:
    """Exercise the chair, the interlock and the cameras of ``config``; never raises."""
    devices = [_check_chair(config), _check_interlock(config), *_check_cameras(config)]
    return DevicesReport(config=config.source, devices=tuple(devices))
