"""Camera faults on demand: a frame source that corrupts another one's frames on a schedule.

Faults (:class:`CameraFaultKind`), each for one camera from grab ``at_grab`` (0-based) for
``grabs`` grabs:

``DROP``
    The camera loses ``count`` frames: its counter and capture time jump ahead (and stay ahead,
    so it is also out of step with the other cameras).
``DUPLICATE``
    The previous frame is delivered again (same counter, time and image).
``FREEZE``
    The image buffer is stuck: a new counter and time, the old image.
``FREEZE_CLOCK``
    A new image and counter, the old capture time.
``DESYNC``
    The capture time is off by ``offset_s``.
``MISSING``
    The camera's frame is absent from the grab.
``STOP``
    The camera stops delivering: the read raises :class:`~spg.errors.DeviceFault`.

Wrap any source (simulated, recorded, live) and put a :class:`~spg.devices.rig.GuardedRig`
around the result; the guard must turn every one of these into a fault.

Target faults (:class:`TargetFault`) are not frame faults: the frames are healthy, but one
target is disturbed in one camera's image only, so that only the monitoring loop's own checks
can catch it.  They need the truth of what was rendered, so the simulated cameras apply them
(:meth:`~spg.sim.cameras.SimulatedCameras.disturb`):

``OCCLUDED``
    The target is hidden from that camera (a hand, a blanket, the gantry): it is not drawn.
``REFLECTION``
    A stray specular reflection (a glossy surface, a wet mask) touches the target in that
    camera: a saturated spot of ``size`` target radii whose centre lies ``offset`` target
    radii from the target's centre (1: its rim), drawn over the rendered frame.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from spg.devices.protocols import Frame
from spg.devices.rig import FrameSource
from spg.errors import DeviceFault, InputError

__all__ = [
    "CameraFault",
    "CameraFaultKind",
    "FaultyCameras",
    "TargetFault",
    "TargetFaultKind",
    "draw_reflection",
]


class CameraFaultKind(enum.Enum):
    """What goes wrong (see the module notes)."""

    DROP = "drop"
    DUPLICATE = "duplicate"
    FREEZE = "freeze"
    FREEZE_CLOCK = "freeze_clock"
    DESYNC = "desync"
    MISSING = "missing"
    STOP = "stop"


@dataclass(frozen=True)
class CameraFault:
    """One scheduled fault.

    Parameters
    ----------
    kind : CameraFaultKind
    camera : str
    at_grab : int
        First affected grab (0-based).
    grabs : int
        Number of affected grabs (``DROP`` acts once; ``STOP`` lasts for ever).
    count : int
        Frames lost (``DROP``).
    offset_s : float
        Capture-time error (``DESYNC``), s.
    """

    kind: CameraFaultKind
    camera: str
    at_grab: int
    grabs: int = 1
    count: int = 1
    offset_s: float = 0.02

    def __post_init__(self) -> None:
        for name in ("at_grab", "grabs", "count"):
            value = getattr(self, name)
            low = 0 if name == "at_grab" else 1
            if int(value) != value or value < low:
                raise InputError(f"must be an integer >= {low}, got {value}", field=name)
        if not math.isfinite(self.offset_s):
            raise InputError("must be finite", field="offset_s")

    def active(self, grab: int) -> bool:
        """Whether this fault affects grab number ``grab``."""
        if self.kind is CameraFaultKind.STOP:
            return grab >= self.at_grab
        return self.at_grab <= grab < self.at_grab + self.grabs


class FaultyCameras:
    """A frame source that injects :class:`CameraFault` s into another source's frames.

    Parameters
    ----------
    source : FrameSource
    faults : sequence of CameraFault
    """

    def __init__(self, source: FrameSource, faults: Sequence[CameraFault] = ()) -> None:
        self.source = source
        self._faults: list[CameraFault] = []
        for fault in faults:
            self.inject(fault)
        self._grab = 0
        self._previous: dict[str, Frame] = {}
        self._delivered: dict[str, Frame] = {}
        self._shift: dict[str, tuple[int, float]] = {}

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order (those of the wrapped source)."""
        return self.source.cameras

    def inject(self, fault: CameraFault) -> None:
        """Schedule another fault (``at_grab`` counts from the first read)."""
        if fault.camera not in self.source.cameras:
            raise InputError(f"no camera {fault.camera!r} in this rig", field="camera")
        self._faults.append(fault)

    def _interval(self, name: str, frame: Frame) -> float:
        previous = self._previous.get(name)
        if previous is None or previous.frame_number == frame.frame_number:
            return 0.04
        return (frame.timestamp_s - previous.timestamp_s) / (
            frame.frame_number - previous.frame_number
        )

    def read(self) -> tuple[Frame, ...]:
        """The wrapped source's frames with the faults of this grab applied."""
        g = self._grab
        self._grab += 1
        active = [f for f in self._faults if f.active(g)]
        for fault in active:
            if fault.kind is CameraFaultKind.STOP:
                raise DeviceFault(
                    f"camera {fault.camera}: no frame (the camera stopped delivering)"
                )
        frames = self.source.read()
        out: list[Frame] = []
        for frame in frames:
            name = frame.camera
            interval = self._interval(name, frame)
            self._previous[name] = frame
            for fault in active:
                if (
                    fault.camera == name
                    and fault.kind is CameraFaultKind.DROP
                    and g == fault.at_grab
                ):
                    n, dt = self._shift.get(name, (0, 0.0))
                    self._shift[name] = (n + fault.count, dt + fault.count * interval)
            n, dt = self._shift.get(name, (0, 0.0))
            frame = replace(
                frame, frame_number=frame.frame_number + n, timestamp_s=frame.timestamp_s + dt
            )
            missing = False
            last = self._delivered.get(name)
            for fault in active:
                if fault.camera != name:
                    continue
                if fault.kind is CameraFaultKind.DUPLICATE and last is not None:
                    frame = last
                elif fault.kind is CameraFaultKind.FREEZE and last is not None:
                    frame = replace(frame, image=last.image)
                elif fault.kind is CameraFaultKind.FREEZE_CLOCK and last is not None:
                    frame = replace(frame, timestamp_s=last.timestamp_s)
                elif fault.kind is CameraFaultKind.DESYNC:
                    frame = replace(frame, timestamp_s=frame.timestamp_s + fault.offset_s)
                elif fault.kind is CameraFaultKind.MISSING:
                    missing = True
            if missing:
                continue
            self._delivered[name] = frame
            out.append(frame)
        return tuple(out)

    def close(self) -> None:
        """Close the wrapped source."""
        self.source.close()


