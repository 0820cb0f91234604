"""The treatment room model: stations and cameras, control frame, chair targets, the patient's
head, ring lights and distractors — one frozen object that the simulator renders and the
configuration refers to (§6-§7).

Frames (see :mod:`spg.room.elements` for the beam system): ``beam``; ``frame`` (the control
frame's local survey system, :mod:`spg.room.control_frame`); ``patient`` (the chair's patient
support, :mod:`spg.room.chair`, equal to ``beam`` with every chair axis at zero); ``scan`` (the
patient's CT system, :mod:`spg.room.head`).  The true head in the room is::

    beam_from_scan = beam_from_patient(chair pose) @ room.patient_from_scan

Chair targets (§8.3, §9.3) are fixed to the backrest and headrest and are given in the
``patient`` frame, so at the chair's axis origin their coordinates are their surveyed beam
coordinates.  Six 8 mm targets sit on the headrest wings and top bar, clear of the head.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from spg.errors import InputError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.frames import RigidTransform
from spg.geometry.rotation import matrix_from_axis_angle
from spg.room.control_frame import ControlFrame, thesis_control_frame
from spg.room.elements import (
    Distractor,
    DistractorKind,
    RingLight,
    TargetSet,
    station_camera,
)
from spg.room.head import PATIENT_FROM_SCAN, HeadModel, standard_head
from spg.room.presets import LayoutName, RoomLayout, layout
from spg.room.visibility import DEFAULT_MAX_INCIDENCE_DEG, Ellipsoid, visible

__all__ = [
    "CHAIR_TARGET_DIAMETER_MM",
    "MountingError",
    "Room",
    "Scene",
    "SceneContents",
    "chair_targets",
    "default_distractors",
    "perturbed_camera",
    "standard_room",
]

#: §9.3: "three retroreflective targets of eight millimetre diameter were attached to the
#: chair's backrest"; §8.3 proposes "probably six".
CHAIR_TARGET_DIAMETER_MM = 8.0

# Headrest front face (normal +Z, towards the face's side) in the patient-support frame, mm.
_CHAIR_TARGETS: tuple[tuple[str, float, float, float], ...] = (
    ("C1", -150.0, 90.0, -150.0),  # left wing, upper (seen from the patient's front)
    ("C2", 150.0, 90.0, -150.0),
    ("C3", -160.0, -60.0, -150.0),  # wings, lower
    ("C4", 160.0, -60.0, -150.0),
    ("C5", -70.0, 190.0, -150.0),  # top bar
    ("C6", 70.0, 190.0, -150.0),
)


def chair_targets() -> TargetSet:
    """The six chair targets in the ``patient`` (support) frame, facing +Z."""
    points = np.array([p for _, *p in _CHAIR_TARGETS])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    return TargetSet(
        "patient",
        tuple(i for i, *_ in _CHAIR_TARGETS),
        points,
        normals,
        np.full(len(points), CHAIR_TARGET_DIAMETER_MM),
    )


def default_distractors() -> tuple[Distractor, ...]:
    """Glossy-wood highlights on the chair (patient frame) and sunlit wall patches (beam frame).

    The glossy-wood highlights move with the chair; :class:`Scene` maps them with the chair pose.
    """

    def make(
        kind: DistractorKind,
        centre: tuple[float, float, float],
        size: float,
        intensity: float,
        normal: tuple[float, float, float],
    ) -> Distractor:
        return Distractor(kind, np.array(centre), size, intensity, normal=np.array(normal))

    wood = (
        make(DistractorKind.GLOSSY_WOOD, (-235.0, -250.0, -140.0), 22.0, 250.0, (-0.3, 0.0, 1.0)),
        make(DistractorKind.GLOSSY_WOOD, (235.0, -250.0, -140.0), 18.0, 240.0, (0.3, 0.0, 1.0)),
        make(DistractorKind.GLOSSY_WOOD, (0.0, 225.0, -155.0), 15.0, 255.0, (0.0, 0.4, 1.0)),
    )
    sun = (
        make(DistractorKind.SUNLIGHT, (-1500.0, 250.0, -1500.0), 600.0, 150.0, (1.0, 0.0, 1.0)),
        make(DistractorKind.SUNLIGHT, (1500.0, -300.0, -1500.0), 600.0, 170.0, (-1.0, 0.0, 1.0)),
    )
    return wood + sun


@dataclass(frozen=True)
class SceneContents:
    """What is in the room at the moment (§8.1.1: the chair is lowered out of the way for
    calibration; §8.4: the frame is removed for the patient).

    Parameters
    ----------
    control_frame, chair, patient : bool
        Which target sets are present.
    distractors : frozenset of DistractorKind
        Which kinds of distractor are switched on (default none).
    ring_lights : bool
        The ring lights on the cameras.
    """

    control_frame: bool = False
    chair: bool = True
    patient: bool = True
    distractors: frozenset[DistractorKind] = frozenset()
    ring_lights: bool = True

    @classmethod
    def calibration(cls) -> SceneContents:
        """The control frame on its mounts, chair lowered, no patient (§8.1.1)."""
        return cls(control_frame=True, chair=False, patient=False)

    @classmethod
    def system_check(cls) -> SceneContents:
        """The chair at zero without a patient (§8.3)."""
        return cls(control_frame=False, chair=True, patient=False)

    @classmethod
    def treatment(cls) -> SceneContents:
        """The patient in the chair (§8.4-8.5)."""
        return cls(control_frame=False, chair=True, patient=True)


@dataclass(frozen=True)
class Scene:
    """Everything visible at one instant, in the beam frame.

    Attributes
    ----------
    targets : TargetSet
        Control, chair and head targets present (ids unique across sets).
    occluders : tuple of Ellipsoid
        The head, when present.
    distractors : tuple of Distractor
        Distractors switched on, in the beam frame.
    ring_lights : bool
    """

    targets: TargetSet
    occluders: tuple[Ellipsoid, ...]
    distractors: tuple[Distractor, ...]
    ring_lights: bool


@dataclass(frozen=True)
class Room:
    """The treatment room.

    Attributes
    ----------
    layout : RoomLayout
        Stations and the cameras on them.
    control_frame : ControlFrame
        The control frame on its mounts.
    chair_targets : TargetSet
        Chair targets, ``patient`` frame.
    head : HeadModel
        The patient's head, ``scan`` frame.
    patient_from_scan : RigidTransform
        How the head sits on the patient support.
    ring_light : RingLight
        The light on every camera.
    distractors : tuple of Distractor
        All distractors (switched on per scene by :class:`SceneContents`).
    max_incidence_deg : float
        Largest angle of incidence at which a target is seen.
    """

    layout: RoomLayout
    control_frame: ControlFrame
    chair_targets: TargetSet
    head: HeadModel
    patient_from_scan: RigidTransform = PATIENT_FROM_SCAN
    ring_light: RingLight = field(default_factory=RingLight)
    distractors: tuple[Distractor, ...] = field(default_factory=default_distractors)
    max_incidence_deg: float = DEFAULT_MAX_INCIDENCE_DEG

    def __post_init__(self) -> None:
        if self.chair_targets.frame != "patient":
            raise InputError("chair targets must be in the 'patient' frame", field="chair_targets")
        if (self.patient_from_scan.target, self.patient_from_scan.source) != ("patient", "scan"):
            raise InputError(f"expected patient_from_scan, got {self.patient_from_scan.name}")
        if not 0.0 < self.max_incidence_deg < 90.0:
            raise InputError(
                f"must be in (0, 90) degrees, got {self.max_incidence_deg}",
                field="max_incidence_deg",
            )
        clash = set(self.control_frame.ids) & set(self.chair_targets.ids)
        clash |= set(self.head.reference.ids) & (
            set(self.control_frame.ids) | set(self.chair_targets.ids)
        )
        if clash:
            raise InputError(f"target ids used twice: {', '.join(sorted(clash))}", field="ids")

    # ----------------------------------------------------------------- cameras
    @property
    def camera_names(self) -> tuple[str, ...]:
        """The camera names in the layout's camera order (``cam1``, ``cam2``, … by default)."""
        return self.layout.camera_names

    def nominal_cameras(self) -> dict[str, Camera]:
        """Each active station's camera at its design position (ideal lens), by camera name."""
        return {
            name: station_camera(self.layout.station(n), self.layout.cameras[n])
            for name, n in zip(self.camera_names, self.layout.active, strict=True)
        }

    def frame_rates_hz(self) -> dict[str, float]:
        """Frame rate of each camera, by camera name."""
        return {
            name: self.layout.cameras[n].frame_rate_hz
            for name, n in zip(self.camera_names, self.layout.active, strict=True)
        }

    # ----------------------------------------------------------------- scene
    def beam_from_scan(self, beam_from_patient: RigidTransform) -> RigidTransform:
        """The head's pose in the beam frame for a given support pose."""
        return beam_from_patient @ self.patient_from_scan

    def scene(
        self,
        contents: SceneContents,
        beam_from_patient: RigidTransform | None = None,
        head_motion: RigidTransform | None = None,
    ) -> Scene:
        """What is in the room, in the beam frame.

        Parameters
        ----------
        contents : SceneContents
        beam_from_patient : RigidTransform, optional
            Pose of the patient support (chair); identity (axis origin) by default.
        head_motion : RigidTransform, optional
            ``beam_from_beam`` motion of the head on top of the support pose (patient drift,
            sway, sudden movement); it does not move the chair targets.
        """
        support = (
            beam_from_patient
            if beam_from_patient is not None
            else RigidTransform.identity(source="patient", target="beam")
        )
        sets: list[TargetSet] = []
        occluders: list[Ellipsoid] = []
        if contents.control_frame:
            sets.append(self.control_frame.targets_beam())
        if contents.chair:
            sets.append(self.chair_targets.transformed(support))
        if contents.patient:
            head_pose = self.beam_from_scan(support)
            if head_motion is not None:
                head_pose = head_motion @ head_pose
            ref, solid = self.head.in_frame(head_pose)
            sets.append(ref)
            occluders.append(solid)
        distractors: list[Distractor] = []
        for d in self.distractors:
            if d.kind not in contents.distractors:
                continue
            if d.kind is DistractorKind.GLOSSY_WOOD:
                if not contents.chair:
                    continue
                centre = support.apply(d.centre[None])[0]
                normal = support.apply_vectors(d.normal[None])[0]
                d = replace(d, centre=centre, normal=normal)
            distractors.append(d)
        return Scene(
            targets=TargetSet.concatenate("beam", sets),
            occluders=tuple(occluders),
            distractors=tuple(distractors),
            ring_lights=contents.ring_lights and self.ring_light.on,
        )

    def visible_targets(self, camera: Camera, scene: Scene) -> TargetSet:
        """The targets of ``scene`` that ``camera`` sees."""
        mask = visible(
            camera,
            scene.targets,
            max_incidence_deg=self.max_incidence_deg,
            occluders=scene.occluders,
        )
        return scene.targets.subset(np.asarray(scene.targets.ids)[mask].tolist())

    def with_seating(self, patient_from_scan: RigidTransform) -> Room:
        """The same room with the patient seated differently on the support."""
        return replace(self, patient_from_scan=patient_from_scan)


