"""Aligning the tumour and entry point with the beam (§8.4.3-8.4.5, Eq. 8.3-8.8).

Frame and conventions
---------------------
Everything is in the **beam frame**: origin at the isocentre, +Y up, +Z along the beam line
pointing *towards the beam delivery system* (so the protons travel along −Z), +X completing a
right-handed system.  Positive angles follow the right-hand rule about the positive axis (they
turn counter-clockwise when seen from the positive end of the axis), as in
:mod:`spg.geometry.motion`.  The motion is an *active* motion of the patient::

    p' = Rx(β) · Ry(α) · (p + t)              (chair: three translations, two rotations)
    p' = Rz(γ) · Rx(β) · Ry(α) · (p + t)      (six-degree-of-freedom couch)

* **Translation** (Eq. 8.3-8.5): ``t = −(Xt, Yt, Zt)`` puts the tumour at the isocentre.
* **α about +Y** (Eq. 8.6) brings the entry point into the vertical plane of the beam (YZ) on
  the beam delivery side: with ``e = entry − tumour``, ``α = atan2(−ex, ez)``.  The thesis gives
  the magnitude ``tan α = ex/ez``; with the right-hand rule the sign is the opposite of that
  quotient (a point on +X must turn *clockwise* seen from above to reach +Z).  The quadrant is
  chosen so that the entry point ends on the +Z side, α in (−180°, 180°]; if it lies directly
  above or below the tumour (``ex = ez = 0``) α is 0.
* **β about +X** (Eq. 8.7) lifts the entry point onto the +Z axis: ``β = atan2(ey, h)`` with
  ``h = sqrt(ex² + ez²)``, i.e. ``sin β = ey/d`` exactly as Eq. 8.7, β in [−90°, 90°].
* ``d = |e|`` (Eq. 8.8).  After the motion the entry point is at ``(0, 0, d)``.
* **Collimator angle λ** (§8.4.5, Fig. 8.4): the tumour axis runs from the tumour point to a
  second tumour point.  Seen along the beam — from the beam delivery system towards the
  isocentre, looking along −Z, with +X to the right and +Y up (the beam's-eye view) — λ is the
  counter-clockwise angle from the vertical (+Y) to the axis projected onto the XY plane, after
  the chair motion: ``λ = atan2(−ux, uy)``.  Rotating the collimator by λ about +Z
  (``Rz(λ)·(0, 1, 0)`` is the projected axis direction) lines its vertical mark up with the
  tumour axis.  λ is in (−180°, 180°].
* **Six degrees of freedom**: a couch with a third rotation can instead turn the patient by
  ``γ = −λ`` about the beam axis, so that the entry point still ends at ``(0, 0, d)`` and the
  tumour axis ends vertical (λ = 0 after the motion) with the collimator in its zero
  orientation.  Without a second tumour point γ = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import DegenerateGeometry
from spg.geometry.motion import PatientMotion
from spg.geometry.validate import FloatArray, as_array

__all__ = ["Alignment", "align"]


@dataclass(frozen=True)
class Alignment:
    """The motion that aligns tumour and entry point with the beam (beam frame, mm, radians).

    Attributes
    ----------
    motion : PatientMotion
        The chair's solution: translation ``−tumour``, then α about +Y, then β about +X (γ = 0).
    six_dof : PatientMotion
        The same with γ = −λ about +Z (the tumour axis ends vertical); γ = 0 without a second
        tumour point.
    distance : float
        ``d``, tumour to entry point, mm (Eq. 8.8).
    collimator : float or None
        λ in radians (see the module notes) after :attr:`motion`; None without a second
        tumour point.
    entry_after : (3,) ndarray of float64
        The entry point after :attr:`motion`: ``(0, 0, d)`` up to rounding, mm.
    second_after : (3,) ndarray of float64 or None
        The second tumour point after :attr:`motion`, mm.
    """

    motion: PatientMotion
    six_dof: PatientMotion
    distance: float
    collimator: float | None
    entry_after: FloatArray
    second_after: FloatArray | None

    @property
    def translation(self) -> FloatArray:
        """``(−Xt, −Yt, −Zt)``, mm (Eq. 8.3-8.5)."""
        return self.motion.translation

    @property
    def alpha(self) -> float:
        """α about +Y, radians (Eq. 8.6)."""
        return self.motion.alpha

    @property
    def beta(self) -> float:
        """β about +X, radians (Eq. 8.7)."""
        return self.motion.beta

    @property
    def alpha_deg(self) -> float:
        """α in degrees."""
        return math.degrees(self.motion.alpha)

    @property
    def beta_deg(self) -> float:
        """β in degrees."""
        return math.degrees(self.motion.beta)

    @property
    def collimator_deg(self) -> float | None:
        """λ in degrees, or None."""
        return None if self.collimator is None else math.degrees(self.collimator)

    @property
    def gamma_deg(self) -> float:
        """The six-degree-of-freedom solution's γ about +Z in degrees."""
        return math.degrees(self.six_dof.gamma)


