"""The bundle adjustment's observation model: collinearity with additional parameters.

For a point ``X`` observed at ``(x, y)`` (image mm) in an image with perspective centre ``C`` and
rotation ``R = Rx(ω)·Ry(κ)·Rz(φ)``, taken with a camera of principal distance ``c`` (signed, see
:mod:`spg.geometry.camera`) and principal point ``(xp, yp)``::

    x − xp + Δx = c·R1/R3,     y − yp + Δy = c·R2/R3          (Eq. 2.16-2.19, 2.48-2.49)

with ``(R1, R2, R3) = R·(X − C)`` (Eq. 2.13-2.15).  The corrections Δ are functions of the
observed reduced coordinates ``x̄ = x − xp``, ``ȳ = y − yp`` and are built in this order:

1. **Affinity and shear of the sensor raster** (optional, ``b1``, ``b2``): the metric coordinates
   of the measurement are ``x̃ = (1 + b1)·x̄ + b2·ȳ``, ``ỹ = ȳ``.  A CCD's pixel spacing
   differs in x and y (aspect ratio, §2.4) and its axes may not be quite perpendicular; this
   comes first because it is a property of the raster the lens image is measured on.
2. **Lens corrections** at ``(x̃, ỹ)``: Brown's radial ``k1, k2, k3`` and decentring ``p1, p2``
   (Eq. 2.45, :mod:`spg.geometry.distortion`) or El-Hakim's ``a1 … a7`` (Eq. 2.47,
   :mod:`spg.geometry.elhakim`).

so that the corrected reduced coordinate is ``u = (x̃, ỹ) + Δlens(x̃, ỹ)`` and the total
correction of Eq. 2.48 is ``Δ = u − (x̄, ȳ)``.

The *misclosure* of an observation is ``v = c·(R1, R2)/R3 − u``: the correction to the (corrected)
observation that makes Eq. 2.48-2.49 hold, as in Eq. 2.22-2.23 where ``∂F/∂x = 1``.  This is the
"backward" photogrammetric formulation also used by DBAT and by the thesis' own program: the
residuals live in the corrected image, in image mm.

Every quantity here is vectorised over observations; the interior orientation is passed as one
row of :data:`INTERIOR_NAMES` per observation so that cameras with different additional
parameters are handled by one call.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from spg.geometry.elhakim import EL_HAKIM_NAMES, el_hakim_correction, el_hakim_jacobians
from spg.geometry.newton import invert_corrections
from spg.geometry.validate import FloatArray

__all__ = [
    "EXTERIOR_NAMES",
    "INTERIOR_NAMES",
    "AdditionalParameters",
    "Linearisation",
    "brown_jacobians",
    "continuous_angles",
    "corrected",
    "interior_names",
    "linearise",
    "observed_from_ideal",
    "rotations_and_axes",
]

#: The interior parameters every camera row carries, in this order (inactive ones are 0).
INTERIOR_NAMES: tuple[str, ...] = (
    "c",
    "xp",
    "yp",
    "k1",
    "k2",
    "k3",
    "p1",
    "p2",
    *EL_HAKIM_NAMES,
    "b1",
    "b2",
)
#: The exterior parameters of an image, in this order (mm and radians).
EXTERIOR_NAMES: tuple[str, ...] = ("Xc", "Yc", "Zc", "omega", "kappa", "phi")

_I = {name: i for i, name in enumerate(INTERIOR_NAMES)}
_BROWN = slice(_I["k1"], _I["p2"] + 1)
_ELH = slice(_I["a1"], _I["a7"] + 1)
_B1, _B2 = _I["b1"], _I["b2"]
N_INTERIOR = len(INTERIOR_NAMES)


class AdditionalParameters(enum.Enum):
    """Which lens corrections a camera carries (§2.2.2)."""

    NONE = "none"
    """An ideal lens: only c, xp, yp."""
    BROWN = "brown"
    """Brown's radial k1, k2, k3 and decentring p1, p2 (Eq. 2.45)."""
    EL_HAKIM = "el-hakim"
    """El-Hakim's a1 … a7 for CCD images (Eq. 2.47)."""