class TargetFaultKind(enum.Enum):
    """How one target is disturbed in one camera (see the module notes)."""

    OCCLUDED = "occluded"
    REFLECTION = "reflection"


@dataclass(frozen=True)
class TargetFault:
    """One target disturbed in one camera's image only.

    Parameters
    ----------
    kind : TargetFaultKind
    camera : str
        The camera whose image is disturbed (the other cameras see the target as it is).
    target : str
        The target's id.
    offset : float
        ``REFLECTION``: distance of the spot's centre from the target's centre, in target radii
        (1: on its rim, so that the spot touches it).
    size : float
        ``REFLECTION``: the spot's radius, in target radii.
    """

    kind: TargetFaultKind
    camera: str
    target: str
    offset: float = 1.0
    size: float = 0.8

    def __post_init__(self) -> None:
        if not isinstance(self.kind, TargetFaultKind):
            raise InputError(f"must be a TargetFaultKind, got {self.kind!r}", field="kind")
        for name, low, high in (("offset", 0.0, 5.0), ("size", 0.1, 5.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise InputError(f"must be within [{low}, {high}], got {value}", field=name)


def draw_reflection(
    image: NDArray[np.uint8],
    centre_px: NDArray[np.float64],
    radius_px: float,
    fault: TargetFault,
) -> NDArray[np.uint8]:
    """``image`` with a saturated reflection touching the target at ``centre_px``.

    Parameters
    ----------
    image : (H, W) uint8
    centre_px : (2,) float64
        The target's image centre ``(column, row)``, pixels.
    radius_px : float
        The target's image radius, pixels.
    fault : TargetFault
        A ``REFLECTION``: where the spot lies (straight up in the image from the target, by
        ``offset`` radii) and how big it is (``size`` radii).

    Returns
    -------
    (H, W) uint8
        A new image; the spot is a flat-topped disc at full scale with a one-pixel soft edge.
    """
    out = image.copy()
    spot = np.asarray(centre_px, dtype=np.float64) - np.array([0.0, fault.offset * radius_px])
    r = max(fault.size * radius_px, 1.0)
    h, w = out.shape
    x0, x1 = max(int(spot[0] - r - 2), 0), min(int(spot[0] + r + 3), w)
    y0, y1 = max(int(spot[1] - r - 2), 0), min(int(spot[1] + r + 3), h)
    if x0 >= x1 or y0 >= y1:
        return out
    yy, xx = np.mgrid[y0:y1, x0:x1]
    distance = np.hypot(xx - spot[0], yy - spot[1])
    cover = np.clip(r + 0.5 - distance, 0.0, 1.0)
    block = out[y0:y1, x0:x1].astype(np.float64)
    out[y0:y1, x0:x1] = np.round(block + cover * (255.0 - block)).astype(np.uint8)
    return out
