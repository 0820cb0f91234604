"""IEC 61217 coordinate systems, SPG's beam frame among them, and chair corrections in table-top
terms.

IEC 61217 chains right-handed systems that all share the isocentre as origin (the eccentric and
table-top translations aside); every angle is right-handed about the positive end of its axis
(the standard's "clockwise seen from the origin looking along the axis"):

* ``f`` fixed: +Zf up, +Yf horizontal from the isocentre towards the gantry stand, +Xf to the
  right of an observer facing the gantry;
* ``g`` gantry: ``fixed_from_gantry = Ry(θg)``; the source lies on +Zg;
* ``b`` beam limiting device: ``gantry_from_bld = Rz(θb)``;
* ``s`` patient support: ``fixed_from_support = Rz(θs)`` (the couch or chair rotation);
* ``t`` table top: ``support_from_table_top = T · Rx(ψt) · Ry(φt)`` — translation
  (lateral Tx, longitudinal Ty, vertical Tz), pitch ψt about Xt, roll φt about Yt (the
  eccentric rotation is not used by SPG and taken as 0);
* ``p`` patient (DICOM LPS: +x left, +y posterior, +z superior): ``table_top_from_patient``
  depends on the patient position (HFS, HFP, FFS, FFP, the decubitus HFDR, HFDL, FFDR, FFDL;
  SITTING for a chair, see below).

SPG's beam frame (origin isocentre, +Y up, +Z towards the beam delivery system, +X
right-handed) is the IEC beam limiting device system of a gantry at 90° with the collimator at
90°: ``fixed_from_gantry(90°) · gantry_from_bld(90°)`` maps +X_spg → +Yf, +Y_spg → +Zf and
+Z_spg → +Xf (the source side).  The mirror-image room (the beam entering from −Xf) is gantry
270° with collimator 270°.  The fixed horizontal beam line has no gantry, so which of the two a
room is is a property of the room, named by ``gantry`` below.

SITTING: DICOM gives no table-top relation for a seated patient.  SPG's (the thesis' chair, §6.2)
is: at patient support angle 0 the patient sits upright facing the source of the fixed beam
line (gantry 90°: facing +Xt), left towards +Yt, head up (+Zt).  With gantry 270° the patient
still faces the source (−Xt, left towards −Yt).

A chair correction :class:`~spg.geometry.motion.PatientMotion` ``p' = R·(p + t)`` (beam frame)
is expressed as the IEC table-top motion that moves the patient the same way from a support at 0
with the table top at the isocentre::

    p'_f = Rz(θs) · (T + Rx(ψt) · Ry(φt) · p_f)

``T`` = (lateral, longitudinal, vertical), mm, along the table-top axes; ``θs`` the rotation (the
chair's vertical axis: yaw), ``ψt`` pitch, ``φt`` roll.  The decomposition is exact (away from a
pitch of ±90°) and :func:`motion_from_table_top` inverts it.

Cross-checked against SlicerRT's IEC 61217 logic (EBATINCA/RadiotherapyTransformsIEC,
``vtkIECTransformLogic``): same elementary rotations and chain order, HFS patient to table top
a −90° rotation about X.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from spg.errors import InputError
from spg.geometry.motion import PatientMotion
from spg.geometry.rotation import rot_x, rot_y, rot_z
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "BEAM_LINE_GANTRY_DEG",
    "PatientPosition",
    "TableTopCorrection",
    "fixed_from_beam",
    "fixed_from_gantry",
    "fixed_from_table_top",
    "gantry_from_bld",
    "motion_from_table_top",
    "source_direction_patient",
    "table_top_correction",
    "table_top_from_matrix",
    "table_top_from_patient",
]


class PatientPosition(enum.Enum):
    """The patient's position on the support (DICOM Patient Position, plus SITTING)."""

    HFS = "HFS"
    HFP = "HFP"
    FFS = "FFS"
    FFP = "FFP"
    HFDR = "HFDR"
    HFDL = "HFDL"
    FFDR = "FFDR"
    FFDL = "FFDL"
    SITTING = "SITTING"


_HALF = math.pi / 2
#: The gantry angle SPG's fixed horizontal beam line corresponds to, degrees (the default of
#: every function here; 270 for the mirror-image room).
BEAM_LINE_GANTRY_DEG = 90.0


