"""Frame faults: dropped, duplicated, frozen, out-of-sync, late and malformed frames (§8.5).

In the monitoring stage a frame that is not fresh is as dangerous as a moved patient: an image
repeated by a stuck driver would show the patient still in place while they move.  Every grab of
every rig therefore passes a :class:`FrameGuard`, which compares each camera's frame with that
camera's previous one and the cameras of one grab with each other:

``DROPPED``
    The frame counter jumped by more than ``max_frame_gap``, or the capture time advanced by
    more than the counter allows (when the frame interval is known).
``DUPLICATED``
    The same frame counter again (a frame delivered twice).
``FROZEN``
    A new counter but the same image (fingerprint of a strided sample of the pixels) or the same
    capture time as before.  A real sensor's noise makes two honest frames differ.
``CLOCK``
    The capture time went backwards.
``OUT_OF_SYNC``
    The capture times of one grab spread more than ``sync_tolerance_s``.
``LATE``
    A frame older than ``max_age_s`` on the rig's clock, or more than ``max_age_s`` ahead of
    it (a stopped clock).
``MISSING``
    A camera delivered nothing, an unknown camera appeared, or the order is wrong.
``MALFORMED``
    The image size changed.

:meth:`FrameGuard.check` returns the faults as data; :meth:`FrameGuard.validate` raises
:class:`FrameFaultError` (a :class:`~spg.errors.DeviceFault`) with one clear message, so the
frames are never passed on as fresh data.  The guard costs a few microseconds per frame: it
hashes about 8,000 sampled pixels per image.
"""

from __future__ import annotations

import enum
import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from spg.devices.protocols import Frame
from spg.errors import DeviceFault, InputError

_SAMPLES = 8192  # pixels sampled per image by default

__all__ = [
    "FaultKind",
    "FrameFault",
    "FrameFaultError",
    "FrameGuard",
    "GuardSettings",
    "image_fingerprint",
]


class FaultKind(enum.Enum):
    """What is wrong with a frame."""

    DROPPED = "dropped"
    DUPLICATED = "duplicated"
    FROZEN = "frozen"
    CLOCK = "clock"
    OUT_OF_SYNC = "out_of_sync"
    LATE = "late"
    MISSING = "missing"
    MALFORMED = "malformed"


@dataclass(frozen=True)
class FrameFault:
    """One detected fault.

    Attributes
    ----------
    kind : FaultKind
    camera : str
        The camera concerned (or ``"rig"`` for a fault of the whole grab).
    frame_number : int
        The offending frame's counter (−1 when there is no frame).
    message : str
        A sentence for the operator and the record.
    """

    kind: FaultKind
    camera: str
    frame_number: int
    message: str


class FrameFaultError(DeviceFault):
    """A grab contained faulty frames; ``faults`` lists them all."""

    def __init__(self, faults: Sequence[FrameFault]) -> None:
        self.faults = tuple(faults)
        first = self.faults[0].message if self.faults else "frame fault"
        more = f" (and {len(self.faults) - 1} more)" if len(self.faults) > 1 else ""
        super().__init__(first + more)

    @property
    def kinds(self) -> frozenset[FaultKind]:
        """The kinds of fault found."""
        return frozenset(f.kind for f in self.faults)


