"""Space resection: the exterior orientation of one image from ≥ 4 points of known position (§2.2).

With the interior orientation known, each observation is a ray of known direction in the camera
frame.  The resection runs in two steps:

1. **Three-point solution** (Grunert, 1841; see Haralick et al., 1994, "Review and analysis of
   solutions of the three point perspective pose estimation problem").  For a triple of points the
   distances ``s1, s2, s3`` from the perspective centre follow from the law of cosines on the
   three rays; with ``u = s2/s1`` and ``v = s3/s1`` both equations are quadratic in ``u`` and
   their resultant is a quartic in ``v``.  The resultant is formed here numerically from the two
   quadratics (no transcribed coefficients), its real positive roots give up to four poses, and
   the camera-frame points are fitted to the object points by the SVD (Kabsch/Horn) absolute
   orientation.  Several well-spread triples are tried and the pose that best reprojects *all*
   points is kept, so the fourth and further points resolve the ambiguity.
2. **Least-squares refinement** of the six exterior parameters on the collinearity equations
   (Eq. 2.16-2.19) with :func:`spg.geometry.lsq.gauss_newton`.

Rays follow the sign convention of :mod:`spg.geometry.camera`: a point at ideal reduced image
coordinates ``(x̄, ȳ)`` lies along ``+(x̄, ȳ, c)`` in the camera frame, ``c`` negative.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from spg.errors import DegenerateGeometry
from spg.geometry.bundle.model import N_INTERIOR, linearise, rotations_and_axes
from spg.geometry.camera import Exterior
from spg.geometry.lsq import gauss_newton
from spg.geometry.rotation import proper_rotation
from spg.geometry.validate import FloatArray, as_array

__all__ = ["grunert_p3p", "resect"]


# Polynomials in v are coefficient arrays, lowest power first.


def _mul(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.convolve(a, b)


def _sub(a: FloatArray, b: FloatArray) -> FloatArray:
    out = np.zeros(max(a.size, b.size))
    out[: a.size] += a
    out[: b.size] -= b
    return out


def _val(a: FloatArray, v: float) -> float:
    return float(np.polyval(a[::-1], v))


def grunert_p3p(world: FloatArray, rays: FloatArray) -> list[tuple[FloatArray, FloatArray]]:
    """All poses that map three object points onto three rays.

    Parameters
    ----------
    world : (3, 3) ndarray
        Object points (rows), mm.
    rays : (3, 3) ndarray
        Unit ray directions in the camera frame (rows).

    Returns
    -------
    list of (R, C)
        Rotation ``R`` (object → camera, as in Eq. 2.1) and perspective centre ``C`` (mm) of each
        real solution (up to four); empty for a degenerate triple.
    """
    p1, p2, p3 = world
    a2 = float(np.sum((p2 - p3) ** 2))
    b2 = float(np.sum((p1 - p3) ** 2))
    c2 = float(np.sum((p1 - p2) ** 2))
    if min(a2, b2, c2) <= 0:
        return []
    ca = float(rays[1] @ rays[2])
    cb = float(rays[0] @ rays[2])
    cg = float(rays[0] @ rays[1])
    # b²·(u² + v² − 2uv·cos α) = a²·(1 + v² − 2v·cos β)     (p2·u² + p1·u + p0 = 0)
    # b²·(1 + u² − 2u·cos γ)   = c²·(1 + v² − 2v·cos β)     (q2·u² + q1·u + q0 = 0)
    # coefficients are polynomials in v, lowest power first.
    pp2 = np.array([b2])
    pp1 = np.array([0.0, -2.0 * b2 * ca])
    pp0 = np.array([-a2, 2.0 * a2 * cb, b2 - a2])
    qq2 = np.array([b2])
    qq1 = np.array([-2.0 * b2 * cg])
    qq0 = np.array([b2 - c2, 2.0 * c2 * cb, -c2])
    # Resultant of two quadratics: (p2q0 − p0q2)² − (p2q1 − p1q2)·(p1q0 − p0q1).
    e0 = _sub(_mul(pp2, qq0), _mul(pp0, qq2))
    e1 = _sub(_mul(pp2, qq1), _mul(pp1, qq2))
    e2 = _sub(_mul(pp1, qq0), _mul(pp0, qq1))
    res = np.trim_zeros(_sub(_mul(e0, e0), _mul(e1, e2)), "b")
    if res.size < 2:
        return []
    scale = np.max(np.abs(res))
    roots = np.roots((res / scale)[::-1])
    out = []
    for v in roots:
        if abs(v.imag) > 1e-6 * max(1.0, abs(v.real)) or v.real <= 0:
            continue
        vr = float(v.real)
        den = _val(e1, vr)
        if abs(den) < 1e-300:
            continue
        u = -_val(e0, vr) / den
        if u <= 0:
            continue
        denom = 1.0 + vr * vr - 2.0 * vr * cb
        if denom <= 0:
            continue
        s1 = math.sqrt(b2 / denom)
        cam = np.array([s1 * rays[0], u * s1 * rays[1], vr * s1 * rays[2]])
        R, C = _absolute_orientation(world, cam)
        out.append((R, C))
    return out


def _absolute_orientation(world: FloatArray, cam: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``R, C`` with ``cam ≈ R·(world − C)`` (rows are points), by the SVD (Kabsch)."""
    wm, cm = world.mean(axis=0), cam.mean(axis=0)
    R = proper_rotation((cam - cm).T @ (world - wm))[0]  # the Umeyama rotation, cam⁰ ≈ R·world⁰
    C = wm - R.T @ cm
    return R, C


