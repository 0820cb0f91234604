"""The 40-target control frame (§6.2, Fig. 6.3) and its transformation into the beam system.

The frame's coordinates were surveyed by theodolite intersection to about 0.1 mm in a local
laboratory system with Y up (package data ``control_frame_40.txt``).  In the treatment room the
frame sits on permanent mounts with its centre near the isocentre; a few of its targets are
coordinated in the beam system during the survey of the beam line and serve as common points to
transform all local coordinates into the beam system (§6.2).  :func:`fit_beam_from_frame` does
that transformation; :func:`nominal_mount` gives the design placement used by the simulator.

Target faces and normals: targets 1-10 are on the front face (+Z local), 11-20 on the left (−X),
21-30 on the back (−Z) and 31-40 on the right (+X); each faces outwards from its face.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.frames import RigidTransform
from spg.geometry.rotation import rot_y
from spg.geometry.validate import FloatArray, as_array
from spg.room.elements import TargetSet

__all__ = [
    "CONTROL_TARGET_DIAMETER_MM",
    "ControlFrame",
    "control_frame_from_points",
    "fit_beam_from_frame",
    "nominal_mount",
    "survey_common_points",
    "thesis_control_frame",
]

#: §6.3: "circular retroreflective targets of eight millimetre diameter".
CONTROL_TARGET_DIAMETER_MM = 8.0
_DATA_FILE = "control_frame_40.txt"

# (first id, last id, outward normal in the local system) per face, from the data file header.
_FACES: tuple[tuple[int, int, tuple[float, float, float]], ...] = (
    (1, 10, (0.0, 0.0, 1.0)),
    (11, 20, (-1.0, 0.0, 0.0)),
    (21, 30, (0.0, 0.0, -1.0)),
    (31, 40, (1.0, 0.0, 0.0)),
)


@dataclass(frozen=True)
class ControlFrame:
    """The control frame: its targets in the local survey system and its placement.

    Attributes
    ----------
    targets : TargetSet
        Targets in the local frame system (``frame == "frame"``), mm.
    beam_from_frame : RigidTransform
        Where the frame sits in the room.
    """

    targets: TargetSet
    beam_from_frame: RigidTransform

    def __post_init__(self) -> None:
        if self.targets.frame != "frame":
            raise InputError(f"control targets must be in frame 'frame', got {self.targets.frame}")
        if (self.beam_from_frame.target, self.beam_from_frame.source) != ("beam", "frame"):
            raise InputError(f"expected beam_from_frame, got {self.beam_from_frame.name}")

    @property
    def ids(self) -> tuple[str, ...]:
        """Target ids."""
        return self.targets.ids

    def targets_beam(self) -> TargetSet:
        """The targets in the beam system."""
        return self.targets.transformed(self.beam_from_frame)

    def placed(self, beam_from_frame: RigidTransform) -> ControlFrame:
        """The same frame with another placement (e.g. the one fitted through common points)."""
        return ControlFrame(self.targets, beam_from_frame)


def _normals_for(ids: tuple[str, ...]) -> FloatArray:
    normals = np.zeros((len(ids), 3))
    for k, i in enumerate(ids):
        try:
            number = int(i)
        except ValueError:
            number = -1
        for first, last, normal in _FACES:
            if first <= number <= last:
                normals[k] = normal
                break
        else:
            raise InputError(f"control target {i!r} is on no known face (ids 1-40)", field="id")
    return normals


def nominal_mount(points_frame: ArrayLike, yaw_deg: float = 0.0) -> RigidTransform:
    """The design placement: the frame's bounding-box centre on the isocentre, local Y up.

    Parameters
    ----------
    points_frame : (N, 3) array_like
        Target coordinates in the local survey system, mm.
    yaw_deg : float
        Rotation of the mounts about the vertical, degrees (0: local X, Y, Z along beam X, Y, Z).
    """
    p = as_array(points_frame, (None, 3), "points_frame")
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    R = rot_y(np.radians(yaw_deg))
    return RigidTransform.from_parts(
        source="frame", target="beam", rotation=R, translation=-(R @ centre)
    )


def control_frame_from_points(
    ids: tuple[str, ...],
    points_frame: ArrayLike,
    *,
    beam_from_frame: RigidTransform | None = None,
    diameter_mm: float = CONTROL_TARGET_DIAMETER_MM,
) -> ControlFrame:
    """The control frame of targets ``ids`` at ``points_frame`` (local mm), placed.

    Parameters
    ----------
    ids : tuple of str
        Target ids (1-40; the id gives the face and so the normal).
    points_frame : (N, 3) array_like, mm
        Local coordinates of the targets.
    beam_from_frame : RigidTransform, optional
        Placement; default :func:`nominal_mount`.
    diameter_mm : float
        Target diameter.

    Raises
    ------
    InputError
        For a target id outside 1-40.
    """
    points = as_array(points_frame, (len(ids), 3), "points_frame")
    targets = TargetSet(
        frame="frame",
        ids=ids,
        points=points,
        normals=_normals_for(ids),
        diameters_mm=np.full(len(ids), float(diameter_mm)),
    )
    mount = beam_from_frame if beam_from_frame is not None else nominal_mount(points)
    return ControlFrame(targets, mount)


def thesis_control_frame(
    *,
    beam_from_frame: RigidTransform | None = None,
    diameter_mm: float = CONTROL_TARGET_DIAMETER_MM,
) -> ControlFrame:
    """The packaged 40-target frame (package data ``control_frame_40.txt``), placed.

    The packaged file is trusted data of the package (``id X Y Z`` lines under ``#`` comments),
    so it is split here without the error reporting that
    :func:`spg.formats.control_frame.read_control_frame` gives a user's frame file.
    """
    text = resources.files("spg.data").joinpath(_DATA_FILE).read_text(encoding="utf-8")
    rows = [line.split() for line in text.splitlines() if line.strip() and line[0] != "#"]
    return control_frame_from_points(
        tuple(row[0] for row in rows),
        np.array([row[1:] for row in rows], dtype=np.float64),
        beam_from_frame=beam_from_frame,
        diameter_mm=diameter_mm,
    )


def survey_common_points(
    frame: ControlFrame,
    ids: tuple[str, ...],
    rng: np.random.Generator,
    sigma_mm: float = 0.1,
) -> FloatArray:
    """Simulate the beam-line survey of some frame targets (§6.2): ``(K, 3)`` beam mm.

    The true placement is ``frame.beam_from_frame``; each coordinate gets Gaussian survey noise
    of ``sigma_mm`` (the theodolite survey reached about 0.1 mm).
    """
    if sigma_mm < 0:
        raise InputError(f"must not be negative, got {sigma_mm}", field="sigma_mm")
    beam = frame.targets_beam().subset(ids).points
    return beam + rng.normal(0.0, sigma_mm, beam.shape)


def fit_beam_from_frame(points_frame: ArrayLike, points_beam: ArrayLike) -> RigidTransform:
    """``beam_from_frame`` through common points, least squares (§6.2).

    Both systems are reduced to their centres of gravity (as in Eq. 8.2) and the rotation is the
    orthogonal Procrustes solution ``R = U·diag(1, 1, det(U Vᵀ))·Vᵀ`` of the cross-covariance
    ``H = Σ b⁰ f⁰ᵀ = U S Vᵀ`` (Kabsch 1976, Horn 1987).  Scale is held at 1: both coordinate
    sets are surveyed in millimetres, and the frame is rigid.

    Parameters
    ----------
    points_frame, points_beam : (K, 3) array_like
        The same K ≥ 3 targets in the local and the beam system, mm.

    Raises
    ------
    DegenerateGeometry
        When the common points are fewer than three or collinear.
    """
    f = as_array(points_frame, (None, 3), "points_frame")
    b = as_array(points_beam, (f.shape[0], 3), "points_beam")
    if f.shape[0] < 3:
        raise DegenerateGeometry(f"need at least 3 common points, got {f.shape[0]}")
    fc, bc = f.mean(axis=0), b.mean(axis=0)
    f0, b0 = f - fc, b - bc
    s = np.linalg.svd(f0, compute_uv=False)
    if s[1] < 1e-6 * max(s[0], 1e-300):
        raise DegenerateGeometry("the common points are collinear: the rotation is undefined")
    U, _, Vt = np.linalg.svd(b0.T @ f0)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)) or 1.0)])
    R = U @ D @ Vt
    return RigidTransform.from_parts(
        source="frame", target="beam", rotation=R, translation=bc - R @ fc
    )
