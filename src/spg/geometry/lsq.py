"""Shared least squares (Eq. 2.24-2.28); data snooping is in :mod:`spg.geometry.snooping`.

Every adjustment in SPG — DLT calibration, intersection, the similarity transform, the bundle —
uses the observation-equation model of the thesis (Eq. 2.24, 2.28)::

    v = A·x̂ − l,    x̂ = N⁻¹·c,   N = Aᵀ·P·A,   c = Aᵀ·P·l,    σ̂0² = vᵀ·P·v / f     (Eq. 2.25-2.27)

with ``f`` = observations − unknowns.  The non-linear problems are solved by Gauss-Newton on a
residual function ``v(x) = computed(x) − observed`` (so the "free terms" are ``l = −v(x0)``),
with Levenberg-Marquardt damping whenever a full Gauss-Newton step fails to reduce ``vᵀPv``.

Numerical notes
---------------
* The normal matrix is *equilibrated* before it is solved or inverted: ``Ns = D⁻¹·N·D⁻¹`` with
  ``D = sqrt(diag N)``.  That makes the solution independent of the units of the unknowns (the DLT
  mixes mm, mm⁻¹ and mm⁻² parameters) and makes the reported condition number a statement about the
  geometry, not about units.  ``condition`` is ``λmax/λmin`` of ``Ns``.
* The cofactor matrix ``Qxx = N⁻¹`` is formed from the eigen-decomposition of ``Ns`` (the same
  decomposition that gives the condition number), so a singular problem is reported as
  :class:`~spg.errors.DegenerateGeometry` with its condition number, never as a LinAlgError
  traceback or as silently huge standard deviations.
* Weights are either ``(M,)`` (a diagonal ``P``) or a full ``(M, M)`` symmetric positive-definite
  ``P``; residuals in results are always in observation units (the weights are not applied).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import ConvergenceError, DegenerateGeometry, InputError
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "DEFAULT_MAX_CONDITION",
    "LSQResult",
    "SingularNormals",
    "cofactor_of",
    "equilibrate",
    "gauss_newton",
    "linear_lsq",
    "whiten",
    "whitening",
]

#: Largest condition number of the equilibrated normal matrix that is still solved.  Beyond
#: about 1e12 fewer than 4 significant digits of the unknowns survive double precision.
DEFAULT_MAX_CONDITION = 1e12

# Relative precision to which vᵀPv can be evaluated: a residual ``computed − observed`` of 0.003 mm
# taken between values of 3000 mm keeps only ~11 significant digits.
_COST_PRECISION = 1e-9


class SingularNormals(DegenerateGeometry):
    """The normal matrix is singular or too ill-conditioned to solve; carries its ``condition``."""

    def __init__(self, message: str, condition: float) -> None:
        super().__init__(message)
        self.condition = condition


@dataclass(frozen=True)
class LSQResult:
    """One least-squares adjustment (Eq. 2.25-2.28).

    Attributes
    ----------
    x : (U,) ndarray of float64
        The estimates x̂.
    cofactor : (U, U) ndarray of float64
        ``Qxx = N⁻¹`` (Eq. 2.26).
    covariance : (U, U) ndarray of float64
        ``σ̂0²·N⁻¹``; NaN when ``dof == 0``.
    std : (U,) ndarray of float64
        Standard deviations, the square roots of the covariance diagonal.
    correlation : (U, U) ndarray of float64
        Correlation matrix of the estimates.
    residuals : (M,) ndarray of float64
        ``v = computed − observed`` at x̂, in observation units (weights not applied), Eq. 2.28.
    sigma0 : float
        A-posteriori standard deviation of unit weight ``sqrt(vᵀPv / f)`` (Eq. 2.27); NaN for
        ``f == 0``.
    dof : int
        Degrees of freedom ``f = M − U``.
    iterations : int
        Number of linearisations (Jacobian evaluations); 1 for :func:`linear_lsq`.
    converged : bool
        Whether the last step met the tolerance.
    condition : float
        Condition number of the equilibrated normal matrix (see the module notes).
    jacobian : (M, U) ndarray of float64
        Design matrix ``A = ∂v/∂x`` at the solution (unweighted), for
        :func:`~spg.geometry.snooping.snoop`.
    """

    x: FloatArray
    cofactor: FloatArray
    covariance: FloatArray
    std: FloatArray
    correlation: FloatArray
    residuals: FloatArray
    sigma0: float
    dof: int
    iterations: int
    converged: bool
    condition: float
    jacobian: FloatArray


# ---------------------------------------------------------------------------------------------
# weights


def whitening(weights: ArrayLike | None, m: int) -> FloatArray | None:
    """``W`` with ``WᵀW = P``: ``None`` for unit weights, ``(M,)`` for diagonal, ``(M, M)`` full."""
    if weights is None:
        return None
    w = np.asarray(weights, dtype=np.float64)
    if w.shape == (m,):
        if not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise InputError("weights must be positive and finite", field="weights")
        return np.sqrt(w)
    if w.shape == (m, m):
        if not np.all(np.isfinite(w)) or not np.allclose(w, w.T, rtol=1e-12, atol=0.0):
            raise InputError("the weight matrix must be symmetric and finite", field="weights")
        try:
            L = np.linalg.cholesky(w)
        except np.linalg.LinAlgError:
            raise InputError(
                "the weight matrix is not positive definite", field="weights"
            ) from None
        return np.ascontiguousarray(L.T)
    raise InputError(
        f"weights must have shape ({m},) or ({m}, {m}), got {w.shape}", field="weights"
    )


def whiten(W: FloatArray | None, a: FloatArray) -> FloatArray:
    """``W·a`` for a vector or matrix ``a`` (rows are observations)."""
    if W is None:
        return a
    if W.ndim == 1:
        return W * a if a.ndim == 1 else W[:, None] * a
    return W @ a


# ---------------------------------------------------------------------------------------------
# the normal equations


def equilibrate(A_w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return ``(Ns, d)``: the equilibrated normal matrix and the scale ``d = sqrt(diag N)``."""
    N = A_w.T @ A_w
    d = np.sqrt(N.diagonal())
    if not math.isfinite(float(d.sum())):
        raise DegenerateGeometry("the design matrix contains non-finite values")
    if not float(d.min()) > 1e-300:
        dead = np.flatnonzero(d <= 1e-300)
        raise SingularNormals(
            f"unknown(s) {', '.join(str(int(i)) for i in dead)} have no influence on the "
            "observations (zero column in the design matrix): condition number inf",
            math.inf,
        )
    return N / (d[:, None] * d), d


