"""The collinearity camera (Eq. 2.1-2.19, 2.48-2.49) shared by calibration, the bundle adjustment
and the image synthesizer.

A camera is its interior orientation (signed principal distance ``c``, principal point
``xp, yp`` and optional lens distortion) and its exterior orientation (perspective centre
``Xc, Yc, Zc`` and angles ``ω, κ, φ`` with ``R = Rx(ω)·Ry(κ)·Rz(φ)``).  ``R`` maps object-space
differences into the camera's intermediate system (Eq. 2.1); an object point projects to::

    x = xp + c·R1/R3 − Δx,   y = yp + c·R2/R3 − Δy      (Eq. 2.11-2.12, 2.48-2.49)

Sign convention: the image is a positive in front of the perspective centre and the camera looks
along its −z' axis, so ``c`` is *negative* for a real camera (as in the thesis' bundle example,
c = −206.265 mm) and points in front of the camera have ``R3 < 0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.distortion import BrownDistortion
from spg.geometry.pixel import PixelGeometry
from spg.geometry.rotation import angles_from_matrix, matrix_from_angles
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "Camera",
    "Exterior",
    "Interior",
    "ProjectiveCamera",
    "camera_centre",
    "finite_projection",
]


@runtime_checkable
class ProjectiveCamera(Protocol):
    """What intersection and monitoring need of any calibrated camera (DLT or collinearity).

    The camera's model is ``undistort(x_observed) ≅ P · [X, Y, Z, 1]ᵀ`` (homogeneous, image mm):
    a 3×4 projective matrix on the distortion-corrected observation (Eq. 2.48-2.51).
    """

    @property
    def projection_matrix(self) -> FloatArray:
        """``(3, 4)`` matrix P mapping homogeneous object mm to homogeneous ideal image mm."""
        ...

    def undistort(self, image_mm: FloatArray) -> FloatArray:
        """``(N, 2)`` observed image mm → ideal (distortion-corrected) image mm."""
        ...

    def project(self, points: FloatArray) -> FloatArray:
        """``(N, 3)`` object mm → ``(N, 2)`` observed image mm (distortion applied)."""
        ...


@dataclass(frozen=True)
class Interior:
    """Interior orientation.

    Parameters
    ----------
    c : float
        Signed principal distance, mm (negative: see the module notes).
    xp, yp : float
        Principal point in image mm.
    distortion : BrownDistortion, optional
        Lens distortion (Eq. 2.45); ``None`` for an ideal lens.
    """

    c: float
    xp: float = 0.0
    yp: float = 0.0
    distortion: BrownDistortion | None = None

    def __post_init__(self) -> None:
        if not np.isfinite(self.c) or self.c == 0.0:
            raise InputError(
                f"principal distance must be finite and non-zero, got {self.c}", field="c"
            )


@dataclass(frozen=True)
class Exterior:
    """Exterior orientation: perspective centre (mm) and angles (radians), Eq. 2.1-2.6."""

    Xc: float
    Yc: float
    Zc: float
    omega: float
    kappa: float
    phi: float
    _R: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        R = matrix_from_angles(self.omega, self.kappa, self.phi)
        R.setflags(write=False)
        object.__setattr__(self, "_R", R)

    @classmethod
    def from_matrix(cls, centre: FloatArray, R: FloatArray) -> Exterior:
        """Build from a perspective centre ``(3,)`` mm and a rotation matrix ``(3, 3)``."""
        c = as_array(centre, (3,), "centre")
        omega, kappa, phi = angles_from_matrix(R)
        return cls(float(c[0]), float(c[1]), float(c[2]), omega, kappa, phi)

    @classmethod
    def look_at(
        cls, centre: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 1.0, 0.0)
    ) -> Exterior:
        """A camera at ``centre`` looking at ``target`` with image +y towards ``up`` (mm)."""
        c = as_array(centre, (3,), "centre")
        t = as_array(target, (3,), "target")
        u = as_array(up, (3,), "up")
        d = t - c
        n = np.linalg.norm(d)
        if n == 0:
            raise DegenerateGeometry("camera centre and target coincide")
        d = d / n
        y_axis = u - (u @ d) * d
        if np.linalg.norm(y_axis) < 1e-9:
            raise DegenerateGeometry("the up vector is parallel to the viewing direction")
        y_axis /= np.linalg.norm(y_axis)
        z_axis = -d  # the camera looks along −z'
        x_axis = np.cross(y_axis, z_axis)
        return cls.from_matrix(c, np.vstack([x_axis, y_axis, z_axis]))

    @property
    def centre(self) -> FloatArray:
        """Perspective centre ``(3,)`` mm."""
        return np.array([self.Xc, self.Yc, self.Zc])

    @property
    def rotation(self) -> FloatArray:
        """``R = Rx(ω)·Ry(κ)·Rz(φ)``, (3, 3)."""
        return self._R


@dataclass(frozen=True)
class Camera:
    """A calibrated collinearity camera, optionally with its pixel raster.

    Parameters
    ----------
    interior : Interior
    exterior : Exterior
    pixel : PixelGeometry, optional
        The raster that maps image mm to pixels (Eq. 2.52-2.53).
    """

    interior: Interior
    exterior: Exterior
    pixel: PixelGeometry | None = None

    def camera_frame(self, points: FloatArray) -> FloatArray:
        """``(N, 3)`` intermediate coordinates ``(R1, R2, R3)`` of object points (Eq. 2.13-2.15)."""
        p = as_array(points, (None, 3), "points")
        return (p - self.exterior.centre) @ self.exterior.rotation.T

    def in_front(self, points: FloatArray) -> np.ndarray:
        """Boolean ``(N,)``: points in front of the camera (``R3·c > 0``)."""
        return self.camera_frame(points)[:, 2] * self.interior.c > 0

    def project(self, points: FloatArray) -> FloatArray:
        """Project ``(N, 3)`` object points (mm) to ``(N, 2)`` observed image mm (Eq. 2.48-2.49).

        Points behind the camera project through the perspective centre like any other; check
        :meth:`in_front` where that matters.
        """
        q = self.camera_frame(points)
        with np.errstate(divide="ignore", invalid="ignore"):
            ideal = self.interior.c * q[:, :2] / q[:, 2:3]
        d = self.interior.distortion
        if d is not None and not d.is_zero:
            ideal = d.distort(ideal)
        return ideal + np.array([self.interior.xp, self.interior.yp])

    def project_pixel(self, points: FloatArray) -> FloatArray:
        """Project ``(N, 3)`` object points to ``(N, 2)`` pixel ``(column, row)``."""
        if self.pixel is None:
            raise InputError("this camera has no pixel geometry", field="pixel")
        return self.pixel.to_pixel(self.project(points))

    @property
    def projection_matrix(self) -> FloatArray:
        """``(3, 4)`` ``P = K·[R | −R·Xc]`` with ``K = [[c, 0, xp], [0, c, yp], [0, 0, 1]]``."""
        K = np.array(
            [
                [self.interior.c, 0.0, self.interior.xp],
                [0.0, self.interior.c, self.interior.yp],
                [0.0, 0.0, 1.0],
            ]
        )
        R = self.exterior.rotation
        return K @ np.hstack([R, -(R @ self.exterior.centre)[:, None]])

    def undistort(self, image_mm: FloatArray) -> FloatArray:
        """``(N, 2)`` observed image mm → ideal image mm (Eq. 2.48-2.49)."""
        xy = as_array(image_mm, (None, 2), "image_mm")
        d = self.interior.distortion
        if d is None or d.is_zero:
            return xy.copy()
        pp = np.array([self.interior.xp, self.interior.yp])
        return d.undistort(xy - pp) + pp

    def dlt_parameters(self) -> FloatArray:
        """The 11 DLT parameters ``b11 … b33`` (Eq. 2.50-2.51) of this camera's ideal projection.

        Lens distortion is not part of the linear model and is ignored here.

        Raises
        ------
        DegenerateGeometry
            When the object-space origin lies in the camera's principal plane, where the DLT's
            normalisation ``b34 = 1`` is impossible.
        """
        P = self.projection_matrix
        if abs(P[2, 3]) < 1e-12 * np.abs(P).max():
            raise DegenerateGeometry(
                "the object origin lies in the camera's principal plane: b34 cannot be 1"
            )
        P = P / P[2, 3]
        return np.concatenate([P[0], P[1], P[2, :3]])


def finite_projection(P: ArrayLike, name: str = "P") -> FloatArray:
    """``P`` as a (3, 4) float array, checked to be a finite camera (``P[:, :3]`` regular).

    Raises
    ------
    DegenerateGeometry
        When the left 3×3 block is singular (a camera at infinity).
    """
    M = as_array(P, (3, 4), name)
    if np.linalg.matrix_rank(M[:, :3], tol=1e-12 * float(np.abs(M).max())) < 3:
        raise DegenerateGeometry(f"{name}: the left 3×3 block is singular (not a finite camera)")
    return M


def camera_centre(P: ArrayLike) -> FloatArray:
    """Perspective centre of a finite projective camera.

    Parameters
    ----------
    P : (3, 4) array_like
        Projection matrix on ideal image mm (object mm → homogeneous image mm).

    Returns
    -------
    (3,) ndarray of float64
        The centre ``C = −M⁻¹·p₄`` in object mm (the right null vector of ``P``).

    Raises
    ------
    DegenerateGeometry
        When ``M = P[:, :3]`` is singular (a camera at infinity).
    """
    M = finite_projection(P)
    return np.asarray(-np.linalg.solve(M[:, :3], M[:, 3]), dtype=np.float64)