def standard_room(
    layout_name: LayoutName = LayoutName.NAC,
    *,
    room_layout: RoomLayout | None = None,
    head: HeadModel | None = None,
    control_frame: ControlFrame | None = None,
) -> Room:
    """The default room.

    The NAC layout with the thesis camera, the 40-target frame on its nominal mounts, six chair
    targets and the standard head, unless given otherwise.
    """
    return Room(
        layout=room_layout if room_layout is not None else layout(layout_name),
        control_frame=control_frame if control_frame is not None else thesis_control_frame(),
        chair_targets=chair_targets(),
        head=head if head is not None else standard_head(),
    )


@dataclass(frozen=True)
class MountingError:
    """How far a real camera is from its station's design (standard deviations).

    The mount, the taped zoom and the lens are never exactly as designed, which is why every
    camera is calibrated (§8.1).  The defaults move a thesis camera's image by about 3 pixels
    (1σ per axis) from the nominal prediction.

    Parameters
    ----------
    position_sigma_mm : float
        Perspective centre, per coordinate, mm.
    angle_sigma_deg : float
        Attitude, per rotation-vector component, degrees.
    principal_distance_sigma_mm, principal_point_sigma_mm : float
        Interior orientation, mm.
    distortion : BrownDistortion, optional
        Lens distortion of the true camera (none by default).
    """

    position_sigma_mm: float = 5.0
    angle_sigma_deg: float = 0.1
    principal_distance_sigma_mm: float = 0.02
    principal_point_sigma_mm: float = 0.01
    distortion: BrownDistortion | None = None

    def __post_init__(self) -> None:
        for name in (
            "position_sigma_mm",
            "angle_sigma_deg",
            "principal_distance_sigma_mm",
            "principal_point_sigma_mm",
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise InputError(f"must be non-negative, got {value}", field=name)

    @classmethod
    def none(cls) -> MountingError:
        """Cameras exactly as designed (ideal lens)."""
        return cls(0.0, 0.0, 0.0, 0.0)


def perturbed_camera(
    camera: Camera, rng: np.random.Generator, error: MountingError | None = None
) -> Camera:
    """A "true" camera drawn near a nominal one with the given :class:`MountingError`.

    Parameters
    ----------
    camera : Camera
        The nominal camera.
    rng : numpy.random.Generator
        Seeded generator.
    error : MountingError, optional
        Default :class:`MountingError()`.
    """
    e = error if error is not None else MountingError()
    centre = camera.exterior.centre + rng.normal(0.0, e.position_sigma_mm, 3)
    dR = matrix_from_axis_angle(np.radians(rng.normal(0.0, e.angle_sigma_deg, 3)))
    exterior = Exterior.from_matrix(centre, dR @ camera.exterior.rotation)
    c = camera.interior.c + rng.normal(0.0, e.principal_distance_sigma_mm)
    xp, yp = camera.interior.xp + rng.normal(0.0, e.principal_point_sigma_mm, 2)
    interior = Interior(c=float(c), xp=float(xp), yp=float(yp), distortion=e.distortion)
    return Camera(interior=interior, exterior=exterior, pixel=camera.pixel)


def cameras_by_name(room: Room, cameras: Mapping[str, Camera]) -> dict[str, Camera]:
    """Check that ``cameras`` names exactly the room's cameras and return them in order."""
    missing = [n for n in room.camera_names if n not in cameras]
    extra = [n for n in cameras if n not in room.camera_names]
    if missing or extra:
        raise InputError(
            f"cameras must be {', '.join(room.camera_names)}; "
            f"missing {missing or 'none'}, unknown {extra or 'none'}",
            field="cameras",
        )
    return {n: cameras[n] for n in room.camera_names}
