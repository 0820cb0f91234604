"""``spg devices check``: exercise every configured device once and say which work.

* chair — query its status and position;
* interlock — raise the permit with a heartbeat, hold it for a few refresh periods, stop the
  heartbeat and check that the permit drops within the heartbeat timeout and the relay reads
  open (the permit relay closes briefly: run the check with the beam interlock chain open);
* cameras — one synchronised grab from the configured rig.

The devices are opened by the :class:`DeviceOpeners` the caller injects (the composition root,
:mod:`spg.assembly.check`, gives the simulators or the real drivers the configuration names).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from spg.config import ChairConfig, InterlockConfig, RoomConfig
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import CameraRig, Chair, PermitState
from spg.errors import InputError, SPGError

__all__ = ["DeviceCheck", "DeviceOpeners", "DevicesReport", "check_devices"]


@dataclass(frozen=True)
class DeviceOpeners:
    """How the check opens the configured devices (each raises an ``SPGError`` when it cannot).

    Attributes
    ----------
    chair : callable
        ``chair(config.chair)`` → an open :class:`~spg.devices.protocols.Chair`.
    interlock : callable
        ``interlock(config.interlock)`` → a :class:`HeartbeatInterlock`, permit off.
    rig : callable
        ``rig(config)`` → an open :class:`~spg.devices.protocols.CameraRig`.
    """

    chair: Callable[[ChairConfig], Chair]
    interlock: Callable[[InterlockConfig], HeartbeatInterlock]
    rig: Callable[[RoomConfig], CameraRig]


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


def _check_chair(config: RoomConfig, open_chair: Callable[[ChairConfig], Chair]) -> DeviceCheck:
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


def _check_interlock(
    config: RoomConfig, open_interlock: Callable[[InterlockConfig], HeartbeatInterlock]
) -> DeviceCheck:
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
        # The keeper looks at the heartbeat every refresh period: a stale heartbeat is seen at
        # most one period after the timeout.  That sum is the promise the check holds it to.
        limit = timeout + interlock.refresh_period_s
        if not _wait(lambda: not interlock.read_back(), 0.5):
            return DeviceCheck("interlock", kind, False, "relay still closed after the drop")
        timing = (
            f"dropped {dropped_after * 1000:.1f} ms after the last heartbeat (limit "
            f"{limit * 1000:.1f} ms: timeout {timeout * 1000:.1f} ms + keeper period "
            f"{interlock.refresh_period_s * 1000:.1f} ms)"
        )
        if dropped_after > limit:
            return DeviceCheck("interlock", kind, False, f"permit {timing}: too late")
        detail = (
            f"{interlock.relay.description}: permit held by the heartbeat, {timing}, "
            "relay reads open"
        )
        return DeviceCheck("interlock", kind, True, detail)
    except SPGError as exc:
        return DeviceCheck("interlock", kind, False, str(exc))
    finally:
        interlock.close()


def _check_cameras(
    config: RoomConfig, open_rig: Callable[[RoomConfig], CameraRig]
) -> list[DeviceCheck]:
    def failed(detail: str) -> list[DeviceCheck]:
        return [DeviceCheck(c.name, c.kind.value, False, detail) for c in config.cameras]

    try:
        rig = open_rig(config)
    except InputError as exc:
        # A configuration error of one camera (field "cam2.paths") is that camera's; the
        # others were not tried, which is not the same as failing.
        culprit = (exc.field or "").partition(".")[0]
        if culprit in {c.name for c in config.cameras}:
            return [
                DeviceCheck(c.name, c.kind.value, False, str(exc))
                if c.name == culprit
                else DeviceCheck(
                    c.name, c.kind.value, False, f"not tried: the rig did not open ({culprit})"
                )
                for c in config.cameras
            ]
        return failed(str(exc))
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


def check_devices(config: RoomConfig, openers: DeviceOpeners) -> DevicesReport:
    """Exercise the chair, the interlock and the cameras of ``config``; never raises.

    Parameters
    ----------
    config : RoomConfig
    openers : DeviceOpeners
        How each device is opened.
    """
    devices = [
        _check_chair(config, openers.chair),
        _check_interlock(config, openers.interlock),
        *_check_cameras(config, openers.rig),
    ]
    return DevicesReport(config=config.source, devices=tuple(devices))
