"""What the monitoring loop (§8.5) is given and what it returns.

* :class:`MonitoringReference` — what positioning leaves behind: the reference targets' positions
  at the end of positioning (their *desired* positions, §8.5), the tumour and entry points'
  positions then, which camera saw which target, and other bright targets in view.
* :class:`MonitoringSettings` — tolerance, window sizing, late-frame limits and the dose.
* :class:`MonitoringSummary` — the frozen result: frames, processing times, the frame of the
  true movement and of the beam-off, false holds, how it ended, every event and permit change,
  and the per-frame trace for the report plots.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spg.devices.protocols import PermitChange
from spg.errors import InputError, ShapeError
from spg.geometry.validate import FloatArray, as_array
from spg.geometry.windows import WindowSettings
from spg.imaging.threshold import Polarity
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.realtime import RealtimeSettings

__all__ = [
    "DEFAULT_TOLERANCE_MM",
    "Fault",
    "FramePublication",
    "MonitoringEnd",
    "MonitoringEvent",
    "MonitoringReference",
    "MonitoringSettings",
    "MonitoringSummary",
    "MonitoringTrace",
    "Publisher",
    "TruthSource",
]

#: The simulator's truth: the rig's frame number → the *true* displacement (mm) of every point of
#: the reference from where it was at the end of positioning, ``(K + 2,)`` in the order of
#: :attr:`MonitoringReference.points_beam_mm` (targets, tumour, entry).  The loop takes the
#: largest over the points it monitors.
TruthSource = Callable[[int], ArrayLike]

#: §8.5: "if the maximum tolerated movement of the patient's head is say two millimetres".
DEFAULT_TOLERANCE_MM = 2.0


class Fault(enum.Enum):
    """Why the loop dropped the beam permit (the record's event kind and frame ``fault``)."""

    TARGET_ABSENT = "target_absent"
    """A window's thresholded sum is zero (§8.5 (iv))."""
    TARGET_AT_EDGE = "target_at_edge"
    """A target reaches its window's border: it is leaving the window."""
    TARGET_MOVED = "target_moved"
    """A target's intersection is farther than the tolerance from its desired position."""
    TUMOUR_MOVED = "tumour_moved"
    """The transformed tumour point moved beyond the tolerance."""
    ENTRY_MOVED = "entry_moved"
    """The transformed entry point moved beyond the tolerance."""
    FRAME_FAULT = "frame_fault"
    """The rig reported a dropped, duplicated, frozen, out-of-sync or missing frame, or the frame's
    counter or capture time is not later than the previous one's (or not a valid time)."""
    LATE_FRAME = "late_frame"
    """A frame older than allowed, or too long after the previous one."""
    EXCEPTION = "exception"
    """Anything raised while processing a frame."""
    INTERLOCK = "interlock"
    """The interlock lost the permit (missed heartbeat, relay fault) or refused it."""
    RAY_INCONSISTENT = "ray_inconsistent"
    """One camera's ray of a target changed from its baseline against the others (a partial
    occlusion, a reflection in its window, a bumped camera): the measurement is not trusted."""

    @property
    def is_movement(self) -> bool:
        """True for the faults that mean the patient moved (end MOVEMENT, not FAULT)."""
        return self in _MOVEMENT

    @property
    def code(self) -> int:
        """Small integer for the frame log (index in declaration order)."""
        return _CODES[self]


_MOVEMENT = frozenset(
    {
        Fault.TARGET_ABSENT,
        Fault.TARGET_AT_EDGE,
        Fault.TARGET_MOVED,
        Fault.TUMOUR_MOVED,
        Fault.ENTRY_MOVED,
    }
)
_CODES = {f: i for i, f in enumerate(Fault)}
FAULTS_BY_CODE: tuple[Fault, ...] = tuple(Fault)


def _points(value: object, shape: tuple[int | None, ...], name: str) -> FloatArray:
    a = as_array(value, shape, name).copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class MonitoringReference:
    """The state positioning hands to monitoring (§8.4.5 → §8.5).

    Parameters
    ----------
    target_ids : sequence of str
        The reference targets, in processing order (the first is checked first: put the one a
        movement shows soonest first, e.g. the bridge of the nose, §8.4.1).
    targets_beam_mm : (K, 3) array_like
        Their positions determined at the end of positioning, beam mm: the desired positions.
    tumour_beam_mm, entry_beam_mm : (3,) array_like
        The tumour and entry points' positions at the end of positioning, beam mm.
    diameters_mm : float or (K,) array_like
        Target diameters (8 mm, §8.2.1).
    seen : (C, K) array_like of bool, optional
        Which camera saw which target at the end of positioning (default: every camera).
    neighbours_beam_mm : (M, 3) array_like, optional
        Other bright targets that may be in view (the chair targets), beam mm.
    plan_id : str, optional
        The plan treated (for the session and the records).
    """

    target_ids: tuple[str, ...]
    targets_beam_mm: FloatArray
    tumour_beam_mm: FloatArray
    entry_beam_mm: FloatArray
    diameters_mm: FloatArray | float = 8.0
    seen: NDArray[np.bool_] | None = None
    neighbours_beam_mm: FloatArray | None = None
    plan_id: str | None = None

    def __post_init__(self) -> None:
        ids = tuple(str(i) for i in self.target_ids)
        if len(set(ids)) != len(ids) or not ids:
            raise InputError("target ids must be distinct and not empty", field="target_ids")
        object.__setattr__(self, "target_ids", ids)
        K = len(ids)
        object.__setattr__(
            self, "targets_beam_mm", _points(self.targets_beam_mm, (K, 3), "targets_beam_mm")
        )
        object.__setattr__(
            self, "tumour_beam_mm", _points(self.tumour_beam_mm, (3,), "tumour_beam_mm")
        )
        object.__setattr__(
            self, "entry_beam_mm", _points(self.entry_beam_mm, (3,), "entry_beam_mm")
        )
        d = np.broadcast_to(np.asarray(self.diameters_mm, dtype=np.float64), (K,)).copy()
        if not np.all(np.isfinite(d) & (d > 0)):
            raise InputError("target diameters must be positive", field="diameters_mm")
        d.setflags(write=False)
        object.__setattr__(self, "diameters_mm", d)
        if self.seen is not None:
            seen = np.asarray(self.seen)
            if seen.dtype != bool or seen.ndim != 2 or seen.shape[1] != K:
                raise ShapeError(f"seen must be a (C, {K}) boolean array, got {seen.shape}")
            seen = seen.copy()
            seen.setflags(write=False)
            object.__setattr__(self, "seen", seen)
        if self.neighbours_beam_mm is not None:
            object.__setattr__(
                self,
                "neighbours_beam_mm",
                _points(self.neighbours_beam_mm, (None, 3), "neighbours_beam_mm"),
            )

    @property
    def points_beam_mm(self) -> FloatArray:
        """``(K + 2, 3)``: the targets, then the tumour and the entry point."""
        return np.vstack([self.targets_beam_mm, self.tumour_beam_mm, self.entry_beam_mm])


@dataclass(frozen=True)
class MonitoringSettings:
    """Limits of the monitoring loop.

    Parameters
    ----------
    tolerance_mm : float
        Largest tolerated movement of a target, the tumour or the entry point (§8.5: 2 mm).
    windows : WindowSettings
        Window sizing (Fig. 8.5).
    polarity : Polarity
        BRIGHT for retro-reflective targets.
    frame_interval_s : float, optional
        The cameras' frame interval; with it a frame that comes more than ``late_factor``
        intervals after the previous one is late.
    late_factor : float
        See ``frame_interval_s`` (1.5: one missing frame is late).
    max_frame_age_s : float, optional
        A frame older than this on ``frame_clock`` (an argument of the loop) is late.
    beam_on_s : float, optional
        Dose: end when the beam has been on this long (frame capture times).
    max_frames : int, optional
        Dose: end after this many frames with the beam on.
    batch_frames : int
        Frames recorded per store transaction (off the timed path).
    noise_allowance_mm : float
        With a truth source, a movement hold whose true displacement is below ``tolerance −
        noise_allowance`` counts as a false hold.
    truth_followup_frames : int
        With a truth source, after a movement hold that came before the true displacement
        exceeded the tolerance (within the noise), keep grabbing this many frames — beam off,
        nothing processed — to find ``movement_frame``.
    consistency_baseline_frames : int
        Healthy frames at the start of monitoring that make the ray-consistency baseline
        (:class:`~spg.geometry.monitoring.RayConsistency`); the check holds from the next one.
    consistency_gate_sigma : float
        The ray-consistency gate in units of each ray's noise measured over the baseline.
    consistency_floor_px : float
        The gate's floor, pixels (pixel-locking and a short baseline; see RayConsistency).
    consistency_mass_floor : float
        Each window's mass (its thresholded sum) is gated too, from the same baseline, at
        ``max(consistency_gate_sigma · σ̂, consistency_mass_floor · mean)``
        (:class:`~spg.imaging.window_mass.WindowMass`: a reflection or partial occlusion).
    realtime : RealtimeSettings
        How the loop is run: its own thread, scheduling, BLAS threads, switch interval
        (:mod:`spg.workflow.monitoring.realtime`; ``room.toml`` ``[monitoring]``).
    """

    tolerance_mm: float = DEFAULT_TOLERANCE_MM
    windows: WindowSettings = field(default_factory=WindowSettings)
    polarity: Polarity = Polarity.BRIGHT
    frame_interval_s: float | None = None
    late_factor: float = 1.5
    max_frame_age_s: float | None = None
    beam_on_s: float | None = None
    max_frames: int | None = None
    batch_frames: int = 50
    noise_allowance_mm: float = 0.25
    truth_followup_frames: int = 10
    consistency_baseline_frames: int = 30
    consistency_gate_sigma: float = 10.0
    consistency_floor_px: float = 0.15
    consistency_mass_floor: float = 0.25
    realtime: RealtimeSettings = field(default_factory=RealtimeSettings)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tolerance_mm) and self.tolerance_mm > 0):
            raise InputError(f"must be positive, got {self.tolerance_mm}", field="tolerance_mm")
        for name in ("frame_interval_s", "max_frame_age_s", "beam_on_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"must be positive, got {value}", field=name)
        if not (math.isfinite(self.late_factor) and self.late_factor > 1.0):
            raise InputError(f"must be > 1, got {self.late_factor}", field="late_factor")
        if self.max_frames is not None and (
            int(self.max_frames) != self.max_frames or self.max_frames < 1
        ):
            raise InputError(
                f"must be a positive integer, got {self.max_frames}", field="max_frames"
            )
        if int(self.batch_frames) != self.batch_frames or self.batch_frames < 1:
            raise InputError(
                f"must be a positive integer, got {self.batch_frames}", field="batch_frames"
            )
        if not (math.isfinite(self.noise_allowance_mm) and self.noise_allowance_mm >= 0):
            raise InputError("must be ≥ 0", field="noise_allowance_mm")
        if int(self.truth_followup_frames) != self.truth_followup_frames or (
            self.truth_followup_frames < 0
        ):
            raise InputError("must be an integer ≥ 0", field="truth_followup_frames")
        frames = self.consistency_baseline_frames
        if isinstance(frames, bool) or int(frames) != frames or not 2 <= frames <= 10_000:
            raise InputError(
                f"must be an integer 2-10000, got {frames!r}", field="consistency_baseline_frames"
            )
        for name in ("consistency_gate_sigma", "consistency_floor_px", "consistency_mass_floor"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"must be positive, got {value}", field=name)


@dataclass(frozen=True)
class MonitoringEvent:
    """Something that happened during monitoring (a hold, a fault, the end).

    Attributes
    ----------
    frame : int or None
        Loop frame index (0 = first monitored frame).
    kind : str
        A :class:`Fault` value, ``"permit_on"``, ``"dose_complete"``, ``"operator_stop"`` …
    message : str
        A sentence for the operator and the record.
    """

    frame: int | None
    kind: str
    message: str


@dataclass(frozen=True)
class FramePublication:
    """One decided frame as the loop publishes it to an observer (the operator console).

    The loop builds it after the frame's decision and permit action, so an observer never
    delays a beam-off; the observer must only store it (a latest-value slot), never wait.

    Attributes
    ----------
    frame : int
        Loop frame index.
    camera_frame : int
        The rig's frame number.
    timestamp_s : float
        Capture time (the rig's clock).
    processing_ms : float
        Frame arrival to decision.
    max_mm, tumour_mm, entry_mm : float
        Largest target displacement and the tumour and entry points' displacements, mm (NaN
        where the frame ended before they were computed).
    displacements_mm : (T,) ndarray
        Each monitored target's displacement, mm, in the order of ``target_ids`` (NaN for the
        targets after a failing one).
    target_ids : tuple of str
    permit_on : bool
        The permit after the frame.
    fault : Fault or None
        What ended the frame, None when it was fully healthy.
    """

    frame: int
    camera_frame: int
    timestamp_s: float
    processing_ms: float
    max_mm: float
    tumour_mm: float
    entry_mm: float
    displacements_mm: FloatArray
    target_ids: tuple[str, ...]
    permit_on: bool
    fault: Fault | None


#: What receives each :class:`FramePublication` (called from the loop's thread).
Publisher = Callable[[FramePublication], None]


@dataclass(frozen=True)
class MonitoringTrace:
    """Per-frame figures of a run, for the report plots (read-only arrays, one entry per frame).

    Attributes
    ----------
    frame : (N,) int64
        Loop frame index.
    camera_frame : (N,) int64
        The rig's frame number.
    timestamp_s : (N,) float64
        Capture time.
    processing_ms : (N,) float64
        Frame arrival to decision.
    max_displacement_mm, tumour_displacement_mm, entry_displacement_mm : (N,) float64
        NaN where the frame ended before the figure was computed.
    permit_on : (N,) bool
        Permit after the frame.
    fault : (N,) int8
        :attr:`Fault.code` of the fault that ended the frame, −1 for none.
    true_displacement_mm : (N,) float64
        From the truth source, NaN without one.
    """

    frame: NDArray[np.int64]
    camera_frame: NDArray[np.int64]
    timestamp_s: FloatArray
    processing_ms: FloatArray
    max_displacement_mm: FloatArray
    tumour_displacement_mm: FloatArray
    entry_displacement_mm: FloatArray
    permit_on: NDArray[np.bool_]
    fault: NDArray[np.int8]
    true_displacement_mm: FloatArray

    def __len__(self) -> int:
        return int(self.frame.shape[0])


@dataclass(frozen=True)
class MonitoringSummary:
    """How a monitoring run went (§8.5, §9.4).

    Attributes
    ----------
    end : MonitoringEnd
        DOSE_COMPLETE, OPERATOR_STOP, MOVEMENT or FAULT.
    reason : str
        One sentence.
    fault : Fault or None
        The fault that dropped the permit, if one did.
    frames : int
        Frames processed.
    beam_on_frames : int
        Frames after which the permit was on.
    processing_ms_p50, processing_ms_p99, processing_ms_max : float or None
        Frame arrival to decision, ms.
    movement_frame : int or None
        First frame whose *true* displacement exceeded the tolerance (truth source only; may
        be one after ``beam_off_frame`` when the hold came within the noise before it).
    beam_off_frame : int or None
        Frame at which the loop dropped the permit because of a movement or fault.
    false_holds : int
        Movement holds whose true displacement was below tolerance − noise allowance.
    max_displacement_mm : float or None
        Largest measured displacement of a monitored point over the run.
    max_true_error_mm : float or None
        Largest |measured − true| displacement (the largest over the monitored points) over
        the frames evaluated in full (truth source only).
    monitored : tuple of str
        Target ids monitored, in processing order.
    excluded : tuple of (str, str)
        Targets left out and why.
    windows_px : dict
        ``{camera: [width, height]}`` of the largest window per camera, pixels.
    events : tuple of MonitoringEvent
    permit_changes : tuple of PermitChange
        Every change of the permit during the run, oldest first.
    monitoring_id : int or None
        The record's id when a store was given.
    trace : MonitoringTrace
    realtime : dict
        How the loop ran: ``{"thread", "policy", "cpus", "threads", "notes"}`` — the scheduling
        the operating system granted and every refusal (:mod:`spg.workflow.monitoring.realtime`).
    """

    end: MonitoringEnd
    reason: str
    fault: Fault | None
    frames: int
    beam_on_frames: int
    processing_ms_p50: float | None
    processing_ms_p99: float | None
    processing_ms_max: float | None
    movement_frame: int | None
    beam_off_frame: int | None
    false_holds: int
    max_displacement_mm: float | None
    max_true_error_mm: float | None
    monitored: tuple[str, ...]
    excluded: tuple[tuple[str, str], ...]
    windows_px: dict[str, list[int]]
    events: tuple[MonitoringEvent, ...]
    permit_changes: tuple[PermitChange, ...]
    monitoring_id: int | None
    trace: MonitoringTrace = field(repr=False)
    realtime: dict[str, Any] = field(default_factory=dict)

    @property
    def held(self) -> bool:
        """True when a movement or a fault dropped the beam (positioning must be repeated)."""
        return self.end in (MonitoringEnd.MOVEMENT, MonitoringEnd.FAULT)

    @property
    def reaction_frames(self) -> int | None:
        """``beam_off_frame − movement_frame`` when both are known."""
        if self.movement_frame is None or self.beam_off_frame is None:
            return None
        return self.beam_off_frame - self.movement_frame

    def figures(self) -> dict[str, Any]:
        """The issue's monitoring figures (``spg demo --json``) plus the end and reason."""
        return {
            "frames": self.frames,
            "processing_ms_p50": self.processing_ms_p50,
            "processing_ms_p99": self.processing_ms_p99,
            "movement_frame": self.movement_frame,
            "beam_off_frame": self.beam_off_frame,
            "false_holds": self.false_holds,
            "end": self.end.value,
            "reason": self.reason,
            "fault": None if self.fault is None else self.fault.value,
            "beam_on_frames": self.beam_on_frames,
            "processing_ms_max": self.processing_ms_max,
            "max_displacement_mm": self.max_displacement_mm,
            "max_true_error_mm": self.max_true_error_mm,
            "monitored": list(self.monitored),
            "excluded": [list(e) for e in self.excluded],
            "windows_px": self.windows_px,
            "monitoring_id": self.monitoring_id,
            "realtime": self.realtime,
        }


def ids_of(reference: MonitoringReference, indices: Sequence[int]) -> tuple[str, ...]:
    """Target ids of ``indices``."""
    return tuple(reference.target_ids[k] for k in indices)