def cofactor_of(Ns: FloatArray, d: FloatArray, max_condition: float) -> tuple[FloatArray, float]:
    """``(N⁻¹, condition)`` from the equilibrated ``Ns``; raises when (nearly) singular."""
    eigval, eigvec = np.linalg.eigh(Ns)
    lmin, lmax = float(eigval[0]), float(eigval[-1])
    condition = lmax / lmin if lmin > 0 else math.inf
    if lmin <= 0 or not condition <= max_condition:
        raise SingularNormals(
            "the normal equations are singular or nearly so: condition number "
            f"{condition:.3g} exceeds {max_condition:.3g} (the unknowns are not determined by "
            "this geometry)",
            condition,
        )
    Qs = (eigvec / eigval) @ eigvec.T
    return Qs / (d[:, None] * d), condition


def _result(
    x: FloatArray,
    J: FloatArray,
    r: FloatArray,
    W: FloatArray | None,
    Q: FloatArray,
    condition: float,
    iterations: int,
    converged: bool,
) -> LSQResult:
    m, u = J.shape
    dof = m - u
    b = whiten(W, r)
    vtpv = float(b @ b)
    sigma0 = math.sqrt(vtpv / dof) if dof > 0 else math.nan
    covariance = sigma0**2 * Q
    q_diag = np.sqrt(Q.diagonal())
    correlation = Q / (q_diag[:, None] * q_diag)
    std = sigma0 * q_diag
    # The caller's functions may return views of their own buffers: keep private copies.
    r, J = r.copy(), J.copy()
    for a in (x, Q, covariance, std, correlation, r, J):
        a.setflags(write=False)
    return LSQResult(
        x=x,
        cofactor=Q,
        covariance=covariance,
        std=std,
        correlation=correlation,
        residuals=r,
        sigma0=sigma0,
        dof=dof,
        iterations=iterations,
        converged=converged,
        condition=condition,
        jacobian=J,
    )


