"""El-Hakim's additional parameters for CCD images (Eq. 2.47).

The corrections are functions of the *observed* reduced coordinates ``x̄ = x − xp``,
``ȳ = y − yp`` and are added to them, as every correction in the thesis (Eq. 2.48-2.49)::

    Δx = x̄·(a4 r² + a5 r cos 2λ + a6 r sin 2λ) + a7 ȳ
    Δy = ȳ·(a1 + a2 cos λ + a3 sin λ + a4 r² + a5 r cos 2λ + a6 r sin 2λ)        (Eq. 2.47)

with ``r² = x̄² + ȳ²`` and ``tan λ = ȳ/x̄``.  a4 is the single radial term, a1 an affine scale of
the y axis, a7 the non-perpendicularity (shear) of the image axes, and a2, a3, a5, a6 harmonic
terms for other systematic errors.  In Cartesian form ``r cos 2λ = (x̄² − ȳ²)/r``,
``r sin 2λ = 2x̄ȳ/r``, ``cos λ = x̄/r`` and ``sin λ = ȳ/r``; at ``r = 0`` (the principal point
itself) λ is taken as 0, where every term but the bounded ``ȳ·a2`` vanishes anyway.

Units: x̄, ȳ in mm; a1, a2, a3, a7 dimensionless, a5 and a6 in mm⁻¹, a4 in mm⁻².

The functions here are vectorised over points with one coefficient row per point (so that one
call serves all the cameras of a bundle adjustment); :class:`ElHakimDistortion` wraps them for
one camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spg.geometry.newton import invert_corrections
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "EL_HAKIM_NAMES",
    "ElHakimDistortion",
    "el_hakim_correction",
    "el_hakim_jacobians",
]

#: The coefficient names in the order of the coefficient vector.
EL_HAKIM_NAMES = ("a1", "a2", "a3", "a4", "a5", "a6", "a7")

# Below this radius (mm) λ is taken as 0 and the 1/r factors are evaluated at this radius, so
# that values and derivatives stay finite at the principal point.
_R_MIN = 1e-12


def _terms(xy: FloatArray) -> tuple[FloatArray, ...]:
    """Common sub-expressions: x, y, r, r², cos λ, sin λ, r·cos 2λ, r·sin 2λ."""
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    r = np.sqrt(r2)
    small = r < _R_MIN
    rs = np.where(small, _R_MIN, r)
    cos_l = np.where(small, 1.0, x / rs)
    sin_l = np.where(small, 0.0, y / rs)
    return x, y, rs, r2, cos_l, sin_l, (x * x - y * y) / rs, 2.0 * x * y / rs


def el_hakim_correction(reduced: FloatArray, a: FloatArray) -> FloatArray:
    """Δ of Eq. 2.47 at ``(N, 2)`` observed reduced coordinates (mm).

    Parameters
    ----------
    reduced : (N, 2) array_like
        ``(x̄, ȳ)`` in mm.
    a : (7,) or (N, 7) array_like
        ``a1 … a7``, one row per point or one row for all.

    Returns
    -------
    (N, 2) ndarray of float64
        ``(Δx, Δy)`` in mm.
    """
    xy = as_array(reduced, (None, 2), "reduced")
    coef = np.broadcast_to(np.asarray(a, dtype=np.float64), (xy.shape[0], 7))
    x, y, _, r2, cos_l, sin_l, rc2, rs2 = _terms(xy)
    a1, a2, a3, a4, a5, a6, a7 = coef.T
    h = a4 * r2 + a5 * rc2 + a6 * rs2
    dx = x * h + a7 * y
    dy = y * (a1 + a2 * cos_l + a3 * sin_l + h)
    return np.column_stack([dx, dy])


def el_hakim_jacobians(reduced: FloatArray, a: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Derivatives of Δ (Eq. 2.47) with respect to the coefficients and to the coordinates.

    Parameters
    ----------
    reduced : (N, 2) array_like
        ``(x̄, ȳ)`` in mm.
    a : (7,) or (N, 7) array_like
        ``a1 … a7``.

    Returns
    -------
    d_coef : (N, 2, 7) ndarray of float64
        ``∂(Δx, Δy)/∂(a1 … a7)``.
    d_xy : (N, 2, 2) ndarray of float64
        ``∂(Δx, Δy)/∂(x̄, ȳ)``.
    """
    xy = as_array(reduced, (None, 2), "reduced")
    n = xy.shape[0]
    coef = np.broadcast_to(np.asarray(a, dtype=np.float64), (n, 7))
    x, y, r, r2, cos_l, sin_l, rc2, rs2 = _terms(xy)
    a1, a2, a3, a4, a5, a6, a7 = coef.T

    d_coef = np.zeros((n, 2, 7))
    d_coef[:, 0, 3] = x * r2
    d_coef[:, 0, 4] = x * rc2
    d_coef[:, 0, 5] = x * rs2
    d_coef[:, 0, 6] = y
    d_coef[:, 1, 0] = y
    d_coef[:, 1, 1] = y * cos_l
    d_coef[:, 1, 2] = y * sin_l
    d_coef[:, 1, 3] = y * r2
    d_coef[:, 1, 4] = y * rc2
    d_coef[:, 1, 5] = y * rs2

    r3 = r**3
    # Partial derivatives of the harmonic terms.
    drc2_dx = 2 * x / r - (x * x - y * y) * x / r3
    drc2_dy = -2 * y / r - (x * x - y * y) * y / r3
    drs2_dx = 2 * y / r - 2 * x * y * x / r3
    drs2_dy = 2 * x / r - 2 * x * y * y / r3
    dcos_dx, dcos_dy = y * y / r3, -x * y / r3
    dsin_dx, dsin_dy = -x * y / r3, x * x / r3
    h = a4 * r2 + a5 * rc2 + a6 * rs2
    dh_dx = 2 * a4 * x + a5 * drc2_dx + a6 * drs2_dx
    dh_dy = 2 * a4 * y + a5 * drc2_dy + a6 * drs2_dy
    t = a1 + a2 * cos_l + a3 * sin_l + h

    d_xy = np.empty((n, 2, 2))
    d_xy[:, 0, 0] = h + x * dh_dx
    d_xy[:, 0, 1] = x * dh_dy + a7
    d_xy[:, 1, 0] = y * (a2 * dcos_dx + a3 * dsin_dx + dh_dx)
    d_xy[:, 1, 1] = t + y * (a2 * dcos_dy + a3 * dsin_dy + dh_dy)
    return d_coef, d_xy


