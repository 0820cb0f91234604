"""Kinematics of the patient chair (§7.4, Fig. 7.6) and its deformation under load.

The chair has three translations and two rotations: a rotation θ about its vertical axis (which,
with the chair's horizontal translations at zero, passes through the isocentre) and a backrest
rotation φ about a horizontal, lateral axis displaced from the vertical axis.  A six-degree-of-
freedom couch adds a roll ψ about the beam (+Z) axis through the isocentre.

Frames
------
``beam``
    Origin at the isocentre, +Y up, +Z along the beam towards the beam delivery system (§6.2).
``patient``
    The patient support (seat, backrest, headrest and the head resting on it).  By definition it
    coincides with ``beam`` when every mechanical axis reads zero, so a point's patient-frame
    coordinates are where it would be in the beam system with the chair at its axis origin.
``chair``
    Origin on the vertical rotation axis at the level of the beam line, axes parallel to
    ``beam`` at θ = 0; it carries the backrest pivot.

The nominal (encoder) pose of the support is::

    beam_from_patient(q) = Rz(ψ) · T(x, y, z) · Ry(θ) · T(b) · Rx(φ) · T(−b)

with ``b`` the backrest pivot in the chair frame.  A commanded :class:`~spg.geometry.motion.
PatientMotion` ``m`` asks for the new pose ``m ∘ beam_from_patient(q)`` (§8.4.4: the chair
computer converts SPG's beam-system translations and rotations into mechanical moves from its
knowledge of the current position).  :func:`solve_axes` finds the axes.  A five-axis chair
cannot produce every rotation; it realises the requested pose up to a rotation about the beam
axis, which keeps the tumour at the isocentre and the entry point on the beam line (§8.4.3) and
is left to the collimator orientation (§8.4.5).  That dropped rotation is reported.

Load deformation (§7.4: ±0.5 mm and ±0.5° absolute under a 70 kg patient, relative moves better)
is a smooth function of the axes drawn once per chair from a seeded generator, so that the
true pose after a long move differs from the nominal by up to about the absolute figures while a
short corrective move changes it very little — which is why positioning iterates (§8.4.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from spg.errors import InputError
from spg.geometry.motion import PatientMotion
from spg.geometry.rotation import rot_x, rot_y, rot_z
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "AxesSolution",
    "ChairAxes",
    "ChairGeometry",
    "LoadDeformation",
    "beam_from_patient",
    "check_limits",
    "pose_error",
    "quantise",
    "solve_axes",
]

_AXIS_NAMES = ("x_mm", "y_mm", "z_mm", "rotation_deg", "backrest_deg", "roll_deg")


@dataclass(frozen=True)
class ChairAxes:
    """Readings of the chair's mechanical axes (what its encoders report).

    Parameters
    ----------
    x_mm, y_mm, z_mm : float
        Translations of the chair base along the beam axes, mm (``y_mm`` raises the seat).
    rotation_deg : float
        Rotation θ about the chair's vertical axis, degrees (counter-clockwise seen from above).
    backrest_deg : float
        Backrest rotation φ about its lateral pivot axis, degrees; negative reclines the patient.
    roll_deg : float
        Roll ψ about the beam axis, degrees; always 0 on a five-axis chair.
    """

    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0
    rotation_deg: float = 0.0
    backrest_deg: float = 0.0
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in _AXIS_NAMES:
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise InputError(f"must be finite, got {value}", field=name)
            object.__setattr__(self, name, value)

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        """The six readings in the order x, y, z (mm), rotation, backrest, roll (degrees)."""
        return (
            self.x_mm,
            self.y_mm,
            self.z_mm,
            self.rotation_deg,
            self.backrest_deg,
            self.roll_deg,
        )


@dataclass(frozen=True)
class ChairGeometry:
    """Dimensions, travel limits and resolution of a chair (§7.4).

    The thesis fixes the vertical travel (seat top from about 1250 mm above the floor, at beam
    level, down to about 50 mm below it; the floor is about 1250 mm below the beam line, §7.2)
    and the resolution.  The horizontal travel, the rotation ranges and the pivot position are
    not given there; the defaults are plausible values for a seated-treatment chair.

    Parameters
    ----------
    floor_y_mm : float
        Beam-frame Y of the floor, mm.
    seat_top_at_zero_mm : float
        Height of the seat top above the floor when ``y_mm`` reads 0, mm.
    seat_top_range_mm : (float, float)
        Lowest and highest seat top above the floor, mm.
    x_range_mm, z_range_mm : (float, float)
        Horizontal travel of the base, mm.
    rotation_range_deg, backrest_range_deg, roll_range_deg : (float, float)
        Rotation ranges, degrees (``roll_range_deg`` only matters with ``has_roll_axis``).
    backrest_pivot_mm : (3,) array_like
        The backrest's lateral pivot axis passes through this chair-frame point, mm; it is
        displaced from the vertical axis (§7.4) — below and behind the head.
    backrest_horizontal_deg : float
        Backrest reading at which the backrest is horizontal; the seat may go below the floor
        only there (§7.4).
    resolution_mm, resolution_deg : float
        Smallest step of the translations and rotations (0.02 mm, 0.01°).
    has_roll_axis : bool
        True for a six-degree-of-freedom couch with a roll axis about the beam.
    """

    floor_y_mm: float = -1250.0
    seat_top_at_zero_mm: float = 500.0
    seat_top_range_mm: tuple[float, float] = (-50.0, 1250.0)
    x_range_mm: tuple[float, float] = (-250.0, 250.0)
    z_range_mm: tuple[float, float] = (-250.0, 250.0)
    rotation_range_deg: tuple[float, float] = (-180.0, 180.0)
    backrest_range_deg: tuple[float, float] = (-90.0, 15.0)
    roll_range_deg: tuple[float, float] = (-10.0, 10.0)
    backrest_pivot_mm: FloatArray = field(default_factory=lambda: np.array([0.0, -700.0, -150.0]))
    backrest_horizontal_deg: float = -90.0
    resolution_mm: float = 0.02
    resolution_deg: float = 0.01
    has_roll_axis: bool = False

    def __post_init__(self) -> None:
        pivot = as_array(self.backrest_pivot_mm, (3,), "backrest_pivot_mm").copy()
        pivot.setflags(write=False)
        object.__setattr__(self, "backrest_pivot_mm", pivot)
        for name in (
            "seat_top_range_mm",
            "x_range_mm",
            "z_range_mm",
            "rotation_range_deg",
            "backrest_range_deg",
            "roll_range_deg",
        ):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise InputError(
                    f"must be an increasing pair of finite numbers, got {lo, hi}", field=name
                )
            object.__setattr__(self, name, (lo, hi))
        if not (self.resolution_mm > 0 and self.resolution_deg > 0):
            raise InputError("resolutions must be positive", field="resolution")

    @property
    def y_range_mm(self) -> tuple[float, float]:
        """Travel of the ``y_mm`` axis implied by the seat-top range, mm."""
        lo, hi = self.seat_top_range_mm
        return (lo - self.seat_top_at_zero_mm, hi - self.seat_top_at_zero_mm)


def _backrest(phi: float, pivot: FloatArray) -> FloatArray:
    """``T(b)·Rx(φ)·T(−b)`` as a 4×4 matrix."""
    M = np.eye(4)
    R = rot_x(phi)
    M[:3, :3] = R
    M[:3, 3] = pivot - R @ pivot
    return M


def beam_from_patient(axes: ChairAxes, geometry: ChairGeometry) -> FloatArray:
    """Nominal pose of the patient support for the given axis readings.

    Parameters
    ----------
    axes : ChairAxes
        Axis readings (mm, degrees).
    geometry : ChairGeometry
        The chair.

    Returns
    -------
    (4, 4) ndarray of float64
        ``beam_from_patient``: maps homogeneous patient-frame points (mm) into the beam frame.
    """
    theta = math.radians(axes.rotation_deg)
    phi = math.radians(axes.backrest_deg)
    psi = math.radians(axes.roll_deg)
    base = np.eye(4)
    base[:3, :3] = rot_y(theta)
    base[:3, 3] = (axes.x_mm, axes.y_mm, axes.z_mm)
    roll = np.eye(4)
    roll[:3, :3] = rot_z(psi)
    return roll @ base @ _backrest(phi, geometry.backrest_pivot_mm)


@dataclass(frozen=True)
class AxesSolution:
    """Axes that realise a commanded motion (:func:`solve_axes`).

    Attributes
    ----------
    axes : ChairAxes
        Target axis readings, not yet quantised.
    dropped_roll_deg : float
        Rotation about the beam axis the chair could not produce, degrees: the realised pose is
        ``Rz(−dropped) ∘ (motion ∘ current)``.  Always 0 with a roll axis.
    """

    axes: ChairAxes
    dropped_roll_deg: float


def _wrap(angle: float) -> float:
    """Wrap radians into (−π, π]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def _zyx_branches(R: FloatArray) -> list[tuple[float, float, float]]:
    """Both decompositions ``R = Rz(ψ)·Ry(θ)·Rx(φ)`` as (θ, φ, ψ), radians."""
    cos_theta = math.hypot(R[2, 1], R[2, 2])
    theta = math.atan2(-R[2, 0], cos_theta)
    if cos_theta < 1e-9:
        # Gimbal lock (θ = ±90°): ψ and φ act about the same axis; put everything into φ.
        phi = math.atan2(R[0, 1], R[1, 1]) if R[2, 0] < 0 else math.atan2(-R[0, 1], R[1, 1])
        return [(theta, phi, 0.0)]
    phi = math.atan2(R[2, 1], R[2, 2])
    psi = math.atan2(R[1, 0], R[0, 0])
    other = (_wrap(math.pi - theta), _wrap(phi + math.pi), _wrap(psi + math.pi))
    return [(theta, phi, psi), other]


