"""OpenCV cameras: video files replayed and live cameras (``VideoCapture``), as frame sources."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from spg.devices.protocols import CameraControl, Frame
from spg.devices.rig import checked_setting, no_control
from spg.errors import DeviceFault, InputError

__all__ = ["VideoCaptureSource", "VideoFileSource"]


def _to_grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:
        raise DeviceFault(f"the camera delivers {image.dtype} images; 8-bit grey is needed")
    return np.ascontiguousarray(image)


def _open_capture(name: str, device: int | str) -> Any:
    capture = cv2.VideoCapture(device)
    if not capture.isOpened():
        capture.release()
        raise DeviceFault(f"camera {name}: cannot open {device!r} with OpenCV")
    return capture


class VideoFileSource:
    """Replays one video file per camera (OpenCV), frame counter and time from the file.

    Parameters
    ----------
    files : Mapping of camera name to path, as a sequence of pairs
        ``[(name, path), …]`` in grab order.

    Raises
    ------
    InputError
        For a missing file.
    DeviceFault
        When OpenCV cannot open a file.
    """

    def __init__(self, files: Sequence[tuple[str, str | Path]]) -> None:
        self._cameras = tuple(name for name, _ in files)
        if not self._cameras or len(set(self._cameras)) != len(self._cameras):
            raise InputError("camera names must be distinct and not empty", field="cameras")
        self._captures: list[Any] = []
        for name, path in files:
            if not Path(path).is_file():
                self.close()
                raise InputError("no such video file", source=str(path), field=name)
            try:
                self._captures.append(_open_capture(name, str(path)))
            except DeviceFault:
                self.close()
                raise

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self._cameras

    def read(self) -> tuple[Frame, ...]:
        """The next frame of every file; the end of a file raises DeviceFault."""
        frames = []
        for name, capture in zip(self._cameras, self._captures, strict=True):
            number = int(capture.get(cv2.CAP_PROP_POS_FRAMES))
            ok, image = capture.read()
            if not ok or image is None:
                raise DeviceFault(f"camera {name}: the video ended or could not be decoded")
            stamp = float(capture.get(cv2.CAP_PROP_POS_MSEC)) / 1e3
            frames.append(Frame(name, number, stamp, _to_grey(image)))
        return tuple(frames)

    def close(self) -> None:
        """Release the files."""
        for capture in self._captures:
            capture.release()
        self._captures = []


#: The OpenCV properties behind SPG's camera controls.
_PROPERTIES = {"gain": cv2.CAP_PROP_GAIN, "offset": cv2.CAP_PROP_BRIGHTNESS}


def _reported(capture: Any, prop: int) -> bool:
    """Whether the device reports property ``prop``: OpenCV returns 0 (or -1) for a property the
    backend does not know, and ``set`` returns False for one it cannot set; setting the value it
    reported tells the two cases of a real 0 apart.
    """
    try:
        value = float(capture.get(prop))
        return math.isfinite(value) and value != -1.0 and bool(capture.set(prop, value))
    except cv2.error:
        return False


class VideoCaptureSource:
    """Live cameras through OpenCV ``VideoCapture`` (a device index or a URL per camera).

    All cameras are latched with ``grab()`` first and decoded with ``retrieve()`` afterwards,
    which keeps free-running cameras within a frame of each other.  The frame counter counts
    successful grabs and the capture time is the rig clock when the grab returned, so lost
    frames show up as gaps in time (set ``GuardSettings.frame_interval_s``).

    Gain and offset (:class:`~spg.devices.protocols.AdjustableCameras`) are ``CAP_PROP_GAIN``
    and ``CAP_PROP_BRIGHTNESS``, offered for a camera only when its device reports them (found
    when the camera is opened), in the device's own units; OpenCV reports no range.

    Parameters
    ----------
    devices : sequence of (name, index or URL)
        In grab order.
    clock : callable, optional
        Monotonic seconds (default :func:`time.monotonic`).
    """

    def __init__(
        self,
        devices: Sequence[tuple[str, int | str]],
        clock: Callable[[], float] | None = None,
    ) -> None:
        self._cameras = tuple(name for name, _ in devices)
        if not self._cameras or len(set(self._cameras)) != len(self._cameras):
            raise InputError("camera names must be distinct and not empty", field="cameras")
        self._clock = clock if clock is not None else time.monotonic
        self._captures: list[Any] = []
        try:
            for name, device in devices:
                self._captures.append(_open_capture(name, device))
        except DeviceFault:
            self.close()
            raise
        self._counter = 0
        self._supported = {
            name: tuple(c for c, prop in _PROPERTIES.items() if _reported(capture, prop))
            for name, capture in zip(self._cameras, self._captures, strict=True)
        }

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self._cameras

    def _capture(self, camera: str) -> Any:
        if camera not in self._cameras:
            raise InputError(f"no camera {camera!r}; cameras: {', '.join(self._cameras)}")
        return self._captures[self._cameras.index(camera)]

    def controls(self, camera: str) -> tuple[CameraControl, ...]:
        """The gain/offset the device of ``camera`` reports (none: empty)."""
        capture = self._capture(camera)
        return tuple(
            CameraControl(name, float(capture.get(_PROPERTIES[name])))
            for name in self._supported[camera]
        )

    def set_control(self, camera: str, name: str, value: float) -> CameraControl:
        """Set ``CAP_PROP_GAIN`` or ``CAP_PROP_BRIGHTNESS`` of ``camera``."""
        capture = self._capture(camera)
        control = next((c for c in self.controls(camera) if c.name == name), None)
        if control is None:
            raise no_control(camera, name)
        v = checked_setting(camera, control, value)
        if not capture.set(_PROPERTIES[name], v):
            raise DeviceFault(f"camera {camera}: the device refused {name} {v:g}")
        return CameraControl(name, float(capture.get(_PROPERTIES[name])))

    def read(self) -> tuple[Frame, ...]:
        """Latch every camera, then decode; a camera that fails raises DeviceFault."""
        stamps = []
        for name, capture in zip(self._cameras, self._captures, strict=True):
            if not capture.grab():
                raise DeviceFault(f"camera {name}: no frame (the camera stopped delivering)")
            stamps.append(self._clock())
        frames = []
        for name, capture, stamp in zip(self._cameras, self._captures, stamps, strict=True):
            ok, image = capture.retrieve()
            if not ok or image is None:
                raise DeviceFault(f"camera {name}: the frame could not be decoded")
            frames.append(Frame(name, self._counter, stamp, _to_grey(image)))
        self._counter += 1
        return tuple(frames)

    def close(self) -> None:
        """Release the cameras."""
        for capture in self._captures:
            capture.release()
        self._captures = []
