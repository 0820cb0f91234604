"""Batch least-squares intersection used by the matcher to score candidate ray combinations.

A linear (homogeneous, SVD) intersection starts a few Gauss-Newton steps on the image residuals,
so the returned ``σ̂0`` is the a-posteriori standard deviation of unit weight of the collinearity
intersection (§2.3): ``σ̂0 = sqrt(vᵀv / (2k − 3))`` in ideal image mm for ``k`` rays.
"""

from __future__ import annotations

import numpy as np

from spg.geometry._validate import FloatArray

_STEPS = 3


def intersect_batch(P: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Intersect ``n`` targets, each observed by the same ``k ≥ 2`` cameras.

    Parameters
    ----------
    P : (k, 3, 4) ndarray
        Projection matrices on ideal image mm.
    x : (n, k, 2) ndarray
        Ideal image observations, mm.

    Returns
    -------
    X : (n, 3) ndarray
        Object points, mm (NaN where the rays are parallel).
    sigma0 : (n,) ndarray
        A-posteriori standard deviation of unit weight, image mm (inf where undetermined).
    """
    n, k, _ = x.shape
    # Scale each P so that its rows have comparable weight in the linear system.
    Pn = P / np.linalg.norm(P[:, 2, :3], axis=1)[:, None, None]
    A = np.empty((n, 2 * k, 4))
    A[:, 0::2, :] = x[:, :, 0:1] * Pn[None, :, 2, :] - Pn[None, :, 0, :]
    A[:, 1::2, :] = x[:, :, 1:2] * Pn[None, :, 2, :] - Pn[None, :, 1, :]
    _, _, vt = np.linalg.svd(A)
    h = vt[:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        X = h[:, :3] / h[:, 3:4]
    for _ in range(_STEPS):
        v, J = _residuals(Pn, x, X)
        N = np.einsum("nri,nrj->nij", J, J)
        b = np.einsum("nri,nr->ni", J, v)
        ok = np.isfinite(X).all(axis=1) & (np.abs(np.linalg.det(N)) > 1e-300)
        dX = np.zeros_like(X)
        if ok.any():
            dX[ok] = np.linalg.solve(N[ok], b[ok][:, :, None])[:, :, 0]
        X = X + dX
    v, _ = _residuals(Pn, x, X)
    redundancy = 2 * k - 3
    with np.errstate(invalid="ignore"):
        sigma0 = np.sqrt(np.einsum("nr,nr->n", v, v) / redundancy)
    sigma0 = np.where(np.isfinite(sigma0), sigma0, np.inf)
    return X, sigma0


def _residuals(P: FloatArray, x: FloatArray, X: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Residuals ``v = x − proj(X)`` ``(n, 2k)`` and the Jacobian ``∂proj/∂X`` ``(n, 2k, 3)``."""
    n, k, _ = x.shape
    Xh = np.concatenate([X, np.ones((n, 1))], axis=1)
    q = np.einsum("kij,nj->nki", P, Xh)  # (n, k, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = q[:, :, :2] / q[:, :, 2:3]
        # d(q_i/q_3)/dX = (P_i − u_i·P_3)[:3] / q_3
        J = (P[None, :, :2, :3] - u[:, :, :, None] * P[None, :, 2:3, :3]) / q[:, :, 2:3, None]
    v = (x - u).reshape(n, 2 * k)
    return np.nan_to_num(v, nan=np.inf), np.nan_to_num(J.reshape(n, 2 * k, 3))
