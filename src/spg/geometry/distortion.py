"""Lens distortion as corrections to observed image coordinates (Eq. 2.45-2.46, 2.48-2.49).

The photogrammetric ("backward") convention of the thesis: the correction ``Δ`` is a function of
the *observed* reduced coordinates ``x̄ = x − xp``, ``ȳ = y − yp`` and is added to them to obtain
the ideal perspective image::

    x − xp + Δx = c·R1/R3,     y − yp + Δy = c·R2/R3        (Eq. 2.48-2.49)

Brown's model (Eq. 2.45) with ``r² = x̄² + ȳ²`` (Eq. 2.46), decentring factor ``1 + P3 r²`` omitted::

    Δx = x̄·(k1 r² + k2 r⁴ + k3 r⁶) + P1·(r² + 2x̄²) + 2·P2·x̄ȳ
    Δy = ȳ·(k1 r² + k2 r⁴ + k3 r⁶) + 2·P1·x̄ȳ + P2·(r² + 2ȳ²)

Units: x̄, ȳ in mm, so k1 is in mm⁻², k2 in mm⁻⁴, k3 in mm⁻⁶, P1 and P2 in mm⁻¹.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spg.errors import ConvergenceError
from spg.geometry.validate import FloatArray, as_array

__all__ = ["BrownDistortion"]


@dataclass(frozen=True)
class BrownDistortion:
    """Brown's radial (k1, k2, k3) and decentring (p1, p2) distortion, Eq. 2.45."""

    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    NAMES = ("k1", "k2", "k3", "p1", "p2")

    def as_array(self) -> FloatArray:
        """``(5,)`` array ``[k1, k2, k3, p1, p2]``."""
        return np.array([self.k1, self.k2, self.k3, self.p1, self.p2])

    @property
    def is_zero(self) -> bool:
        """True when every coefficient is zero."""
        return not np.any(self.as_array())

    def correction(self, reduced: FloatArray) -> FloatArray:
        """Δ of Eq. 2.45 at ``(N, 2)`` observed reduced coordinates ``(x̄, ȳ)`` in mm."""
        xy = as_array(reduced, (None, 2), "reduced")
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        dx = x * radial + self.p1 * (r2 + 2 * x * x) + 2 * self.p2 * x * y
        dy = y * radial + 2 * self.p1 * x * y + self.p2 * (r2 + 2 * y * y)
        return np.column_stack([dx, dy])

    def correction_jacobian(self, reduced: FloatArray) -> FloatArray:
        """``(N, 2, 5)`` derivatives of Δ with respect to ``[k1, k2, k3, p1, p2]``."""
        xy = as_array(reduced, (None, 2), "reduced")
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        J = np.empty((xy.shape[0], 2, 5))
        J[:, 0, 0], J[:, 1, 0] = x * r2, y * r2
        J[:, 0, 1], J[:, 1, 1] = x * r2**2, y * r2**2
        J[:, 0, 2], J[:, 1, 2] = x * r2**3, y * r2**3
        J[:, 0, 3], J[:, 1, 3] = r2 + 2 * x * x, 2 * x * y
        J[:, 0, 4], J[:, 1, 4] = 2 * x * y, r2 + 2 * y * y
        return J

    def undistort(self, observed_reduced: FloatArray) -> FloatArray:
        """Ideal reduced coordinates ``x̄ + Δ(x̄)`` from observed ones, ``(N, 2)`` mm."""
        xy = as_array(observed_reduced, (None, 2), "observed_reduced")
        return xy + self.correction(xy)

    def distort(
        self, ideal_reduced: FloatArray, *, tol: float = 1e-12, max_iter: int = 50
    ) -> FloatArray:
        """Observed reduced coordinates whose correction gives ``ideal_reduced``, ``(N, 2)`` mm.

        Solves ``x̄ + Δ(x̄) = ideal`` by fixed-point iteration ``x̄ ← ideal − Δ(x̄)``, which converges
        for any physically plausible lens (|∂Δ/∂x̄| < 1 over the image).

        Raises
        ------
        ConvergenceError
            When the iteration does not reach ``tol`` mm in ``max_iter`` steps.
        """
        ideal = as_array(ideal_reduced, (None, 2), "ideal_reduced")
        if self.is_zero:
            return ideal.copy()
        xy = ideal.copy()
        # A diverging iteration overflows; stop at the first non-finite iterate and report it as
        # non-convergence rather than as a warning or a shape error.
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(max_iter):
                new = ideal - self.correction(xy)
                if np.max(np.abs(new - xy), initial=0.0) < tol:
                    return new
                if not np.all(np.isfinite(new)):
                    break
                xy = new
        raise ConvergenceError(
            "lens distortion could not be inverted: the model is too strong for the image area"
        )