# ---------------------------------------------------------------------------------------------
# public solvers


def linear_lsq(
    A: ArrayLike,
    l: ArrayLike,
    weights: ArrayLike | None = None,
    *,
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> LSQResult:
    """Solve the linear observation equations ``v = A·x − l`` (Eq. 2.24-2.28).

    Parameters
    ----------
    A : (M, U) array_like
        Design matrix.
    l : (M,) array_like
        Observations ("free terms").
    weights : (M,) or (M, M) array_like, optional
        Weight matrix ``P`` (diagonal or full); unit weights when omitted.
    max_condition : float, optional
        Largest accepted condition number of the equilibrated normal matrix.

    Returns
    -------
    LSQResult
        With ``residuals = A·x̂ − l`` and ``iterations = 1``.

    Raises
    ------
    DegenerateGeometry
        When ``M < U``; :class:`SingularNormals` (a DegenerateGeometry carrying
        ``condition``) when the normal matrix is (nearly) singular.
    ShapeError
        For inconsistent shapes or non-finite input.
    """
    A_ = as_array(A, (None, None), "A")
    m, u = A_.shape
    l_ = as_array(l, (m,), "l")
    if m < u:
        raise DegenerateGeometry(f"{m} observations cannot determine {u} unknowns")
    W = whitening(weights, m)
    A_w = whiten(W, A_)
    Ns, d = equilibrate(A_w)
    Q, condition = cofactor_of(Ns, d, max_condition)
    x = Q @ (A_w.T @ whiten(W, l_))  # Eq. 2.25-2.26
    r = A_ @ x - l_  # Eq. 2.28
    return _result(x, A_, r, W, Q, condition, 1, True)


def gauss_newton(
    residual_fn: Callable[[FloatArray], FloatArray],
    jacobian_fn: Callable[[FloatArray], FloatArray],
    x0: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    max_iterations: int = 50,
    tolerance: float = 1e-10,
    damping: bool = True,
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> LSQResult:
    """Iterative least squares on ``v(x) = computed(x) − observed`` (Eq. 2.20-2.28).

    Each iteration linearises ``v`` at the current estimate (``A = ∂v/∂x``, ``l = −v``) and solves
    the normal equations (Eq. 2.25).  With ``damping`` a step that does not reduce ``vᵀPv`` is
    replaced by a Levenberg-Marquardt step ``(Ns + λ·I)·δ = −g`` on the equilibrated normals with
    growing λ; λ shrinks again after each successful step.

    Parameters
    ----------
    residual_fn : callable
        ``x (U,) -> v (M,)``, computed minus observed, in observation units.
    jacobian_fn : callable
        ``x (U,) -> (M, U)`` derivatives of ``v`` with respect to ``x``.
    x0 : (U,) array_like
        Provisional values.
    weights : (M,) or (M, M) array_like, optional
        Weight matrix ``P``; unit weights when omitted.
    max_iterations : int, optional
        Most linearisations before giving up (the result then has ``converged=False``).
    tolerance : float, optional
        Convergence when the Gauss-Newton step changes the weighted computed observations by at
        most ``tolerance·(1 + sqrt(vᵀPv))`` (an absolute and a relative part in observation
        units), or when it fails to lower ``vᵀPv`` although it promised less than 1e-9 of it
        (the minimum to the precision at which ``vᵀPv`` can be evaluated).
    damping : bool, optional
        Use Levenberg-Marquardt damping when a Gauss-Newton step fails (default); ``False`` takes
        every full Gauss-Newton step.
    max_condition : float, optional
        Largest accepted condition number of the equilibrated normal matrix.

    Returns
    -------
    LSQResult
        Statistics are evaluated at the returned estimate; ``converged`` says whether the
        tolerance was met within ``max_iterations``.

    Raises
    ------
    DegenerateGeometry
        When ``M < U``; :class:`SingularNormals` (a DegenerateGeometry carrying ``condition``)
        when a column of the design matrix vanishes or the normal matrix is (nearly) singular.
    ConvergenceError
        When the residuals become non-finite, or no damped step can reduce the cost.
    """
    x = as_array(x0, (None,), "x0").copy()
    if max_iterations < 1:
        raise InputError(f"must be at least 1, got {max_iterations}", field="max_iterations")
    u = x.size
    r = np.array(residual_fn(x), dtype=np.float64)
    if r.ndim != 1:
        raise InputError(f"residual_fn must return shape (M,), got {r.shape}", field="residual_fn")
    m = r.size
    if m < u:
        raise DegenerateGeometry(f"{m} observations cannot determine {u} unknowns")
    if not np.all(np.isfinite(r)):
        raise ConvergenceError("the residuals are not finite at the provisional values")
    W = whitening(weights, m)
    b = whiten(W, r)
    cost = float(b @ b)
    lam = 0.0
    eye = np.eye(u)
    converged = False
    iterations = 0
    J = np.empty((m, u))
    Ns = d = None
    while iterations < max_iterations:
        J = np.asarray(jacobian_fn(x), dtype=np.float64)
        if J.shape != (m, u):
            raise InputError(
                f"jacobian_fn must return shape ({m}, {u}), got {J.shape}", field="jacobian_fn"
            )
        iterations += 1
        A_w = whiten(W, J)
        Ns, d = equilibrate(A_w)
        gs = (A_w.T @ b) / d
        limit = tolerance * (1.0 + math.sqrt(cost))
        try:
            gn_step = np.linalg.solve(Ns, -gs) / d
        except np.linalg.LinAlgError:
            raise SingularNormals(
                "the normal equations are singular: condition number inf", math.inf
            ) from None
        change = float(np.linalg.norm(A_w @ gn_step))
        if change <= limit:
            # The full Gauss-Newton step no longer changes the fit: converged.  Take it unless
            # rounding made the cost worse.
            converged = True
            x_new = x + gn_step
            r_new = np.array(residual_fn(x_new), dtype=np.float64)
            b_new = whiten(W, r_new)
            cost_new = float(b_new @ b_new)
            if math.isfinite(cost_new) and cost_new <= cost:
                x, r, b, cost = x_new, r_new, b_new, cost_new
            break
        while True:
            step = gn_step if lam == 0.0 else np.linalg.solve(Ns + lam * eye, -gs) / d
            x_new = x + step
            r_new = np.array(residual_fn(x_new), dtype=np.float64)
            b_new = whiten(W, r_new)
            cost_new = float(b_new @ b_new)
            if math.isfinite(cost_new) and (cost_new < cost or not damping):
                x, r, b, cost = x_new, r_new, b_new, cost_new
                lam = lam / 10.0 if lam > 1e-7 else 0.0
                break
            if not damping:
                raise ConvergenceError("the adjustment diverged: the residuals became non-finite")
            if change * change <= _COST_PRECISION * cost:
                # The Gauss-Newton step would lower vᵀPv by less than the cost can be evaluated
                # to (residuals are differences of large computed and observed values): this is
                # the minimum to working precision.
                converged = True
                break
            lam = max(1e-4, lam * 10.0)
            if lam > 1e10:
                raise ConvergenceError(
                    "no damped step reduces the residuals: the model or its Jacobian is "
                    "inconsistent"
                )
        if converged:
            break
    if not converged or Ns is None or d is None:
        # Statistics belong to the returned estimate: linearise once more there.
        J = np.asarray(jacobian_fn(x), dtype=np.float64)
        Ns, d = equilibrate(whiten(W, J))
    Q, condition = cofactor_of(Ns, d, max_condition)
    return _result(x, J, r, W, Q, condition, iterations, converged)
