"""The simulated treatment room assembled for the workflow: cameras, chair, relay and patient.

:class:`SimulatedRoom` builds, from a :class:`~spg.config.RoomConfig` whose devices are all
simulated, the room model (stations and cameras of the configuration), the chair controller
(in-process, or served on a pseudo-terminal and driven through the serial driver), the rendered
cameras that see the chair's *true*, load-deformed pose, a relay module for the beam permit, and
a patient seated at a seeded random pose with the plan a CT scan of them would give.  It is the
:class:`~spg.workflow.context.RoomSetup` of its context: a stage's ``prepare`` puts the control
frame on its mounts, removes it, or seats the patient.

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

import numpy as np

from spg.config import (
    ChairKind,
    InterlockKind,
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
from spg.geometry.frames import RigidTransform
from spg.geometry.validate import FloatArray
from spg.room.chair import ChairGeometry, beam_from_patient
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
    ) -> None:
        if not config.simulated:
            raise InputError(
                "the room configuration names real devices; SimulatedRoom needs a simulated room",
                source=config.source,
            )
        assert isinstance(config.chair, SimChairConfig)
        self.config = config
        self.seed = int(seed)
        room = room_for_config(config)
        rng = np.random.default_rng([self.seed, 7])
        if seat_patient:
            room = room.with_seating(_random_seating(room, rng))
        self.room = room
        self.plan: Plan = make_plan(room.head, rng, ct_noise_mm=ct_noise_mm)
        chair_cfg = config.chair
        self.chair_geometry = ChairGeometry(has_roll_axis=chair_cfg.roll_axis)
        self._clock = _ScaledClock(time_scale)
        self.chair_clock = self._clock
        """The chair controller's clock (hold, step, release: the QA dynamic test)."""
        self.chair_model = ChairModel(
            self.chair_geometry,
            rng=np.random.default_rng([chair_cfg.seed, self.seed]),
            load_kg=chair_cfg.load_kg,
            zero=chair_cfg.zero,
            speed_mm_s=chair_cfg.speed_mm_s,
            speed_deg_s=chair_cfg.speed_deg_s,
            clock=self._clock,
        )
        self.link = link
        self._server: PtyChairServer | None = None
        self.chair: Chair
        if link is ChairLink.PTY:
            self._server = PtyChairServer(self.chair_model)
            path = self._server.start()
            self.chair = SerialChair.open(path, move_timeout_s=60.0)
        else:
            self.chair = SimulatedChair(
                self.chair_model, sleep=lambda s: time.sleep(s / time_scale), poll_s=0.5
            )
        # The simulator of spg.assembly.rig.open_rig, on this room with its seated patient.
        self.rig: GuardedRig = simulated_rig(
            room,
            seed=self.seed,
            camera_seeds={c.name: c.seed for c in config.cameras},
            patient_pose=lambda: self.chair_model.beam_from_patient,
            contents=SceneContents.calibration(),
        )
        self.interlock_config = (
            config.interlock
            if isinstance(config.interlock, SimInterlockConfig)
            else SimInterlockConfig()
        )
        assert config.interlock.kind is InterlockKind.SIM
        assert config.chair.kind is ChairKind.SIM
        self.relay_open_delay_s = 0.0
        """How long the simulated relay contact takes to open (a QA defect), s."""
        self.relay_module: RelayModule | None = None
        """The relay module behind the last permit opened by :meth:`interlock`."""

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
        axes = self.chair_model.zero
        zero = RigidTransform(
            source="patient",
            target="beam",
            matrix=self.chair_model.deformation.perturbation(axes)
            @ beam_from_patient(axes, self.chair_geometry),
        )
        return Survey(
            control=self.room.control_frame.targets_beam(),
            chair_zero=self.room.chair_targets.transformed(zero),
        )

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
        """A fail-safe permit on a simulated relay module (``[interlock] kind = "sim"``)."""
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
        apply_defects(self, parse_defects(defects))
        return qa_environment(self)

    # ------------------------------------------------------------------ truth
    def true_beam_from_scan(self) -> RigidTransform:
        """Where the patient's head really is now (chair's true pose; no head motion)."""
        support = RigidTransform(
            source="patient", target="beam", matrix=self.chair_model.beam_from_patient
        )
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