def _nearest_turn(angle: float, reference: float) -> float:
    """``angle + 2πk`` closest to ``reference`` (radians)."""
    return angle + 2.0 * math.pi * round((reference - angle) / (2.0 * math.pi))


def solve_axes(motion: PatientMotion, current: ChairAxes, geometry: ChairGeometry) -> AxesSolution:
    """Axes that move the support by ``motion`` from its pose at ``current`` (§8.4.4).

    The requested pose is ``motion ∘ beam_from_patient(current)`` (``motion`` acts in the beam
    system, translation first, Eq. 8.3-8.7).  Its rotation is split as ``Rz(ψ)·Ry(θ)·Rx(φ)``;
    of the two splits the one nearest the current axes is taken (on a five-axis chair, the one
    with the smaller dropped roll).

    Parameters
    ----------
    motion : PatientMotion
        The commanded motion; ``gamma`` must be 0 on a chair without a roll axis.
    current : ChairAxes
        The present axis readings.
    geometry : ChairGeometry
        The chair.

    Returns
    -------
    AxesSolution
        Target axes (check them with :func:`check_limits`) and the dropped roll.

    Raises
    ------
    InputError
        ``motion.gamma`` is not 0 and the chair has no roll axis.
    """
    if motion.gamma != 0.0 and not geometry.has_roll_axis:
        raise InputError(
            "this chair has no roll axis: a rotation about the beam axis cannot be executed",
            field="gamma",
        )
    desired = motion.as_matrix() @ beam_from_patient(current, geometry)
    R = desired[:3, :3]
    t = desired[:3, 3]
    theta_now = math.radians(current.rotation_deg)
    phi_now = math.radians(current.backrest_deg)
    psi_now = math.radians(current.roll_deg)
    best: tuple[float, tuple[float, float, float]] | None = None
    for theta, phi, psi in _zyx_branches(R):
        theta = _nearest_turn(theta, theta_now)
        if geometry.has_roll_axis:
            cost = abs(theta - theta_now) + abs(_wrap(phi - phi_now)) + abs(_wrap(psi - psi_now))
        else:
            cost = 1e3 * abs(psi) + abs(theta - theta_now) + abs(_wrap(phi - phi_now))
        if best is None or cost < best[0]:
            best = (cost, (theta, phi, psi))
    assert best is not None
    theta, phi, psi = best[1]
    # The roll is realised (couch) or dropped (chair); either way undo it before solving for
    # the base translation: Rz(−ψ)·desired = T(p)·Ry(θ)·T(b)·Rx(φ)·T(−b).
    t_unrolled = rot_z(-psi) @ t
    b = geometry.backrest_pivot_mm
    p = t_unrolled - rot_y(theta) @ (b - rot_x(phi) @ b)
    axes = ChairAxes(
        x_mm=float(p[0]),
        y_mm=float(p[1]),
        z_mm=float(p[2]),
        rotation_deg=math.degrees(theta),
        backrest_deg=math.degrees(phi),
        roll_deg=math.degrees(psi) if geometry.has_roll_axis else 0.0,
    )
    dropped = 0.0 if geometry.has_roll_axis else math.degrees(psi)
    return AxesSolution(axes=axes, dropped_roll_deg=dropped)


