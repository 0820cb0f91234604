"""The annual check's software fault injection between the room's devices and the loop.

* :class:`FaultyRig` wraps the room's camera rig and injects one fault at a given grab: a camera
  exception, a hang past the grab deadline, a frozen or stale frame; below the rig's guard (in a
  :class:`~spg.devices.rig.GuardedRig`'s source) a dropped, out-of-sync or missing frame
  (:class:`FrameFaults`); in the images, the phantom's targets masked out (an occlusion, in
  every camera or one target in one camera).  In the simulated room the faults that need the
  simulator's insides (the lights, a stray reflection, the relay) go through its fault bench.
* :class:`WithheldHeartbeat` wraps the beam permit and stops passing the loop's heartbeats on
  from a given moment: the interlock's keeper must then drop the permit by itself.

Every wrapper works on any rig or permit, simulated or real: nothing here imports the simulator.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from spg.devices.deadline import DEFAULT_GRAB_DEADLINE_S
from spg.devices.protocols import CameraRig, Frame, PermitChange, PermitState
from spg.devices.rig import FrameSource, GuardedRig
from spg.errors import DeviceFault, InputError
from spg.geometry.camera import ProjectiveCamera
from spg.geometry.dlt import DLTCamera
from spg.geometry.validate import FloatArray
from spg.workflow.monitoring.run import MonitoringReference, MonitoringSettings, MonitoringSummary
from spg.workflow.monitoring.setup import PreparedMonitoring
from spg.workflow.qa.environment import CheckedInterlock, FaultBench, QAUnavailable
from spg.workflow.qa.types import QAResult

__all__ = [
    "CAMERA_FAULTS",
    "HANG_S",
    "MASK_FAULTS",
    "RIG_FAULTS",
    "TARGET_FAULTS",
    "FaultTally",
    "FaultyRig",
    "FrameFaults",
    "TargetMask",
    "WithheldHeartbeat",
    "judge_fault",
    "one_camera_target",
    "reset_guard",
]

#: The faults :class:`FaultyRig` puts in at the camera rig in any room, simulated or real, in the
#: order the annual checks inject them (the checks' own faults follow).
RIG_FAULTS = (
    "camera-exception",
    "camera-hang",
    "frozen-frame",
    "stale-frame",
    "dropped-frame",
    "desynchronised-frame",
    "missing-frame",
)
#: A camera read that hangs: past the loop's grab deadline (and any heartbeat), s.
HANG_S = DEFAULT_GRAB_DEADLINE_S + 0.3
#: The frame faults put in below the rig's frame guard (their :class:`FrameFaults` kinds).
CAMERA_FAULTS = {
    "dropped-frame": "drop",
    "desynchronised-frame": "desync",
    "missing-frame": "missing",
}
#: The faults of one target in one camera (the simulated cameras' target-fault kinds).
TARGET_FAULTS = {"target-occluded-in-one-camera": "occluded", "stray-reflection": "reflection"}
#: The occlusions made by masking the images: every target in every camera, or one in one.
MASK_FAULTS = ("targets-occluded", "target-occluded-in-one-camera")
#: How many grabs a frame fault lasts (the guard must catch the first).
_FAULT_GRABS = 3
#: The out-of-sync fault: the camera's capture time is off by this much (the guard allows 5 ms).
_DESYNC_S = 0.020


class FrameFaults:
    """A frame source whose first camera goes wrong for a few reads (below the rig's guard).

    ``drop``: its counter and capture time jump one frame ahead and stay ahead; ``desync``: its
    capture time is 20 ms off; ``missing``: its frame is absent from the grab.
    """

    def __init__(self, source: FrameSource, kind: str) -> None:
        if kind not in CAMERA_FAULTS.values():
            raise InputError(f"unknown frame fault {kind!r}", field="kind")
        self.source = source
        self._kind = kind
        self._left = _FAULT_GRABS
        self._shift: tuple[int, float] = (0, 0.0)
        self._last: Frame | None = None

    @property
    def cameras(self) -> tuple[str, ...]:
        """The wrapped source's cameras."""
        return self.source.cameras

    def read(self) -> tuple[Frame, ...]:
        """The source's frames, the first camera's changed while the fault lasts."""
        frames = list(self.source.read())
        first = frames[0]
        if self._left > 0:
            self._left -= 1
            if self._kind == "drop" and self._shift == (0, 0.0):
                last = self._last
                interval = 0.04 if last is None else max(first.timestamp_s - last.timestamp_s, 0.0)
                self._shift = (1, interval)
            if self._kind == "desync":
                frames[0] = replace(first, timestamp_s=first.timestamp_s + _DESYNC_S)
            elif self._kind == "missing":
                del frames[0]
        n, dt = self._shift
        if n and frames and frames[0].camera == first.camera:
            frames[0] = replace(
                frames[0],
                frame_number=frames[0].frame_number + n,
                timestamp_s=frames[0].timestamp_s + dt,
            )
        self._last = first
        return tuple(frames)

    def close(self) -> None:
        """The room's source stays open."""


class TargetMask:
    """Where the phantom's targets are in each camera, to mask them out of its images.

    Parameters
    ----------
    cameras : sequence of DLTCamera
        The calibrated cameras, rig order, with their pixel rasters.
    targets_beam_mm : (K, 3) array
        The targets' positions (beam mm).
    diameter_mm : float
        Their diameter.
    """

    def __init__(
        self, cameras: Sequence[DLTCamera], targets_beam_mm: FloatArray, diameter_mm: float
    ) -> None:
        self._centres: list[FloatArray] = []
        self._radii: list[float] = []
        points = np.asarray(targets_beam_mm, dtype=np.float64)
        for camera in cameras:
            centre = camera.project_pixel(points)
            r = 0.0
            for axis in np.eye(3):
                edge = camera.project_pixel(points + 0.5 * diameter_mm * axis)
                r = max(r, float(np.linalg.norm(edge - centre, axis=1).max()))
            self._centres.append(centre)
            self._radii.append(2.0 * r + 3.0)  # the target, its blur and its halo

    def mask(self, frame: Frame, camera: int, targets: Sequence[int] | None = None) -> Frame:
        """``frame`` (camera index ``camera``) with those targets (all: None) covered by the
        image's median grey value.
        """
        image = np.array(frame.image, copy=True)
        rows, cols = np.indices(image.shape)
        centres = self._centres[camera]
        chosen = range(len(centres)) if targets is None else targets
        fill = np.uint8(np.median(image))
        r = self._radii[camera]
        for k in chosen:
            u, v = centres[k]
            image[(cols - u) ** 2 + (rows - v) ** 2 <= r * r] = fill
        return replace(frame, image=image)


def reset_guard(rig: object) -> None:
    """Forget the frames the rig's guard has seen (after a fault: the next frame starts anew)."""
    guard = getattr(rig, "guard", None)
    if guard is not None:
        guard.reset()


class FaultyRig:
    """The room's rig with one fault injected at grab ``at`` (1-based).

    Parameters
    ----------
    rig : CameraRig
        The room's rig (a :class:`~spg.devices.rig.GuardedRig` for the frame faults).
    fault : str
        The fault's name (``spg.workflow.qa.annual.FAULTS`` and the configured room's).
    bench : FaultBench, optional
        The simulated room's fault bench: it puts in what needs the simulator's insides.
        Without one the frame faults go in below the guard and the occlusions by masking.
    mask : TargetMask, optional
        For the occlusions by masking.
    target : int
        The target the one-camera faults disturb (its index for a mask, its id for a bench).
    inject : callable, optional
        A fault of the check's own, called at the fault's grab.
    pace_s : float
        For a fault that acts through time (a keeper's heartbeat timeout, a relay module's
        watchdog): every grab after the fault's takes at least this long, the room's frame
        interval, s, as the room's cameras do.  Simulated frames come as fast as the host makes
        them; on a fast host the check's frames ended before a 100 ms timeout and it read "not
        detected".  0 (the default) leaves the grabs as they come.
    """

    def __init__(
        self,
        rig: CameraRig,
        fault: str,
        at: int,
        *,
        bench: FaultBench | None = None,
        mask: TargetMask | None = None,
        target: str = "",
        target_index: int = 0,
        inject: Callable[[], None] | None = None,
        hang_s: float = HANG_S,
        pace_s: float = 0.0,
    ) -> None:
        self._rig = rig
        self._pace_s = pace_s
        self._grabbed_at = 0.0
        self._fault = fault
        self._bench = bench
        self._mask = mask
        self._hang_s = hang_s
        self._at = at
        self._target = target
        self._target_index = target_index
        self._inject = inject
        self._count = 0
        self._last: tuple[Frame, ...] = ()
        self._source: FrameSource | None = None
        self.cameras: Sequence[str] = tuple(getattr(rig, "cameras", ()))

    def _before(self) -> tuple[Frame, ...] | None:
        fault, bench = self._fault, self._bench
        if fault == "camera-exception":
            raise DeviceFault("QA fault bench: the camera driver raised")
        if fault == "frozen-frame" and self._last:
            return self._last
        if bench is not None:
            if fault == "targets-occluded":
                bench.occlude(True)
            elif fault == "lights-off":
                bench.lights(False)
            elif fault in TARGET_FAULTS:
                bench.disturb_target(TARGET_FAULTS[fault], self._target)
            elif fault in CAMERA_FAULTS:
                bench.camera_fault(CAMERA_FAULTS[fault])
            elif fault == "relay-read-back":
                bench.relay_reads(False)
            elif fault == "watchdog-expiry":
                bench.relay_deaf(True)
        elif fault in CAMERA_FAULTS:
            if not isinstance(self._rig, GuardedRig):
                raise InputError(
                    f"{fault} goes in below the frame guard: the rig has none", field="rig"
                )
            self._source = self._rig.source
            self._rig.source = FrameFaults(self._source, CAMERA_FAULTS[fault])
        if self._inject is not None:
            self._inject()
        return None

    def grab(self) -> tuple[Frame, ...]:
        """The room's grab, with the fault at its grab."""
        self._count += 1
        injecting = self._count == self._at
        if self._pace_s > 0.0 and self._count > self._at:
            time.sleep(max(0.0, self._grabbed_at + self._pace_s - time.monotonic()))
        self._grabbed_at = time.monotonic()
        if injecting:
            again = self._before()
            if again is not None:
                return again
        frames = tuple(self._rig.grab())
        masking = self._bench is None and self._fault in MASK_FAULTS and self._count >= self._at
        if masking and self._mask is not None:
            if self._fault == "targets-occluded":
                frames = tuple(self._mask.mask(f, c) for c, f in enumerate(frames))
            else:
                first = self._mask.mask(frames[0], 0, [self._target_index])
                frames = (first, *frames[1:])
        if injecting:
            if self._fault == "camera-hang":
                time.sleep(self._hang_s)
            if self._fault == "stale-frame":
                frames = tuple(replace(f, timestamp_s=f.timestamp_s - 10.0) for f in frames)
        self._last = frames
        return frames

    def heal(self) -> None:
        """The room's own frame source back, the guard reset."""
        if self._source is not None and isinstance(self._rig, GuardedRig):
            self._rig.source = self._source
            self._source = None
        reset_guard(self._rig)

    def close(self) -> None:
        """The room's rig stays open."""


class WithheldHeartbeat:
    """The beam permit with the loop's heartbeats withheld after the first ``after`` of them.

    Everything else (the request, the drop, the state, the read-back) goes to the permit as it
    is: only the keeper's own heartbeat timeout can take the permit away.
    """

    def __init__(self, interlock: CheckedInterlock, after: int) -> None:
        self._interlock = interlock
        self._after = after
        self.beats = 0

    @property
    def state(self) -> PermitState:
        """The permit's state."""
        return self._interlock.state

    @property
    def changes(self) -> tuple[PermitChange, ...]:
        """The permit's changes."""
        return self._interlock.changes

    def request_permit(self, reason: str) -> PermitChange:
        """Passed on."""
        return self._interlock.request_permit(reason)

    def heartbeat(self) -> PermitState:
        """Passed on for the first ``after`` beats, then withheld."""
        self.beats += 1
        if self.beats <= self._after:
            return self._interlock.heartbeat()
        return self._interlock.state

    def drop(self, reason: str) -> PermitChange:
        """Passed on."""
        return self._interlock.drop(reason)

    def read_back(self) -> bool:
        """The relay as read back."""
        return self._interlock.read_back()

    def close(self) -> None:
        """Passed on."""
        self._interlock.close()


def judge_fault(
    fault: str, summary: MonitoringSummary, beam_off: bool, at_frame: int, *, timed: bool
) -> str | None:
    """Why the run with ``fault`` injected at frame ``at_frame`` (0-based) fails the check, or
    ``None`` when it passed: the permit was on before the fault, the beam ended off (the relay
    confirming it), and the hold came in the fault's frame or the next (``timed``: a fault that
    acts through time, any time after it was injected).
    """
    held = summary.beam_off_frame
    if summary.beam_on_frames == 0:
        return f"{fault}: the permit was never raised ({summary.reason})"
    if not beam_off:
        return f"{fault}: the beam stayed on"
    if held is None:
        return f"{fault}: not detected"
    if held < at_frame - 1:
        return (
            f"{fault}: inconclusive, the beam was held at frame {held}, before the fault was "
            f"injected ({summary.reason})"
        )
    if held > at_frame and not timed:
        return (
            f"{fault}: held at frame {held}, more than one frame after the fault's frame "
            f"{at_frame - 1} ({summary.reason})"
        )
    return None


def one_camera_target(
    reference: MonitoringReference,
    cameras: Sequence[ProjectiveCamera],
    thresholds: Sequence[int],
    settings: MonitoringSettings,
) -> str:
    """A target monitored with a window of its own that the first camera sees."""
    names = [f"camera {k + 1}" for k in range(len(cameras))]
    prepared = PreparedMonitoring(cameras, names, reference, thresholds, settings)
    row = {t: k for k, t in enumerate(reference.target_ids)}
    seen = np.asarray(reference.seen)
    for target in prepared.monitored_ids:
        if seen[0, row[target]]:
            return target
    raise QAUnavailable("no monitored target is seen by the first camera")


@dataclass
class FaultTally:
    """The faults of one interlock check as they are judged, and the check's result: the count
    of faults that did not end with the beam off (must be 0), with every failure and pass.
    """

    failures: list[str] = field(default_factory=list)
    passes: list[str] = field(default_factory=list)

    def judged(self, fault: str, failure: str | None, summary: MonitoringSummary) -> None:
        """A monitored fault's verdict (:func:`judge_fault`, ``None`` when it passed)."""
        if failure is not None:
            self.failures.append(failure)
        else:
            self.passes.append(f"{fault} pass (frame {summary.beam_off_frame}: {summary.reason})")

    def failed(self, fault: str, why: object) -> None:
        """A fault that failed, or could not run, and why."""
        self.failures.append(f"{fault}: {why}")

    def processes(self, results: Iterable[tuple[str, str, str]]) -> None:
        """The process-level faults' ``(fault, why, note)``
        (:func:`~spg.workflow.qa.process_faults.run_process_faults`).
        """
        for fault, why, note in results:
            if why:
                self.failed(fault, why)
            else:
                self.passes.append(f"{fault} pass" + (f" ({note})" if note else ""))

    def result(
        self, name: str, faults: Sequence[str], *, how: str = "", note: str = ""
    ) -> QAResult:
        """The check's result over ``faults``: "K of N faults ended with the beam off{how}
        (the faults{note})", then the failures and the passes.
        """
        total = len(faults)
        detail = (
            f"{total - len(self.failures)} of {total} faults ended with the beam off{how} "
            f"({', '.join(faults)}{note})"
        )
        if self.failures:
            detail += "; FAILED: " + "; ".join(self.failures)
        detail += "; " + "; ".join(self.passes)
        return QAResult.judge(name, float(len(self.failures)), 0.0, "count", detail)
