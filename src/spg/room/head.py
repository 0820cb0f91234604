"""The patient's head: reference targets, tumour, second tumour point and entry points (§8.2),
defined in the patient's scan (CT) frame, and the patient plan generated from it.

Frames
------
``scan``
    The CT scanner's system, DICOM "LPS": +x towards the patient's left, +y posterior, +z
    superior, origin wherever the scanner put it (here about 130 mm below the head's centre).
``patient``
    The patient support of :mod:`spg.room.chair` (seat, backrest, headrest and the head resting
    on it); it coincides with ``beam`` when every chair axis reads zero.

:data:`PATIENT_FROM_SCAN` says how the head sits on the support: upright, facing +Z (towards the
beam delivery system; the backrest pivot lies behind, at −Z), the patient's left towards +X.
At the chair's axis origin, therefore, ``beam_from_scan = PATIENT_FROM_SCAN`` and the tumour lies
about 56 mm from the isocentre, so positioning has real work to do.

The head is an ellipsoid (half-width 76 mm, half-length 98 mm, half-height 112 mm).  The reference
targets (§8.2.1: circular, 8-10 mm) sit on the face and forehead where they move least, spread
over about 70 × 100 mm, and all eight are seen by the treatment cameras of the NAC layout at chair
zero.  Target ``R1`` is on the bridge of the nose, the naming the thesis suggests (§8.4.1).  The
face is much flatter than the ellipsoid, so a target's normal is that of the face surface (a
sphere centred 200 mm behind the head's centre), while its position is on the ellipsoid.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from spg.errors import InputError
from spg.geometry.frames import RigidTransform
from spg.geometry.validate import FloatArray, as_array
from spg.room.elements import TargetSet
from spg.room.plan import Plan
from spg.room.visibility import Ellipsoid

__all__ = [
    "PATIENT_FROM_SCAN",
    "HeadModel",
    "make_plan",
    "standard_head",
]

#: Head centre in the scan frame, mm.
_HEAD_CENTRE = np.array([6.0, -18.0, 130.0])
#: Semi-axes along the scan frame's x (left-right), y (anterior-posterior), z (up-down), mm.
_HEAD_SEMI_AXES = np.array([76.0, 98.0, 112.0])

# Reference targets: (id, lateral angle towards the patient's left, elevation), degrees; the
# direction from the head centre is (sin θ cos e, −cos θ cos e, sin e) in LPS.
_REFERENCE_LAYOUT: tuple[tuple[str, float, float], ...] = (
    ("R1", 0.0, 0.0),  # bridge of the nose
    ("R2", 0.0, 36.0),  # mid forehead
    ("R3", 18.0, 26.0),  # left forehead
    ("R4", -22.0, 22.0),  # right forehead
    ("R5", 18.0, 0.0),  # left brow / cheekbone
    ("R6", -24.0, 8.0),  # right brow
    ("R7", 10.0, 58.0),  # left hairline
    ("R8", -14.0, 62.0),  # right hairline
)

# The face is much flatter than the skull's ellipsoid: a target's normal is that of the face
# surface, modelled as a sphere centred this far behind the head centre (about 300 mm radius).
_FACE_CENTRE_POSTERIOR_MM = 200.0

# Treatment points (scan mm, relative to the head centre): the tumour right of centre, slightly
# anterior and up; the second tumour point 22 mm above it defines the tumour axis (§8.4.5).
_TUMOUR_OFFSET = np.array([-22.0, -8.0, 18.0])
_TUMOUR2_OFFSET = np.array([-22.0, -8.0, 40.0])
# Entry points: where rays from the tumour leave the head, directions (lateral angle towards the
# patient's left, elevation) in degrees.  E1 faces the beam at the axis origin (small rotations),
# E2 needs about 90° of chair rotation, E3 a tilt of the backrest.
_ENTRY_LAYOUT: tuple[tuple[str, float, float], ...] = (
    ("E1", -20.0, 5.0),  # right frontal
    ("E2", -90.0, 0.0),  # right lateral
    ("E3", -10.0, 30.0),  # frontal, superior oblique
)

#: How the seated head lies on the patient support (support ``patient`` frame from ``scan``):
#: scan +x (left) → +X, +y (posterior) → −Z, +z (superior) → +Y; head centre at (10, 30, −35) mm.
_R_PATIENT_FROM_SCAN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_HEAD_CENTRE_PATIENT = np.array([10.0, 30.0, -35.0])
PATIENT_FROM_SCAN = RigidTransform.from_parts(
    source="scan",
    target="patient",
    rotation=_R_PATIENT_FROM_SCAN,
    translation=_HEAD_CENTRE_PATIENT - _R_PATIENT_FROM_SCAN @ _HEAD_CENTRE,
)


@dataclass(frozen=True)
class HeadModel:
    """A patient's head in the scan frame (``"scan"``).

    Attributes
    ----------
    shape : Ellipsoid
        The head as a solid, which also hides targets behind it.
    reference : TargetSet
        Reference targets on the skin (or mask).
    tumour, tumour_2 : (3,) ndarray
        Tumour pivot point and second tumour point (the tumour axis, §8.4.5), mm.
    entries : Mapping[str, (3,) ndarray]
        Beam entry points on the skin, mm.
    """

    shape: Ellipsoid
    reference: TargetSet
    tumour: FloatArray
    tumour_2: FloatArray
    entries: Mapping[str, FloatArray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.shape.frame != "scan" or self.reference.frame != "scan":
            raise InputError("a head model is defined in the 'scan' frame")
        if not 6 <= len(self.reference) <= 12:
            raise InputError(
                f"expected 6-12 reference targets, got {len(self.reference)}", field="reference"
            )
        for name in ("tumour", "tumour_2"):
            v = as_array(getattr(self, name), (3,), name).copy()
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        entries = {}
        for key, value in self.entries.items():
            v = as_array(value, (3,), f"entry {key}").copy()
            v.setflags(write=False)
            entries[str(key)] = v
        if not entries:
            raise InputError("a head needs at least one entry point", field="entries")
        object.__setattr__(self, "entries", entries)

    def treatment_points(self) -> dict[str, FloatArray]:
        """``T`` (tumour), ``T2`` (second tumour point) and the entry points, scan mm."""
        return {"T": self.tumour, "T2": self.tumour_2, **self.entries}

    def in_frame(self, transform: RigidTransform) -> tuple[TargetSet, Ellipsoid]:
        """Reference targets and head solid mapped by ``transform`` (``*_from_scan``)."""
        return self.reference.transformed(transform), self.shape.transformed(transform)


def _direction(lateral_deg: float, elevation_deg: float) -> FloatArray:
    t, e = np.radians(lateral_deg), np.radians(elevation_deg)
    return np.array([np.sin(t) * np.cos(e), -np.cos(t) * np.cos(e), np.sin(e)])


def standard_head(target_diameter_mm: float = 9.0) -> HeadModel:
    """The reference head: eight targets, tumour, second tumour point and three entry points.

    Parameters
    ----------
    target_diameter_mm : float
        Reference target diameter, 8-10 mm (§8.2.1).
    """
    if not 8.0 <= target_diameter_mm <= 10.0:
        raise InputError(
            f"reference targets are 8-10 mm (§8.2.1), got {target_diameter_mm}",
            field="target_diameter_mm",
        )
    shape = Ellipsoid("scan", _HEAD_CENTRE, _HEAD_SEMI_AXES, np.eye(3))
    face_centre = _HEAD_CENTRE + np.array([0.0, _FACE_CENTRE_POSTERIOR_MM, 0.0])
    ids, points, normals = [], [], []
    for name, lateral, elevation in _REFERENCE_LAYOUT:
        p, _ = shape.surface_point(_direction(lateral, elevation))
        ids.append(name)
        points.append(p)
        normals.append((p - face_centre) / np.linalg.norm(p - face_centre))
    reference = TargetSet(
        "scan",
        tuple(ids),
        np.array(points),
        np.array(normals),
        np.full(len(ids), float(target_diameter_mm)),
    )
    tumour = _HEAD_CENTRE + _TUMOUR_OFFSET
    entries = {
        name: shape.exit_point(tumour, _direction(lateral, elevation))
        for name, lateral, elevation in _ENTRY_LAYOUT
    }
    return HeadModel(
        shape=shape,
        reference=reference,
        tumour=tumour,
        tumour_2=_HEAD_CENTRE + _TUMOUR2_OFFSET,
        entries=entries,
    )


def make_plan(
    head: HeadModel,
    rng: np.random.Generator,
    ct_noise_mm: float = 0.5,
    patient: str = "SIM-0001",
) -> Plan:
    """The plan a CT scan of ``head`` would give (§8.2.2).

    The scan locates the reference targets with an error: each coordinate gets independent
    Gaussian noise of standard deviation ``ct_noise_mm`` (0.3-1 mm for a modern CT; Adams 1990
    quotes about 1.5 mm as a vector).  The tumour, second tumour point and entry points *define*
    the treatment goal, so they are copied exactly: the head's true tumour is the planned one,
    and positioning errors are measured against it.

    Parameters
    ----------
    head : HeadModel
    rng : numpy.random.Generator
        Seeded generator (deterministic plans).
    ct_noise_mm : float
        Standard deviation per coordinate, mm (≥ 0).
    patient : str
        Patient id written into the plan.

    Returns
    -------
    spg.room.plan.Plan
        Reference ids ``R…``, tumour ``T``, second tumour ``T2``, entries ``E…``.
    """
    if not np.isfinite(ct_noise_mm) or ct_noise_mm < 0:
        raise InputError(f"must be a non-negative number, got {ct_noise_mm}", field="ct_noise_mm")
    noisy = head.reference.points + rng.normal(0.0, ct_noise_mm, head.reference.points.shape)
    return Plan(
        patient=patient,
        reference_ids=head.reference.ids,
        references_scan=noisy,
        tumour_id="T",
        tumour_scan=head.tumour.copy(),
        second_tumour_id="T2",
        second_tumour_scan=head.tumour_2.copy(),
        entries_scan={k: v.copy() for k, v in head.entries.items()},
        source="<simulated plan>",
    )