def _angular_error(R: FloatArray, C: FloatArray, world: FloatArray, rays: FloatArray) -> float:
    q = (world - C) @ R.T
    n = np.linalg.norm(q, axis=1)
    cosines = np.einsum("ij,ij->i", q, rays) / np.where(n > 0, n, 1.0)
    return float(np.sum(1.0 - np.clip(cosines, -1.0, 1.0)))


def _triples(image: FloatArray, limit: int = 12) -> list[tuple[int, int, int]]:
    """Well-spread triples of observations: the largest image triangles first."""
    n = image.shape[0]
    if n <= 7:
        combos = list(itertools.combinations(range(n), 3))
    else:
        # Candidates from the extremes of the point spread.
        centre = image.mean(axis=0)
        far = list(np.argsort(-np.linalg.norm(image - centre, axis=1))[:8])
        combos = list(itertools.combinations(sorted(int(i) for i in far), 3))

    def area(t: tuple[int, ...]) -> float:
        a, b, c = image[list(t)]
        return abs(float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])))

    combos.sort(key=area, reverse=True)
    return [(int(a), int(b), int(c)) for a, b, c in combos[:limit]]


def resect(world: FloatArray, ideal: FloatArray, c: float) -> Exterior:
    """Exterior orientation of an image from ≥ 4 points of known position.

    Parameters
    ----------
    world : (N, 3) array_like
        Object points, mm.
    ideal : (N, 2) array_like
        Their ideal (distortion-corrected) image coordinates reduced to the principal point, mm.
    c : float
        Signed principal distance, mm.

    Returns
    -------
    Exterior
        Perspective centre and ω, κ, φ refined by least squares on all points.

    Raises
    ------
    DegenerateGeometry
        Fewer than four points, or no pose that places the points in front of the camera.
    """
    X = as_array(world, (None, 3), "world")
    xy = as_array(ideal, (X.shape[0], 2), "ideal")
    n = X.shape[0]
    if n < 4:
        raise DegenerateGeometry(
            f"space resection needs at least 4 points of known position, got {n}"
        )
    rays = np.column_stack([xy, np.full(n, c)])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    best: tuple[float, FloatArray, FloatArray] | None = None
    for t in _triples(xy):
        for R, C in grunert_p3p(X[list(t)], rays[list(t)]):
            err = _angular_error(R, C, X, rays)
            if best is None or err < best[0]:
                best = (err, R, C)
    if best is None:
        raise DegenerateGeometry("space resection failed: the points are collinear or degenerate")
    ext0 = Exterior.from_matrix(best[2], best[1])
    x0 = np.array([ext0.Xc, ext0.Yc, ext0.Zc, ext0.omega, ext0.kappa, ext0.phi])

    interior = np.zeros((n, N_INTERIOR))
    interior[:, 0] = c

    def residual(x: FloatArray, *, jacobian: bool = False) -> tuple[FloatArray, FloatArray]:
        R, axes = rotations_and_axes(x[None, :])
        lin = linearise(
            xy,
            interior,
            X,
            np.repeat(x[None, :3], n, axis=0),
            np.repeat(R, n, axis=0),
            np.repeat(axes, n, axis=0),
            jacobian=jacobian,
        )
        return lin.misclosure.ravel(), lin.d_exterior.reshape(
            2 * n, 6
        ) if jacobian else lin.d_exterior

    fit = gauss_newton(
        lambda x: residual(x)[0],
        lambda x: residual(x, jacobian=True)[1],
        x0,
        max_iterations=30,
        max_condition=1e14,
    )
    ext = Exterior(*(float(v) for v in fit.x))
    return ext
