"""Two-view geometry from projection matrices: fundamental matrices, epipolar distances
and the "in front of the camera" test (§4.3.2).

Everything here works on *ideal* (distortion-corrected) image millimetres, the coordinates in which
a :class:`~spg.geometry.camera.ProjectiveCamera`'s ``P`` is linear (Eq. 2.48-2.51).

Cheirality in SPG's conventions
-------------------------------
Image coordinates are a positive with +x right and +y up (Eq. 2.52-2.53) and a real camera has a
negative principal distance (``c < 0``, the camera looks along its −z' axis).  For such a camera
``P = K·[R | −R·Xc]`` with ``K = diag(c, c, 1)`` gives ``w = P₃·X̃ = R3 < 0`` for a point in front,
while ``det(P[:, :3]) = c²·det(R) > 0``.  The product ``sign(det M)·w`` does not change when ``P``
is multiplied by any non-zero scalar, so the same rule — *in front ⇔ sign(det M)·w < 0* — holds
for a DLT camera fitted to observations in the same image frame (its ``P`` is only known up to
scale, Eq. 2.50).  (Hartley & Zisserman's rule has the opposite sign because their image +y axis
points down: flipping one image axis flips the sign of ``det M``.)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import DegenerateGeometry
from spg.geometry.camera import camera_centre, finite_projection
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "epipolar_distance",
    "fundamental_matrix",
    "in_front",
]


def fundamental_matrix(P_from: ArrayLike, P_to: ArrayLike) -> FloatArray:
    """Fundamental matrix: an ideal image point of one camera → its epipolar line in another.

    Parameters
    ----------
    P_from, P_to : (3, 4) array_like
        Projection matrices (ideal image mm) of the first and the second camera.

    Returns
    -------
    (3, 3) ndarray of float64
        ``F = [e']ₓ · P_to · P_from⁺`` with the epipole ``e' = P_to · C_from`` (Hartley & Zisserman
        Eq. 9.1); ``x_toᵀ · F · x_from = 0`` for corresponding points, and ``l = F · x̃_from`` is the
        epipolar line in the second image.  Normalised to unit Frobenius norm.

    Raises
    ------
    DegenerateGeometry
        When the two perspective centres coincide (no baseline: no epipolar geometry).
    """
    A = finite_projection(P_from, "P_from")
    B = finite_projection(P_to, "P_to")
    C = np.append(camera_centre(A), 1.0)
    C_to = camera_centre(B)
    baseline = float(np.linalg.norm(C[:3] - C_to))
    if baseline <= 1e-9 * max(1.0, float(np.linalg.norm(C[:3]))):
        raise DegenerateGeometry("the two cameras share one perspective centre: no epipolar line")
    e = B @ C
    ex = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
    F = ex @ B @ np.linalg.pinv(A)
    return F / np.linalg.norm(F)


def epipolar_distance(F: ArrayLike, x_from: ArrayLike, x_to: ArrayLike) -> FloatArray:
    """Distances of points in the second image from the epipolar lines of points in the first.

    Parameters
    ----------
    F : (3, 3) array_like
        Fundamental matrix from :func:`fundamental_matrix` (first → second image).
    x_from : (N, 2) array_like
        Ideal image points of the first camera, mm.
    x_to : (K, 2) array_like
        Ideal image points of the second camera, mm.

    Returns
    -------
    (N, K) ndarray of float64
        ``d[n, k]``: distance in image mm of ``x_to[k]`` from the epipolar line of ``x_from[n]``.
        Of the two one-sided distances this is the one measured in the second image; use
        ``epipolar_distance(F.T, x_to, x_from).T`` for the other.

    Raises
    ------
    DegenerateGeometry
        When a point of the first image is the epipole (its epipolar line is undefined).
    """
    Fm = as_array(F, (3, 3), "F")
    a = as_array(x_from, (None, 2), "x_from")
    b = as_array(x_to, (None, 2), "x_to")
    xh = np.hstack([a, np.ones((len(a), 1))])
    lines = xh @ Fm.T  # (N, 3): l = F·x̃
    norm = np.hypot(lines[:, 0], lines[:, 1])
    # F·x̃ vanishes at the epipole; relative to |F| = 1 and |x̃| that is rounding-level.
    if np.any(norm <= 1e-10 * np.abs(Fm).max() * np.linalg.norm(xh, axis=1)):
        raise DegenerateGeometry("an image point coincides with the epipole: no epipolar line")
    values = lines[:, :2] @ b.T + lines[:, 2:3]  # (N, K)
    return np.abs(values) / norm[:, None]


def in_front(P: ArrayLike, points: ArrayLike) -> np.ndarray:
    """Which object points lie in front of a camera (SPG's image conventions, see module notes).

    Parameters
    ----------
    P : (3, 4) array_like
        Projection matrix on ideal image mm.
    points : (N, 3) array_like
        Object points, mm.

    Returns
    -------
    (N,) ndarray of bool
        ``sign(det M) · (P₃ · X̃) < 0``.
    """
    M = finite_projection(P)
    X = as_array(points, (None, 3), "points")
    w = X @ M[2, :3] + M[2, 3]
    return np.asarray(np.sign(np.linalg.det(M[:, :3])) * w < 0)
