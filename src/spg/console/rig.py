"""The console's view of the camera rig: one owner at a time, every grab published, and the
simulation panel's camera faults (docs/CONSOLE.md).

:class:`ConsoleRig` is the rig the workflow context is handed in the console.  Each grab stores
its frames and their wall-clock arrival in a latest-value slot (one reference assignment: the
monitoring loop never waits for the live view); the live view encodes them on its own thread.
``owner`` is the lock a stage or the monitoring run holds for its whole duration; the live view
grabs by itself only when it can take the lock without waiting.

In the simulated room the frames pass through a :class:`~spg.sim.camera_faults.FaultyCameras`
before the room's own frame guard, so a frozen, missing or desynchronised camera injected from
the simulation panel is caught exactly as a real one would be, and an occluder (a dark disc, a
hand in front of a target) can be painted into one camera's image.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from spg.devices.protocols import AdjustableCameras, CameraControl, CameraRig, Frame
from spg.devices.rig import GuardedRig, checked_setting, no_control
from spg.errors import InputError, StageRefused
from spg.sim.camera_faults import CameraFault, CameraFaultKind, FaultyCameras

__all__ = ["ConsoleRig", "Grab", "Occluder"]


@dataclass(frozen=True)
class Grab:
    """The latest grab: its frames (rig order) and the wall-clock time it arrived, s."""

    frames: tuple[Frame, ...]
    arrived_s: float


@dataclass(frozen=True)
class Occluder:
    """A dark disc painted over one camera's image (the simulation panel's occlusion).

    Attributes
    ----------
    camera : str
    centre_px : (float, float)
        Pixel ``(column, row)``.
    radius_px : float
    """

    camera: str
    centre_px: tuple[float, float]
    radius_px: float


class ConsoleRig:
    """A :class:`~spg.devices.protocols.CameraRig` that publishes every grab.

    Parameters
    ----------
    inner : CameraRig
        The room's rig.  A :class:`~spg.devices.cameras.GuardedRig` of a simulator gets the
        fault injector between its source and its guard when ``simulated`` is True.
    simulated : bool
    """

    def __init__(self, inner: CameraRig, *, simulated: bool = False) -> None:
        self.owner = threading.Lock()
        self.occluders: tuple[Occluder, ...] = ()
        self._simulated = simulated
        self.rebind(inner)

    def rebind(self, inner: CameraRig) -> None:
        """Grab from ``inner`` from now on (the room's rig opened again after a monitoring run
        in its own process had it); no fault stays injected, the occluders stay.  The controls
        kept while the rig was handed over (:meth:`kept_controls`) are the caller's to apply.
        """
        self.inner = inner
        self.latest: Grab | None = None
        self.faulty: FaultyCameras | None = None
        if self._simulated and isinstance(inner, GuardedRig):
            self.faulty = FaultyCameras(inner.source)
        self._reads = 0  # reads through the injector: its grab numbers
        self._handed: dict[str, tuple[CameraControl, ...]] | None = None

    # ------------------------------------------------------------------ the hand-over
    def hand_over(self, cameras: Sequence[str]) -> None:
        """Keep the gain and offset of ``cameras`` as they are now: the room's rig is about to
        be closed and its cameras opened by a monitoring process (:mod:`spg.console.handover`).

        Until :meth:`rebind`, :meth:`controls` shows the kept values, :meth:`set_control`
        refuses (the cameras are not this process's), and :meth:`keep_control` records a
        value set in the process that holds them.
        """
        if self._handed is None:
            self._handed = {camera: self.controls(camera) for camera in cameras}

    @property
    def handed_over(self) -> bool:
        """Whether the cameras are held by a monitoring process (:meth:`hand_over`)."""
        return self._handed is not None

    def kept_controls(self) -> dict[str, dict[str, float]]:
        """The kept gain/offset values by camera (empty while the rig is not handed over)."""
        handed = self._handed or {}
        return {cam: {c.name: c.value for c in cs} for cam, cs in handed.items() if cs}

    def _kept(self, camera: str, name: str) -> CameraControl:
        handed = self._handed or {}
        if camera not in handed:
            raise InputError(f"no camera {camera!r}; cameras: {', '.join(handed)}", field="camera")
        for control in handed[camera]:
            if control.name == name:
                return control
        raise no_control(camera, name)

    def check_control(self, camera: str, name: str, value: float) -> None:
        """Refuse (InputError) a value the handed-over camera's control does not accept."""
        checked_setting(camera, self._kept(camera, name), value)

    def keep_control(self, camera: str, name: str, value: float) -> CameraControl:
        """Record ``value``, set in the monitoring process that holds the cameras, so that it
        is the camera's again when the rig comes back.

        Raises
        ------
        InputError
            The camera has no such control, or the value is out of its range.
        StageRefused
            The rig is not handed over (set it with :meth:`set_control`).
        """
        if self._handed is None:
            raise StageRefused("the console holds the cameras: set the control directly")
        kept = self._kept(camera, name)
        control = replace(kept, value=checked_setting(camera, kept, value))
        self._handed[camera] = tuple(control if c.name == name else c for c in self._handed[camera])
        return control

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        names = getattr(self.inner, "cameras", None)
        if names is None:
            raise InputError("the camera rig does not name its cameras", field="rig")
        return tuple(names)

    def grab(self) -> tuple[Frame, ...]:
        """One checked frame per camera, published to :attr:`latest`."""
        inner = self.inner
        if self.faulty is not None and isinstance(inner, GuardedRig):
            self._reads += 1
            frames = inner.guard.validate(self.faulty.read())
        else:
            frames = tuple(inner.grab())
        arrived = time.time()
        if self.occluders:
            frames = tuple(self._occlude(f) for f in frames)
        self.latest = Grab(frames, arrived)
        return frames

    def _occlude(self, frame: Frame) -> Frame:
        discs = [o for o in self.occluders if o.camera == frame.camera]
        if not discs:
            return frame
        image = np.array(frame.image, copy=True)
        for o in discs:
            centre = (round(o.centre_px[0]), round(o.centre_px[1]))
            cv2.circle(image, centre, round(o.radius_px), 0, thickness=-1)
        return replace(frame, image=image)

    def inject(self, kind: CameraFaultKind, camera: str, grabs: int) -> None:
        """Make ``camera`` fail by ``kind`` for the next ``grabs`` grabs (simulated room only).

        Raises
        ------
        InputError
            In a real room, or for an unknown camera.
        """
        if self.faulty is None:
            raise InputError("camera faults can be injected only in the simulated room")
        if camera not in self.cameras:
            raise InputError(f"no camera {camera!r}; cameras: {', '.join(self.cameras)}")
        self.faulty.inject(CameraFault(kind, camera, at_grab=self._reads, grabs=grabs))

    def controls(self, camera: str) -> tuple[CameraControl, ...]:
        """The gain/offset ``camera`` supports (empty where the room's cameras have none); the
        kept values while the rig is handed over.
        """
        if self._handed is not None:
            return self._handed.get(camera, ())
        inner = self.inner
        return inner.controls(camera) if isinstance(inner, AdjustableCameras) else ()

    def set_control(self, camera: str, name: str, value: float) -> CameraControl:
        """Set the gain or offset of ``camera`` (InputError where it has none).

        Raises
        ------
        StageRefused
            While the rig is handed over: the cameras are the monitoring process's.
        """
        if self._handed is not None:
            raise StageRefused(
                f"camera {camera} is held by the monitoring process: its {name} can be set only "
                "there while the run lasts"
            )
        inner = self.inner
        if not isinstance(inner, AdjustableCameras):
            raise no_control(camera, name)
        return inner.set_control(camera, name, value)

    def clear_faults(self) -> None:
        """End every injected camera fault (the simulation panel's "Clear")."""
        if self.faulty is not None and isinstance(self.inner, GuardedRig):
            self.faulty = FaultyCameras(self.inner.source)
            self._reads = 0
            self.inner.guard.reset()

    def close(self) -> None:
        """Release the room's rig."""
        self.inner.close()
