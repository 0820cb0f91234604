"""The small interfaces behind which every device of the treatment room sits (§7.1, Fig. 7.1).

Each interface has a real driver and a simulator, separate classes with the same methods, so the
workflow never knows which it talks to:

* :class:`CameraRig` — synchronised grabs from several cameras (:class:`Frame`); a frame source
  whose cameras have a gain or an offset offers them as :class:`AdjustableCameras`.
* :class:`Chair` — the patient chair's controller (§7.4, §8.4.4).
* :class:`Relay` — one relay output of a relay module, the low-level half of the beam permit.
* :class:`Interlock` — the fail-safe beam permit built on a :class:`Relay` (§7.1, §8.5).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from spg.devices.chair_protocol import ChairState
from spg.errors import ShapeError
from spg.geometry.motion import PatientMotion
from spg.room.chair import ChairAxes

__all__ = [
    "CONTROLS",
    "AdjustableCameras",
    "CameraControl",
    "CameraRig",
    "Chair",
    "ChairMoveResult",
    "ChairStatus",
    "Frame",
    "Interlock",
    "PermitChange",
    "PermitState",
    "Relay",
]

# ---------------------------------------------------------------------------------------------
# Cameras


@dataclass(frozen=True)
class Frame:
    """One image from one camera.

    Parameters
    ----------
    camera : str
        The camera's name (as in ``room.toml``).
    frame_number : int
        The camera's own running frame counter (≥ 0); gaps mean dropped frames.
    timestamp_s : float
        Capture time, seconds on the rig's monotonic clock.
    image : (H, W) ndarray of uint8
        Grey values; stored as a read-only view.
    """

    camera: str
    frame_number: int
    timestamp_s: float
    image: NDArray[np.uint8]

    def __post_init__(self) -> None:
        if not isinstance(self.camera, str) or not self.camera:
            raise ShapeError("camera must be a non-empty name")
        if isinstance(self.frame_number, bool) or not isinstance(
            self.frame_number, int | np.integer
        ):
            raise ShapeError(f"frame_number must be an integer, got {self.frame_number!r}")
        if self.frame_number < 0:
            raise ShapeError(f"frame_number must be >= 0, got {self.frame_number}")
        object.__setattr__(self, "frame_number", int(self.frame_number))
        if not math.isfinite(float(self.timestamp_s)):
            raise ShapeError(f"timestamp_s must be finite, got {self.timestamp_s}")
        object.__setattr__(self, "timestamp_s", float(self.timestamp_s))
        image = np.asarray(self.image)
        if image.ndim != 2 or image.dtype != np.uint8:
            raise ShapeError(
                f"image must be a (H, W) uint8 array, got shape {image.shape} dtype {image.dtype}"
            )
        view = image.view()
        view.setflags(write=False)
        object.__setattr__(self, "image", view)


#: The camera controls SPG knows: the sensor's gain (a factor on the grey values) and its offset
#: (black level, added to them), §4.2.3's "by inspection" beside the threshold.
CONTROLS = ("gain", "offset")


@dataclass(frozen=True)
class CameraControl:
    """One adjustable setting of one camera, where the camera supports it.

    Attributes
    ----------
    name : str
        One of :data:`CONTROLS`.
    value : float
        The current setting, in the device's own units (``unit``).
    minimum, maximum : float or None
        The range the device accepts; None where the device does not report one.
    step : float or None
        The smallest change it distinguishes; None where unknown.
    unit : str
        ``"×"`` for a factor, ``"grey levels"``, or ``"device units"`` (a driver that passes the
        device's own scale through, e.g. OpenCV's ``CAP_PROP_GAIN``).
    """

    name: str
    value: float
    minimum: float | None = None
    maximum: float | None = None
    step: float | None = None
    unit: str = "device units"


@runtime_checkable
class AdjustableCameras(Protocol):
    """A frame source (or rig) whose cameras have gain and/or offset controls."""

    def controls(self, camera: str) -> tuple[CameraControl, ...]:
        """The controls camera ``camera`` supports now (empty: none)."""
        ...

    def set_control(self, camera: str, name: str, value: float) -> CameraControl:
        """Set control ``name`` of ``camera``; returns it as the device now reports it.

        Raises
        ------
        InputError
            An unknown camera, a control the camera does not support, a value out of range.
        DeviceFault
            The device refused the setting.
        """
        ...


@runtime_checkable
class CameraRig(Protocol):
    """Several cameras grabbed together."""

    def grab(self) -> tuple[Frame, ...]:
        """One synchronised frame from every camera, in the configured camera order.

        Raises
        ------
        DeviceFault
            A camera dropped, duplicated, froze or lost synchronisation; such frames are never
            returned as fresh data.
        """
        ...

    def close(self) -> None:
        """Release the cameras."""
        ...


# ---------------------------------------------------------------------------------------------
# Chair


@dataclass(frozen=True)
class ChairMoveResult:
    """A completed chair move.

    Attributes
    ----------
    seq : int
        The move's sequence number on the controller link.
    axes : ChairAxes
        Axis readings at the end of the move (encoder values; the true pose under load differs
        by up to ±0.5 mm, ±0.5°, §7.4 — SPG re-measures, §8.4.5).
    dropped_roll_deg : float
        Rotation about the beam axis the chair could not execute (five-axis chair), degrees.
    """

    seq: int
    axes: ChairAxes
    dropped_roll_deg: float


@dataclass(frozen=True)
class ChairStatus:
    """What the chair controller reports about itself."""

    state: ChairState
    last_seq: int


@runtime_checkable
class Chair(Protocol):
    """The chair controller as SPG commands it (§7.4, §8.4.4).

    Every method raises :class:`~spg.errors.DeviceFault` with a message naming the command and
    the chair's error code when the chair rejects a command, does not answer in time or the
    link fails.  No method ever repeats a move that may already have been executed.
    """

    def move(self, motion: PatientMotion) -> ChairMoveResult:
        """Move the patient by ``motion`` (beam system) and wait until the move is complete.

        The new pose of the patient support is ``motion ∘ current pose``.
        """
        ...

    def move_to_zero(self) -> ChairMoveResult:
        """Drive to the configured "zero" position (§8.3) and wait until there."""
        ...

    def position(self) -> ChairAxes:
        """The present axis readings."""
        ...

    def status(self) -> ChairStatus:
        """State and the sequence number of the last accepted move."""
        ...

    def stop(self) -> None:
        """Emergency stop: halt every axis now; the chair stays STOPPED until :meth:`reset`."""
        ...

    def reset(self) -> None:
        """Clear a latched emergency stop (an explicit operator action)."""
        ...

    def close(self) -> None:
        """Release the link."""
        ...


# ---------------------------------------------------------------------------------------------
# Beam permit


@runtime_checkable
class Relay(Protocol):
    """One permit relay of a relay module with a module-side watchdog.

    ``set(True)`` energises the relay (closes the permit contact); the module drops it by itself
    when :meth:`refresh` is not called within its watchdog time.  After such a drop the module
    must not re-energise on a refresh, only on ``set(True)`` after ``set(False)``.
    """

    @property
    def description(self) -> str:
        """Where the relay is, for messages and records (e.g. ``modbus 10.0.0.5:502 coil 0``)."""
        ...

    def set(self, closed: bool) -> None:
        """Command the relay: ``True`` energises, ``False`` de-energises and clears a trip."""
        ...

    def read(self) -> bool:
        """Read back the relay's actual state (``True`` = contact closed, permit given)."""
        ...

    def refresh(self) -> None:
        """Re-arm the module watchdog while the relay is closed; never closes an open relay."""
        ...

    def close(self) -> None:
        """Release the link (the module watchdog then drops the relay)."""
        ...


