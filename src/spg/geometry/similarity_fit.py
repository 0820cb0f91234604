"""The least-squares adjustment of the similarity transform (Eq. 8.1-8.2, §8.4.2).

The adjustment (:func:`fit_similarity`)
---------------------------------------
1. **Closed form** (Umeyama, 1991, doi:10.1109/34.88573; Horn, 1987): the SVD of the
   cross-covariance of the reduced points gives the least-squares rotation (a proper one, det +1)
   and scale.  This is the provisional solution, and on its own the non-iterative transform of
   :func:`spg.geometry.similarity.similarity_closed_form`.
2. **Iterative least squares** (Gauss-Newton, :func:`spg.geometry.lsq.gauss_newton`) on
   Thompson's Rodrigues parameters and the scale, with the coordinates reduced to their centroids
   (§8.4.2).  The unknowns are ``x = (a, b, c, s, t⁰x, t⁰y, t⁰z)``: the Rodrigues parameters of a
   rotation *relative to the provisional one*, ``R = R(a, b, c)·R₀`` with
   ``R(a, b, c) = (I − S)⁻¹(I + S)`` (:func:`~spg.geometry.rotation.matrix_from_rodrigues`),
   and the translation of the reduced systems ``t⁰`` (zero at the solution, but it carries three
   of the seven degrees of freedom and their share of the redundancy).  Relative parameters keep
   the iteration well defined for any rotation — Rodrigues parameters of the rotation itself are
   infinite at 180°, which a scan frame can well be from the beam frame — and the reported
   Rodrigues parameters of ``R`` and their standard deviations follow by propagation.
   The observations are the *new* coordinates (unit weights); the old ones are held fixed.

Results: the transform, scale, rotation, Rodrigues parameters, translation and their standard
deviations from ``σ̂0²·N⁻¹``, the residuals ``v = transformed − observed new`` per point, σ̂0
(Eq. 2.27), the mean discrepancy-vector length (Fig. 9.5), and data snooping
(:func:`spg.geometry.snooping.snoop`) naming the gross-error suspects — a misidentified reference
target shows up as the largest standardized residual.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import ConvergenceError, InputError
from spg.geometry.lsq import LSQResult, gauss_newton
from spg.geometry.rotation import (
    matrix_from_rodrigues,
    quaternion_from_matrix,
)
from spg.geometry.similarity import (
    ScaleMode,
    Similarity,
    TransformView,
    held_scale,
    point_pairs,
    umeyama,
)
from spg.geometry.snooping import Snooping, Suspect, snoop
from spg.geometry.validate import FloatArray, as_array

__all__ = ["SimilarityFit", "TransformedPoints", "fit_similarity"]

_AXES = ("X", "Y", "Z")
_I3 = np.eye(3)
_I3.setflags(write=False)


def _cross(u: FloatArray, v: FloatArray) -> FloatArray:
    """``u × v`` for two 3-vectors, written out (``np.cross`` costs ~15 µs)."""
    a, b, c = u.tolist()
    d, e, f = v.tolist()
    return np.array([b * f - c * e, c * d - a * f, a * e - b * d])


def _skew(v: FloatArray) -> FloatArray:
    """``[v]×`` without argument checks (inner loops; :func:`rotation.skew` is the public one)."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


# ---------------------------------------------------------------------------------------------
# results


@dataclass(frozen=True)
class TransformedPoints:
    """Points carried through a fitted transform with propagated uncertainty.

    Attributes
    ----------
    points : (N, 3) ndarray of float64
        Coordinates in the target frame, mm.
    covariance : (N, 3, 3) ndarray of float64
        Their covariance from the transform parameters' covariance, mm².
    std : (N, 3) ndarray of float64
        Standard deviations, mm.
    frame : str
        The frame of ``points``.
    """

    points: FloatArray
    covariance: FloatArray
    std: FloatArray
    frame: str


