"""Rotations: the thesis' ω-κ-φ matrix (Eq. 2.2-2.6), Thompson's Rodrigues parameters, quaternions
and axis-angle.

Conventions
-----------
* ``R = Rx(ω) · Ry(κ) · Rz(φ)`` with the elementary matrices of Eq. 2.2-2.4 (angles in radians).
  In the collinearity equations (Eq. 2.1) ``R`` maps object-space differences into the camera's
  intermediate system: ``x' = s·R·(X − Xc)``.
* Rodrigues parameters (a, b, c) in Thompson's (1969) form (used by the similarity transform,
  Eq. 8.1-8.2): ``R = (I − S)⁻¹ (I + S)`` with ``S = ½·[[0, −c, b], [c, 0, −a], [−b, a, 0]]``.
  They equal ``2·tan(θ/2)·axis`` for a rotation by θ about the unit vector ``axis``, so they are
  singular only at θ = 180°.
* Quaternions are ``(w, x, y, z)`` with ``w ≥ 0`` (scalar first), unit norm.
* Axis-angle is a rotation vector ``θ·axis`` (radians).
"""

from __future__ import annotations

import numpy as np

from spg.errors import DegenerateGeometry
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "angles_from_matrix",
    "axis_angle_from_matrix",
    "det3",
    "matrix_from_angles",
    "matrix_from_axis_angle",
    "matrix_from_quaternion",
    "matrix_from_rodrigues",
    "proper_rotation",
    "quaternion_from_matrix",
    "rodrigues_from_matrix",
    "rot_x",
    "rot_y",
    "rot_z",
    "skew",
]


def rot_x(omega: float) -> FloatArray:
    """Rotation about X by ``omega`` radians, Eq. 2.2."""
    c, s = np.cos(omega), np.sin(omega)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(kappa: float) -> FloatArray:
    """Rotation about Y by ``kappa`` radians, Eq. 2.3."""
    c, s = np.cos(kappa), np.sin(kappa)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(phi: float) -> FloatArray:
    """Rotation about Z by ``phi`` radians, Eq. 2.4."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def matrix_from_angles(omega: float, kappa: float, phi: float) -> FloatArray:
    """Return ``R = Rx(ω)·Ry(κ)·Rz(φ)`` (Eq. 2.5-2.6).

    Parameters
    ----------
    omega, kappa, phi : float
        Rotation angles about X, Y and Z in radians.

    Returns
    -------
    (3, 3) ndarray of float64
        The rotation matrix; its elements are those of Eq. 2.6, e.g. ``r13 = sin κ``.
    """
    so, co = np.sin(omega), np.cos(omega)
    sk, ck = np.sin(kappa), np.cos(kappa)
    sp, cp = np.sin(phi), np.cos(phi)
    # Eq. 2.6, element by element.
    return np.array(
        [
            [ck * cp, -ck * sp, sk],
            [co * sp + so * sk * cp, co * cp - so * sk * sp, -so * ck],
            [so * sp - co * sk * cp, so * cp + co * sk * sp, co * ck],
        ]
    )


def angles_from_matrix(R: FloatArray) -> tuple[float, float, float]:
    """Invert Eq. 2.6: return ``(ω, κ, φ)`` in radians with κ in [−π/2, π/2].

    Parameters
    ----------
    R : (3, 3) array_like
        A rotation matrix.

    Returns
    -------
    tuple of float
        ``(omega, kappa, phi)`` in radians.  At gimbal lock (|κ| = π/2) ω is returned as 0 and
        φ absorbs the remaining rotation.
    """
    R = as_array(R, (3, 3), "R")
    # r13 = sin κ; r23 = −sin ω cos κ; r33 = cos ω cos κ; r12 = −cos κ sin φ; r11 = cos κ cos φ.
    cos_kappa = float(np.hypot(R[0, 0], R[0, 1]))
    kappa = float(np.arctan2(R[0, 2], cos_kappa))
    if cos_kappa > 1e-12:
        omega = float(np.arctan2(-R[1, 2], R[2, 2]))
        phi = float(np.arctan2(-R[0, 1], R[0, 0]))
    else:  # gimbal lock: only ω ± φ is defined
        omega = 0.0
        phi = float(np.arctan2(R[1, 0], R[1, 1]))
    return omega, kappa, phi


def skew(v: FloatArray) -> FloatArray:
    """Return the cross-product matrix ``[v]×`` of a 3-vector (``[v]× w = v × w``)."""
    v = as_array(v, (3,), "v")
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def matrix_from_rodrigues(abc: FloatArray) -> FloatArray:
    """Rotation matrix from Thompson's Rodrigues parameters, ``R = (I − S)⁻¹(I + S)``.

    Parameters
    ----------
    abc : (3,) array_like
        Rodrigues parameters (a, b, c), dimensionless.

    Returns
    -------
    (3, 3) ndarray of float64

    Notes
    -----
    ``S = ½·[[0, −c, b], [c, 0, −a], [−b, a, 0]] = ½·[abc]×``.  The closed form used here is the
    Cayley transform expanded: ``R = I + 2/(1 + g²/4)·(S + S²)`` with ``g = |abc|``; it equals the
    matrix product without a matrix inversion.
    """
    g = as_array(abc, (3,), "abc")
    S = 0.5 * skew(g)
    denom = 1.0 + 0.25 * float(g @ g)
    return np.eye(3) + (2.0 / denom) * (S + S @ S)


def rodrigues_from_matrix(R: FloatArray) -> FloatArray:
    """Thompson's Rodrigues parameters of a rotation matrix: ``S = (I + R)⁻¹ (R − I)``.

    Parameters
    ----------
    R : (3, 3) array_like

    Returns
    -------
    (3,) ndarray of float64
        (a, b, c).

    Raises
    ------
    DegenerateGeometry
        For a rotation by 180°, where the parameters are infinite.
    """
    R = as_array(R, (3, 3), "R")
    # Via the quaternion: abc = 2·(x, y, z)/w, which is stable for all θ < 180°.
    q = quaternion_from_matrix(R)
    if q[0] < 1e-12:
        raise DegenerateGeometry("Rodrigues parameters are undefined for a 180° rotation")
    return 2.0 * q[1:] / q[0]


def matrix_from_quaternion(q: FloatArray) -> FloatArray:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised here)."""
    q = as_array(q, (4,), "q")
    n = float(np.linalg.norm(q))
    if n < 1e-15:
        raise DegenerateGeometry("the zero quaternion is not a rotation")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w ≥ 0`` of a rotation matrix (Shepperd's method)."""
    R = as_array(R, (3, 3), "R")
    tr = float(np.trace(R))
    # Shepperd: pick the largest of 4w², 4x², 4y², 4z² as pivot to avoid cancellation.
    candidates = [tr, R[0, 0], R[1, 1], R[2, 2]]
    k = int(np.argmax(candidates))
    if k == 0:
        w = 0.5 * np.sqrt(max(1.0 + tr, 0.0))
        q = np.array(
            [
                w,
                (R[2, 1] - R[1, 2]) / (4 * w),
                (R[0, 2] - R[2, 0]) / (4 * w),
                (R[1, 0] - R[0, 1]) / (4 * w),
            ]
        )
    elif k == 1:
        x = 0.5 * np.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 0.0))
        q = np.array(
            [
                (R[2, 1] - R[1, 2]) / (4 * x),
                x,
                (R[0, 1] + R[1, 0]) / (4 * x),
                (R[0, 2] + R[2, 0]) / (4 * x),
            ]
        )
    elif k == 2:
        y = 0.5 * np.sqrt(max(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 0.0))
        q = np.array(
            [
                (R[0, 2] - R[2, 0]) / (4 * y),
                (R[0, 1] + R[1, 0]) / (4 * y),
                y,
                (R[1, 2] + R[2, 1]) / (4 * y),
            ]
        )
    else:
        z = 0.5 * np.sqrt(max(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 0.0))
        q = np.array(
            [
                (R[1, 0] - R[0, 1]) / (4 * z),
                (R[0, 2] + R[2, 0]) / (4 * z),
                (R[1, 2] + R[2, 1]) / (4 * z),
                z,
            ]
        )
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def matrix_from_axis_angle(rotvec: FloatArray) -> FloatArray:
    """Rotation matrix of a rotation vector ``θ·axis`` (radians), by Rodrigues' formula."""
    v = as_array(rotvec, (3,), "rotvec")
    theta = float(np.linalg.norm(v))
    K = skew(v)
    if theta < 1e-8:  # series expansion keeps full precision near zero
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (np.sin(theta) / theta) * K + ((1 - np.cos(theta)) / theta**2) * (K @ K)