def quantise(axes: ChairAxes, geometry: ChairGeometry) -> ChairAxes:
    """Round the axes to the chair's resolution (0.02 mm, 0.01°)."""

    def q(value: float, step: float) -> float:
        return round(round(value / step) * step, 6)

    return ChairAxes(
        x_mm=q(axes.x_mm, geometry.resolution_mm),
        y_mm=q(axes.y_mm, geometry.resolution_mm),
        z_mm=q(axes.z_mm, geometry.resolution_mm),
        rotation_deg=q(axes.rotation_deg, geometry.resolution_deg),
        backrest_deg=q(axes.backrest_deg, geometry.resolution_deg),
        roll_deg=q(axes.roll_deg, geometry.resolution_deg),
    )


def check_limits(axes: ChairAxes, geometry: ChairGeometry) -> tuple[str, ...]:
    """Every travel-limit violation of ``axes``, as readable sentences (empty when reachable).

    Besides the per-axis ranges, the seat may go below the floor only with the backrest
    horizontal (§7.4).
    """
    problems: list[str] = []
    ranges = {
        "x_mm": geometry.x_range_mm,
        "y_mm": geometry.y_range_mm,
        "z_mm": geometry.z_range_mm,
        "rotation_deg": geometry.rotation_range_deg,
        "backrest_deg": geometry.backrest_range_deg,
        "roll_deg": geometry.roll_range_deg if geometry.has_roll_axis else (0.0, 0.0),
    }
    for name, (lo, hi) in ranges.items():
        value = getattr(axes, name)
        if name == "roll_deg" and not geometry.has_roll_axis:
            if value != 0.0:
                problems.append(f"roll_deg={value:.2f}: this chair has no roll axis")
            continue
        if not lo - 1e-9 <= value <= hi + 1e-9:
            problems.append(f"{name}={value:.2f} outside [{lo:.2f}, {hi:.2f}]")
    seat_top = geometry.seat_top_at_zero_mm + axes.y_mm
    horizontal = abs(axes.backrest_deg - geometry.backrest_horizontal_deg) <= 0.5
    if seat_top < 0.0 and not horizontal:
        problems.append(
            f"seat top {seat_top:.1f} mm is below the floor but the backrest is not horizontal"
        )
    return tuple(problems)