@dataclass(frozen=True)
class SimilarityFit(TransformView):
    """A least-squares similarity transform and its statistics (Eq. 8.1-8.2, §8.4.2).

    Attributes
    ----------
    transform : Similarity
        ``new = t + s·R·old`` with its frames.
    scale_mode : ScaleMode
    scale_std : float
        Standard deviation of the scale (0 when held fixed).
    rodrigues : (3,) ndarray of float64
        Thompson's Rodrigues parameters (a, b, c) of ``R``; ``inf`` at exactly 180°.
    rodrigues_std : (3,) ndarray of float64
        Their standard deviations.
    translation_std : (3,) ndarray of float64
        Standard deviations of ``t``, mm.
    residuals : (N, 3) ndarray of float64
        ``v = transformed − observed new``, mm.
    sigma0 : float
        A-posteriori standard deviation of unit weight, mm (Eq. 2.27).
    dof : int
        ``3N − 7`` (``3N − 6`` with the scale fixed).
    iterations : int
        Gauss-Newton linearisations after the closed-form provisional values.
    mean_discrepancy : float
        Mean length of the discrepancy vectors ``|v_i|``, mm (the thesis' Fig. 9.5 measure).
    ids : tuple of str
        Point ids (row numbers as text when none were given).
    suspects : tuple of Suspect
        Points with a standardized residual beyond the critical value, largest ``|w|`` first.
    snooping : Snooping
        The full data-snooping result (per coordinate, in point-major order X, Y, Z).
    parameters : (U,) ndarray of float64
        The adjusted unknowns ``(a, b, c[, s], t⁰x, t⁰y, t⁰z)`` relative to the provisional
        rotation and the centroids (see the module notes).
    covariance : (U, U) ndarray of float64
        Their covariance, ``σ²·N⁻¹``.
    centroid : (3,) ndarray of float64
        Centre of gravity of the old points (source frame, mm), to which the adjustment was
        reduced (Eq. 8.2); transformed points are least uncertain there.
    """

    transform: Similarity
    scale_mode: ScaleMode
    scale_std: float
    rodrigues: FloatArray
    rodrigues_std: FloatArray
    translation_std: FloatArray
    residuals: FloatArray
    sigma0: float
    dof: int
    iterations: int
    mean_discrepancy: float
    ids: tuple[str, ...]
    suspects: tuple[Suspect, ...]
    snooping: Snooping
    parameters: FloatArray
    covariance: FloatArray
    centroid: FloatArray
    _rotation0: FloatArray = field(repr=False)

    @property
    def ranking(self) -> tuple[Suspect, ...]:
        """Every point by its largest ``|w|``, largest first, significant or not.

        With σ̂0 (no a-priori σ) two swapped targets inflate σ̂0 and mask each other: neither
        need exceed the critical value, but they still head this ranking — the first point to
        check when σ̂0 is implausibly large (§8.4.2: "very poor residuals").
        """
        w = np.abs(np.asarray(self.snooping.w)).reshape(-1, 3)
        axis = np.argmax(w, axis=1)
        order = np.argsort(-w.max(axis=1), kind="stable")
        return tuple(
            Suspect(
                index=int(i),
                id=self.ids[i],
                w=float(self.snooping.w[3 * i + axis[i]]),
                axis=_AXES[axis[i]],
            )
            for i in order
        )

    @property
    def discrepancies(self) -> FloatArray:
        """``(N,)`` lengths of the discrepancy vectors ``|v_i|``, mm."""
        return np.sqrt(np.einsum("ij,ij->i", self.residuals, self.residuals))

    def apply_with_std(self, points: ArrayLike) -> TransformedPoints:
        """Transform points (e.g. tumour and entry point) with propagated uncertainty.

        ``p_new = c_new + t⁰ + s·R(a, b, c)·R₀·(p − c_old)``; its covariance is
        ``J·Σx·Jᵀ`` with ``J`` the derivatives with respect to the adjusted unknowns.  The
        points themselves are taken as error-free in the source frame.

        Parameters
        ----------
        points : (N, 3) array_like
            Points in the source frame, mm.

        Returns
        -------
        TransformedPoints
        """
        p = as_array(points, (None, 3), "points")
        d = p - self.centroid
        J = _jacobian(
            self.parameters, d, self._rotation0, self.scale_mode is ScaleMode.FREE, self.scale
        )  # (3N, U)
        J = J.reshape(p.shape[0], 3, -1)
        cov = np.einsum("nij,jk,nlk->nil", J, self.covariance, J)
        out = self.apply(p)
        std = np.sqrt(np.einsum("nii->ni", cov))
        for a in (out, cov, std):
            a.setflags(write=False)
        return TransformedPoints(points=out, covariance=cov, std=std, frame=self.target)


# ---------------------------------------------------------------------------------------------
# iterative least squares


def _jacobian(
    x: FloatArray, old0: FloatArray, R0: FloatArray, free_scale: bool, fixed_scale: float
) -> FloatArray:
    """``(3N, U)`` derivatives of ``t⁰ + s·R(g)·R₀·old⁰`` with respect to ``(g[, s], t⁰)``.

    From ``(I − S)·R = I + S``: ``dR = (I − S)⁻¹·dS·(I + R)``, and with ``dS = ½[e_k]×``
    ``∂(R·p)/∂g = −½·(I − S)⁻¹·[(I + R)·p]×``.
    """
    g = x[:3]
    s = x[3] if free_scale else fixed_scale
    S = 0.5 * _skew(g)
    Rg = _cayley(g)
    M = np.linalg.inv(_I3 - S)
    p = old0 @ R0.T  # R₀·old⁰
    q = p + p @ Rg.T  # (I + R)·p
    n = old0.shape[0]
    u = 7 if free_scale else 6
    J = np.zeros((n, 3, u))
    Q = np.zeros((n, 3, 3))  # [q]× per point
    Q[:, 0, 1], Q[:, 0, 2] = -q[:, 2], q[:, 1]
    Q[:, 1, 0], Q[:, 1, 2] = q[:, 2], -q[:, 0]
    Q[:, 2, 0], Q[:, 2, 1] = -q[:, 1], q[:, 0]
    J[:, :, :3] = -0.5 * s * np.einsum("ij,njk->nik", M, Q)
    if free_scale:
        J[:, :, 3] = p @ Rg.T
    J[:, :, u - 3 :] = np.eye(3)
    return J.reshape(3 * n, u)


