"""Rigid motions of the patient in the beam coordinate system (§6.2, §8.4.3-8.4.4).

The beam coordinate system has its origin at the isocentre (the beam line meets the chair's
vertical axis), +Y up, +Z along the beam towards the beam delivery system and +X completing a
right-handed system.

A :class:`PatientMotion` is what SPG commands: first the translation ``t`` (Eq. 8.3-8.5), then the
rotation α about the vertical +Y axis through the isocentre, then β about the +X axis through the
isocentre, and — for a six-degree-of-freedom couch only — γ about the +Z (beam) axis::

    p' = Rz(γ) · Rx(β) · Ry(α) · (p + t)

with the elementary matrices of Eq. 2.2-2.4 (a positive angle turns counter-clockwise seen from
the positive end of its axis).  The thesis' chair executes t, α and β (γ = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from spg.geometry.rotation import rot_x, rot_y, rot_z
from spg.geometry.validate import FloatArray, as_array

__all__ = ["PatientMotion"]


@dataclass(frozen=True)
class PatientMotion:
    """A commanded patient motion in the beam system.

    Parameters
    ----------
    translation : (3,) array_like
        ``t``, mm, applied first.
    alpha : float
        Rotation about +Y through the isocentre, radians (applied second).
    beta : float
        Rotation about +X through the isocentre, radians (applied third).
    gamma : float, optional
        Rotation about +Z (the beam axis), radians, applied last; 0 for the thesis' chair.
    """

    translation: FloatArray
    alpha: float = 0.0
    beta: float = 0.0
    gamma: float = 0.0
    _R: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = as_array(self.translation, (3,), "translation").copy()
        t.setflags(write=False)
        object.__setattr__(self, "translation", t)
        for name in ("alpha", "beta", "gamma"):
            as_array(getattr(self, name), (), name)
        R = rot_z(self.gamma) @ rot_x(self.beta) @ rot_y(self.alpha)
        R.setflags(write=False)
        object.__setattr__(self, "_R", R)

    @classmethod
    def identity(cls) -> PatientMotion:
        """No motion."""
        return cls(np.zeros(3))

    @property
    def rotation(self) -> FloatArray:
        """``Rz(γ)·Rx(β)·Ry(α)``, (3, 3)."""
        return self._R

    def apply(self, points: FloatArray) -> FloatArray:
        """Move ``(N, 3)`` points (mm, beam frame): ``p' = R·(p + t)``."""
        p = as_array(points, (None, 3), "points")
        return (p + self.translation) @ self._R.T

    def as_matrix(self) -> FloatArray:
        """The motion as a 4×4 homogeneous matrix acting on column vectors."""
        M = np.eye(4)
        M[:3, :3] = self._R
        M[:3, 3] = self._R @ self.translation
        return M