@dataclass(frozen=True)
class ElHakimDistortion:
    """El-Hakim's seven additional parameters of one camera (Eq. 2.47)."""

    a1: float = 0.0
    a2: float = 0.0
    a3: float = 0.0
    a4: float = 0.0
    a5: float = 0.0
    a6: float = 0.0
    a7: float = 0.0

    NAMES = EL_HAKIM_NAMES

    def as_array(self) -> FloatArray:
        """``(7,)`` array ``[a1, …, a7]``."""
        return np.array([getattr(self, n) for n in EL_HAKIM_NAMES])

    @property
    def is_zero(self) -> bool:
        """True when every coefficient is zero."""
        return not np.any(self.as_array())

    def correction(self, reduced: FloatArray) -> FloatArray:
        """Δ at ``(N, 2)`` observed reduced coordinates, mm (Eq. 2.47)."""
        return el_hakim_correction(reduced, self.as_array())

    def undistort(self, observed_reduced: FloatArray) -> FloatArray:
        """Ideal reduced coordinates ``x̄ + Δ(x̄)`` from observed ones, ``(N, 2)`` mm."""
        xy = as_array(observed_reduced, (None, 2), "observed_reduced")
        return xy + self.correction(xy)

    def distort(
        self, ideal_reduced: FloatArray, *, tol: float = 1e-12, max_iter: int = 50
    ) -> FloatArray:
        """Observed reduced coordinates whose corrected value is ``ideal_reduced``, (N, 2) mm.

        Newton's method on ``x̄ + Δ(x̄) = ideal`` (the shear and y-scale terms make the
        fixed-point iteration of the radial models converge slowly).

        Raises
        ------
        ConvergenceError
            When the iteration does not reach ``tol`` mm in ``max_iter`` steps.
        """
        ideal = as_array(ideal_reduced, (None, 2), "ideal_reduced")
        if self.is_zero:
            return ideal.copy()
        a = self.as_array()
        eye = np.eye(2)

        def residual_and_jacobian(xy: FloatArray) -> tuple[FloatArray, FloatArray]:
            _, d_xy = el_hakim_jacobians(xy, a)
            return xy + el_hakim_correction(xy, a) - ideal, d_xy + eye

        return invert_corrections(
            ideal.copy(),
            residual_and_jacobian,
            tol=tol,
            max_iter=max_iter,
            failure=(
                "El-Hakim corrections could not be inverted: the model is too strong for the image"
            ),
        )