class PermitState(enum.Enum):
    """The beam permit as SPG gives it to the interlock (§7.1)."""

    OFF = "off"  #: no permit (the default)
    ON = "on"  #: permit given, refreshed by the heartbeat
    FAULT = "fault"  #: no permit because something failed; needs an explicit new request


@dataclass(frozen=True)
class PermitChange:
    """One change of the beam permit, for the record store.

    Attributes
    ----------
    time_s : float
        Wall-clock time of the change, seconds since the Unix epoch (UTC).
    state : PermitState
        The state after the change.
    reason : str
        Why: the caller's reason for a request or drop, or what failed.
    """

    time_s: float
    state: PermitState
    reason: str


@runtime_checkable
class Interlock(Protocol):
    """The fail-safe beam permit used by the monitoring loop (§8.5).

    The permit is on only while :meth:`heartbeat` is called within the heartbeat timeout; it is
    raised only by :meth:`request_permit` and dropped by a missed heartbeat, a relay or link
    fault, a read-back mismatch, :meth:`drop` or :meth:`close`.
    """

    @property
    def state(self) -> PermitState:
        """The present permit state."""
        ...

    @property
    def changes(self) -> tuple[PermitChange, ...]:
        """Every permit change so far, oldest first."""
        ...

    def request_permit(self, reason: str) -> PermitChange:
        """Raise the permit: an explicit, recorded request (needs a fresh heartbeat)."""
        ...

    def heartbeat(self) -> PermitState:
        """Refresh the permit; cheap, called every monitoring frame.  Returns the state."""
        ...

    def drop(self, reason: str) -> PermitChange:
        """Drop the permit now."""
        ...

    def close(self) -> None:
        """Drop the permit and release the relay."""
        ...
