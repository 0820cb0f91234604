"""Live camera views for the browser (§4.2.2-4.2.4): downscaled grey and binary images with
their overlays, encoded on the console's own thread (docs/CONSOLE.md, "Live views").

:class:`LatestSlot` is how everything reaches the browsers: a writer replaces the value (one
assignment under a lock that nobody holds for longer than that), each WebSocket reads the newest
value when it is ready for one, and whatever it missed is simply dropped.  No writer ever waits
for a reader, so a stalled or closed browser delays nothing.

:class:`LiveView` runs at ``rate_hz`` (the console's 12 Hz) while at least one page shows camera
images: it grabs by itself when no stage owns the rig (otherwise it shows the frames the stage
or the monitoring loop grabbed), and encodes each camera's image downscaled to ``width`` pixels
as JPEG, with the binary view at the camera's threshold and the suggested (Otsu) threshold
(§4.2.3).

A live message is one binary WebSocket frame (:func:`pack_live`): a 4-byte big-endian length,
that many bytes of UTF-8 JSON (the cameras, their overlays, the faults; each camera's
``image_bytes`` and ``binary_bytes``), then the JPEGs themselves, each camera's grey and binary
image in the order of ``cameras``.  The page hands the JPEGs to the browser's image decoder as
blobs, so it parses only the small JSON on its main thread (no base64 text of the images), and a
permit state never waits behind a large parse (docs/CONSOLE.md, "The permit's way to the
browser").
"""

from __future__ import annotations

import json
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from spg.devices.frame_guard import FrameFaultError
from spg.devices.protocols import Frame
from spg.errors import DeviceFault, describe_exception
from spg.imaging.detect import DetectOptions, SizeGate, detect
from spg.imaging.threshold import ThresholdMethod
from spg.workflow.monitoring.preview import Preview

__all__ = ["LatestSlot", "LiveView", "encode_camera", "pack_live", "unpack_live"]


