"""The camera model of "Bundle Adjustment in the Large" (BAL), beside the photogrammetric one.

BAL problems (Agarwal, Snavely, Seitz and Szeliski, "Bundle Adjustment in the Large", ECCV 2010,
doi:10.1007/978-3-642-15552-9_3) describe each camera by nine numbers: a rotation vector
``ω`` (Rodrigues), a translation ``t``, a focal length ``f`` and two radial distortion
coefficients ``k1``, ``k2``.  A point ``X`` projects as::

    P = R(ω)·X + t,     p = −(P_x, P_y)/P_z,
    r(p) = 1 + k1·‖p‖² + k2·‖p‖⁴,     x_pixel = f·r(p)·p

(the camera looks down its −z axis; pixels are measured from the image centre).  Unlike the
collinearity model of :mod:`spg.geometry.bundle.model` there is no principal point, the distortion
acts on the ideal image (a "forward" model) and the world has no unit: BAL files carry no scale.

The residual of an observation is ``x_pixel − observed`` (pixels), the cost ``½·Σ r²`` — the
definition of :func:`scipy.optimize.least_squares`.  :func:`project` evaluates the model and its
analytic derivatives; the rotation-vector part uses the right Jacobian of SO(3),
``∂(R·X)/∂ω = −R·[X]×·J_r(ω)`` with
``J_r(ω) = I − (1 − cos θ)/θ²·[ω]× + (θ − sin θ)/θ³·[ω]×²`` (θ = ‖ω‖; series near θ = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spg.errors import InputError
from spg.geometry.validate import FloatArray

__all__ = [
    "BAL_CAMERA_NAMES",
    "BALProblem",
    "BALProjection",
    "project",
    "rodrigues",
]

#: The nine parameters of a BAL camera, in the file's order.
BAL_CAMERA_NAMES: tuple[str, ...] = ("rx", "ry", "rz", "tx", "ty", "tz", "f", "k1", "k2")

# Below this angle (radians) the trigonometric coefficients are taken from their series:
# (1 − cos θ)/θ² loses all digits to cancellation near θ = 1e-8, the series is exact to 1e-32.
_SMALL = 1e-4


@dataclass(frozen=True)
class BALProblem:
    """A BAL bundle-adjustment problem (its start values or a solution).

    Attributes
    ----------
    camera_index : (N,) ndarray of int
        Camera of each observation (0-based).
    point_index : (N,) ndarray of int
        Point of each observation (0-based).
    observations : (N, 2) ndarray
        Observed image coordinates, pixels from the image centre.
    cameras : (C, 9) ndarray
        :data:`BAL_CAMERA_NAMES` per camera (radians, world units, pixels, 1).
    points : (P, 3) ndarray
        Point coordinates, world units.
    """

    camera_index: np.ndarray
    point_index: np.ndarray
    observations: FloatArray
    cameras: FloatArray
    points: FloatArray

    def __post_init__(self) -> None:
        n = len(self.camera_index)
        if self.point_index.shape != (n,) or self.observations.shape != (n, 2):
            raise InputError("observations, their cameras and points differ in number")
        if self.cameras.ndim != 2 or self.cameras.shape[1] != 9:
            raise InputError("a BAL camera has 9 parameters")
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise InputError("a BAL point has 3 coordinates")
        if n and (self.camera_index.min() < 0 or self.camera_index.max() >= len(self.cameras)):
            raise InputError("an observation names a camera that does not exist")
        if n and (self.point_index.min() < 0 or self.point_index.max() >= len(self.points)):
            raise InputError("an observation names a point that does not exist")
        for name in ("observations", "cameras", "points"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise InputError(f"the {name} are not all finite")

    @property
    def n_cameras(self) -> int:
        """Number of cameras."""
        return int(self.cameras.shape[0])

    @property
    def n_points(self) -> int:
        """Number of points."""
        return int(self.points.shape[0])

    def with_parameters(self, cameras: FloatArray, points: FloatArray) -> BALProblem:
        """The same observations with other camera and point values."""
        return BALProblem(self.camera_index, self.point_index, self.observations, cameras, points)


@dataclass(frozen=True)
class BALProjection:
    """The projections of a set of observations and, optionally, their derivatives.

    Attributes
    ----------
    pixel : (N, 2) ndarray
        Projected image coordinates, pixels.
    depth : (N,) ndarray
        ``P_z`` (negative in front of a BAL camera).
    d_camera : (N, 2, 9) ndarray
        ``∂pixel/∂(ω, t, f, k1, k2)`` (empty without derivatives).
    d_point : (N, 2, 3) ndarray
        ``∂pixel/∂X`` (empty without derivatives).
    """

    pixel: FloatArray
    depth: FloatArray
    d_camera: FloatArray
    d_point: FloatArray


def _skew(v: FloatArray) -> FloatArray:
    """``[v]×`` of each row of ``v`` (…, 3) → (…, 3, 3)."""
    K = np.zeros((*v.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return K


def _coefficients(theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``sin θ/θ``, ``(1 − cos θ)/θ²`` and ``(θ − sin θ)/θ³``, with series for small θ."""
    small = theta < _SMALL
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def rodrigues(omega: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation matrices and right Jacobians of rotation vectors.

    Parameters
    ----------
    omega : (K, 3) ndarray
        Rotation vectors (axis × angle, radians).

    Returns
    -------
    R : (K, 3, 3) ndarray
        ``R = I + sin θ/θ·K + (1 − cos θ)/θ²·K²`` with ``K = [ω]×`` (Rodrigues' formula).
    J_r : (K, 3, 3) ndarray
        Right Jacobian: ``R(ω + δ) ≈ R(ω)·Exp(J_r·δ)``.
    """
    theta = np.linalg.norm(omega, axis=1)[:, None, None]
    a, b, c = _coefficients(theta)
    K = _skew(omega)
    K2 = K @ K
    eye = np.eye(3)
    return eye + a * K + b * K2, eye - b * K + c * K2


def project(
    cameras: FloatArray,
    points: FloatArray,
    camera_index: np.ndarray,
    point_index: np.ndarray,
    *,
    jacobian: bool = True,
) -> BALProjection:
    """Project points into BAL cameras (the model in the module notes), with derivatives.

    Parameters
    ----------
    cameras : (C, 9) ndarray
        :data:`BAL_CAMERA_NAMES` per camera.
    points : (P, 3) ndarray
        World coordinates.
    camera_index, point_index : (N,) ndarray of int
        The camera and point of each observation.
    jacobian : bool
        Also return the analytic derivatives.

    Returns
    -------
    BALProjection
    """
    R, Jr = rodrigues(cameras[:, :3])
    X = points[point_index]
    Rc = R[camera_index]
    P = np.einsum("nij,nj->ni", Rc, X) + cameras[camera_index, 3:6]
    f = cameras[camera_index, 6]
    k1 = cameras[camera_index, 7]
    k2 = cameras[camera_index, 8]
    z = P[:, 2]
    p = -P[:, :2] / z[:, None]
    n2 = np.einsum("ni,ni->n", p, p)
    r = 1.0 + n2 * (k1 + k2 * n2)
    pixel = (f * r)[:, None] * p
    if not jacobian:
        return BALProjection(pixel, z, np.empty((0, 2, 9)), np.empty((0, 2, 3)))
    # ∂pixel/∂p = f·(r·I + 2·(k1 + 2·k2·‖p‖²)·p·pᵀ)
    s = 2.0 * (k1 + 2.0 * k2 * n2)
    d_p = s[:, None, None] * p[:, :, None] * p[:, None, :]
    d_p[:, 0, 0] += r
    d_p[:, 1, 1] += r
    d_p *= f[:, None, None]
    # ∂p/∂P = [[−1/z, 0, −p_x/z], [0, −1/z, −p_y/z]]  (p = −P_xy/z)
    inv = 1.0 / z
    dp_dP = np.zeros((len(z), 2, 3))
    dp_dP[:, 0, 0] = -inv
    dp_dP[:, 1, 1] = -inv
    dp_dP[:, :, 2] = -p * inv[:, None]
    A = d_p @ dp_dP  # ∂pixel/∂P, (N, 2, 3)
    d_point = A @ Rc
    d_camera = np.empty((len(z), 2, 9))
    # ∂P/∂ω = −R·[X]×·J_r(ω)
    d_camera[:, :, 0:3] = -(d_point @ _skew(X)) @ Jr[camera_index]
    d_camera[:, :, 3:6] = A
    d_camera[:, :, 6] = r[:, None] * p
    d_camera[:, :, 7] = (f * n2)[:, None] * p
    d_camera[:, :, 8] = (f * n2 * n2)[:, None] * p
    return BALProjection(pixel, z, d_camera, d_point)