@dataclass(frozen=True)
class GuardSettings:
    """Limits of the frame guard.

    Parameters
    ----------
    sync_tolerance_s : float
        Largest spread of capture times within one grab, s (default 5 ms; a hardware-triggered
        rig is within microseconds, free-running cameras at 25 Hz within 20 ms).
    frame_interval_s : float, optional
        Nominal time between frames; enables the check that capture times agree with the
        counter (a counter that hides drops).
    max_frame_gap : int
        Largest accepted counter step (1: every frame must arrive).
    max_age_s : float, optional
        A frame older than this on the guard's clock is late (needs ``clock``).
    sample_stride : int, optional
        Pixel stride of the fingerprint sample; default about 8,000 sampled pixels per image
        (stride 6 for 512 × 512, 20 for 2048 × 1536).
    """

    sync_tolerance_s: float = 0.005
    frame_interval_s: float | None = None
    max_frame_gap: int = 1
    max_age_s: float | None = None
    sample_stride: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sync_tolerance_s) and self.sync_tolerance_s >= 0):
            raise InputError("must be a non-negative time in s", field="sync_tolerance_s")
        for name in ("frame_interval_s", "max_age_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"must be positive, got {value}", field=name)
        if int(self.max_frame_gap) != self.max_frame_gap or self.max_frame_gap < 1:
            raise InputError("must be an integer >= 1", field="max_frame_gap")
        stride = self.sample_stride
        if stride is not None and (int(stride) != stride or stride < 1):
            raise InputError("must be an integer >= 1", field="sample_stride")

    def stride_for(self, shape: tuple[int, ...]) -> int:
        """The fingerprint stride for images of ``shape``."""
        if self.sample_stride is not None:
            return int(self.sample_stride)
        return max(1, round(math.sqrt(shape[0] * shape[1] / _SAMPLES)))


def image_fingerprint(image: np.ndarray, stride: int = 6) -> int:
    """CRC-32 of the pixels ``image[s//2::s, s//2::s]`` (with the image shape).

    Cheap enough for every frame (a 512 × 512 image at stride 6 samples 7,396 pixels, in about
    5 µs) and, because sensor noise touches every pixel, different for any two honestly captured
    frames.
    """
    offset = stride // 2
    sample = np.ascontiguousarray(image[offset::stride, offset::stride])
    return zlib.crc32(sample.tobytes(), zlib.crc32(np.asarray(image.shape).tobytes()))


@dataclass
class _Last:
    frame_number: int
    timestamp_s: float
    fingerprint: int
    shape: tuple[int, ...]


class FrameGuard:
    """Checks every grab of a rig against the previous one (see the module notes).

    Parameters
    ----------
    cameras : sequence of str
        The camera names, in the order a grab must deliver them.
    settings : GuardSettings, optional
    clock : callable, optional
        The rig's clock (seconds), needed for ``max_age_s``.
    """

    def __init__(
        self,
        cameras: Sequence[str],
        settings: GuardSettings | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        names = tuple(cameras)
        if not names or len(set(names)) != len(names):
            raise InputError("camera names must be distinct and not empty", field="cameras")
        self._cameras = names
        self.settings = settings if settings is not None else GuardSettings()
        if self.settings.max_age_s is not None and clock is None:
            raise InputError("max_age_s needs a clock", field="max_age_s")
        self._clock = clock
        self._last: dict[str, _Last] = {}

    @property
    def cameras(self) -> tuple[str, ...]:
        """The expected camera order."""
        return self._cameras

    def reset(self) -> None:
        """Forget the previous frames (after an explicit restart of the cameras)."""
        self._last.clear()

    def check(self, frames: Sequence[Frame]) -> tuple[FrameFault, ...]:
        """Every fault of this grab; the grab becomes the reference for the next one."""
        faults: list[FrameFault] = []
        names = tuple(f.camera for f in frames)
        if names != self._cameras:
            missing = [c for c in self._cameras if c not in names]
            extra = [c for c in names if c not in self._cameras]
            if missing:
                detail = f"camera {', '.join(missing)} delivered no frame"
            elif extra:
                detail = f"unknown camera {', '.join(extra)} in the grab"
            else:
                detail = f"cameras out of order: {', '.join(names)}"
            faults.append(FrameFault(FaultKind.MISSING, "rig", -1, detail))
        s = self.settings
        for frame in frames:
            faults.extend(self._check_one(frame))
        stamps = [f.timestamp_s for f in frames]
        if len(stamps) > 1 and max(stamps) - min(stamps) > s.sync_tolerance_s:
            spread_ms = 1e3 * (max(stamps) - min(stamps))
            late = frames[int(np.argmax(stamps))]
            early = frames[int(np.argmin(stamps))]
            faults.append(
                FrameFault(
                    FaultKind.OUT_OF_SYNC,
                    "rig",
                    late.frame_number,
                    f"cameras out of sync: {early.camera} and {late.camera} captured "
                    f"{spread_ms:.1f} ms apart (tolerance {1e3 * s.sync_tolerance_s:.1f} ms)",
                )
            )
        if s.max_age_s is not None and self._clock is not None and frames:
            now = self._clock()
            for frame in frames:
                age = now - frame.timestamp_s
                # Two-sided: a frame "from the future" means the rig's clock stopped or jumped,
                # and a one-sided test would then pass every frame however stale (NaN fails too).
                if not -s.max_age_s <= age <= s.max_age_s:
                    what = (
                        f"{1e3 * age:.1f} ms old"
                        if age > 0
                        else f"{-1e3 * age:.1f} ms ahead of the rig's clock (has it stopped?)"
                    )
                    faults.append(
                        FrameFault(
                            FaultKind.LATE,
                            frame.camera,
                            frame.frame_number,
                            f"camera {frame.camera} frame {frame.frame_number} is "
                            f"{what} (limit {1e3 * s.max_age_s:.1f} ms)",
                        )
                    )
        return tuple(faults)

    def validate(self, frames: Sequence[Frame]) -> tuple[Frame, ...]:
        """Return ``frames`` when the grab is sound, else raise :class:`FrameFaultError`."""
        faults = self.check(frames)
        if faults:
            raise FrameFaultError(faults)
        return tuple(frames)

    def _check_one(self, frame: Frame) -> list[FrameFault]:
        s = self.settings
        image = frame.image
        fp = image_fingerprint(image, s.stride_for(image.shape))
        last = self._last.get(frame.camera)
        self._last[frame.camera] = _Last(frame.frame_number, frame.timestamp_s, fp, image.shape)
        if last is None:
            return []
        cam, n = frame.camera, frame.frame_number
        out: list[FrameFault] = []

        def fault(kind: FaultKind, message: str) -> None:
            out.append(FrameFault(kind, cam, n, f"camera {cam}: {message}"))

        if image.shape != last.shape:
            fault(FaultKind.MALFORMED, f"image size changed from {last.shape} to {image.shape}")
        step = n - last.frame_number
        if step == 0:
            fault(FaultKind.DUPLICATED, f"frame {n} delivered twice")
            return out
        if step < 0:
            fault(FaultKind.CLOCK, f"frame counter went back from {last.frame_number} to {n}")
            return out
        if step > s.max_frame_gap:
            fault(
                FaultKind.DROPPED,
                f"{step - 1} frame(s) dropped between {last.frame_number} and {n}",
            )
        dt = frame.timestamp_s - last.timestamp_s
        if dt == 0.0:
            fault(
                FaultKind.FROZEN,
                f"frame {n} has the same capture time as frame {last.frame_number}",
            )
        elif dt < 0.0:
            fault(FaultKind.CLOCK, f"capture time went back by {-1e3 * dt:.1f} ms at frame {n}")
        elif (
            s.frame_interval_s is not None
            and step <= s.max_frame_gap
            and dt > (step + 0.5) * s.frame_interval_s
        ):
            missed = round(dt / s.frame_interval_s) - step
            fault(
                FaultKind.DROPPED,
                f"capture time advanced {1e3 * dt:.1f} ms over {step} frame(s): about "
                f"{missed} frame(s) lost",
            )
        if fp == last.fingerprint:
            fault(FaultKind.FROZEN, f"frame {n} repeats the image of frame {last.frame_number}")
        return out
