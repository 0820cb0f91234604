"""Intersection of one target at a time for the monitoring loop (§8.5).

§8.5 processes the reference targets *sequentially*: each one is centred in its window in all
cameras, intersected at once and compared with its desired position, so that a movement stops
the beam before the remaining targets are even looked at.  :class:`MonitoringIntersector` gives
the same least-squares point as :func:`spg.geometry.intersection.intersect` (the linear solution,
then Gauss-Newton in image space) at a fraction of its cost for one target: for three cameras a
numpy call costs more than the arithmetic it does, so the projection matrices and the lenses are
unpacked into Python floats once and every frame runs in scalar arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import ConvergenceError, DegenerateGeometry
from spg.geometry.camera import ProjectiveCamera
from spg.geometry.distortion import BrownDistortion
from spg.geometry.intersection import _condition, _projection_matrices
from spg.geometry.lsq import DEFAULT_MAX_CONDITION
from spg.geometry.validate import FloatArray, as_array

__all__ = ["MonitoringIntersector"]


class MonitoringIntersector:
    """Intersection of one target at a time in scalar arithmetic, for the monitoring loop.

    §8.5 processes the reference targets *sequentially*: each target is centred in its window in
    all cameras, intersected at once and compared with its desired position, so that a movement
    stops the beam before the remaining targets are even looked at.  For one target and three
    cameras a numpy call costs more than the arithmetic it does (~1-5 µs each), so this class
    unpacks the projection matrices into Python floats once and solves the same 3-unknown
    normal equations as :func:`intersect` in scalar arithmetic: the linear solution, then
    Gauss-Newton in image space.  The only arrays are the caller's input and ``out``.

    Every camera must see the target (a missing target means beam off before any calculation,
    §8.5 (iv)).

    Parameters
    ----------
    cameras : sequence of ProjectiveCamera
        C ≥ 2 calibrated cameras.
    max_iterations : int, optional
        Most Gauss-Newton iterations after the linear solution.
    tolerance : float, optional
        Convergence when a step is below ``tolerance·(1 + |X|)`` mm.
    max_condition : float, optional
        Largest accepted condition number of the normal matrix.
    """

    __slots__ = ("_cameras", "_coef", "_lens", "_max_condition", "_max_it", "_tol")

    def __init__(
        self,
        cameras: Sequence[ProjectiveCamera],
        *,
        max_iterations: int = 10,
        tolerance: float = 1e-10,
        max_condition: float = DEFAULT_MAX_CONDITION,
    ) -> None:
        P = _projection_matrices(cameras)
        self._cameras = tuple(cameras)
        self._coef = [tuple(float(v) for v in Pc.ravel()) for Pc in P]
        self._lens = [_scalar_lens(cam) for cam in cameras]
        self._max_it = int(max_iterations)
        self._tol = float(tolerance)
        self._max_condition = float(max_condition)

    @property
    def cameras(self) -> tuple[ProjectiveCamera, ...]:
        """The cameras, in observation order."""
        return self._cameras

    def intersect_into(self, image_mm: ArrayLike, out: FloatArray) -> float:
        """Intersect one target and write X, Y, Z (mm, object frame) into ``out``.

        Parameters
        ----------
        image_mm : (C, 2) array_like
            Observed image mm of the target in every camera (all finite).
        out : (3,) ndarray of float64
            Receives the point.

        Returns
        -------
        float
            σ̂0 of the intersection, image mm (Eq. 2.27).

        Raises
        ------
        ShapeError
            A missing (NaN) or mis-shaped observation.
        DegenerateGeometry
            Rays that do not fix the point.
        ConvergenceError
            When the iteration does not converge.
        """
        C = len(self._cameras)
        obs = as_array(image_mm, (C, 2), "image_mm")
        xy = [
            _undistort_one(lens, cam, obs, c)
            for c, (cam, lens) in enumerate(zip(self._cameras, self._lens, strict=True))
        ]
        # Linear solution with unit-length rows (step 1 of the module notes).
        n11 = n12 = n13 = n22 = n23 = n33 = g1 = g2 = g3 = 0.0
        for (p11, p12, p13, p14, p21, p22, p23, p24, p31, p32, p33, p34), (x, y) in zip(
            self._coef, xy, strict=True
        ):
            for a1, a2, a3, b in (
                (x * p31 - p11, x * p32 - p12, x * p33 - p13, p14 - x * p34),
                (y * p31 - p21, y * p32 - p22, y * p33 - p23, p24 - y * p34),
            ):
                s = 1.0 / math.sqrt(a1 * a1 + a2 * a2 + a3 * a3)
                a1, a2, a3, b = a1 * s, a2 * s, a3 * s, b * s
                n11 += a1 * a1
                n12 += a1 * a2
                n13 += a1 * a3
                n22 += a2 * a2
                n23 += a2 * a3
                n33 += a3 * a3
                g1 += a1 * b
                g2 += a2 * b
                g3 += a3 * b
        X, Y, Z = self._solve(n11, n12, n13, n22, n23, n33, g1, g2, g3)
        previous = math.inf
        for _ in range(self._max_it):
            n11 = n12 = n13 = n22 = n23 = n33 = g1 = g2 = g3 = 0.0
            for (p11, p12, p13, p14, p21, p22, p23, p24, p31, p32, p33, p34), (x, y) in zip(
                self._coef, xy, strict=True
            ):
                iw = 1.0 / (p31 * X + p32 * Y + p33 * Z + p34)
                u = (p11 * X + p12 * Y + p13 * Z + p14) * iw
                v = (p21 * X + p22 * Y + p23 * Z + p24) * iw
                ru, rv = u - x, v - y  # computed − observed
                j1, j2, j3 = (p11 - u * p31) * iw, (p12 - u * p32) * iw, (p13 - u * p33) * iw
                k1, k2, k3 = (p21 - v * p31) * iw, (p22 - v * p32) * iw, (p23 - v * p33) * iw
                n11 += j1 * j1 + k1 * k1
                n12 += j1 * j2 + k1 * k2
                n13 += j1 * j3 + k1 * k3
                n22 += j2 * j2 + k2 * k2
                n23 += j2 * j3 + k2 * k3
                n33 += j3 * j3 + k3 * k3
                g1 += j1 * ru + k1 * rv
                g2 += j2 * ru + k2 * rv
                g3 += j3 * ru + k3 * rv
            d1, d2, d3 = self._solve(n11, n12, n13, n22, n23, n33, g1, g2, g3)
            X, Y, Z = X - d1, Y - d2, Z - d3
            step = math.sqrt(d1 * d1 + d2 * d2 + d3 * d3)
            rho = step / previous
            # As intersection._remaining(): previous is inf after the first step (rho = 0).
            remaining = min(step, step * rho / (1.0 - rho)) if 0.0 < rho < 0.5 else step
            if remaining <= self._tol * (1.0 + math.sqrt(X * X + Y * Y + Z * Z)):
                break
            previous = step
        else:
            raise ConvergenceError(
                f"the intersection did not converge in {self._max_it} iterations"
            )
        out[0], out[1], out[2] = X, Y, Z
        vtv = 0.0  # at the returned point (Eq. 2.27)
        for (p11, p12, p13, p14, p21, p22, p23, p24, p31, p32, p33, p34), (x, y) in zip(
            self._coef, xy, strict=True
        ):
            iw = 1.0 / (p31 * X + p32 * Y + p33 * Z + p34)
            ru = (p11 * X + p12 * Y + p13 * Z + p14) * iw - x
            rv = (p21 * X + p22 * Y + p23 * Z + p24) * iw - y
            vtv += ru * ru + rv * rv
        return math.sqrt(vtv / (2 * C - 3))

    def intersect(self, image_mm: ArrayLike) -> tuple[FloatArray, float]:
        """Like :meth:`intersect_into`, returning ``(point (3,), sigma0)``."""
        out = np.empty(3)
        sigma0 = self.intersect_into(image_mm, out)
        return out, sigma0

    def _solve(
        self,
        n11: float,
        n12: float,
        n13: float,
        n22: float,
        n23: float,
        n33: float,
        g1: float,
        g2: float,
        g3: float,
    ) -> tuple[float, float, float]:
        """Solve the symmetric 3×3 system by its adjugate, after a cheap conditioning test."""
        c11 = n22 * n33 - n23 * n23
        c12 = n13 * n23 - n12 * n33
        c13 = n12 * n23 - n13 * n22
        c22 = n11 * n33 - n13 * n13
        c23 = n12 * n13 - n11 * n23
        c33 = n11 * n22 - n12 * n12
        det = n11 * c11 + n12 * c12 + n13 * c13
        trace = n11 + n22 + n33
        # For a positive-definite N, λmax ≤ tr and λmin ≥ det/tr², so cond ≤ tr³/det: one
        # comparison proves a well-conditioned system; only doubtful ones get the exact test.
        if not (det > 0.0 and math.isfinite(det)) or trace**3 > self._max_condition * det:
            N = np.array([[n11, n12, n13], [n12, n22, n23], [n13, n23, n33]])
            cond = float(_condition(N[None])[0]) if np.all(np.isfinite(N)) else math.inf
            if not cond <= self._max_condition:
                raise DegenerateGeometry(
                    f"the rays do not fix the point: condition number {cond:.3g}"
                )
        inv = 1.0 / det
        return (
            (c11 * g1 + c12 * g2 + c13 * g3) * inv,
            (c12 * g1 + c22 * g2 + c23 * g3) * inv,
            (c13 * g1 + c23 * g2 + c33 * g3) * inv,
        )


# Brown coefficients and principal point of a camera whose undistort() is the standard
# ``x + Δ(x − pp)`` (Eq. 2.45, 2.48-2.51), for scalar evaluation in the monitoring loop.
_Lens = tuple[float, float, float, float, float, float, float]


def _scalar_lens(cam: ProjectiveCamera) -> _Lens | None:
    """Unpack the camera's lens for scalar undistortion, or None to call ``cam.undistort``.

    A camera's ``undistort`` costs ~15 µs per call in argument checks and small-array overhead,
    which for 8 targets × 3 cameras per frame is most of the monitoring budget.  The lens is
    read from the attributes that :class:`~spg.geometry.camera.Camera` (``interior``) and
    :class:`~spg.geometry.dlt.DLTCamera` (``distortion``, ``principal_point``) expose, and the
    scalar formula is *verified against the camera's own method* on a grid across the chip;
    any other camera, or any disagreement, falls back to ``cam.undistort``.
    """
    interior = getattr(cam, "interior", None)
    if interior is not None:
        lens, pp = getattr(interior, "distortion", None), (interior.xp, interior.yp)
    elif hasattr(cam, "principal_point"):
        lens, pp = getattr(cam, "distortion", None), tuple(cam.principal_point)
    else:
        return None
    if lens is None:
        coef: _Lens = (0.0, 0.0, 0.0, 0.0, 0.0, float(pp[0]), float(pp[1]))
    elif isinstance(lens, BrownDistortion):
        coef = (lens.k1, lens.k2, lens.k3, lens.p1, lens.p2, float(pp[0]), float(pp[1]))
    else:
        return None
    grid = np.array([[x, y] for x in (-3.0, -1.0, 0.0, 1.5, 3.0) for y in (-2.5, 0.0, 0.7, 2.5)])
    want = as_array(cam.undistort(grid), grid.shape, "undistort")
    got = np.array([_brown(coef, x, y) for x, y in grid])
    return coef if np.allclose(got, want, rtol=0.0, atol=1e-13) else None


def _brown(lens: _Lens, x: float, y: float) -> tuple[float, float]:
    """``x + Δ(x − pp)`` with Brown's Δ (Eq. 2.45) in scalar arithmetic."""
    k1, k2, k3, p1, p2, xp, yp = lens
    u, v = x - xp, y - yp
    r2 = u * u + v * v
    radial = r2 * (k1 + r2 * (k2 + r2 * k3))
    return (
        x + u * radial + p1 * (r2 + 2.0 * u * u) + 2.0 * p2 * u * v,
        y + v * radial + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * v * v),
    )


def _undistort_one(
    lens: _Lens | None, cam: ProjectiveCamera, obs: FloatArray, c: int
) -> tuple[float, float]:
    if lens is None:
        x, y = cam.undistort(obs[c : c + 1])[0]
        return float(x), float(y)
    return _brown(lens, float(obs[c, 0]), float(obs[c, 1]))