def fixed_from_gantry(gantry: float) -> FloatArray:
    """``Ry(θg)``: gantry → fixed rotation, (3, 3); ``gantry`` in radians."""
    return rot_y(gantry)


def gantry_from_bld(collimator: float) -> FloatArray:
    """``Rz(θb)``: beam limiting device → gantry rotation, (3, 3); radians."""
    return rot_z(collimator)


def fixed_from_table_top(support: float, pitch: float = 0.0, roll: float = 0.0) -> FloatArray:
    """``Rz(θs)·Rx(ψt)·Ry(φt)``: the rotation of table top → fixed, (3, 3); radians."""
    return rot_z(support) @ rot_x(pitch) @ rot_y(roll)


def _check_gantry(gantry: float) -> float:
    for allowed in (_HALF, 3 * _HALF):
        if abs(math.remainder(gantry - allowed, 2 * math.pi)) < 1e-9:
            return allowed
    raise InputError(
        f"SPG's fixed horizontal beam is at gantry 90° or 270°, not {math.degrees(gantry):g}°",
        field="gantry",
    )


def fixed_from_beam(gantry: float = _HALF) -> FloatArray:
    """SPG's beam frame → IEC fixed, (3, 3): the beam limiting device system at gantry = collimator.

    Parameters
    ----------
    gantry : float
        π/2 (90°, the source on +Xf; default) or 3π/2 (270°, the source on −Xf).
    """
    g = _check_gantry(gantry)
    return fixed_from_gantry(g) @ gantry_from_bld(g)


_TABLE_TOP_FROM_PATIENT = {
    # columns: the patient's +x (left), +y (posterior), +z (superior) in table-top axes
    PatientPosition.HFS: ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    PatientPosition.HFP: ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    PatientPosition.FFS: ((-1, 0, 0), (0, 0, -1), (0, -1, 0)),
    PatientPosition.FFP: ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    # decubitus: lying on the right (R) or left (L) side, so the patient's left points up (R) or
    # down (L); posterior = superior × left completes the right-handed LPS triad
    PatientPosition.HFDR: ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
    PatientPosition.HFDL: ((0, 0, -1), (-1, 0, 0), (0, 1, 0)),
    PatientPosition.FFDR: ((0, 0, 1), (-1, 0, 0), (0, -1, 0)),
    PatientPosition.FFDL: ((0, 0, -1), (1, 0, 0), (0, -1, 0)),
}


def table_top_from_patient(position: PatientPosition, gantry: float = _HALF) -> FloatArray:
    """The rotation DICOM patient (LPS) → IEC table top, (3, 3).

    ``gantry`` matters only for SITTING (the patient faces the source of the fixed beam line).
    """
    if position is PatientPosition.SITTING:
        # SPG's seated patient at chair zero: scan axes in the beam frame (left +X, posterior
        # −Z, superior +Y), carried into the fixed frame; at support 0 fixed = table top.
        beam_from_patient = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
        return np.rint(fixed_from_beam(gantry) @ beam_from_patient)
    return np.array(_TABLE_TOP_FROM_PATIENT[position], dtype=float).T


def source_direction_patient(
    gantry: float,
    support: float,
    pitch: float,
    roll: float,
    position: PatientPosition,
    *,
    fixed_beam_gantry: float = _HALF,
) -> FloatArray:
    """The unit vector from the isocentre towards the source, in DICOM patient coordinates.

    Parameters
    ----------
    gantry, support, pitch, roll : float
        IEC 61217 gantry angle θg, patient support angle θs, table-top pitch ψt and roll φt,
        radians.
    position : PatientPosition
    fixed_beam_gantry : float
        For SITTING, the gantry angle of the room's fixed beam line (π/2 or 3π/2).

    Returns
    -------
    (3,) ndarray
        ``u_p = p_from_t · (f_from_t)ᵀ · Ry(θg)·(0, 0, 1)``.
    """
    u_fixed = fixed_from_gantry(gantry) @ np.array([0.0, 0.0, 1.0])
    u_table = fixed_from_table_top(support, pitch, roll).T @ u_fixed
    u = table_top_from_patient(position, fixed_beam_gantry).T @ u_table
    return u / np.linalg.norm(u)


