"""Camera rigs: recorded image sequences, video files and live OpenCV cameras, each behind the
:class:`~spg.devices.protocols.CameraRig` protocol and the :class:`FrameGuard`.

A rig is a *frame source* (reads one raw frame per camera) wrapped in a :class:`GuardedRig`,
which passes every grab through :class:`~spg.devices.frame_guard.FrameGuard` so that dropped,
duplicated, frozen, late or out-of-sync frames raise :class:`~spg.errors.DeviceFault` instead of
reaching the workflow.  The simulated cameras (:mod:`spg.sim.cameras`) are one more frame
source.  :func:`open_rig` builds the rig a configuration asks for.

Recording format (:class:`RecordingSource`, :func:`write_recording`): a directory with one
sub-directory of 8-bit grey PNG files per camera and an index ``frames.csv``::

    camera,frame_number,timestamp_s,file
    camera1,0,0.000000,camera1/000000.png
    camera2,0,0.000000,camera2/000000.png
    ...

Grab *k* returns each camera's *k*-th row, in the camera order of the first grab.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import cv2
import numpy as np

from spg.config import CameraKind, CameraPreset, RoomConfig
from spg.devices.frame_guard import FrameGuard, GuardSettings
from spg.devices.protocols import Frame
from spg.errors import DeviceFault, InputError
from spg.imaging.io import read_grey, write_grey
from spg.room.elements import MACHINE_VISION_CAMERA, THESIS_CAMERA, Station
from spg.room.model import Room, SceneContents, standard_room
from spg.room.presets import LayoutName, RoomLayout, layout

if TYPE_CHECKING:
    from spg.sim.patient_motion import PatientMotionModel

__all__ = [
    "CombinedSource",
    "FrameSource",
    "GuardedRig",
    "ImageSequenceSource",
    "RecordingSource",
    "VideoCaptureSource",
    "VideoFileSource",
    "open_rig",
    "room_for_config",
    "write_recording",
]

_INDEX = "frames.csv"
_COLUMNS = ("camera", "frame_number", "timestamp_s", "file")


@runtime_checkable
class FrameSource(Protocol):
    """Where raw frames come from: one frame per camera per :meth:`read`, unchecked."""

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        ...

    def read(self) -> tuple[Frame, ...]:
        """One raw frame per camera (raise :class:`~spg.errors.DeviceFault` when one fails)."""
        ...

    def close(self) -> None:
        """Release the devices or files."""
        ...


class GuardedRig:
    """A :class:`~spg.devices.protocols.CameraRig`: a frame source behind a frame guard.

    Parameters
    ----------
    source : FrameSource
    settings : GuardSettings, optional
        The guard's limits.
    clock : callable, optional
        The rig's clock, for the age check (``settings.max_age_s``).
    """

    def __init__(
        self,
        source: FrameSource,
        settings: GuardSettings | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.source = source
        self.guard = FrameGuard(source.cameras, settings, clock)
        self._closed = False

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self.source.cameras

    def grab(self) -> tuple[Frame, ...]:
        """One checked frame per camera; faults raise :class:`FrameFaultError`."""
        if self._closed:
            raise DeviceFault("the camera rig is closed")
        return self.guard.validate(self.source.read())

    def close(self) -> None:
        """Release the source (idempotent)."""
        if not self._closed:
            self._closed = True
            self.source.close()

    def __enter__(self) -> GuardedRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------ recordings
def write_recording(directory: str | Path, grabs: Iterable[Sequence[Frame]]) -> int:
    """Write grabs as a recording (see the module notes); returns the number of grabs.

    Raises
    ------
    InputError
        When the directory already holds a recording, or a grab's cameras differ from the first.
    """
    root = Path(directory)
    index_path = root / _INDEX
    if index_path.exists():
        raise InputError("a recording exists here already", source=str(index_path))
    root.mkdir(parents=True, exist_ok=True)
    count = 0
    cameras: tuple[str, ...] | None = None
    rows = []
    for grab in grabs:
        names = tuple(f.camera for f in grab)
        if cameras is None:
            cameras = names
            for name in cameras:
                (root / name).mkdir(exist_ok=True)
        elif names != cameras:
            raise InputError(f"grab {count} has cameras {names}, expected {cameras}")
        for frame in grab:
            rel = f"{frame.camera}/{count:06d}.png"
            write_grey(root / rel, np.asarray(frame.image))
            rows.append((frame.camera, frame.frame_number, f"{frame.timestamp_s:.6f}", rel))
        count += 1
    with index_path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(_COLUMNS)
        writer.writerows(rows)
    return count


class RecordingSource:
    """Replays a recording written by :func:`write_recording` (or by hand in that format).

    Parameters
    ----------
    directory : str or Path
    loop : bool
        Start again at the end (frame counters and times continue, so the guard stays quiet);
        otherwise the end raises :class:`~spg.errors.DeviceFault`.

    Raises
    ------
    InputError
        For a missing or malformed index (naming the file and line).
    """

    def __init__(self, directory: str | Path, *, loop: bool = False) -> None:
        self._root = Path(directory)
        index_path = self._root / _INDEX
        try:
            text = index_path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise InputError("no recording index", source=str(index_path)) from None
        except OSError as exc:
            raise InputError(f"cannot read: {exc}", source=str(index_path)) from None
        per_camera: dict[str, list[tuple[int, float, str]]] = {}
        reader = csv.reader(text.splitlines())
        header = next(reader, None)
        if header is None or tuple(h.strip() for h in header) != _COLUMNS:
            raise InputError(
                f"the header must be {','.join(_COLUMNS)}", source=str(index_path), line=1
            )
        for line, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != 4:
                raise InputError(
                    f"expected 4 fields, found {len(row)}", source=str(index_path), line=line
                )
            name, number, stamp, rel = (v.strip() for v in row)
            try:
                entry = (int(number), float(stamp), rel)
            except ValueError:
                raise InputError(
                    "frame_number must be an integer and timestamp_s a number",
                    source=str(index_path),
                    line=line,
                ) from None
            per_camera.setdefault(name, []).append(entry)
        if not per_camera:
            raise InputError("the recording holds no frames", source=str(index_path))
        lengths = {len(v) for v in per_camera.values()}
        if len(lengths) != 1:
            raise InputError(
                "every camera must have the same number of frames", source=str(index_path)
            )
        self._cameras = tuple(per_camera)
        self._rows = per_camera
        self._length = lengths.pop()
        self._loop = loop
        self._position = 0
        self._span_s = self._duration()

    def _duration(self) -> float:
        stamps = [row[1] for rows in self._rows.values() for row in rows]
        first = [rows[0] for rows in self._rows.values()]
        last = [rows[-1] for rows in self._rows.values()]
        step = 0.0
        if self._length > 1:
            step = (max(s for _, s, _ in last) - min(s for _, s, _ in first)) / (self._length - 1)
        return max(stamps) - min(stamps) + step

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self._cameras

    def __len__(self) -> int:
        return self._length

    def read(self) -> tuple[Frame, ...]:
        """The next grab of the recording."""
        k, lap = self._position % self._length, self._position // self._length
        if lap and not self._loop:
            raise DeviceFault(f"the recording {self._root} has ended after {self._length} grabs")
        self._position += 1
        frames = []
        for name in self._cameras:
            number, stamp, rel = self._rows[name][k]
            try:
                image = read_grey(self._root / rel)
            except InputError as exc:
                raise DeviceFault(f"camera {name}: {exc}") from None
            frames.append(
                Frame(name, number + lap * self._length, stamp + lap * self._span_s, image)
            )
        return tuple(frames)

    def close(self) -> None:
        """Nothing to release."""


class ImageSequenceSource:
    """Replays plain image files, one list per camera, in order (``room.toml`` ``kind = "files"``).

    Frame *k* of every camera gets counter *k* and capture time ``k · frame_interval_s`` (the
    files carry no time); use :class:`RecordingSource` for recorded times.

    Parameters
    ----------
    files : sequence of (name, sequence of paths)
        In grab order; every camera must have the same number of files.
    frame_interval_s : float
        Nominal time between frames.
    loop : bool
        Start again at the end instead of raising :class:`~spg.errors.DeviceFault`.
    """

    def __init__(
        self,
        files: Sequence[tuple[str, Sequence[str | Path]]],
        *,
        frame_interval_s: float = 0.04,
        loop: bool = False,
    ) -> None:
        self._cameras = tuple(name for name, _ in files)
        if not self._cameras or len(set(self._cameras)) != len(self._cameras):
            raise InputError("camera names must be distinct and not empty", field="cameras")
        self._files = {name: [Path(p) for p in paths] for name, paths in files}
        counts = {len(v) for v in self._files.values()}
        if 0 in counts:
            empty = [n for n, v in self._files.items() if not v]
            raise InputError(f"camera {empty[0]} has no image files", field="paths")
        if len(counts) != 1:
            raise InputError(
                "every camera must have the same number of image files, got "
                + ", ".join(f"{n}: {len(v)}" for n, v in self._files.items()),
                field="paths",
            )
        if not frame_interval_s > 0:
            raise InputError("must be positive", field="frame_interval_s")
        self._length = counts.pop()
        self._interval = float(frame_interval_s)
        self._loop = loop
        self._position = 0

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self._cameras

    def read(self) -> tuple[Frame, ...]:
        """The next image of every camera."""
        k = self._position
        if k >= self._length and not self._loop:
            raise DeviceFault(f"the image sequence has ended after {self._length} frames")
        self._position += 1
        frames = []
        for name in self._cameras:
            path = self._files[name][k % self._length]
            try:
                image = read_grey(path)
            except InputError as exc:
                raise DeviceFault(f"camera {name}: {exc}") from None
            frames.append(Frame(name, k, k * self._interval, image))
        return tuple(frames)

    def close(self) -> None:
        """Nothing to release."""


class CombinedSource:
    """Several frame sources read as one rig, frames in a given camera order.

    Parameters
    ----------
    sources : sequence of FrameSource
        Their cameras together must be exactly ``order``.
    order : sequence of str
        Camera order of the grabs.
    """

    def __init__(self, sources: Sequence[FrameSource], order: Sequence[str]) -> None:
        names = [n for s in sources for n in s.cameras]
        if sorted(names) != sorted(order) or len(set(names)) != len(names):
            raise InputError(
                f"the sources' cameras {names} do not match the rig's {list(order)}",
                field="cameras",
            )
        self._sources = tuple(sources)
        self._order = tuple(order)

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self._order

    def read(self) -> tuple[Frame, ...]:
        """One read of every source, reordered (a source's missing frame stays missing)."""
        by_name = {f.camera: f for s in self._sources for f in s.read()}
        return tuple(by_name[n] for n in self._order if n in by_name)

    def close(self) -> None:
        """Close every source."""
        for s in self._sources:
            s.close()


# ------------------------------------------------------------------------------ OpenCV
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


class VideoCaptureSource:
    """Live cameras through OpenCV ``VideoCapture`` (a device index or a URL per camera).

    All cameras are latched with ``grab()`` first and decoded with ``retrieve()`` afterwards,
    which keeps free-running cameras within a frame of each other.  The frame counter counts
    successful grabs and the capture time is the rig clock when the grab returned, so lost
    frames show up as gaps in time (set ``GuardSettings.frame_interval_s``).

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

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self._cameras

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


# ------------------------------------------------------------------------------ configuration
_VIDEO_SUFFIXES = frozenset({".avi", ".mp4", ".mkv", ".mov", ".m4v", ".mpg", ".mpeg", ".webm"})


def room_for_config(config: RoomConfig) -> Room:
    """The room model a configuration describes: its layout, extra stations and cameras.

    Raises
    ------
    InputError
        For a camera on an unknown station or two cameras on one station.
    """
    base = layout(config.layout)
    stations = {s.number: s for s in base.stations}
    for extra in config.stations:
        stations[extra.number] = Station.polar(
            extra.number, extra.distance_mm, extra.azimuth_deg, extra.elevation_deg
        )
    active = tuple(c.station for c in config.cameras)
    for c in config.cameras:
        if c.station not in stations:
            raise InputError(f"no station {c.station}", source=config.source, field=c.name)
    if len(set(active)) != len(active):
        raise InputError("two cameras on one station", source=config.source, field="cameras")
    models = {
        CameraPreset.THESIS: THESIS_CAMERA,
        CameraPreset.MACHINE_VISION: MACHINE_VISION_CAMERA,
    }
    cameras = {}
    for c in config.cameras:
        model = models[c.model]
        if config.layout is not LayoutName.NAC and c.station in base.cameras:
            # The laboratory layouts keep their lenses (configuration 2's 8 mm on camera 1).
            lab = base.cameras[c.station]
            model = replace(model, focal_length_mm=lab.focal_length_mm, zoom_range_mm=None)
        cameras[c.station] = model
    room_layout = RoomLayout(
        config.layout,
        tuple(stations[n] for n in sorted(stations)),
        active,
        cameras,
        tuple(c.name for c in config.cameras),
    )
    return standard_room(room_layout=room_layout)


def _expand(paths: Sequence[Path], source: str, name: str) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        if any(ch in str(p) for ch in "*?["):
            matches = sorted(p.parent.glob(p.name))
            if not matches:
                raise InputError(f"no file matches {p}", source=source, field=f"{name}.paths")
            out.extend(matches)
        else:
            out.append(p)
    return out


def open_rig(
    config: RoomConfig,
    *,
    patient_pose: Callable[[], Any] | None = None,
    clock: Callable[[], float] | None = None,
    guard: GuardSettings | None = None,
    contents: SceneContents | None = None,
    motion: PatientMotionModel | None = None,
    seed: int = 0,
) -> GuardedRig:
    """Open the camera rig a room configuration describes, behind the frame guard.

    ``kind = "sim"`` cameras render the room (:class:`~spg.sim.cameras.SimulatedCameras`,
    one simulator for all of them, with each camera's ``seed``); ``"files"`` cameras replay one
    video file or a list of image files (glob patterns expanded, sorted); ``"opencv"`` cameras
    open a device index or URL through ``VideoCapture``.

    Parameters
    ----------
    config : RoomConfig
    patient_pose : callable, optional
        The chair's ``beam_from_patient`` for the simulated cameras (the simulated chair's true
        pose); identity by default.
    clock : callable, optional
        Monotonic seconds for simulated (paced) and live cameras; virtual time for the
        simulator when omitted.
    guard : GuardSettings, optional
        Default: the simulator's frame interval, or a 20 ms sync tolerance for live cameras.
    contents : SceneContents, optional
        What the simulated room holds at first.
    motion : PatientMotionModel, optional
        Patient motion for the simulated cameras.
    seed : int
        Base seed of the simulator.

    Raises
    ------
    InputError
        For a bad configuration (unknown station, missing file).
    DeviceFault
        When a camera cannot be opened.
    """
    room = room_for_config(config)
    kinds = {c.kind for c in config.cameras}
    sources: list[FrameSource] = []
    sim = [c for c in config.cameras if c.kind is CameraKind.SIM]
    interval: float | None = None
    try:
        if sim:
            from spg.sim.cameras import SimulatedCameras

            sim_room = room
            if len(sim) != len(config.cameras):
                keep = tuple(c.station for c in sim)
                sim_room = replace(
                    room,
                    layout=room.layout.with_cameras(keep, None, tuple(c.name for c in sim)),
                )
            simulator = SimulatedCameras(
                sim_room,
                seed=seed,
                camera_seeds={c.name: c.seed for c in sim},
                patient_pose=patient_pose,
                contents=contents,
                motion=motion,
                clock=clock,
            )
            interval = simulator.frame_interval_s
            sources.append(simulator)
        files = [c for c in config.cameras if c.kind is CameraKind.FILES]
        videos = [
            c for c in files if len(c.paths) == 1 and c.paths[0].suffix.lower() in _VIDEO_SUFFIXES
        ]
        images = [c for c in files if c not in videos]
        if videos:
            sources.append(VideoFileSource([(c.name, c.paths[0]) for c in videos]))
        if images:
            sources.append(
                ImageSequenceSource(
                    [(c.name, _expand(c.paths, config.source, c.name)) for c in images]
                )
            )
        live = [c for c in config.cameras if c.kind is CameraKind.OPENCV]
        if live:
            devices: list[tuple[str, int | str]] = []
            for c in live:
                device: int | str | None = c.index if c.index is not None else c.url
                if device is None:
                    raise InputError("needs an index or a url", source=config.source, field=c.name)
                devices.append((c.name, device))
            sources.append(VideoCaptureSource(devices, clock=clock))
    except BaseException:
        for opened in sources:
            opened.close()
        raise
    source: FrameSource = (
        sources[0] if len(sources) == 1 else CombinedSource(sources, room.camera_names)
    )
    if guard is None:
        if kinds == {CameraKind.SIM}:
            guard = GuardSettings(frame_interval_s=interval)
        elif CameraKind.OPENCV in kinds:
            guard = GuardSettings(sync_tolerance_s=0.02)
        else:
            guard = GuardSettings()
    return GuardedRig(source, guard, clock)
