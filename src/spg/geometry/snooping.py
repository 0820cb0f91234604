"""Data snooping: standardized residuals, redundancy numbers and gross-error suspects (Eq. 2.28).

After an adjustment (:mod:`spg.geometry.lsq`), each observation's residual is standardized by its
own standard deviation and tested (Baarda's w-test with an a-priori σ, Pope's τ-test with the
a-posteriori σ̂0).  :class:`Suspect` names a flagged coordinate of a point for the adjustments that
report them per point (the DLT calibration, the similarity fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.geometry.lsq import cofactor_of, equilibrate, whiten, whitening
from spg.geometry.validate import FloatArray, as_array

__all__ = ["Snooping", "Suspect", "critical_value", "snoop"]


@dataclass(frozen=True)
class Suspect:
    """A coordinate of a point that data snooping flags as a possible gross error.

    Attributes
    ----------
    index : int
        Row of the point in the adjustment's input.
    id : str
        The point's id (its row number as text when no ids were given).
    w : float
        The standardized residual (signed) of the flagged coordinate.
    axis : str
        The coordinate: ``"x"`` or ``"y"`` for an image observation (the DLT calibration),
        ``"X"``, ``"Y"`` or ``"Z"`` for an object point (the similarity fit).
    """

    index: int
    id: str
    w: float
    axis: str


@dataclass(frozen=True)
class Snooping:
    """Data snooping of one adjustment (standardized residuals and redundancy numbers).

    Attributes
    ----------
    w : (M,) ndarray of float64
        Standardized residuals ``w_i = v_i / (σ·sqrt(q_vv,ii))``; 0 where the observation has no
        redundancy (``r_i ≈ 0``), which no test can check.
    redundancy : (M,) ndarray of float64
        Redundancy numbers ``r_i = (Q_vv·P)_ii``, between 0 and 1, summing to ``f``.
    critical : float
        The critical value ``|w_i|`` is compared with (``inf`` when the test is impossible).
    test : str
        Which test was used, with its significance level and critical value.
    suspects : list of int
        Indices of the observations with ``|w_i| > critical``, largest ``|w_i|`` first.
    """

    w: FloatArray
    redundancy: FloatArray
    critical: float
    test: str
    suspects: list[int]


# ---------------------------------------------------------------------------------------------
# data snooping


@lru_cache(maxsize=256)
def critical_value(alpha: float, dof: int | None = None) -> float:
    """Critical value of the standardized residual for a two-sided test at level ``alpha``.

    Parameters
    ----------
    alpha : float
        Significance level α0 of the test of *one* observation (two-sided).
    dof : int, optional
        ``None``: Baarda's w-test with an a-priori σ — the normal quantile ``z(1 − α0/2)``
        (3.29 for α0 = 0.001).  An integer ``f``: Pope's τ-test with the a-posteriori σ̂0 —
        ``τc = sqrt(f)·t / sqrt(f − 1 + t²)`` with ``t`` the ``1 − α0/2`` quantile of Student's
        t with ``f − 1`` degrees of freedom (Pope, 1976).  ``inf`` for ``f < 2``, where τ cannot
        exceed its bound ``sqrt(f)`` and no test is possible.

    Returns
    -------
    float
    """
    if not 0.0 < alpha < 1.0:
        raise InputError(f"must lie in (0, 1), got {alpha}", field="alpha")
    # scipy.special's quantiles are the ones scipy.stats.norm/t.ppf call, without importing
    # scipy.stats (about 0.2 s idle on every bundle, calibration and positioning run)
    from scipy import special

    if dof is None:
        return float(special.ndtri(1.0 - alpha / 2.0))
    if dof < 2:
        return math.inf
    t = float(special.stdtrit(dof - 1, 1.0 - alpha / 2.0))
    return math.sqrt(dof) * t / math.sqrt(dof - 1 + t * t)


def snoop(
    jacobian: ArrayLike,
    residuals: ArrayLike,
    weights: ArrayLike | None,
    sigma0: float,
    *,
    alpha: float = 0.001,
    a_priori_sigma: float | None = None,
    cofactor: ArrayLike | None = None,
) -> Snooping:
    """Data snooping: standardized residuals, redundancy numbers and the gross-error suspects.

    ``Q_vv = P⁻¹ − A·N⁻¹·Aᵀ``, ``r_i = (Q_vv·P)_ii`` and ``w_i = v_i / (σ·sqrt(q_vv,ii))``.

    Two tests, both two-sided at level ``alpha`` (α0) per observation:

    * **Baarda's w-test** when ``a_priori_sigma`` is given: σ is the a-priori standard deviation
      of unit weight and ``w_i ~ N(0, 1)`` without gross errors; critical value
      ``z(1 − α0/2)`` = 3.29 for α0 = 0.001.
    * **Pope's τ-test** otherwise: σ = σ̂0 (the a-posteriori value, Eq. 2.27); ``w_i`` then follows
      Pope's τ distribution with ``f`` degrees of freedom and the critical value is
      ``sqrt(f)·t / sqrt(f − 1 + t²)``, ``t`` the ``1 − α0/2`` quantile of Student's t with
      ``f − 1`` degrees of freedom (see :func:`critical_value`).

    Only the largest suspect should be judged a gross error: one blunder raises the ``w`` of its
    neighbours too, so remove it and re-adjust before judging the next.

    Parameters
    ----------
    jacobian : (M, U) array_like
        Design matrix ``A`` at the solution (unweighted).
    residuals : (M,) array_like
        ``v`` in observation units.
    weights : (M,) or (M, M) array_like or None
        The adjustment's weight matrix ``P``.
    sigma0 : float
        The adjustment's σ̂0 (used by the τ-test).
    alpha : float, optional
        Significance level α0 per observation, default 0.001.
    a_priori_sigma : float, optional
        A-priori σ of unit weight; selects Baarda's w-test.
    cofactor : (U, U) array_like, optional
        ``N⁻¹`` when already known (e.g. :attr:`LSQResult.cofactor`); computed otherwise.

    Returns
    -------
    Snooping
    """
    A = as_array(jacobian, (None, None), "jacobian")
    m, u = A.shape
    v = as_array(residuals, (m,), "residuals")
    dof = m - u
    W = whitening(weights, m)
    A_w = whiten(W, A)
    if cofactor is None:
        Ns, d = equilibrate(A_w)
        Q, _ = cofactor_of(Ns, d, math.inf)
    else:
        Q = as_array(cofactor, (u, u), "cofactor")
    if W is None:
        # q_vv,ii = 1 − a_i·N⁻¹·a_iᵀ, without forming the M×M matrix; r_i = q_vv,ii (P = I).
        q_vv = 1.0 - np.einsum("ij,ij->i", A @ Q, A)  # a BLAS product: 3× the 3-term einsum
        redundancy = q_vv
    elif W.ndim == 1:
        p = W * W
        # q_vv,ii = 1/p_i − a_i·N⁻¹·a_iᵀ, without forming the M×M matrix.
        q_vv = 1.0 / p - np.einsum("ij,ij->i", A @ Q, A)
        redundancy = q_vv * p
    else:
        P = W.T @ W
        Q_vv = np.linalg.inv(P) - A @ Q @ A.T
        q_vv = np.diag(Q_vv).copy()
        redundancy = np.einsum("ij,ji->i", Q_vv, P)
    if a_priori_sigma is not None:
        if not a_priori_sigma > 0 or not math.isfinite(a_priori_sigma):
            raise InputError(f"must be positive, got {a_priori_sigma}", field="a_priori_sigma")
        sigma = float(a_priori_sigma)
        critical = critical_value(alpha, None)
        test = (
            f"Baarda w-test, a-priori sigma {sigma:.6g}, alpha0 {alpha:g} two-sided, "
            f"critical |w| {critical:.3f}"
        )
    else:
        sigma = float(sigma0)
        critical = critical_value(alpha, dof)
        test = (
            f"Pope tau-test, a-posteriori sigma0 {sigma:.6g}, f {dof}, alpha0 {alpha:g} "
            f"two-sided, critical |tau| {critical:.3f}"
        )
    testable = (redundancy > 1e-10) & (q_vv > 0)
    w = np.zeros(m)
    if sigma > 0 and math.isfinite(sigma):
        w[testable] = v[testable] / (sigma * np.sqrt(q_vv[testable]))
    order = np.argsort(-np.abs(w), kind="stable")
    suspects = order[np.abs(w[order]) > critical].tolist()
    w.setflags(write=False)
    redundancy.setflags(write=False)
    return Snooping(w=w, redundancy=redundancy, critical=critical, test=test, suspects=suspects)
