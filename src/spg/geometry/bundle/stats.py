"""Precision and data snooping of a bundle adjustment from the partitioned normals (Eq. 2.31-2.41).

The cofactor matrix ``Q = N⁻¹`` is never formed whole.  Its parts follow from the reduced
camera-side matrix ``S`` (Eq. 2.40: ``Ṁ = S⁻¹``) and the point blocks::

    Q_cc   = S⁻¹                                              (Eq. 2.40)
    Q_cp,i = −Q_cc·W_i·V_i⁻¹                                  (Eq. 2.37)
    Q_pp,i = V_i⁻¹ + V_i⁻¹·W_iᵀ·Q_cc·W_i·V_i⁻¹                (Eq. 2.41)

With ``Y_i = W_i·L_i⁻ᵀ`` and ``Z_i = Q_cc·Y_i`` (computed chunk by chunk) these are
``Q_cp,i = −Z_i·L_i⁻¹`` and ``Q_pp,i = L_i⁻ᵀ·(I + Y_iᵀ·Z_i)·L_i⁻¹``.  The redundancy number of
an image coordinate is ``r = 1 − p·a·Q·aᵀ`` with ``a`` its design-matrix row, which only needs
the blocks of its own image, camera and point.  Standardized residuals are
``w = v / (σ·sqrt(q_vv)) = √p·v / (σ·sqrt(r))`` with σ = σ̂0 (Pope's τ) or the a-priori σ0
(Baarda's w), tested against :func:`spg.geometry.snooping.critical_value`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spg.geometry.bundle.layout import Layout
from spg.geometry.bundle.normals import NormalBlocks, ReducedSolution, dense_chunk, point_chunks
from spg.geometry.bundle.problem import BundleOptions, SnoopingTest
from spg.geometry.snooping import critical_value
from spg.geometry.validate import FloatArray

__all__ = ["Precision", "precision"]


@dataclass(frozen=True)
class Precision:
    """Cofactors and observation statistics (solver order).

    Attributes
    ----------
    Q_cc : (C, C) ndarray
        Cofactor matrix of the camera-side unknowns.
    Q_pp : (M, 3, 3) ndarray
        Cofactor blocks of the points (zero rows and columns for fixed coordinates).
    redundancy : (N, 2) ndarray
    w : (N, 2) ndarray
        Standardized residuals.
    prior_redundancy : float
    critical : float
    test : str
    """

    Q_cc: FloatArray
    Q_pp: FloatArray
    redundancy: FloatArray
    w: FloatArray
    prior_redundancy: float
    critical: float
    test: str


def precision(
    layout: Layout,
    blocks: NormalBlocks,
    solution: ReducedSolution,
    Jc: FloatArray,
    Jp: FloatArray,
    e_w: FloatArray,
    Q_cc: FloatArray,
    sigma0: float,
    options: BundleOptions,
) -> Precision:
    """Cofactors, redundancy numbers and standardized residuals at the solution.

    Parameters
    ----------
    layout : Layout
    blocks : NormalBlocks
        Undamped blocks at the solution.
    solution : ReducedSolution
        The undamped solution at the solution (for ``Linv`` and ``Y``).
    Jc, Jp : ndarray
        Weighted design-matrix blocks ``√p·A`` per observation, ``(N, 2, k)`` and ``(N, 2, 3)``.
    e_w : (N, 2) ndarray
        Weighted residuals ``√p·v``.
    Q_cc : (C, C) ndarray
        ``S⁻¹``.
    sigma0 : float
        σ̂0 (mm).
    options : BundleOptions

    Returns
    -------
    Precision
    """
    C = blocks.n_camera
    M = blocks.V.shape[0]
    n = Jp.shape[0]
    Linv = solution.Linv
    Y = solution.Y
    pt = blocks.obs_point
    Q_pp = np.empty((M, 3, 3))
    hat = _camera_terms(layout, Jc, Q_cc)  # p·a_c·Q_cc·a_cᵀ, then the point terms are added
    for lo, hi in point_chunks(M, C):
        a, b = blocks.ptr[lo], blocks.ptr[hi]
        Linv_c = Linv[lo:hi]
        Jc_c, Jp_c = Jc[a:b], Jp[a:b]
        local_pt = pt[a:b] - lo
        if C:
            Yd = dense_chunk(Y[a:b], blocks.G[a:b], pt[a:b], lo, hi, C)
            Z = Q_cc @ Yd
            # Z_p on each observation's own camera-side rows (zero where no unknown).
            Gc = blocks.G[a:b]
            real = Gc < C
            flat = np.where(real, Gc, 0)[:, :, None] * Z.shape[1] + (3 * local_pt)[:, None, None]
            Zg = np.take(Z.ravel(), flat + np.arange(3))  # (n, k, 3)
            Zg *= real[:, :, None]
            # inner_p = Y_pᵀ·Q_cc·Y_p = Σ over the point's observations of Y_oᵀ·Z_p[G_o]: Y_p is
            # the sum of the observations' blocks scattered to their rows.
            inner = np.add.reduceat(
                np.matmul(Y[a:b].transpose(0, 2, 1), Zg), blocks.ptr[lo:hi] - a, axis=0
            )
            Qcp = -np.matmul(Zg, Linv_c[local_pt])
            hat[a:b] += 2.0 * np.sum(np.matmul(Jc_c, Qcp) * Jp_c, axis=2)
        else:
            inner = np.zeros((hi - lo, 3, 3))
        inner[:, [0, 1, 2], [0, 1, 2]] += 1.0
        Q_pp[lo:hi] = np.matmul(Linv_c.transpose(0, 2, 1), np.matmul(inner, Linv_c))
        hat[a:b] += np.sum(np.matmul(Jp_c, Q_pp[lo:hi][local_pt]) * Jp_c, axis=2)
    fixed = layout.point_fixed
    Q_pp = np.where(fixed[:, :, None] | fixed[:, None, :], 0.0, Q_pp)
    redundancy = np.clip(1.0 - hat, 0.0, 1.0)

    prior = 0.0
    if layout.prior_idx.size:
        prior += float(np.sum(1.0 - layout.prior_w * Q_cc[layout.prior_idx, layout.prior_idx]))
    if layout.point_weighted.any():
        diag = np.einsum("mii->mi", Q_pp)
        prior += float(np.sum((1.0 - layout.point_w * diag)[layout.point_weighted]))

    dof = layout.dof
    if options.snooping is SnoopingTest.BAARDA_W:
        sigma = options.image_std
        critical = critical_value(options.alpha, None)
        test = (
            f"Baarda w-test, a-priori sigma {sigma:.6g} mm, alpha0 {options.alpha:g} two-sided, "
            f"critical |w| {critical:.3f}"
        )
    else:
        sigma = sigma0
        critical = critical_value(options.alpha, dof) if dof >= 2 else math.inf
        test = (
            f"Pope tau-test, a-posteriori sigma0 {sigma:.6g} mm, f {dof}, alpha0 "
            f"{options.alpha:g} two-sided, critical |tau| {critical:.3f}"
        )
    w = np.zeros((n, 2))
    testable = redundancy > 1e-10
    if sigma > 0 and math.isfinite(sigma):
        w[testable] = e_w[testable] / (sigma * np.sqrt(redundancy[testable]))
    return Precision(Q_cc, Q_pp, redundancy, w, prior, critical, test)


def _camera_terms(layout: Layout, Jc: FloatArray, Q_cc: FloatArray) -> FloatArray:
    """``p·a_c·Q_cc·a_cᵀ`` of every image coordinate, ``(N, 2)``: one product per image.

    The observations of an image share their camera-side rows, so ``Q_cc`` on those rows is one
    ``k × k`` matrix per image, applied to the image's stacked design-matrix rows at once.
    """
    n, _, k = Jc.shape
    C = Q_cc.shape[0]
    out = np.zeros((n, 2))
    if C == 0 or n == 0:
        return out
    by_image, bounds, image_G = layout.image_order()
    Qpad = np.zeros((C + 1, C + 1))
    Qpad[:C, :C] = Q_cc
    Q_img = Qpad[image_G[:, :, None], image_G[:, None, :]]  # (K, k, k)
    Jc2 = Jc[by_image].reshape(-1, k)
    term = np.empty(2 * n)
    for j in range(len(image_G)):
        J = Jc2[2 * bounds[j] : 2 * bounds[j + 1]]
        term[2 * bounds[j] : 2 * bounds[j + 1]] = np.einsum("ij,ij->i", J @ Q_img[j], J)
    out[by_image] = term.reshape(n, 2)
    return out
