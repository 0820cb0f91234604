"""What every workflow stage is handed: the room's devices, its survey, the record store, the
clock, the settings and the session state machine (thesis chapter 8).

A stage function takes one :class:`WorkflowContext` and never builds a device itself, so the same
code runs against the simulated room (tests, ``spg demo``) and the real one.  The context owns the
:class:`~spg.workflow.session.Session`: each stage asks it for permission first and reports its
outcome to it afterwards, and :func:`restore_session` rebuilds that state from the records
database so that separate command-line invocations (``spg calibrate-room`` today, ``spg
system-check`` tomorrow) continue one session.

Frames: every surveyed coordinate here is in the ``beam`` frame (mm); image positions are pixels
``(column, row)`` until a stage converts them to image mm with the camera's raster.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from spg.config import RoomConfig
from spg.devices.deadline import call_within
from spg.devices.protocols import CameraRig, Chair, Frame, Interlock
from spg.errors import DeviceFault, InputError, StageRefused
from spg.geometry.camera import Camera, ProjectiveCamera
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import B_NAMES, DLTCamera
from spg.geometry.pixel import PixelGeometry
from spg.room.elements import TargetSet
from spg.store import CalibrationRecord, RecordStore
from spg.workflow.operator import Ask, Operator, Unattended
from spg.workflow.session import Session

__all__ = [
    "CameraSlot",
    "NoSetup",
    "RoomSetup",
    "SceneKind",
    "Survey",
    "WorkflowContext",
    "WorkflowSettings",
    "camera_from_record",
    "configured_slots",
    "restore_session",
    "settings_from_config",
]

#: A grab in a stage (calibration, checks, positioning) that takes longer is a fault, seconds.
#: Generous: the beam is off in these stages, and a simulated room renders whole frames (which
#: took over 10 s on a loaded 2-core machine); the point is that a hang ends, not how soon.
STAGE_GRAB_DEADLINE_S = 60.0


class SceneKind(enum.Enum):
    """What must be in front of the cameras for a stage."""

    CALIBRATION = "calibration"
    """The control frame on its mounts, the chair lowered out of view (§8.1.1)."""
    SYSTEM_CHECK = "system check"
    """The chair at its zero position without a patient (§8.3)."""
    TREATMENT = "treatment"
    """The patient seated in the chair (§8.4-8.5)."""


@runtime_checkable
class RoomSetup(Protocol):
    """Brings the room into the state a stage needs (the operator's job in a real room)."""

    def prepare(self, scene: SceneKind) -> None:
        """Make ``scene`` the one the cameras see (e.g. place or remove the control frame)."""
        ...


class NoSetup:
    """A :class:`RoomSetup` for a room the operator prepares by hand: does nothing."""

    def prepare(self, scene: SceneKind) -> None:
        """Nothing to do: the operator has set up the room."""


@dataclass(frozen=True)
class CameraSlot:
    """One configured camera: its name, frame-grabber channel, station and raster (§8.1.2).

    Parameters
    ----------
    name : str
        The camera's name (``room.toml``); the records and the session use it.
    channel : int
        Its channel on the frame grabber (the thesis' MVP channel 0, 1 or 2).
    station : int
        The mount it sits on.
    pixel : PixelGeometry
        Its raster (Eq. 2.52-2.53).
    """

    name: str
    channel: int
    station: int
    pixel: PixelGeometry


def configured_slots(config: RoomConfig, nominal: Mapping[str, Camera]) -> tuple[CameraSlot, ...]:
    """The configured cameras as slots, with the rasters of their design cameras.

    Parameters
    ----------
    config : RoomConfig
    nominal : mapping of str to Camera
        Each configured camera's design camera, by name (``Room.nominal_cameras()``).
    """
    slots = []
    for c in config.cameras:
        pixel = nominal[c.name].pixel
        assert pixel is not None
        slots.append(CameraSlot(c.name, c.channel, c.station, pixel))
    return tuple(slots)


class Survey:
    """The surveyed coordinates the stages compare with, beam frame, mm.

    Parameters
    ----------
    control : TargetSet or None
        Control-frame targets on their mounts (§6.2, §8.1.5).
    chair_zero : TargetSet or None
        Chair (backrest) targets with the chair at its zero position (§8.3).
    missing : mapping of str to str, optional
        Why ``control`` or ``chair_zero`` is absent (the ``room.toml`` key to configure): a
        stage that needs it is refused with that reason.
    """

    def __init__(
        self,
        control: TargetSet | None,
        chair_zero: TargetSet | None,
        *,
        missing: Mapping[str, str] | None = None,
    ) -> None:
        for name, targets in (("control", control), ("chair_zero", chair_zero)):
            if targets is not None and targets.frame != "beam":
                raise InputError("surveyed targets must be in the beam frame", field=name)
        self._control = control
        self._chair_zero = chair_zero
        self._missing = dict(missing or {})

    def _need(self, name: str, targets: TargetSet | None) -> TargetSet:
        if targets is None:
            why = self._missing.get(name, f"the room has no survey of {name}")
            raise StageRefused(why)
        return targets

    @property
    def control(self) -> TargetSet:
        """The control targets; refused (:class:`StageRefused`) when not surveyed."""
        return self._need("control", self._control)

    @property
    def chair_zero(self) -> TargetSet:
        """The chair targets at zero; refused (:class:`StageRefused`) when not surveyed."""
        return self._need("chair_zero", self._chair_zero)


@dataclass(frozen=True)
class WorkflowSettings:
    """Limits and choices of the workflow stages (mm, degrees, pixels).

    Parameters
    ----------
    sigma0_limit_mm : float
        Largest acceptable σ̂0 of a DLT calibration, image mm (§8.1.5: 0.010).
    calibration_check_mm : float
        Largest acceptable discrepancy vector of a re-intersected control target (§8.1.5, §9.1).
    system_check_mm : float
        Largest acceptable discrepancy vector of a chair target at zero (§8.3).
    positioning_mm, positioning_deg : float
        Tolerances of the tumour point (distance from the isocentre) and of the entry direction
        (angle from the beam axis) that end positioning (§8.4.5).
    aim_fraction : float
        Positioning keeps correcting while the measured error exceeds this fraction of the
        tolerances and moves remain: the measurement is not the truth, so a patient measured
        just inside the tolerance may really be just outside it.
    max_positioning_moves : int
        Chair moves before positioning gives up (§8.4.5).
    transform_residual_mm : float
        Largest acceptable discrepancy of a reference target in the scan → beam transform; a
        misidentified target shows up here (§8.4.2).
    min_control_points : int
        Fewest identified control targets a calibration accepts (the DLT needs 6).
    min_chair_targets : int
        Fewest chair targets the system check must intersect.
    control_gate_px : float
        Gate of the identification by predicted positions when the prediction comes from a
        previous calibration (§8.1.4).
    nominal_gate_px : float
        Gate for the first assignment when the prediction comes from the nominal station geometry
        (first use, §9.6 (i)): the prediction is then only roughly right.
    reference_gate_px : float
        Gate for re-identifying the reference targets after a chair move (§8.4.5).
    target_size_px : (int, int)
        Smallest and largest accepted target extent in pixels (the search's size gate, §4.3.1).
    epipolar_gate_mm : float
        Epipolar gate of the automatic reference matching (§4.3.2), image mm.
    volume_radius_mm : float
        Matched points farther than this from the isocentre are not reference targets.
    """

    sigma0_limit_mm: float = 0.010
    calibration_check_mm: float = 1.0
    system_check_mm: float = 1.0
    positioning_mm: float = 0.5
    positioning_deg: float = 0.5
    aim_fraction: float = 0.2
    max_positioning_moves: int = 5
    transform_residual_mm: float = 3.0
    min_control_points: int = 8
    min_chair_targets: int = 3
    control_gate_px: float = 8.0
    nominal_gate_px: float = 25.0
    reference_gate_px: float = 15.0
    target_size_px: tuple[int, int] = (2, 60)
    epipolar_gate_mm: float = 0.03
    volume_radius_mm: float = 300.0

    def __post_init__(self) -> None:
        for name in (
            "sigma0_limit_mm",
            "calibration_check_mm",
            "system_check_mm",
            "positioning_mm",
            "positioning_deg",
            "transform_residual_mm",
            "control_gate_px",
            "nominal_gate_px",
            "reference_gate_px",
            "epipolar_gate_mm",
            "volume_radius_mm",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"must be positive, got {value}", field=name)
        if not 0.0 < self.aim_fraction <= 1.0:
            raise InputError(f"must be in (0, 1], got {self.aim_fraction}", field="aim_fraction")
        if self.max_positioning_moves < 1:
            raise InputError("must be at least 1", field="max_positioning_moves")
        if self.min_control_points < 6:
            raise InputError("the DLT needs at least 6 control points", field="min_control_points")
        if self.min_chair_targets < 1:
            raise InputError("must be at least 1", field="min_chair_targets")
        lo, hi = self.target_size_px
        if not 1 <= lo <= hi:
            raise InputError(f"must be 1 <= min <= max, got {lo, hi}", field="target_size_px")


def settings_from_config(config: RoomConfig) -> WorkflowSettings:
    """The workflow settings with the tolerances of ``room.toml`` (``[tolerances]``)."""
    t = config.tolerances
    return WorkflowSettings(
        system_check_mm=t.system_check_mm,
        positioning_mm=t.positioning_mm,
        positioning_deg=t.positioning_deg,
        max_positioning_moves=t.max_positioning_moves,
    )


def camera_from_record(record: CalibrationRecord, pixel: PixelGeometry | None) -> DLTCamera:
    """The DLT camera of a stored calibration (parameters ``b11 … b33`` and ``k1 … p2``).

    Raises
    ------
    InputError
        When the record is not accepted or lacks a DLT parameter.
    """
    if not record.accepted:
        raise InputError(f"calibration {record.id} was rejected", field="calibration")
    missing = [n for n in B_NAMES if n not in record.parameters]
    if missing:
        raise InputError(f"calibration {record.id} lacks {', '.join(missing)}", field="parameters")
    b = np.array([record.parameters[n] for n in B_NAMES])
    coefficients = {
        n: record.parameters[n] for n in BrownDistortion.NAMES if n in record.parameters
    }
    distortion = BrownDistortion(**coefficients) if coefficients else None
    return DLTCamera(b, distortion, pixel)


class WorkflowContext:
    """The room as the workflow sees it, and the session that orders the stages.

    Parameters
    ----------
    cameras : sequence of CameraSlot
        The configured cameras, in the rig's grab order.
    rig : CameraRig
        Grabs one frame from every camera.
    chair : Chair
        The chair controller.
    store : RecordStore
        Where every result goes.
    survey : Survey
        Surveyed control and chair targets.
    nominal : mapping of int to ProjectiveCamera
        Each station's design geometry, used for the predictions of a first calibration.
    calibration_dir : Path
        The directory of the stations' parameter files (created when missing).
    settings : WorkflowSettings, optional
    setup : RoomSetup, optional
        Prepares the room for a stage (the simulator switches its scene; default: nothing).
    interlock : Interlock, optional
        The beam permit, for monitoring.
    thresholds : mapping of str to int, optional
        Default threshold per camera name, used until a calibration keeps its own (§9.5).
    clock : callable, optional
        Monotonic seconds.
    operator : str
        Who is at the console, for the operator-action records and the fractions.
    room_name : str
        The room's name (``room.toml`` ``name``): the fractions treated here carry it.
    session : Session, optional
        The session state; by default restored from the records (:func:`restore_session`).
    asks : Operator, optional
        How the stages ask the operator (:mod:`spg.workflow.operator`); default: unattended,
        every question answered yes.
    qa_required : bool
        Refuse the patient stages while a failed daily QA is unacknowledged (a configured room;
        :mod:`spg.workflow.qa_gate`).
    """

    def __init__(
        self,
        *,
        cameras: Sequence[CameraSlot],
        rig: CameraRig,
        chair: Chair,
        store: RecordStore,
        survey: Survey,
        nominal: Mapping[int, ProjectiveCamera],
        calibration_dir: Path,
        settings: WorkflowSettings | None = None,
        setup: RoomSetup | None = None,
        interlock: Interlock | None = None,
        thresholds: Mapping[str, int] | None = None,
        clock: Callable[[], float] = time.monotonic,
        operator: str = "operator",
        room_name: str = "room",
        session: Session | None = None,
        asks: Operator | None = None,
        qa_required: bool = False,
    ) -> None:
        names = [c.name for c in cameras]
        if len(set(names)) != len(names) or not names:
            raise InputError("camera names must be distinct and not empty", field="cameras")
        channels = [c.channel for c in cameras]
        if len(set(channels)) != len(channels):
            raise InputError("camera channels must be distinct", field="cameras")
        self.cameras = tuple(cameras)
        self.rig = rig
        self.chair = chair
        self.store = store
        self.survey = survey
        self.nominal = dict(nominal)
        self.calibration_dir = Path(calibration_dir)
        self.settings = settings if settings is not None else WorkflowSettings()
        self.setup: RoomSetup = setup if setup is not None else NoSetup()
        self.interlock = interlock
        self.thresholds = dict(thresholds or {})
        self.clock = clock
        self.operator = operator
        self.room_name = room_name
        self.asks: Operator = asks if asks is not None else Unattended()
        self.session = session if session is not None else restore_session(store, self.cameras)
        self.qa_required = bool(qa_required)

    # ------------------------------------------------------------------ cameras
    @property
    def camera_names(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return tuple(c.name for c in self.cameras)

    def slot(self, *, channel: int | None = None, name: str | None = None) -> CameraSlot:
        """The camera on ``channel`` (or called ``name``)."""
        for c in self.cameras:
            if (channel is not None and c.channel == channel) or (
                name is not None and c.name == name
            ):
                return c
        what = f"channel {channel}" if channel is not None else f"camera {name!r}"
        known = ", ".join(f"{c.name} (channel {c.channel})" for c in self.cameras)
        raise InputError(f"no {what}; the room has {known}", field="camera")

    def grab(self) -> dict[str, Frame]:
        """One synchronised frame per camera, by camera name.

        Raises
        ------
        DeviceFault
            A camera failed, did not deliver within :data:`STAGE_GRAB_DEADLINE_S` (a read that
            hangs), or the rig delivered frames of unknown cameras.
        """
        grabbed = call_within("camera rig", STAGE_GRAB_DEADLINE_S, self.rig.grab)
        frames = {f.camera: f for f in grabbed}
        missing = [n for n in self.camera_names if n not in frames]
        if missing:
            raise DeviceFault(f"the camera rig delivered no frame from {', '.join(missing)}")
        return frames

    def calibration_record(self, name: str) -> CalibrationRecord:
        """The current accepted calibration of camera ``name``.

        Raises
        ------
        StageRefused
            When the camera has no accepted calibration in this session.
        """
        self.slot(name=name)
        if name not in self.session.calibrations:
            raise StageRefused(f"camera {name} has no accepted calibration")
        return self.store.calibration(self.session.calibrations[name])

    def calibrated_cameras(self) -> dict[str, DLTCamera]:
        """The current calibrations as cameras, by name in grab order.

        Raises
        ------
        StageRefused
            When a camera has no accepted calibration.
        """
        missing = self.session.missing_cameras()
        if missing:
            raise StageRefused(
                f"the stage needs an accepted calibration of camera(s) {', '.join(missing)}"
            )
        return {
            c.name: camera_from_record(
                self.store.calibration(self.session.calibrations[c.name]), c.pixel
            )
            for c in self.cameras
        }

    def threshold(self, name: str) -> int | None:
        """The threshold to use for camera ``name``: the one its current calibration kept, else
        the configured default, else ``None`` (suggest one from the image).
        """
        cal_id = self.session.calibrations.get(name)
        if cal_id is not None:
            kept = self.store.calibration(cal_id).threshold
            if kept is not None:
                return kept
        return self.thresholds.get(name)

    # ------------------------------------------------------------------ the operator
    def confirm(self, question: Ask, detail: str) -> None:
        """Ask the operator ``question``; record a person's answer; a "no" stops the stage.

        An :class:`~spg.workflow.operator.Unattended` run (``--yes``, the demo) answers yes
        without a record of its own: nobody was asked.

        Raises
        ------
        StageRefused
            The operator declined.
        """
        answer = bool(self.asks.ask(question, detail))
        if not isinstance(self.asks, Unattended):
            self.record_action(
                f"asked: {question.value}",
                {"detail": detail, "answer": "yes" if answer else "no"},
            )
        if not answer:
            raise StageRefused(f"the operator declined to {question.value}: {detail}")

    # ------------------------------------------------------------------ records
    def record_action(self, action: str, detail: Mapping[str, object] | None = None) -> int:
        """Record an operator action (a confirmation, an edit, a refusal)."""
        return self.store.record_operator_action(
            operator=self.operator, action=action, detail=dict(detail or {})
        )

    def close(self) -> None:
        """Release the devices (the store is the caller's)."""
        for device in (self.interlock, self.rig, self.chair):
            if device is not None:
                device.close()


def restore_session(store: RecordStore, cameras: Sequence[CameraSlot]) -> Session:
    """The session state implied by the records: what a new invocation may do next.

    * the current calibration of a camera is its latest accepted calibration at its configured
      station;
    * the calibration check counts if the latest one made with exactly the current calibrations
      passed (a check of another room sharing the database does not hide it);
    * the system check likewise; a failed latest system check for the current calibrations
      demands recalibration (§8.3);
    * positioning never carries over: the patient must be positioned in the same session that
      monitors them.

    Parameters
    ----------
    store : RecordStore
    cameras : sequence of CameraSlot

    Returns
    -------
    Session
    """
    session = Session(tuple(c.name for c in cameras))
    for c in cameras:
        record = store.latest_calibration(str(c.station), camera=c.name)
        if record is not None:
            session = session.calibrated(c.name, record.id)
    if session.missing_cameras():
        return session
    current = session.current
    check = store.latest_calibration_check(sorted(current))
    if check is None or frozenset(check.calibration_ids) != current:
        return session
    session = session.calibration_checked(current, passed=check.passed)
    if not check.passed:
        return session
    system = store.latest_system_check(sorted(current))
    if system is not None:
        session = session.system_checked(current, passed=system.passed)
    return session