def interior_names(model: AdditionalParameters, affinity: bool = False) -> tuple[str, ...]:
    """The interior parameters a camera with ``model`` (and optionally affinity) carries.

    Parameters
    ----------
    model : AdditionalParameters
    affinity : bool, optional
        Add the raster's affinity ``b1`` and shear ``b2``.

    Returns
    -------
    tuple of str
        Names from :data:`INTERIOR_NAMES`, in that order.
    """
    names: list[str] = ["c", "xp", "yp"]
    if model is AdditionalParameters.BROWN:
        names += ["k1", "k2", "k3", "p1", "p2"]
    elif model is AdditionalParameters.EL_HAKIM:
        names += list(EL_HAKIM_NAMES)
    if affinity:
        names += ["b1", "b2"]
    return tuple(names)


# ---------------------------------------------------------------------------------------------
# lens and raster corrections


def brown_jacobians(
    xy: FloatArray, k: FloatArray, p: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Brown's corrections (Eq. 2.45) and their derivatives, one coefficient row per point.

    Parameters
    ----------
    xy : (N, 2) ndarray
        Reduced coordinates, mm.
    k : (N, 3) ndarray
        k1 (mm⁻²), k2 (mm⁻⁴), k3 (mm⁻⁶).
    p : (N, 2) ndarray
        p1, p2 (mm⁻¹).

    Returns
    -------
    delta : (N, 2) ndarray
        ``(Δx, Δy)``, mm; equal to :meth:`BrownDistortion.correction`.
    d_coef : (N, 2, 5) ndarray
        Derivatives with respect to ``[k1, k2, k3, p1, p2]``.
    d_xy : (N, 2, 2) ndarray
        Derivatives with respect to ``(x, y)``.
    """
    x, y = xy[:, 0], xy[:, 1]
    k1, k2, k3 = k[:, 0], k[:, 1], k[:, 2]
    p1, p2 = p[:, 0], p[:, 1]
    r2 = x * x + y * y
    rho = r2 * (k1 + r2 * (k2 + r2 * k3))
    drho = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # dρ/d(r²)
    delta = np.empty_like(xy)
    delta[:, 0] = x * rho + p1 * (r2 + 2 * x * x) + 2 * p2 * x * y
    delta[:, 1] = y * rho + 2 * p1 * x * y + p2 * (r2 + 2 * y * y)
    n = xy.shape[0]
    d_coef = np.empty((n, 2, 5))
    d_coef[:, 0, 0], d_coef[:, 1, 0] = x * r2, y * r2
    d_coef[:, 0, 1], d_coef[:, 1, 1] = x * r2**2, y * r2**2
    d_coef[:, 0, 2], d_coef[:, 1, 2] = x * r2**3, y * r2**3
    d_coef[:, 0, 3], d_coef[:, 1, 3] = r2 + 2 * x * x, 2 * x * y
    d_coef[:, 0, 4], d_coef[:, 1, 4] = 2 * x * y, r2 + 2 * y * y
    d_xy = np.empty((n, 2, 2))
    d_xy[:, 0, 0] = rho + 2 * x * x * drho + 6 * p1 * x + 2 * p2 * y
    d_xy[:, 0, 1] = 2 * x * y * drho + 2 * p1 * y + 2 * p2 * x
    d_xy[:, 1, 0] = 2 * x * y * drho + 2 * p1 * y + 2 * p2 * x
    d_xy[:, 1, 1] = rho + 2 * y * y * drho + 2 * p1 * x + 6 * p2 * y
    return delta, d_coef, d_xy


@dataclass(frozen=True)
class Corrected:
    """Corrected reduced observations and their derivatives (see the module notes).

    Attributes
    ----------
    u : (N, 2) ndarray
        ``(x̃, ỹ) + Δlens(x̃, ỹ)``, mm.
    d_reduced : (N, 2, 2) ndarray
        ``∂u/∂(x̄, ȳ)``.
    d_interior : (N, 2, P) ndarray
        ``∂u/∂(interior)`` in the order of :data:`INTERIOR_NAMES` (zero for ``c``).
    """

    u: FloatArray
    d_reduced: FloatArray
    d_interior: FloatArray


def corrected(
    xy: FloatArray,
    interior: FloatArray,
    *,
    jacobian: bool = True,
    lens: frozenset[AdditionalParameters] | None = None,
) -> Corrected:
    """Apply the raster and lens corrections to observed image coordinates (Eq. 2.48-2.49).

    Parameters
    ----------
    xy : (N, 2) ndarray
        Observed image coordinates, mm.
    interior : (N, P) ndarray
        One row of :data:`INTERIOR_NAMES` values per observation.
    jacobian : bool, optional
        Also compute the derivatives (otherwise they are empty arrays).
    lens : frozenset of AdditionalParameters, optional
        The lens models whose coefficient derivatives are needed (all by default); leaving one
        out skips its derivatives, which are then zero.

    Returns
    -------
    Corrected
    """
    n = xy.shape[0]
    reduced = xy - interior[:, 1:3]
    b1, b2 = interior[:, _B1], interior[:, _B2]
    metric = np.empty_like(reduced)
    metric[:, 0] = (1.0 + b1) * reduced[:, 0] + b2 * reduced[:, 1]
    metric[:, 1] = reduced[:, 1]
    k, p = interior[:, _BROWN][:, :3], interior[:, _BROWN][:, 3:]
    a = interior[:, _ELH]
    if not jacobian:
        u = metric.copy()
        if np.any(interior[:, _BROWN]):
            u += brown_jacobians(metric, k, p)[0]
        if np.any(a):
            u += el_hakim_correction(metric, a)
        return Corrected(u, np.empty((0, 2, 2)), np.empty((0, 2, N_INTERIOR)))
    d_int = np.zeros((n, 2, N_INTERIOR))
    want = lens if lens is not None else frozenset(AdditionalParameters)
    u = metric.copy()
    M = np.broadcast_to(np.eye(2), (n, 2, 2)).copy()  # ∂u/∂(x̃, ỹ)
    # The coefficient derivatives are needed even where the coefficients are still zero.
    if AdditionalParameters.BROWN in want or np.any(interior[:, _BROWN]):
        delta_b, d_coef_b, d_xy_b = brown_jacobians(metric, k, p)
        d_int[:, :, _BROWN] = d_coef_b
        u += delta_b
        M += d_xy_b
    if AdditionalParameters.EL_HAKIM in want or np.any(a):
        d_coef_e, d_xy_e = el_hakim_jacobians(metric, a)
        d_int[:, :, _ELH] = d_coef_e
        if np.any(a):
            u += el_hakim_correction(metric, a)
            M += d_xy_e
    # ∂(x̃, ỹ)/∂(x̄, ȳ) = [[1 + b1, b2], [0, 1]]
    d_red = np.empty((n, 2, 2))
    d_red[:, :, 0] = M[:, :, 0] * (1.0 + b1)[:, None]
    d_red[:, :, 1] = M[:, :, 0] * b2[:, None] + M[:, :, 1]
    d_int[:, :, 1] = -d_red[:, :, 0]  # x̄ = x − xp
    d_int[:, :, 2] = -d_red[:, :, 1]
    d_int[:, :, _B1] = M[:, :, 0] * reduced[:, 0:1]
    d_int[:, :, _B2] = M[:, :, 0] * reduced[:, 1:2]
    return Corrected(u, d_red, d_int)


def observed_from_ideal(
    ideal: FloatArray, interior: FloatArray, *, tol: float = 1e-13, max_iter: int = 50
) -> FloatArray:
    """Observed image coordinates whose corrected value is ``ideal`` (inverse of :func:`corrected`).

    Parameters
    ----------
    ideal : (N, 2) ndarray
        Ideal reduced coordinates ``c·(R1, R2)/R3``, mm.
    interior : (N, P) ndarray
        Interior rows (:data:`INTERIOR_NAMES`).
    tol : float, optional
        Convergence tolerance, mm.
    max_iter : int, optional
        Most Newton steps.

    Returns
    -------
    (N, 2) ndarray
        Observed image coordinates (principal point included), mm.

    Raises
    ------
    ConvergenceError
        When Newton's method does not converge (corrections too strong for the image).
    """

    def residual_and_jacobian(xy: FloatArray) -> tuple[FloatArray, FloatArray]:
        corr = corrected(xy, interior)
        return corr.u - ideal, corr.d_reduced

    return invert_corrections(
        ideal + interior[:, 1:3],
        residual_and_jacobian,
        tol=tol,
        max_iter=max_iter,
        failure=(
            "the image corrections could not be inverted: the model is too strong for the image"
        ),
    )


# ---------------------------------------------------------------------------------------------
# collinearity


def rotations_and_axes(exterior: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation matrices and the axes of their angle derivatives, per image.

    With ``R = Rx(ω)·Ry(κ)·Rz(φ)`` (Eq. 2.5-2.6), ``∂R/∂θ = [a_θ]×·R`` for each angle θ, where
    ``a_ω = e_x``, ``a_κ = Rx(ω)·e_y`` and ``a_φ = Rx(ω)·Ry(κ)·e_z`` (the third column of R).
    So ``∂q/∂θ = a_θ × q`` for ``q = R·(X − C)``: no derivative matrices are needed.

    Parameters
    ----------
    exterior : (K, 6) ndarray
        Rows ``Xc, Yc, Zc, ω, κ, φ`` (mm, radians).

    Returns
    -------
    R : (K, 3, 3) ndarray
    axes : (K, 3, 3) ndarray
        ``axes[k, i]`` is ``a_θ`` for θ = ω, κ, φ (i = 0, 1, 2).
    """
    om, ka, ph = exterior[:, 3], exterior[:, 4], exterior[:, 5]
    so, co = np.sin(om), np.cos(om)
    sk, ck = np.sin(ka), np.cos(ka)
    sp, cp = np.sin(ph), np.cos(ph)
    R = np.empty((exterior.shape[0], 3, 3))
    # Eq. 2.6, element by element.
    R[:, 0, 0] = ck * cp
    R[:, 0, 1] = -ck * sp
    R[:, 0, 2] = sk
    R[:, 1, 0] = co * sp + so * sk * cp
    R[:, 1, 1] = co * cp - so * sk * sp
    R[:, 1, 2] = -so * ck
    R[:, 2, 0] = so * sp - co * sk * cp
    R[:, 2, 1] = so * cp + co * sk * sp
    R[:, 2, 2] = co * ck
    axes = np.zeros((exterior.shape[0], 3, 3))
    axes[:, 0, 0] = 1.0
    axes[:, 1, 1], axes[:, 1, 2] = co, so
    axes[:, 2] = R[:, :, 2]
    return R, axes


def continuous_angles(
    angles: tuple[float, float, float], previous: FloatArray
) -> tuple[float, float, float]:
    """The representation of a rotation's ``(ω, κ, φ)`` closest to ``previous`` (radians).

    ``(ω, κ, φ)`` and ``(ω + π, π − κ, φ + π)`` give the same matrix (Eq. 2.6), and every angle
    is defined modulo 2π; of these the one nearest to ``previous`` keeps reported angles
    continuous with the provisional values (e.g. ω = 198° stays 198°, not −162°).
    """
    om, ka, ph = angles
    best: tuple[float, float, float] = angles
    best_d = np.inf
    for cand in ((om, ka, ph), (om + np.pi, np.pi - ka, ph + np.pi)):
        wrapped = tuple(
            float(a + 2 * np.pi * np.round((p - a) / (2 * np.pi)))
            for a, p in zip(cand, previous, strict=True)
        )
        d = float(np.sum((np.array(wrapped) - previous) ** 2))
        if d < best_d:
            best, best_d = (wrapped[0], wrapped[1], wrapped[2]), d
    return best


@dataclass(frozen=True)
class Linearisation:
    """Misclosures and design-matrix blocks of a set of observations (Eq. 2.20-2.24).

    Attributes
    ----------
    misclosure : (N, 2) ndarray
        ``v = c·(R1, R2)/R3 − u`` in image mm (the residuals at the current values).
    d_point : (N, 2, 3) ndarray
        ``∂v/∂(X, Y, Z)``.
    d_exterior : (N, 2, 6) ndarray
        ``∂v/∂(Xc, Yc, Zc, ω, κ, φ)``.
    d_interior : (N, 2, P) ndarray
        ``∂v/∂(interior)`` in the order of :data:`INTERIOR_NAMES`.
    depth : (N,) ndarray
        ``R3·c``, positive for points in front of the camera.
    """

    misclosure: FloatArray
    d_point: FloatArray
    d_exterior: FloatArray
    d_interior: FloatArray
    depth: FloatArray


def linearise(
    xy: FloatArray,
    interior: FloatArray,
    points: FloatArray,
    centres: FloatArray,
    R: FloatArray,
    axes: FloatArray,
    *,
    jacobian: bool = True,
    lens: frozenset[AdditionalParameters] | None = None,
) -> Linearisation:
    """Evaluate Eq. 2.48-2.49 and its derivatives for N observations.

    Parameters
    ----------
    xy : (N, 2) ndarray
        Observed image coordinates, mm.
    interior : (N, P) ndarray
        Interior row of each observation's camera (:data:`INTERIOR_NAMES`).
    points : (N, 3) ndarray
        Object point of each observation, mm.
    centres : (N, 3) ndarray
        Perspective centre of each observation's image, mm.
    R, axes : (N, 3, 3) ndarray
        Rotation and derivative axes of each observation's image (:func:`rotations_and_axes`).
    jacobian : bool, optional
        Also compute the design-matrix blocks (otherwise they are empty).
    lens : frozenset of AdditionalParameters, optional
        Lens models whose coefficient derivatives are needed (see :func:`corrected`).

    Returns
    -------
    Linearisation
    """
    d = points - centres
    q = np.einsum("nij,nj->ni", R, d)  # (R1, R2, R3), Eq. 2.13-2.15
    c = interior[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv3 = 1.0 / q[:, 2]
        ratio = q[:, :2] * inv3[:, None]
    corr = corrected(xy, interior, jacobian=jacobian, lens=lens)
    v = c[:, None] * ratio - corr.u
    depth = q[:, 2] * c
    if not jacobian:
        empty = np.empty((0, 2, 3))
        return Linearisation(v, empty, np.empty((0, 2, 6)), np.empty((0, 2, N_INTERIOR)), depth)
    n = xy.shape[0]
    f_q = np.zeros((n, 2, 3))  # ∂(c·q12/q3)/∂q
    cq = c * inv3
    f_q[:, 0, 0] = cq
    f_q[:, 1, 1] = cq
    f_q[:, 0, 2] = -cq * ratio[:, 0]
    f_q[:, 1, 2] = -cq * ratio[:, 1]
    d_point = np.einsum("nij,njk->nik", f_q, R)
    d_ext = np.empty((n, 2, 6))
    d_ext[:, :, :3] = -d_point
    dq_dangle = np.cross(axes, q[:, None, :])  # (n, 3 angles, 3 components)
    d_ext[:, :, 3:] = np.einsum("nij,nkj->nik", f_q, dq_dangle)
    d_int = -corr.d_interior
    d_int[:, :, 0] = ratio
    return Linearisation(v, d_point, d_ext, d_int, depth)
