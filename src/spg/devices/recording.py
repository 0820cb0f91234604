"""Recorded frames: the recording directory and plain image sequences, as frame sources.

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
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from spg.devices.protocols import Frame
from spg.errors import DeviceFault, InputError
from spg.imaging.io import read_grey, write_grey
from spg.outputs import private_file

__all__ = ["ImageSequenceSource", "RecordingSource", "write_recording"]

_INDEX = "frames.csv"
_COLUMNS = ("camera", "frame_number", "timestamp_s", "file")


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
    with private_file(index_path, "w", newline="") as fh:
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
