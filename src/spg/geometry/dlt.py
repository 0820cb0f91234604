"""The direct linear transformation (DLT) camera (Eq. 2.50-2.51); its calibration is in
:mod:`spg.geometry.dlt_calibration` (§2.3, §8.1.5).

The DLT relates object points ``X, Y, Z`` (mm) to image points ``x, y`` (image mm) by 11
parameters ``b11 … b33``::

    x + Δx = (b11·X + b12·Y + b13·Z + b14) / (b31·X + b32·Y + b33·Z + 1)      (Eq. 2.50)
    y + Δy = (b21·X + b22·Y + b23·Z + b24) / (b31·X + b32·Y + b33·Z + 1)      (Eq. 2.51)

i.e. a 3×4 projective matrix ``P`` with ``b34 = 1`` acting on the *corrected* image coordinates.
The corrections ``Δ`` are Brown's lens distortion (Eq. 2.45, :mod:`spg.geometry.distortion`)
evaluated at the observed coordinates reduced to the principal point implied by the DLT::

    xp = (b11·b31 + b12·b32 + b13·b33) / (b31² + b32² + b33²)
    yp = (b21·b31 + b22·b32 + b23·b33) / (b31² + b32² + b33²)

Interior and exterior orientation follow from ``P = λ·K·[R | −R·C]`` with::

    K = [[c, c·skew, xp], [0, c·aspect, yp], [0, 0, 1]]

in the sign convention of :mod:`spg.geometry.camera` (``c < 0``, the camera looking along −z').
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.choices import DistortionModel
from spg.geometry.distortion import BrownDistortion
from spg.geometry.pixel import PixelGeometry
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "B_NAMES",
    "DLTCamera",
    "DLTDecomposition",
    "DistortionModel",
    "b_of",
    "projection_from_b",
]

#: The DLT parameter names in the order of the parameter vector ``b``.
B_NAMES = ("b11", "b12", "b13", "b14", "b21", "b22", "b23", "b24", "b31", "b32", "b33")


def projection_from_b(b: FloatArray) -> FloatArray:
    """The ``(3, 4)`` matrix ``P`` of the 11 DLT parameters (``b34 = 1``)."""
    return np.array(
        [
            [b[0], b[1], b[2], b[3]],
            [b[4], b[5], b[6], b[7]],
            [b[8], b[9], b[10], 1.0],
        ]
    )


def b_of(P: FloatArray) -> FloatArray:
    """The 11 parameters of a ``(3, 4)`` matrix already normalised to ``P34 = 1``."""
    return np.concatenate([P[0], P[1], P[2, :3]])


@dataclass(frozen=True)
class DLTDecomposition:
    """Interior and exterior orientation implied by a DLT.

    Attributes
    ----------
    camera : Camera
        Principal distance ``c`` (mm, negative), principal point ``xp, yp`` (image mm), the DLT's
        distortion and pixel raster, and the exterior orientation ``Xc, Yc, Zc`` (mm) and
        ``ω, κ, φ`` (radians).  A collinearity camera has ``aspect = 1`` and ``skew = 0``; with
        other values its :meth:`~spg.geometry.camera.Camera.project` approximates the DLT.
    aspect : float
        Ratio of the principal distances in y and x (1 for square image mm).
    skew : float
        Shear of the image axes: ``K12 = c·skew`` (0 for perpendicular axes).
    """

    camera: Camera
    aspect: float
    skew: float


@dataclass(frozen=True, eq=False)
class DLTCamera:
    """A DLT-calibrated camera (Eq. 2.50-2.51), a :class:`~spg.geometry.camera.ProjectiveCamera`.

    Parameters
    ----------
    b : (11,) array_like
        ``b11 … b33`` in the order of :data:`B_NAMES`; object mm to image mm.
    distortion : BrownDistortion, optional
        Corrections Δ (Eq. 2.45) about the principal point implied by ``b``.
    pixel : PixelGeometry, optional
        The raster mapping image mm to pixels (Eq. 2.52-2.53).

    Raises
    ------
    InputError
        When ``b`` is not 11 finite numbers or does not describe a perspective camera
        (``b31 = b32 = b33 = 0`` or a singular left 3×3 block).

    Notes
    -----
    Instances compare by identity (``eq=False``): they hold arrays.
    """

    b: FloatArray
    distortion: BrownDistortion | None = None
    pixel: PixelGeometry | None = None
    _P: FloatArray = field(init=False, repr=False)
    _pp: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b = as_array(self.b, (11,), "b").copy()
        P = projection_from_b(b)
        M = P[:, :3]
        n3 = float(M[2] @ M[2])
        scale = float(np.abs(M).max())
        if n3 == 0.0 or abs(float(np.linalg.det(M))) <= 1e-12 * scale**2 * np.sqrt(n3):
            raise InputError(
                "these parameters do not describe a perspective camera "
                "(b31 = b32 = b33 = 0 or a singular 3×3 block)",
                field="b",
            )
        pp = np.array([M[0] @ M[2], M[1] @ M[2]]) / n3
        for a in (b, P, pp):
            a.setflags(write=False)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "_P", P)
        object.__setattr__(self, "_pp", pp)
        if self.distortion is not None and self.distortion.is_zero:
            object.__setattr__(self, "distortion", None)

    # --- construction --------------------------------------------------------------------

    @classmethod
    def from_camera(cls, camera: Camera) -> DLTCamera:
        """The DLT of a collinearity camera, with its lens distortion and pixel raster."""
        return cls(camera.dlt_parameters(), camera.interior.distortion, camera.pixel)

    @classmethod
    def from_projection_matrix(
        cls,
        P: ArrayLike,
        distortion: BrownDistortion | None = None,
        pixel: PixelGeometry | None = None,
    ) -> DLTCamera:
        """From any ``(3, 4)`` projective matrix, normalised here to ``P34 = 1``.

        Raises
        ------
        DegenerateGeometry
            When ``P34 ≈ 0``: the object origin lies in the camera's principal plane and the
            DLT's normalisation is impossible.
        """
        P_ = as_array(P, (3, 4), "P")
        if abs(P_[2, 3]) <= 1e-12 * float(np.abs(P_).max()):
            raise DegenerateGeometry(
                "the object origin lies in the camera's principal plane: b34 cannot be 1"
            )
        P_ = P_ / P_[2, 3]
        return cls(np.concatenate([P_[0], P_[1], P_[2, :3]]), distortion, pixel)

    # --- the ProjectiveCamera protocol --------------------------------------------------

    @property
    def projection_matrix(self) -> FloatArray:
        """``(3, 4)`` P with ``P34 = b34 = 1`` (read-only)."""
        return self._P

    @property
    def principal_point(self) -> FloatArray:
        """``(2,)`` principal point ``(xp, yp)`` implied by the DLT, image mm."""
        return self._pp

    def undistort(self, image_mm: FloatArray) -> FloatArray:
        """``(N, 2)`` observed image mm → corrected ``x + Δ(x − xp)`` (Eq. 2.50-2.51)."""
        xy = as_array(image_mm, (None, 2), "image_mm")
        if self.distortion is None:
            return xy.copy()
        return xy + self.distortion.correction(xy - self._pp)

    def project(self, points: FloatArray) -> FloatArray:
        """``(N, 3)`` object mm → ``(N, 2)`` observed image mm (Eq. 2.50-2.51, distortion applied).

        Points in the camera's vanishing plane (denominator 0) give non-finite coordinates.
        """
        ideal = self.project_ideal(points)
        if self.distortion is None:
            return ideal
        return self.distortion.distort(ideal - self._pp) + self._pp

    def project_ideal(self, points: FloatArray) -> FloatArray:
        """``(N, 3)`` object mm → ``(N, 2)`` corrected (distortion-free) image mm."""
        p = as_array(points, (None, 3), "points")
        P = self._P
        u = p @ P[:, :3].T + P[:, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            return u[:, :2] / u[:, 2:3]

    def project_pixel(self, points: FloatArray) -> FloatArray:
        """``(N, 3)`` object mm → ``(N, 2)`` pixel ``(column, row)``."""
        if self.pixel is None:
            raise InputError("this camera has no pixel geometry", field="pixel")
        return self.pixel.to_pixel(self.project(points))

    # --- parameters ------------------------------------------------------------------------

    def parameters(self, model: DistortionModel | None = None) -> dict[str, float]:
        """``{b11: …, …, b33: …}`` plus the distortion coefficients of ``model``.

        Without ``model`` every non-zero coefficient of :attr:`distortion` is included.
        """
        out = {name: float(v) for name, v in zip(B_NAMES, self.b, strict=True)}
        d = self.distortion or BrownDistortion()
        names = (
            model.names
            if model is not None
            else tuple(n for n in BrownDistortion.NAMES if getattr(d, n) != 0.0)
        )
        out.update({n: float(getattr(d, n)) for n in names})
        return out

    # --- decomposition -------------------------------------------------------------------

    def decompose(self) -> DLTDecomposition:
        """Interior (xp, yp, c, aspect, skew) and exterior (Xc, Yc, Zc, ω, κ, φ) orientation.

        Solves ``M = λ·K·R`` for the left 3×3 block ``M`` of ``P`` in closed form (an RQ
        decomposition): ``r3 = m3/λ`` with ``|λ| = |m3|``, ``xp = m1·m3/|m3|²``,
        ``yp = m2·m3/|m3|²``, then ``r2`` and ``r1`` by Gram-Schmidt.  Of the four sign choices
        that reproduce ``P`` exactly, the one with ``c < 0`` (camera looking along −z', see
        :mod:`spg.geometry.camera`), ``aspect > 0`` and a proper rotation (det R = +1) is
        returned.  The perspective centre is ``C = −M⁻¹·p4``.

        Returns
        -------
        DLTDecomposition
        """
        P = self._P
        M, p4 = P[:, :3], P[:, 3]
        m1, m2, m3 = M
        norm3 = float(np.linalg.norm(m3))
        xp, yp = self._pp
        for sign in (1.0, -1.0):
            lam = sign * norm3
            r3 = m3 / lam
            u2 = m2 / lam - yp * r3  # = c·aspect·r2
            u1 = m1 / lam - xp * r3  # = c·r1 + c·skew·r2
            c_aspect = -float(np.linalg.norm(u2))  # c < 0 and aspect > 0
            r2 = u2 / c_aspect
            c_skew = float(u1 @ r2)
            w1 = u1 - c_skew * r2
            c = -float(np.linalg.norm(w1))
            r1 = w1 / c
            R = np.vstack([r1, r2, r3])
            if np.linalg.det(R) > 0:
                break
        centre = -np.linalg.solve(M, p4)
        exterior = Exterior.from_matrix(np.asarray(centre, dtype=np.float64), R)
        interior = Interior(c=c, xp=float(xp), yp=float(yp), distortion=self.distortion)
        return DLTDecomposition(
            camera=Camera(interior, exterior, self.pixel),
            aspect=c_aspect / c,
            skew=c_skew / c,
        )