def _model(
    x: FloatArray, old0: FloatArray, R0: FloatArray, free_scale: bool, fixed_scale: float
) -> FloatArray:
    """``(N, 3)`` reduced new coordinates ``t⁰ + s·R(g)·R₀·old⁰``."""
    s = x[3] if free_scale else fixed_scale
    R = _cayley(x[:3]) @ R0
    return x[-3:] + s * (old0 @ R.T)


def _cayley(g: FloatArray) -> FloatArray:
    """Thompson's ``R = (I − S)⁻¹(I + S)`` for the adjustment's inner loop.

    The closed form of :func:`spg.geometry.rotation.matrix_from_rodrigues` without its argument
    checks (the tests hold the two equal).
    """
    S = 0.5 * _skew(g)
    return _I3 + (2.0 / (1.0 + 0.25 * float(g @ g))) * (S + S @ S)


def _rodrigues_and_jacobian(g: FloatArray, R0: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rodrigues parameters of ``R(g)·R₀`` and their ``(3, 3)`` derivative with respect to ``g``.

    With Gibbs vectors ``ρ = abc/2`` (``ρ = tan(θ/2)·axis``) rotations compose as quaternions
    ``(1, ρ_g)⊗(1, ρ₀)``: ``ρ = (ρ_g + ρ₀ + ρ_g × ρ₀)/(1 − ρ_g·ρ₀)``.  Its derivative with
    respect to ``ρ_g`` is ``(I − [ρ₀]×)/d + n·ρ₀ᵀ/d²`` (``n``, ``d`` numerator and denominator),
    which equals ``∂abc/∂g``.  At 180° (``d = 0``) the parameters are infinite.
    """
    q0 = quaternion_from_matrix(R0)
    rho_g = 0.5 * g
    if q0[0] <= 1e-15:
        rho0 = np.full(3, np.inf)
        return rho0, np.full((3, 3), np.inf)
    rho0 = q0[1:] / q0[0]
    num = rho_g + rho0 + _cross(rho_g, rho0)
    den = 1.0 - float(rho_g @ rho0)
    if abs(den) <= 1e-15:
        return np.full(3, np.inf), np.full((3, 3), np.inf)
    D = (_I3 - _skew(rho0)) / den + np.outer(num, rho0) / den**2
    return 2.0 * num / den, D


def fit_similarity(
    old: ArrayLike,
    new: ArrayLike,
    *,
    source: str,
    target: str,
    ids: Sequence[str] | None = None,
    scale: ScaleMode = ScaleMode.FREE,
    fixed_scale: float = 1.0,
    a_priori_sigma: float | None = None,
    alpha: float = 0.001,
    max_iterations: int = 20,
    tolerance: float = 1e-12,
) -> SimilarityFit:
    """Least-squares similarity ``new = t + s·R·old`` with statistics (Eq. 8.1-8.2, §8.4.2).

    Parameters
    ----------
    old : (N, 3) array_like
        Points in the source frame (e.g. scan), mm; N ≥ 3 and not collinear.
    new : (N, 3) array_like
        The same points observed in the target frame (e.g. beam), mm.
    source, target : str
        Frame names carried by the result.
    ids : sequence of str, optional
        Point ids for the suspects list; row numbers when omitted.
    scale : ScaleMode, optional
        FREE (default: 7 parameters) or FIXED at ``fixed_scale`` (6 parameters).
    fixed_scale : float, optional
        Scale held when ``scale`` is FIXED (default 1).
    a_priori_sigma : float, optional
        A-priori standard deviation of the new coordinates, mm.  When given the covariances use
        it and data snooping uses Baarda's w-test; otherwise σ̂0 and Pope's τ-test.
    alpha : float, optional
        Significance level of the data-snooping test per coordinate (default 0.001).
    max_iterations : int, optional
        Most Gauss-Newton linearisations.
    tolerance : float, optional
        Convergence tolerance of :func:`spg.geometry.lsq.gauss_newton`.

    Returns
    -------
    SimilarityFit

    Raises
    ------
    DegenerateGeometry
        Fewer than 3 points, collinear points, or singular normal equations.
    ConvergenceError
        When the adjustment does not converge.
    InputError
        Mismatched ids, a non-positive ``fixed_scale`` or ``a_priori_sigma``.
    """
    a, b = point_pairs(old, new)
    n = a.shape[0]
    fixed = held_scale(scale, fixed_scale)
    free = fixed is None
    if ids is None:
        names = tuple(str(i) for i in range(n))
    else:
        names = tuple(str(i) for i in ids)
        if len(names) != n:
            raise InputError(f"{len(names)} ids for {n} points", field="ids")
    if a_priori_sigma is not None and not (math.isfinite(a_priori_sigma) and a_priori_sigma > 0):
        raise InputError(f"must be positive, got {a_priori_sigma}", field="a_priori_sigma")
    # §8.4.2: reduce both systems to their centres of gravity (Eq. 8.2).
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    a0, b0 = a - ca, b - cb
    s0, R0 = umeyama(a0, b0, fixed)  # provisional values
    hold = 1.0 if fixed is None else fixed
    x0 = np.concatenate([np.zeros(3), [s0] if free else [], np.zeros(3)])

    def residual(x: FloatArray) -> FloatArray:
        return (_model(x, a0, R0, free, hold) - b0).ravel()  # v = transformed − observed

    def jacobian(x: FloatArray) -> FloatArray:
        return _jacobian(x, a0, R0, free, hold)

    lsq: LSQResult = gauss_newton(
        residual, jacobian, x0, max_iterations=max_iterations, tolerance=tolerance
    )
    if not lsq.converged:
        raise ConvergenceError(
            f"the similarity adjustment did not converge in {max_iterations} iterations"
        )
    x = lsq.x
    sigma2 = lsq.sigma0**2 if a_priori_sigma is None else float(a_priori_sigma) ** 2
    cov = sigma2 * lsq.cofactor
    g = x[:3]
    s = float(x[3]) if free else hold
    R = matrix_from_rodrigues(g) @ R0
    t0 = x[-3:]
    translation = cb + t0 - s * (R @ ca)
    transform = Similarity(s, R, translation, source, target)

    abc, D = _rodrigues_and_jacobian(g, R0)
    if np.all(np.isfinite(D)):
        abc_std = np.sqrt(np.diag(D @ cov[:3, :3] @ D.T))
    else:  # a rotation of exactly 180°: Rodrigues parameters are infinite
        abc_std = np.full(3, np.inf)
    # t = c_new + t⁰ − s·R(g)·R₀·c_old: propagate through the same Jacobian as any point.
    Jt = _jacobian(x, -ca[None, :], R0, free, hold)  # derivatives of t⁰ + s·R·(−c_old)
    t_cov = Jt @ cov @ Jt.T
    v = lsq.residuals.reshape(n, 3)
    sn = snoop(
        lsq.jacobian,
        lsq.residuals,
        None,
        lsq.sigma0,
        alpha=alpha,
        a_priori_sigma=a_priori_sigma,
        cofactor=lsq.cofactor,
    )
    # Residuals at the rounding level of the coordinates (noise-free data) are not normally
    # distributed and carry no information: no point can be a gross-error suspect then.
    spread = math.sqrt(float(np.einsum("ij,ij->", b0, b0)) / n)
    resolved = (a_priori_sigma is not None) or lsq.sigma0 > 1e-10 * spread
    suspects = _suspects(sn, names) if resolved else ()
    for arr in (abc, abc_std, v, cov):
        arr.setflags(write=False)
    return SimilarityFit(
        transform=transform,
        scale_mode=ScaleMode.FREE if free else ScaleMode.FIXED,
        scale_std=float(math.sqrt(cov[3, 3])) if free else 0.0,
        rodrigues=abc,
        rodrigues_std=abc_std,
        translation_std=np.sqrt(np.diag(t_cov)),
        residuals=v,
        sigma0=lsq.sigma0,
        dof=lsq.dof,
        iterations=lsq.iterations,
        mean_discrepancy=float(np.mean(np.sqrt(np.einsum("ij,ij->i", v, v)))),
        ids=names,
        suspects=suspects,
        snooping=sn,
        parameters=x,
        covariance=cov,
        _rotation0=R0,
        centroid=ca,
    )


def _suspects(sn: Snooping, names: tuple[str, ...]) -> tuple[Suspect, ...]:
    """One entry per point with a coordinate beyond the critical value, largest ``|w|`` first."""
    seen: set[int] = set()
    out = []
    for k in sn.suspects:  # already sorted by |w|
        point, axis = divmod(k, 3)
        if point in seen:
            continue
        seen.add(point)
        out.append(Suspect(index=point, id=names[point], w=float(sn.w[k]), axis=_AXES[axis]))
    return tuple(out)