def pose_error(actual: FloatArray, wanted: FloatArray) -> tuple[float, float]:
    """Size of the rigid difference ``actual · wanted⁻¹`` between two 4×4 poses.

    Returns
    -------
    (float, float)
        Displacement of the isocentre, mm, and rotation angle, degrees.
    """
    A = as_array(actual, (4, 4), "actual")
    W = as_array(wanted, (4, 4), "wanted")
    E = A @ np.linalg.inv(W)
    cos_angle = np.clip((np.trace(E[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.linalg.norm(E[:3, 3])), math.degrees(math.acos(cos_angle))


@dataclass(frozen=True)
class LoadDeformation:
    """Deviation of the true support pose from the nominal one under a seated patient (§7.4).

    The deviation is a small rigid motion, in the beam frame, that depends smoothly on the axis
    readings: a constant sag plus sinusoids of each axis with random amplitude and phase (one
    draw per chair, from a seeded generator), scaled by ``load_kg / 70``.  Translation errors
    stay within ±0.5 mm per component and the yaw error about the chair's vertical axis within
    ±0.5°.  A first move of some ten millimetres and degrees changes the error by a few tenths,
    a corrective move of a fraction of a millimetre by a few micrometres, so the corrective move
    lands much closer (§8.4.5).

    Use :meth:`draw` to create one.
    """

    load_kg: float
    sag_mm: FloatArray  # (3,) constant translation at 70 kg
    yaw_bias_deg: float
    translation_amplitude_mm: FloatArray  # (5, 3): axis j → beam X, Y, Z component
    translation_phase: FloatArray  # (5, 3) radians
    yaw_amplitude_deg: FloatArray  # (5,)
    tilt_amplitude_deg: FloatArray  # (5, 2): about beam X and Z
    rotation_phase: FloatArray  # (5, 3) radians

    # Periods of the sinusoids: 150 mm of translation, 30° of rotation.
    _PERIODS = (150.0, 150.0, 150.0, 30.0, 30.0)

    @classmethod
    def draw(cls, rng: np.random.Generator, load_kg: float = 70.0) -> LoadDeformation:
        """Draw one chair's deformation from ``rng`` (deterministic for a seeded generator).

        Parameters
        ----------
        rng : numpy.random.Generator
            The generator (e.g. ``np.random.default_rng(seed)``).
        load_kg : float
            Patient mass, kg; 0 gives a rigid chair.
        """
        if not (math.isfinite(load_kg) and 0.0 <= load_kg <= 250.0):
            raise InputError(f"must be within 0..250 kg, got {load_kg}", field="load_kg")
        sag = np.array(
            [rng.uniform(-0.05, 0.05), rng.uniform(-0.15, -0.05), rng.uniform(-0.05, 0.05)]
        )
        return cls(
            load_kg=float(load_kg),
            sag_mm=sag,
            yaw_bias_deg=float(rng.uniform(-0.1, 0.1)),
            translation_amplitude_mm=rng.uniform(0.02, 0.07, size=(5, 3)),
            translation_phase=rng.uniform(0.0, 2.0 * math.pi, size=(5, 3)),
            yaw_amplitude_deg=rng.uniform(0.02, 0.08, size=5),
            tilt_amplitude_deg=rng.uniform(0.0, 0.01, size=(5, 2)),
            rotation_phase=rng.uniform(0.0, 2.0 * math.pi, size=(5, 3)),
        )

    def _waves(self, axes: ChairAxes) -> FloatArray:
        q = np.array(axes.as_tuple()[:5])
        return 2.0 * math.pi * q / np.array(self._PERIODS)

    def perturbation(self, axes: ChairAxes) -> FloatArray:
        """``true_from_nominal`` (4×4, beam frame) at the given axis readings.

        The true pose is ``perturbation(axes) @ beam_from_patient(axes, geometry)``; the rotation
        part turns about the chair's vertical axis at ``(x_mm, ·, z_mm)``.
        """
        scale = self.load_kg / 70.0
        w = self._waves(axes)[:, None]
        d = self.sag_mm + np.sum(
            self.translation_amplitude_mm * np.sin(w + self.translation_phase), axis=0
        )
        yaw = self.yaw_bias_deg + float(
            np.sum(self.yaw_amplitude_deg * np.sin(w[:, 0] + self.rotation_phase[:, 0]))
        )
        tilt = np.sum(self.tilt_amplitude_deg * np.sin(w + self.rotation_phase[:, 1:]), axis=0)
        R = (
            rot_y(math.radians(scale * yaw))
            @ rot_x(math.radians(scale * tilt[0]))
            @ rot_z(math.radians(scale * tilt[1]))
        )
        centre = np.array([axes.x_mm, 0.0, axes.z_mm])
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = centre - R @ centre + scale * d
        return M