def axis_angle_from_matrix(R: FloatArray) -> FloatArray:
    """Rotation vector ``θ·axis`` (radians, θ in [0, π]) of a rotation matrix."""
    q = quaternion_from_matrix(R)
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-15:
        return np.zeros(3)
    theta = 2.0 * np.arctan2(s, q[0])
    return theta * q[1:] / s


def det3(M: FloatArray) -> float:
    """Determinant of a 3×3 matrix, written out (~10× cheaper than ``np.linalg.det``)."""
    (a, b, c), (d, e, f), (g, h, i) = M.tolist()
    return float(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g))


def proper_rotation(
    cross: FloatArray, out: FloatArray | None = None
) -> tuple[FloatArray, FloatArray, float]:
    """The proper rotation closest to a 3×3 cross-covariance (Umeyama 1991, Kabsch).

    Parameters
    ----------
    cross : (3, 3) ndarray
        ``Σ new⁰·old⁰ᵀ`` of two point sets reduced to their centroids (any positive factor).
    out : (3, 3) ndarray, optional
        Where to write ``R`` (the monitoring loop's buffer: nothing allocated for it).

    Returns
    -------
    R : (3, 3) ndarray
        The rotation (det +1) that maximises ``tr(Rᵀ·cross)``: ``new⁰ ≈ s·R·old⁰``.
    singular_values : (3,) ndarray
        Of ``cross``, largest first (the scale is ``(D₁ + D₂ + sign·D₃) / Σ|old⁰|²``).
    sign : float
        −1.0 when the last singular direction was flipped to forbid a reflection, else +1.0.
    """
    U, D, Vt = np.linalg.svd(cross)
    sign = 1.0 if det3(U) * det3(Vt) > 0 else -1.0
    if sign < 0.0:
        U[:, 2] *= -1.0
    return np.matmul(U, Vt, out=out), D, sign
