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

import math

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
    "proper_rotation_floats",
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


# Below this, the largest eigenvalue of Horn's matrix is not separated enough from the next for
# the closed form (p'(λ) ≥ _SEPARATION·λ³; targets spread in one direction only come near it).
_SEPARATION = 0.25


def proper_rotation_floats(
    h00: float,
    h01: float,
    h02: float,
    h10: float,
    h11: float,
    h12: float,
    h20: float,
    h21: float,
    h22: float,
    bound: float = math.inf,
) -> tuple[float, float, float, float, float, float, float, float, float] | None:
    """:func:`proper_rotation` in plain floats, by Horn's quaternion form (Horn 1987).

    The rotation that maximises ``tr(Rᵀ·cross)`` over proper rotations is ``R(q)`` for the unit
    quaternion ``q`` that is the eigenvector of the largest eigenvalue ``λ`` of Horn's symmetric,
    traceless 4×4 matrix ``N`` built from ``cross``.  ``λ`` is the largest root of
    ``det(N − λI) = λ⁴ + c₂λ² + c₁λ + c₀`` (``c₂ = −2·‖cross‖²``, ``c₁ = −8·det(cross)``,
    ``c₀ = det N``), found by Newton's method from the upper bound ``√3·‖cross‖`` (from above
    the iteration decreases monotonically onto the largest root, as all roots are real), and
    ``q`` is a column of ``adj(N − λI) = p'(λ)·q·qᵀ`` (Theobald 2005's "quaternion
    characteristic polynomial").  No array and no LAPACK call: for the monitoring loop's one
    rotation a frame.

    Parameters
    ----------
    h00, …, h22 : float
        ``cross`` (3×3) by rows, as for :func:`proper_rotation` (``new⁰ ≈ R·old⁰``).
    bound : float, optional
        A known upper bound of ``λ`` (Newton starts from the smaller of it and ``√3·‖cross‖``,
        so a tight one saves iterations).  For ``cross = H₀ + ΔH`` with ``H₀`` symmetric
        positive semi-definite, ``tr H₀ + 2·‖ΔH‖`` is one (Weyl's inequality; ``N`` is linear in
        ``cross``, ``N(H₀)``'s largest eigenvalue is ``tr H₀`` and ``‖N(ΔH)‖ = 2·‖ΔH‖``).

    Returns
    -------
    tuple of 9 floats or None
        ``R`` by rows; None when the closed form is not reliable — the largest eigenvalue not
        well separated (nearly collinear points, or no fit at all: NaN) or a rotation of more
        than 120° — and :func:`proper_rotation` is to be used instead.
    """
    # Horn's S = Σ old⁰·new⁰ᵀ = crossᵀ.
    sxx, sxy, sxz = h00, h10, h20
    syx, syy, syz = h01, h11, h21
    szx, szy, szz = h02, h12, h22
    n00 = sxx + syy + szz
    n01 = syz - szy
    n02 = szx - sxz
    n03 = sxy - syx
    n11 = sxx - syy - szz
    n12 = sxy + syx
    n13 = szx + sxz
    n22 = syy - sxx - szz
    n23 = syz + szy
    n33 = szz - sxx - syy
    frob = (h00 * h00 + h01 * h01 + h02 * h02 + h10 * h10 + h11 * h11 + h12 * h12) + (
        h20 * h20 + h21 * h21 + h22 * h22
    )
    c2 = -2.0 * frob
    c1 = -8.0 * (
        h00 * (h11 * h22 - h12 * h21)
        - h01 * (h10 * h22 - h12 * h20)
        + h02 * (h10 * h21 - h11 * h20)
    )
    # det N by the 2×2 minors of rows 0-1 and 2-3 (Laplace).
    s0 = n00 * n11 - n01 * n01
    s1 = n00 * n12 - n02 * n01
    s2 = n00 * n13 - n03 * n01
    s3 = n01 * n12 - n02 * n11
    s4 = n01 * n13 - n03 * n11
    s5 = n02 * n13 - n03 * n12
    t5 = n22 * n33 - n23 * n23
    t4 = n12 * n33 - n23 * n13
    t3 = n12 * n23 - n22 * n13
    t2 = n02 * n33 - n23 * n03
    t1 = n02 * n23 - n22 * n03
    t0 = n02 * n13 - n12 * n03
    c0 = s0 * t5 - s1 * t4 + s2 * t3 + s3 * t2 - s4 * t1 + s5 * t0
    lam = min((3.0 * frob) ** 0.5, bound)  # √3·‖cross‖ ≥ σ₁ + σ₂ + σ₃ ≥ λ
    dp = 0.0
    for _ in range(64):
        l2 = lam * lam
        dp = (4.0 * l2 + 2.0 * c2) * lam + c1
        if not dp > _SEPARATION * l2 * lam:
            return None  # not separated (or NaN)
        step = ((l2 + c2) * l2 + c1 * lam + c0) / dp
        lam -= step
        if abs(step) <= 1e-12 * lam:  # quadratic convergence: the next step would be < 1 ulp
            break
    else:
        return None
    # q ∝ the cofactors of row 0 of A = N − λI (rows 1-3 of A).
    a11 = n11 - lam
    a22 = n22 - lam
    a33 = n33 - lam
    m01 = n02 * n13 - n12 * n03  # 2×2 minors of rows 2, 3 (columns i, j)
    m02 = n02 * n23 - a22 * n03
    m03 = n02 * a33 - n23 * n03
    m12 = n12 * n23 - a22 * n13
    m13 = n12 * a33 - n23 * n13
    m23 = a22 * a33 - n23 * n23
    w = a11 * m23 - n12 * m13 + n13 * m12
    x = -(n01 * m23 - n12 * m03 + n13 * m02)
    y = n01 * m13 - a11 * m03 + n13 * m01
    z = -(n01 * m12 - a11 * m02 + n12 * m01)
    norm_sq = w * w + x * x + y * y + z * z
    dp = (4.0 * lam * lam + 2.0 * c2) * lam + c1
    if not norm_sq >= 0.25 * dp * dp:  # ‖adj column 0‖ = |p'(λ)|·|w|: |w| < ½ is beyond 120°
        return None
    s = 1.0 / norm_sq
    ww, xx, yy, zz = w * w * s, x * x * s, y * y * s, z * z * s
    xy, xz, yz = x * y * s, x * z * s, y * z * s
    wx, wy, wz = w * x * s, w * y * s, w * z * s
    return (
        ww + xx - yy - zz,
        2.0 * (xy - wz),
        2.0 * (xz + wy),
        2.0 * (xy + wz),
        ww - xx + yy - zz,
        2.0 * (yz - wx),
        2.0 * (xz - wy),
        2.0 * (yz + wx),
        ww - xx - yy + zz,
    )