@dataclass(frozen=True)
class TableTopCorrection:
    """A patient correction in IEC 61217 table-top terms (see the module docstring).

    Attributes
    ----------
    lateral_mm, longitudinal_mm, vertical_mm : float
        Table-top translation along Xt, Yt, Zt, mm.
    rotation : float
        Patient support (yaw) rotation θs about the vertical axis, radians.
    pitch, roll : float
        Table-top pitch ψt about Xt and roll φt about Yt, radians.
    """

    lateral_mm: float
    longitudinal_mm: float
    vertical_mm: float
    rotation: float
    pitch: float
    roll: float

    @property
    def translation_mm(self) -> FloatArray:
        """(lateral, longitudinal, vertical), mm."""
        return np.array([self.lateral_mm, self.longitudinal_mm, self.vertical_mm])

    def degrees(self) -> dict[str, float]:
        """The correction with its angles in degrees (the units of every SPG boundary)."""
        return {
            "lateral_mm": self.lateral_mm,
            "longitudinal_mm": self.longitudinal_mm,
            "vertical_mm": self.vertical_mm,
            "pitch_deg": math.degrees(self.pitch),
            "roll_deg": math.degrees(self.roll),
            "rotation_deg": math.degrees(self.rotation),
        }


def table_top_correction(motion: PatientMotion, gantry: float = _HALF) -> TableTopCorrection:
    """Express a chair motion (beam frame) as an IEC table-top correction.

    Parameters
    ----------
    motion : PatientMotion
        ``p' = R·(p + t)`` in SPG's beam frame (Eq. 8.3-8.8).
    gantry : float
        The fixed beam line's gantry angle (π/2 or 3π/2).

    Returns
    -------
    TableTopCorrection
        ``R_f = F·R·Fᵀ = Rz(θs)·Rx(ψt)·Ry(φt)`` and ``T = Rz(θs)ᵀ·R_f·F·t`` with
        ``F = fixed_from_beam(gantry)``.
    """
    return table_top_from_matrix(motion.as_matrix(), gantry)


def table_top_from_matrix(motion_beam: FloatArray, gantry: float = _HALF) -> TableTopCorrection:
    """An IEC table-top correction from any rigid motion ``p' = R·p + d`` of the beam frame.

    Parameters
    ----------
    motion_beam : (4, 4) array_like
        Homogeneous motion acting on column vectors (e.g. several chair moves composed).
    gantry : float
        The fixed beam line's gantry angle (π/2 or 3π/2).
    """
    M = as_array(motion_beam, (4, 4), "motion_beam")
    F = fixed_from_beam(gantry)
    R = F @ M[:3, :3] @ F.T
    # R = Rz(θ)·Rx(ψ)·Ry(φ): row 2 is (−cosψ·sinφ, sinψ, cosψ·cosφ), column 1 is
    # (−sinθ·cosψ, cosθ·cosψ, sinψ).
    pitch = math.asin(float(np.clip(R[2, 1], -1.0, 1.0)))
    roll = math.atan2(-R[2, 0], R[2, 2])
    rotation = math.atan2(-R[0, 1], R[1, 1])
    T = rot_z(rotation).T @ (F @ M[:3, 3])
    return TableTopCorrection(
        lateral_mm=float(T[0]),
        longitudinal_mm=float(T[1]),
        vertical_mm=float(T[2]),
        rotation=float(rotation),
        pitch=float(pitch),
        roll=float(roll),
    )


def motion_from_table_top(correction: TableTopCorrection, gantry: float = _HALF) -> FloatArray:
    """The 4×4 beam-frame motion (column vectors) that a table-top correction makes.

    The inverse of :func:`table_top_correction`: ``p'_f = Rz(θs)·(T + Rx(ψt)·Ry(φt)·p_f)``
    carried into the beam frame.
    """
    F = fixed_from_beam(gantry)
    c = correction
    R_f = fixed_from_table_top(c.rotation, c.pitch, c.roll)
    d_f = rot_z(c.rotation) @ as_array(c.translation_mm, (3,), "translation_mm")
    M = np.eye(4)
    M[:3, :3] = F.T @ R_f @ F
    M[:3, 3] = F.T @ d_f
    return M