class LatestSlot:
    """A latest-value slot: ``put`` replaces, ``get`` returns ``(version, value)``."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._version = 0
        self._value: Any = None

    def put(self, value: Any) -> None:
        """Replace the value (never waits for a reader)."""
        with self._lock:
            self._version += 1
            self._value = value

    def get(self) -> tuple[int, Any]:
        """The version and the newest value (version 0: nothing yet)."""
        with self._lock:
            return self._version, self._value


def _jpeg(image: np.ndarray, quality: int = 70) -> bytes:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - cv2 encodes every uint8 image
        raise DeviceFault("the live view could not encode an image")
    return data.tobytes()


def pack_live(message: dict[str, Any], images: list[bytes]) -> bytes:
    """One live message as a binary WebSocket frame (see the module notes).

    Parameters
    ----------
    message : dict
        The JSON part; each of its ``cameras`` has ``image_bytes`` and ``binary_bytes``.
    images : list of bytes
        The JPEGs, each camera's grey then binary image, in the order of ``cameras``.
    """
    header = json.dumps(message).encode("utf-8")
    return struct.pack(">I", len(header)) + header + b"".join(images)


def unpack_live(data: bytes) -> tuple[dict[str, Any], list[bytes]]:
    """The JSON part and the JPEGs of a frame made by :func:`pack_live` (what the page does).

    Raises
    ------
    ValueError
        For a frame whose lengths do not add up (naming which part is short).
    """
    if len(data) < 4:
        raise ValueError(f"live frame of {len(data)} bytes has no header length")
    (n,) = struct.unpack(">I", data[:4])
    if len(data) < 4 + n:
        raise ValueError(f"live frame of {len(data)} bytes is shorter than its header ({n} bytes)")
    message = json.loads(data[4 : 4 + n].decode("utf-8"))
    images, at = [], 4 + n
    for camera in message.get("cameras", []):
        for key in ("image_bytes", "binary_bytes"):
            size = int(camera[key])
            if at + size > len(data):
                raise ValueError(f"live frame is short of camera {camera['name']}'s {key}")
            images.append(data[at : at + size])
            at += size
    if at != len(data):
        raise ValueError(f"live frame has {len(data) - at} bytes after its images")
    return message, images


@dataclass(frozen=True)
class CameraView:
    """What the live view shows of one camera besides its image (pixel coordinates)."""

    threshold: int | None
    found: list[list[Any]]
    expected: list[list[Any]]
    windows: list[list[float]]


def encode_camera(preview: Preview, threshold: int | None) -> dict[str, Any]:
    """The grey and binary JPEGs of one downscaled image and its suggested threshold.

    Parameters
    ----------
    preview : Preview
        The camera's image, downscaled (:meth:`~spg.workflow.monitoring.preview.Preview.of`).
    threshold : int or None
        The binary view's threshold; None uses the suggestion.

    Returns
    -------
    dict
        ``image`` and ``binary`` (JPEG bytes), ``width`` and ``height`` (the camera's full
        size, pixels: the overlays' coordinates), ``scale`` (downscaled/full), ``suggested``
        (Otsu's threshold of the downscaled image, §4.2.3) and ``threshold`` (the one the binary
        view used).
    """
    small = preview.image
    suggested, _ = cv2.threshold(small, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    t = int(suggested) if threshold is None else int(threshold)
    _, binary = cv2.threshold(small, t - 1, 255, cv2.THRESH_BINARY)
    w, h = preview.full_size
    return {
        "width": w,
        "height": h,
        "scale": preview.scale,
        "image": _jpeg(small),
        "binary": _jpeg(binary, 50),
        "suggested": int(suggested),
        "threshold": t,
    }


def search_targets(
    image: np.ndarray, threshold: int | None, size_px: tuple[int, int]
) -> list[tuple[float, float]]:
    """Target centres found in ``image`` at ``threshold`` (the stages' search, §4.3.1), pixels."""
    lo, hi = size_px
    options = DetectOptions(
        threshold=threshold, auto=ThresholdMethod.OTSU, gate=SizeGate(lo, lo, hi, hi)
    )  # Otsu when no threshold is set, as the stages' capture does (the plateau takes seconds)
    found = detect(np.asarray(image), options)
    xy = np.asarray(found.targets.xy, dtype=np.float64).reshape(-1, 2)
    return [(float(x), float(y)) for x, y in xy]


class LiveView:
    """The thread that makes the live-view messages (see the module notes); its :attr:`slot`
    holds the newest message as a binary frame (:func:`pack_live`).

    Parameters
    ----------
    grab : callable
        Grabs now if the rig is free (returns without grabbing otherwise); raises
        :class:`~spg.errors.DeviceFault` for a faulty grab.
    latest : callable
        The latest images as ``(images, arrived_s)`` or None: each a camera's full
        :class:`~spg.devices.protocols.Frame` (the console's own rig: downscaled here, searched
        at full size) or a :class:`~spg.workflow.monitoring.preview.Preview` the monitoring
        process downscaled.
    views : callable
        Camera name → :class:`CameraView` (overlays and threshold) for the current stage.
    watching : callable
        Whether any browser is connected (the view does nothing otherwise).
    searching : callable
        Whether the live search may run (not while monitoring: the loop has the processor).
    size_px : (int, int)
        The search's size gate.
    rate_hz, width : float, int
    controls : callable, optional
        Camera name → its gain/offset controls as dicts (empty where it has none).
    """

    def __init__(
        self,
        *,
        grab: Callable[[], None],
        latest: Callable[[], tuple[Sequence[Frame | Preview], float] | None],
        views: Callable[[str], CameraView],
        watching: Callable[[], bool],
        searching: Callable[[], bool],
        size_px: tuple[int, int] = (2, 60),
        rate_hz: float = 10.0,
        width: int = 512,
        search_period_s: float = 0.5,
        controls: Callable[[str], list[dict[str, Any]]] | None = None,
    ) -> None:
        self.slot = LatestSlot()
        self._controls = controls if controls is not None else (lambda camera: [])
        self._grab = grab
        self._latest = latest
        self._views = views
        self._watching = watching
        self._searching = searching
        self.size_px = size_px
        self.period_s = 1.0 / rate_hz
        self.width = width
        self.search_period_s = search_period_s
        self.faults: dict[str, str] = {}
        self._fault_at = 0.0
        self._found: dict[str, list[tuple[float, float]]] = {}
        self._searched_at = 0.0
        self._last: object = None
        self._next_grab = 0.0
        self._stop = threading.Event()
        self.wake = threading.Event()
        """Set when new images are ready elsewhere (a monitoring process's previews, which it
        sends at this view's rate): the next message is made at once, not at the next tick."""
        self._thread = threading.Thread(target=self._run, name="spg-live-view", daemon=True)

    def start(self) -> None:
        """Start the thread."""
        self._thread.start()

    def close(self) -> None:
        """Stop the thread."""
        self._stop.set()
        self.wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        # Its own clock for the console's own grabs; woken at once by images made elsewhere.
        # Two clocks of the same rate beat: a tick just before the monitoring process's image
        # found nothing new and the next took it a period late, so 10 Hz images reached the page
        # at 6-7 Hz (docs/BENCHMARKS.md, "Operator console", run 7).
        next_at = time.monotonic()
        while not self._stop.is_set():
            if self._watching():
                try:
                    self.tick()
                except Exception as exc:  # the live view must never stop: show the problem
                    self.faults = {"rig": f"live view: {describe_exception(exc)}"}
            next_at = max(next_at + self.period_s, time.monotonic())
            if self.wake.wait(max(0.0, next_at - time.monotonic())):
                self.wake.clear()
                next_at = time.monotonic()

    def tick(self) -> None:
        """Grab (if the rig is free), encode and publish one live-view message.

        A scene that renders slowly (the control frame's many targets in the simulator) is
        grabbed at most a third of the time, so the view never starves a stage of processor.
        """
        now = time.monotonic()
        try:
            if now >= self._next_grab:
                self._grab()
                took = time.monotonic() - now
                self._next_grab = now + min(2.0 * took, 1.0)
        except FrameFaultError as exc:
            self.faults = {f.camera: f.message for f in exc.faults}
            self._fault_at = time.monotonic()
        except DeviceFault as exc:
            self.faults = {"rig": str(exc)}
            self._fault_at = time.monotonic()
        else:
            if time.monotonic() - self._fault_at > 1.0:
                self.faults = {}
        latest = self._latest()
        if latest is None:
            if self.faults:
                self.slot.put(pack_live({"type": "live", "cameras": [], "faults": self.faults}, []))
            return
        frames, arrived = latest
        key = (arrived, tuple(f.frame_number for f in frames))
        if key == self._last and not self.faults:
            return
        self._last = key
        search = self._searching() and time.monotonic() - self._searched_at > self.search_period_s
        cameras = []
        images: list[bytes] = []
        for f in frames:
            view = self._views(f.camera)
            preview = f if isinstance(f, Preview) else Preview.of(f, self.width)
            encoded = encode_camera(preview, view.threshold)
            images += [encoded.pop("image"), encoded.pop("binary")]
            if search and isinstance(f, Frame):  # at full size, as the stages search
                self._found[f.camera] = search_targets(f.image, view.threshold, self.size_px)
            found = view.found or [[x, y, None, "found"] for x, y in self._found.get(f.camera, [])]
            cameras.append(
                {
                    "name": f.camera,
                    "frame": f.frame_number,
                    **encoded,
                    "image_bytes": len(images[-2]),
                    "binary_bytes": len(images[-1]),
                    "found": found,
                    "expected": view.expected,
                    "windows": view.windows,
                    "controls": self._controls(f.camera),
                    "fault": self.faults.get(f.camera) or self.faults.get("rig"),
                }
            )
        if search:
            self._searched_at = time.monotonic()
        message = {
            "type": "live",
            "captured_at_ms": arrived * 1e3,
            "cameras": cameras,
            "faults": self.faults,
        }
        self.slot.put(pack_live(message, images))  # encoded once for every browser
