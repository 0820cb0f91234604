"""How a seated patient moves on the chair: slow drift, breathing-like sway and sudden movements
(§8.5: "the patient is closely monitored … for any movements").

A :class:`PatientMotionModel` is a pure function of time: :meth:`PatientMotionModel.at` gives the
head's displacement ``beam_from_beam`` (a rigid motion in the beam frame) ``t`` seconds after the
motion started.  The clock lives with whoever asks — the simulated cameras evaluate the model at
each frame's capture time — so a test or the demo drives it with any clock it likes.

The displacement is composed of

* a drift: ``drift_mm_per_s · t`` and a rotation vector ``drift_deg_per_s · t``;
* a sway: ``sway_amplitude_mm · sin(2π t / sway_period_s + phase)`` (breathing moves the head a
  few tenths of a millimetre, mostly up and down and forwards and back);
* sudden movements: each starts at ``at_s`` and reaches its full translation and rotation after
  ``duration_s`` along a smooth (raised-cosine) ramp, then stays.

Rotations turn about ``pivot_mm`` (beam frame; the neck, below the head, by default chosen by the
simulator), translations are added after.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.geometry.frames import RigidTransform
from spg.geometry.rotation import matrix_from_axis_angle
from spg.geometry.validate import FloatArray, as_array

__all__ = ["PatientMotionModel", "SuddenMovement"]


def _vector(value: ArrayLike, name: str) -> FloatArray:
    v = as_array(value, (3,), name).copy()
    v.setflags(write=False)
    return v


@dataclass(frozen=True)
class SuddenMovement:
    """A movement that starts at ``at_s`` and is complete after ``duration_s``.

    Parameters
    ----------
    at_s : float
        Start, seconds after the motion started.
    translation_mm : (3,) array_like
        Final translation, beam mm.
    rotation_deg : (3,) array_like
        Final rotation vector (axis × angle), degrees, about the pivot.
    duration_s : float
        Length of the ramp (> 0).
    """

    at_s: float
    translation_mm: FloatArray = field(default_factory=lambda: np.zeros(3))
    rotation_deg: FloatArray = field(default_factory=lambda: np.zeros(3))
    duration_s: float = 0.2

    def __post_init__(self) -> None:
        if not math.isfinite(self.at_s) or self.at_s < 0:
            raise InputError(f"must be a time >= 0 s, got {self.at_s}", field="at_s")
        if not math.isfinite(self.duration_s) or self.duration_s <= 0:
            raise InputError(f"must be positive, got {self.duration_s}", field="duration_s")
        object.__setattr__(self, "translation_mm", _vector(self.translation_mm, "translation_mm"))
        object.__setattr__(self, "rotation_deg", _vector(self.rotation_deg, "rotation_deg"))

    def fraction(self, t_s: float) -> float:
        """How much of the movement has happened at ``t_s`` (0 → 1, raised cosine)."""
        u = (t_s - self.at_s) / self.duration_s
        if u <= 0.0:
            return 0.0
        if u >= 1.0:
            return 1.0
        return 0.5 - 0.5 * math.cos(math.pi * u)


@dataclass(frozen=True)
class PatientMotionModel:
    """Drift + sway + sudden movements of the head (see the module notes).

    Parameters
    ----------
    drift_mm_per_s, drift_deg_per_s : (3,) array_like
        Linear drift of position (mm/s) and rotation vector (deg/s).
    sway_amplitude_mm : (3,) array_like
        Amplitude of the breathing-like sway per beam axis, mm.
    sway_period_s : float
        Period of the sway (about 4 s for breathing).
    sway_phase_rad : float
    sudden : tuple of SuddenMovement
    pivot_mm : (3,) array_like, optional
        Centre of the rotations, beam mm; ``None`` lets the simulator choose (the neck).
    """

    drift_mm_per_s: FloatArray = field(default_factory=lambda: np.zeros(3))
    drift_deg_per_s: FloatArray = field(default_factory=lambda: np.zeros(3))
    sway_amplitude_mm: FloatArray = field(default_factory=lambda: np.zeros(3))
    sway_period_s: float = 4.0
    sway_phase_rad: float = 0.0
    sudden: tuple[SuddenMovement, ...] = ()
    pivot_mm: FloatArray | None = None

    def __post_init__(self) -> None:
        for name in ("drift_mm_per_s", "drift_deg_per_s", "sway_amplitude_mm"):
            object.__setattr__(self, name, _vector(getattr(self, name), name))
        if self.pivot_mm is not None:
            object.__setattr__(self, "pivot_mm", _vector(self.pivot_mm, "pivot_mm"))
        if not math.isfinite(self.sway_period_s) or self.sway_period_s <= 0:
            raise InputError(f"must be positive, got {self.sway_period_s}", field="sway_period_s")
        if not math.isfinite(self.sway_phase_rad):
            raise InputError("must be finite", field="sway_phase_rad")
        object.__setattr__(self, "sudden", tuple(self.sudden))

    @classmethod
    def still(cls) -> PatientMotionModel:
        """No motion at all."""
        return cls()

    @classmethod
    def breathing(
        cls, amplitude_mm: float = 0.2, period_s: float = 4.0, phase_rad: float = 0.0
    ) -> PatientMotionModel:
        """A gentle sway, mostly vertical, with a smaller forward-backward part."""
        a = float(amplitude_mm)
        if not math.isfinite(a) or a < 0:
            raise InputError(f"must be an amplitude >= 0 mm, got {a}", field="sway_mm")
        return cls(
            sway_amplitude_mm=np.array([0.2 * a, a, 0.5 * a]),
            sway_period_s=period_s,
            sway_phase_rad=phase_rad,
        )

    def with_sudden(self, movement: SuddenMovement) -> PatientMotionModel:
        """The same motion with one more sudden movement."""
        return PatientMotionModel(
            self.drift_mm_per_s,
            self.drift_deg_per_s,
            self.sway_amplitude_mm,
            self.sway_period_s,
            self.sway_phase_rad,
            (*self.sudden, movement),
            self.pivot_mm,
        )

    def at(self, t_s: float, pivot_mm: ArrayLike | None = None) -> RigidTransform:
        """The displacement ``beam_from_beam`` at ``t_s`` seconds after the start.

        Parameters
        ----------
        t_s : float
            Time since the motion started; times before 0 give the identity.
        pivot_mm : (3,) array_like, optional
            Rotation centre when the model has none (default the isocentre).
        """
        if not math.isfinite(t_s):
            raise InputError(f"must be finite, got {t_s}", field="t_s")
        t = max(float(t_s), 0.0)
        translation = self.drift_mm_per_s * t + self.sway_amplitude_mm * math.sin(
            2.0 * math.pi * t / self.sway_period_s + self.sway_phase_rad
        )
        rotvec = self.drift_deg_per_s * t
        for move in self.sudden:
            f = move.fraction(t)
            translation = translation + f * move.translation_mm
            rotvec = rotvec + f * move.rotation_deg
        if self.pivot_mm is not None:
            pivot = self.pivot_mm
        elif pivot_mm is not None:
            pivot = as_array(pivot_mm, (3,), "pivot_mm")
        else:
            pivot = np.zeros(3)
        R = matrix_from_axis_angle(np.radians(rotvec))
        # p' = R·(p − pivot) + pivot + translation
        return RigidTransform.from_parts(
            source="beam", target="beam", rotation=R, translation=pivot - R @ pivot + translation
        )