def _half_open(angle: float) -> float:
    """Map atan2's −π (from a negative zero) to π, so angles lie in (−π, π]."""
    return math.pi if angle <= -math.pi else angle


def align(
    tumour: ArrayLike,
    entry: ArrayLike,
    second_tumour_point: ArrayLike | None = None,
) -> Alignment:
    """Translations and rotations that put the tumour at the isocentre and the entry point on the
    beam line (Eq. 8.3-8.8), with the collimator angle from a second tumour point (§8.4.5).

    Parameters
    ----------
    tumour : (3,) array_like
        Tumour ("pivot") point in the beam frame, mm.
    entry : (3,) array_like
        Entry point in the beam frame, mm.
    second_tumour_point : (3,) array_like, optional
        A second point on the tumour axis, beam frame, mm.

    Returns
    -------
    Alignment

    Raises
    ------
    DegenerateGeometry
        When the entry point (or the second tumour point) coincides with the tumour point, or the
        tumour axis is parallel to the beam after the motion (λ undefined).
    ShapeError
        For anything but finite 3-vectors.

    Examples
    --------
    An entry point 100 mm from the tumour along +X needs a quarter turn about +Y, clockwise
    seen from above (α = −90°):

    >>> a = align([10.0, 0.0, 0.0], [110.0, 0.0, 0.0])
    >>> round(a.alpha_deg, 6), round(a.beta_deg, 6), a.distance
    (-90.0, 0.0, 100.0)
    >>> a.entry_after.round(9).tolist()
    [0.0, 0.0, 100.0]
    """
    t = as_array(tumour, (3,), "tumour")
    e = as_array(entry, (3,), "entry")
    v = e - t
    d = float(np.linalg.norm(v))  # Eq. 8.8
    if not d > 1e-9 * (1.0 + float(np.linalg.norm(t))):
        raise DegenerateGeometry(
            "the entry point coincides with the tumour point: the beam direction is undefined"
        )
    ex, ey, ez = (float(c) for c in v)
    h = math.hypot(ex, ez)
    alpha = _half_open(math.atan2(-ex, ez)) if h > 1e-12 * d else 0.0  # Eq. 8.6, right-hand
    beta = math.atan2(ey, h)  # Eq. 8.7: sin β = ey/d
    motion = PatientMotion(-t, alpha=alpha, beta=beta)  # Eq. 8.3-8.5
    entry_after = motion.apply(e[None, :])[0]

    collimator: float | None = None
    second_after: FloatArray | None = None
    gamma = 0.0
    if second_tumour_point is not None:
        s = as_array(second_tumour_point, (3,), "second_tumour_point")
        axis_length = float(np.linalg.norm(s - t))
        if not axis_length > 1e-9 * (1.0 + float(np.linalg.norm(t))):
            raise DegenerateGeometry(
                "the second tumour point coincides with the tumour point: no tumour axis"
            )
        second_after = motion.apply(s[None, :])[0]
        ux, uy = float(second_after[0]), float(second_after[1])
        if math.hypot(ux, uy) <= 1e-9 * axis_length:
            raise DegenerateGeometry(
                "the tumour axis lies along the beam: the collimator angle is undefined"
            )
        collimator = _half_open(math.atan2(-ux, uy)) + 0.0  # §8.4.5: Rz(λ)·(0,1,0) ∥ the axis
        gamma = 0.0 - collimator  # (+ 0.0 and 0.0 − keep −0.0 out of reports)
        second_after.setflags(write=False)
    entry_after.setflags(write=False)
    return Alignment(
        motion=motion,
        six_dof=PatientMotion(-t, alpha=alpha, beta=beta, gamma=gamma),
        distance=d,
        collimator=collimator,
        entry_after=entry_after,
        second_after=second_after,
    )
