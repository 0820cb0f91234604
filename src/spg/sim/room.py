"""The simulated treatment room assembled for the workflow: cameras, chair, relay and patient.

:class:`SimulatedRoom` builds, from a :class:`~spg.config.RoomConfig` whose devices are all
simulated, the room model (stations and cameras of the configuration), the chair controller
(in-process, or served on a pseudo-terminal and driven through the serial driver), the rendered
cameras that see the chair's *true*, load-deformed pose, a relay module for the beam permit, and
a patient seated at a seeded random pose with the plan a CT scan of them would give.  It is the
:class:`~spg.workflow.context.RoomSetup` of its context: a stage's ``prepare`` puts the control
frame on its mounts, removes it, or seats the patient.

The chair and the relay may also be real devices, or the simulators on their real transports
(``spg sim chair``, ``spg sim interlock``): the composition root then opens them and hands them
in (``chair=``, ``interlock=``), and the rendered scene follows the position that chair reports
at each grab.  The cameras are always simulated here: they see the simulated room.

It also knows the truth that a real room hides: :meth:`SimulatedRoom.true_alignment_error` is how
far the patient's tumour really is from the isocentre and the entry direction from the beam
axis, which is what the demo's figures report.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from spg.config import (
    RoomConfig,
    SimChairConfig,
    SimInterlockConfig,
)
from spg.config.room_model import room_for_config
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import Chair
from spg.devices.rig import GuardedRig
from spg.devices.serial_chair import SerialChair
from spg.errors import InputError
from spg.formats.sim_state import SimRoomState
from spg.geometry.frames import RigidTransform
from spg.geometry.validate import FloatArray
from spg.room.chair import ChairAxes, ChairGeometry, beam_from_patient
from spg.room.head import make_plan
from spg.room.model import Room, SceneContents
from spg.room.plan import Plan
from spg.sim.cameras import SimulatedCameras, simulated_rig
from spg.sim.chair import ChairModel, SimulatedChair
from spg.sim.chair_pty import PtyChairServer
from spg.sim.patient_motion import PatientMotionModel, SuddenMovement
from spg.sim.qa import apply_defects, parse_defects, qa_environment
from spg.sim.relay import RelayModule, SimulatedRelay
from spg.sim.truth import SimulatorTruth
from spg.store import RecordStore
from spg.workflow.context import (
    CameraSlot,
    SceneKind,
    Survey,
    WorkflowContext,
    WorkflowSettings,
    configured_slots,
    settings_from_config,
)
from spg.workflow.monitoring.aids import MonitoringAids, SimulatedPatient
from spg.workflow.monitoring.types import TruthSource
from spg.workflow.qa.environment import QAEnvironment

__all__ = ["ChairLink", "SimulatedRoom", "patient_motion_model"]


def patient_motion_model(patient: SimulatedPatient) -> PatientMotionModel:
    """The motion model of the simulated patient: breathing sway, then a seeded sudden move."""
    motion = PatientMotionModel.breathing(patient.sway_mm)
    if patient.movement_after_s is None:
        return motion
    rng = np.random.default_rng([patient.seed, 13])
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return motion.with_sudden(
        SuddenMovement(
            at_s=patient.movement_after_s,
            translation_mm=patient.movement_mm * direction,
            duration_s=0.3,
        )
    )


class ChairLink(enum.Enum):
    """How the workflow reaches the simulated chair controller."""

    IN_PROCESS = "in-process"  #: message objects straight to the model (fast tests)
    PTY = "pty"  #: the wire protocol over a pseudo-terminal, through the serial driver


class _ScaledClock:
    """Monotonic seconds running ``factor`` times faster than the wall clock (chair moves).

    It can be held and stepped (the QA dynamic test takes each frame at a known instant of the
    chair's trajectory) and released again; it never runs backwards.
    """

    def __init__(self, factor: float) -> None:
        self.factor = float(factor)
        self._t0 = time.monotonic()
        self._held: float | None = None

    def __call__(self) -> float:
        if self._held is not None:
            return self._held
        return (time.monotonic() - self._t0) * self.factor

    def hold(self) -> float:
        """Stop the clock where it is; returns its time, s."""
        if self._held is None:
            self._held = self()
        return self._held

    def step(self, dt_s: float) -> float:
        """Advance the held clock by ``dt_s`` (>= 0) seconds; returns its time."""
        if self._held is None:
            raise InputError("the chair clock is not held", field="clock")
        if not dt_s >= 0.0:
            raise InputError(f"must be >= 0 s, got {dt_s}", field="dt_s")
        self._held += float(dt_s)
        return self._held

    def release(self) -> None:
        """Run again from the held time on."""
        if self._held is not None:
            self._t0 = time.monotonic() - self._held / self.factor
            self._held = None


def _random_seating(room: Room, rng: np.random.Generator) -> RigidTransform:
    """The patient seated a little differently from the standard seating (§8.4.1)."""
    offset = RigidTransform.from_rotation_vector(
        source="patient",
        target="patient",
        rotvec_deg=rng.normal(0.0, 3.0, 3),
        translation=rng.normal(0.0, 8.0, 3),
    )
    return offset @ room.patient_from_scan


class SimulatedRoom:
    """The simulated room of a configuration (see the module notes).

    Parameters
    ----------
    config : RoomConfig
        Must have a simulated chair, relay and cameras.
    seed : int
        Seeds the patient's seating and the plan; the cameras and the chair use their configured
        seeds combined with it.
    link : ChairLink
        In-process (default) or over a pseudo-terminal.
    time_scale : float
        How much faster than real time the simulated chair moves (its speeds stay as
        configured; a demo does not need to wait minutes for the chair).
    ct_noise_mm : float
        Error of the CT scan's reference-target coordinates, per coordinate (1 σ), mm.
    seat_patient : bool
        Seat the patient at a random pose (default) or exactly as the standard seating.
    chair : Chair, optional
        The opened chair of a ``[chair]`` that is not ``kind = "sim"`` (a real controller or
        ``spg sim chair``); its reported axes place the rendered patient and chair.
    interlock : callable, optional
        Opens the permit of an ``[interlock]`` that is not ``kind = "sim"``.
    survey : Survey, optional
        The configured ``[survey]`` (default: the simulated room's own).
    """

    def __init__(
        self,
        config: RoomConfig,
        *,
        seed: int = 0,
        link: ChairLink = ChairLink.IN_PROCESS,
        time_scale: float = 50.0,
        ct_noise_mm: float = 0.2,
        seat_patient: bool = True,
        chair: Chair | None = None,
        interlock: Callable[[], HeartbeatInterlock] | None = None,
        survey: Survey | None = None,
    ) -> None:
        if not config.simulated_scene:
            raise InputError(
                "the room configuration names real cameras; SimulatedRoom needs simulated ones",
                source=config.source,
            )
        if isinstance(config.chair, SimChairConfig) == (chair is not None):
            raise InputError(
                "a simulated [chair] is built here; any other chair must be opened and given",
                source=config.source,
                field="chair",
            )
        if isinstance(config.interlock, SimInterlockConfig) == (interlock is not None):
            raise InputError(
                "a simulated [interlock] is built here; any other permit must be given",
                source=config.source,
                field="interlock",
            )
        self.config = config
        self.seed = int(seed)
        room = room_for_config(config)
        rng = np.random.default_rng([self.seed, 7])
        if seat_patient:
            room = room.with_seating(_random_seating(room, rng))
        self.room = room
        self.plan: Plan = make_plan(room.head, rng, ct_noise_mm=ct_noise_mm)
        self._survey = survey
        self._open_interlock = interlock
        self._clock = _ScaledClock(time_scale)
        self.chair_clock = self._clock
        """The chair controller's clock (hold, step, release: the QA dynamic test)."""
        self.link = link
        self._server: PtyChairServer | None = None
        self._model: ChairModel | None = None
        self.chair: Chair
        if chair is not None:
            # A chair of its own (real, or `spg sim chair`): the scene follows what it reports.
            self.chair_geometry = ChairGeometry()
            self.chair = chair
        else:
            chair_cfg = config.chair
            assert isinstance(chair_cfg, SimChairConfig)
            self.chair_geometry = ChairGeometry(has_roll_axis=chair_cfg.roll_axis)
            self._model = ChairModel(
                self.chair_geometry,
                rng=np.random.default_rng([chair_cfg.seed, self.seed]),
                load_kg=chair_cfg.load_kg,
                zero=chair_cfg.zero,
                speed_mm_s=chair_cfg.speed_mm_s,
                speed_deg_s=chair_cfg.speed_deg_s,
                clock=self._clock,
            )
            if link is ChairLink.PTY:
                self._server = PtyChairServer(self._model)
                path = self._server.start()
                self.chair = SerialChair.open(path, move_timeout_s=60.0)
            else:
                self.chair = SimulatedChair(
                    self._model, sleep=lambda s: time.sleep(s / time_scale), poll_s=0.5
                )
        # The simulator of spg.assembly.rig.open_rig, on this room with its seated patient.
        self.rig: GuardedRig = simulated_rig(
            room,
            seed=self.seed,
            camera_seeds={c.name: c.seed for c in config.cameras},
            patient_pose=self.support_pose,
            contents=SceneContents.calibration(),
        )
        self.interlock_config = (
            config.interlock
            if isinstance(config.interlock, SimInterlockConfig)
            else SimInterlockConfig()
        )
        self.relay_open_delay_s = 0.0
        """How long the simulated relay contact takes to open (a QA defect), s."""
        self.relay_module: RelayModule | None = None
        """The relay module behind the last permit opened by :meth:`interlock`."""

    # ------------------------------------------------------------------ the chair
    @property
    def chair_model(self) -> ChairModel:
        """The in-process chair controller (``[chair] kind = "sim"``).

        Raises
        ------
        InputError
            When the chair is a controller of its own (real or ``spg sim chair``).
        """
        if self._model is None:
            raise InputError(
                'the chair is a controller of its own (not kind = "sim"): the simulated '
                "room cannot reach inside it",
                source=self.config.source,
                field="chair",
            )
        return self._model

    def support_pose(self) -> FloatArray:
        """The patient support's pose now, 4×4 ``beam_from_patient`` (mm).

        The in-process chair's true pose (load deformation included); a chair of its own is
        asked where it is (its reported axes, at each grab).
        """
        if self._model is not None:
            return self._model.beam_from_patient
        return beam_from_patient(self.chair.position(), self.chair_geometry)

    def state(self, audit_seq: int | None) -> SimRoomState | None:
        """Where the in-process chair rests now (None for a chair of its own: it keeps its own).

        Raises
        ------
        InputError
            While the chair moves.
        """
        if self._model is None:
            return None
        axes, repeat = self._model.resting()
        return SimRoomState(self.seed, self.config.name, audit_seq, axes, repeat)

    def restore(self, state: SimRoomState) -> bool:
        """Put the chair (and so the seated patient) back where ``state`` left it.

        Returns False, changing nothing, for another seed's or room's state or a chair of its
        own.
        """
        if self._model is None or state.seed != self.seed or state.room != self.config.name:
            return False
        self._model.rest_at(state.chair_axes, state.repeat)
        return True

    # ------------------------------------------------------------------ RoomSetup
    @property
    def cameras(self) -> SimulatedCameras:
        """The camera simulator (scene contents, patient motion, truth of the last grab)."""
        source = self.rig.source
        assert isinstance(source, SimulatedCameras)
        return source

    def prepare(self, scene: SceneKind) -> None:
        """Put the control frame up (calibration), take it away (system check) or seat the
        patient (treatment).
        """
        contents = {
            SceneKind.CALIBRATION: SceneContents.calibration(),
            SceneKind.SYSTEM_CHECK: SceneContents.system_check(),
            SceneKind.TREATMENT: SceneContents.treatment(),
        }[scene]
        current = self.cameras.contents
        self.cameras.set_contents(replace(contents, distractors=current.distractors))
        self.rig.guard.reset()

    # ------------------------------------------------------------------ the workflow's view
    def slots(self) -> tuple[CameraSlot, ...]:
        """The configured cameras with the simulated rasters."""
        return configured_slots(self.config, self.room.nominal_cameras())

    def survey(self) -> Survey:
        """Control targets on their mounts and chair targets at the configured zero (§8.3).

        The chair targets "will have been initially coordinated in the beam system during the
        survey of the beam line" (§8.3): the survey measured the real chair at its zero, so it
        includes the chair's deformation there; what the system check then tests is that the
        chair returns to that zero and that the cameras have not moved.
        """
        if self._model is None:
            # A chair of its own: its zero is its axes' origin, rendered at the reported pose.
            matrix = beam_from_patient(ChairAxes(), self.chair_geometry)
        else:
            axes = self._model.zero
            matrix = self._model.deformation.perturbation(axes) @ beam_from_patient(
                axes, self.chair_geometry
            )
        zero = RigidTransform(source="patient", target="beam", matrix=matrix)
        control = self.room.control_frame.targets_beam()
        chair_zero = self.room.chair_targets.transformed(zero)
        given = self._survey
        if given is not None:  # the configured [survey] files replace the simulator's own
            if self.config.survey.control is not None:
                control = given.control
            if self.config.survey.chair is not None:
                chair_zero = given.chair_zero
        return Survey(control=control, chair_zero=chair_zero)

    def nominal_cameras(self) -> dict[int, object]:
        """Each configured station's design camera, by station number."""
        by_name = self.room.nominal_cameras()
        return {c.station: by_name[c.name] for c in self.config.cameras}

    def context(
        self,
        store: RecordStore,
        calibration_dir: Path,
        *,
        settings: WorkflowSettings | None = None,
        operator: str = "operator",
    ) -> WorkflowContext:
        """A workflow context on this room."""
        if settings is None:
            settings = settings_from_config(self.config)
        return WorkflowContext(
            cameras=self.slots(),
            rig=self.rig,
            chair=self.chair,
            store=store,
            survey=self.survey(),
            nominal=self.nominal_cameras(),  # type: ignore[arg-type]
            calibration_dir=calibration_dir,
            settings=settings,
            setup=self,
            operator=operator,
            room_name=self.config.name,
        )

    def interlock(self, clock: Callable[[], float] = time.monotonic) -> HeartbeatInterlock:
        """A fail-safe permit on a simulated relay module (``[interlock] kind = "sim"``), or
        the configured permit of its own.
        """
        if self._open_interlock is not None:
            return self._open_interlock()
        cfg = self.interlock_config
        module = RelayModule(
            cfg.watchdog_ms / 1000.0, clock=clock, open_delay_s=self.relay_open_delay_s
        )
        self.relay_module = module
        return HeartbeatInterlock(
            SimulatedRelay(module),
            heartbeat_timeout_s=cfg.heartbeat_timeout_ms / 1000.0,
            clock=clock,
        )

    # ------------------------------------------------------------------ monitoring aids
    @property
    def frame_interval_s(self) -> float:
        """The simulated cameras' frame interval, s."""
        return self.cameras.frame_interval_s

    def monitoring_aids(self) -> MonitoringAids:
        """The frame interval, the truth and the patient's motion, for the monitoring stage."""
        return MonitoringAids(
            frame_interval_s=self.frame_interval_s, truth=self, patient_motion=self
        )

    def monitoring_truth(self, reference_ids: Sequence[str], entry_id: str) -> TruthSource:
        """The true displacements of these targets, the tumour and the entry point, per frame,
        from where they truly are now (:class:`~spg.sim.truth.SimulatorTruth`).
        """
        head = self.room.head
        points = np.vstack(
            [head.reference.subset(reference_ids).points, head.tumour, head.entries[entry_id]]
        )
        return SimulatorTruth(self.cameras, points, self.true_beam_from_scan())

    def target_diameters_mm(self, reference_ids: Sequence[str]) -> FloatArray:
        """``(K,)`` diameters of the simulated head's reference targets, mm."""
        diameters: FloatArray = self.room.head.reference.subset(reference_ids).diameters_mm
        return diameters

    def set_patient_motion(self, motion: SimulatedPatient | None) -> None:
        """Make the simulated patient breathe and move as ``motion`` says (None: keep still)."""
        self.cameras.set_motion(None if motion is None else patient_motion_model(motion))

    # ------------------------------------------------------------------ QA
    def qa_environment(self, defects: Sequence[str] = ()) -> QAEnvironment:
        """The QA capabilities of this room (docs/QA.md), with ``defects`` built in first.

        Raises
        ------
        InputError
            An unknown defect name.
        """
        if self._model is None or self._open_interlock is not None:
            raise InputError(
                "the QA programme with simulated cameras and a real (or separately simulated) "
                "chair or relay is not built yet: run it in the fully simulated room",
                source=self.config.source,
            )
        room = cast(Any, self)  # QARoom's chair_model is this room's property
        apply_defects(room, parse_defects(defects))
        return qa_environment(room)

    # ------------------------------------------------------------------ truth
    def true_beam_from_scan(self) -> RigidTransform:
        """Where the patient's head really is now (chair's true pose; no head motion)."""
        support = RigidTransform(source="patient", target="beam", matrix=self.support_pose())
        return self.room.beam_from_scan(support)

    def true_alignment_error(self, entry_id: str) -> tuple[float, float]:
        """The true tumour distance from the isocentre (mm) and entry-axis angle (degrees).

        The goal of positioning (§8.4.3): the tumour at the isocentre, the entry point on the
        +Z beam axis.
        """
        pose = self.true_beam_from_scan()
        entry = self.room.head.entries[entry_id]
        tumour_beam, entry_beam = pose.apply(np.vstack([self.room.head.tumour, entry]))
        axis = entry_beam - tumour_beam
        cos = float(np.clip(axis[2] / np.linalg.norm(axis), -1.0, 1.0))
        return float(np.linalg.norm(tumour_beam)), math.degrees(math.acos(cos))

    def true_points_beam(self, scan_points: FloatArray) -> FloatArray:
        """Scan-frame points where they really are in the beam frame now, mm."""
        return self.true_beam_from_scan().apply(scan_points)

    def close(self) -> None:
        """Release the chair link and the cameras."""
        self.chair.close()
        if self._server is not None:
            self._server.stop()
        self.rig.close()
