"""Levenberg-Marquardt adjustment of a BAL problem on SPG's partitioned normal equations.

The unknowns are the nine parameters of every camera (the camera side) and the three coordinates
of every point; the normal equations have the structure of §2.2.1 and are solved by reducing the
point blocks out (:func:`spg.geometry.bundle.normals.solve_reduced`, Eq. 2.40, 2.44), with the
reduced matrix accumulated from pairs of observations (a BAL camera sees few of the points:
:func:`~spg.geometry.bundle.normals.reduction_plan`).

**Damping.**  Marquardt's ``(N + λ·diag(N))·δ = −Jᵀr`` (``diag(N)`` makes the step independent of
the parameters' scales, as SciPy's ``x_scale="jac"``), with Nielsen's update of ``λ`` from the
gain ratio ``ρ`` = actual ÷ predicted decrease of the cost: ``λ·max(1/3, 1 − (2ρ − 1)³)`` after a
step that lowers the cost, ``λ·ν`` (``ν`` doubling) after one that does not.

**Gauge.**  A BAL problem has no datum: a similarity of the world (7 parameters) changes no
residual, so ``N`` is singular.  The adjustment does not fix one — ``λ`` never falls below
``BALOptions.min_damping``, and a damped ``N + λ·diag(N)`` is positive definite whenever no
diagonal element is zero, so every step is regular and the gauge directions, which do not lower
the cost, are damped out of it.  The solution is therefore one of the equivalent solutions, near
the start values; costs and residuals are those of any of them.  A camera or point without
observations (a zero diagonal) is refused before the adjustment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.bundle.bal import BALProblem, BALProjection, project
from spg.geometry.bundle.normals import (
    NormalBlocks,
    SingularBlock,
    reduction_plan,
    solve_reduced,
)
from spg.geometry.validate import FloatArray

__all__ = ["BALOptions", "BALResult", "adjust_bal", "bal_cost"]


@dataclass(frozen=True)
class BALOptions:
    """How to run a BAL adjustment.

    Parameters
    ----------
    max_iterations : int
        Most solutions of the normal equations (successful and rejected steps together).
    function_tolerance : float
        Converged when a step lowers the cost by less than this fraction of it.
    initial_damping : float
        Marquardt's ``λ`` at the start.
    min_damping : float
        The smallest ``λ`` (keeps the datum-free normals regular, see the module notes).
    blas_threads : int or None
        BLAS threads during the adjustment (threadpoolctl); ``None`` leaves the BLAS as it is.
    """

    max_iterations: int = 100
    function_tolerance: float = 1e-6
    initial_damping: float = 1e-4
    min_damping: float = 1e-12
    blas_threads: int | None = 1

    def __post_init__(self) -> None:
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise InputError(
                f"must be a positive integer, got {self.max_iterations}", field="max_iterations"
            )
        if not 0 < self.function_tolerance < 1:
            raise InputError(
                f"must lie in (0, 1), got {self.function_tolerance}", field="function_tolerance"
            )
        if not (0 < self.min_damping <= self.initial_damping < 1e16):
            raise InputError(
                "need 0 < min_damping <= initial_damping < 1e16, got "
                f"{self.min_damping} and {self.initial_damping}",
                field="initial_damping",
            )


@dataclass(frozen=True)
class BALResult:
    """The outcome of :func:`adjust_bal`.

    Attributes
    ----------
    problem : BALProblem
        The adjusted problem (the observations with the estimated cameras and points).
    initial_cost, final_cost : float
        ``½·Σ r²`` at the start values and at the estimate, pixels².
    rms : float
        RMS reprojection error at the estimate, ``sqrt(Σ r² / (2N))``, pixels.
    iterations : int
        Solutions of the normal equations.
    converged : bool
    reason : str
        Why the iteration stopped.
    cost_history : tuple of float
        The cost after each accepted step (the start first).
    """

    problem: BALProblem
    initial_cost: float
    final_cost: float
    rms: float
    iterations: int
    converged: bool
    reason: str
    cost_history: tuple[float, ...]


def bal_cost(problem: BALProblem) -> float:
    """``½·Σ r²`` of a BAL problem at its values, pixels² (SciPy's ``least_squares`` cost)."""
    proj = project(
        problem.cameras, problem.points, problem.camera_index, problem.point_index, jacobian=False
    )
    r = proj.pixel - problem.observations
    return 0.5 * float(np.sum(r * r))


class _Structure:
    """Observations sorted by point, camera-side indices and the reduction plan (built once)."""

    def __init__(self, problem: BALProblem) -> None:
        order = np.argsort(problem.point_index, kind="stable")
        self.cam = np.asarray(problem.camera_index[order], dtype=np.int64)
        self.pt = np.asarray(problem.point_index[order], dtype=np.int64)
        self.obs = problem.observations[order]
        n_cam, n_pt = problem.n_cameras, problem.n_points
        counts = np.bincount(self.pt, minlength=n_pt)
        cam_counts = np.bincount(self.cam, minlength=n_cam)
        for what, c in (("camera", cam_counts), ("point", counts)):
            missing = np.flatnonzero(c == 0)
            if missing.size:
                listed = ", ".join(str(int(i)) for i in missing[:5])
                more = f" and {missing.size - 5} more" if missing.size > 5 else ""
                raise DegenerateGeometry(
                    f"{what} {listed}{more} (0-based) has no observations: nothing determines it"
                )
        self.ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.by_cam = np.argsort(self.cam, kind="stable")  # every camera is observed
        self.cam_bounds = np.concatenate([[0], np.cumsum(cam_counts)]).astype(np.int64)
        self.C = 9 * n_cam
        self.G = 9 * self.cam[:, None] + np.arange(9)[None, :]
        self.plan = reduction_plan(self.ptr, self.G, self.cam, self.C)

    def residuals(
        self, cameras: FloatArray, points: FloatArray, *, jacobian: bool
    ) -> tuple[FloatArray, BALProjection]:
        proj = project(cameras, points, self.cam, self.pt, jacobian=jacobian)
        return proj.pixel - self.obs, proj

    def blocks(self, r: FloatArray, Jc: FloatArray, Jp: FloatArray) -> NormalBlocks:
        V = np.add.reduceat(np.matmul(Jp.transpose(0, 2, 1), Jp), self.ptr[:-1], axis=0)
        bp = -np.add.reduceat(np.einsum("nri,nr->ni", Jp, r), self.ptr[:-1], axis=0)
        # U is block diagonal: one 9×9 block per camera, one BLAS product over its stacked rows.
        n_cam = self.C // 9
        Jc2 = Jc[self.by_cam].reshape(-1, 9)
        r2 = r[self.by_cam].reshape(-1)
        U = np.zeros((self.C, self.C))
        bc = np.empty(self.C)
        b = self.cam_bounds
        for j in range(n_cam):
            J = Jc2[2 * b[j] : 2 * b[j + 1]]
            U[9 * j : 9 * j + 9, 9 * j : 9 * j + 9] = J.T @ J
            bc[9 * j : 9 * j + 9] = -(J.T @ r2[2 * b[j] : 2 * b[j + 1]])
        W = np.matmul(Jc.transpose(0, 2, 1), Jp)  # (n, 9, 3)
        return NormalBlocks(V, bp, U, bc, W, self.G, self.ptr, self.pt, self.plan)


def adjust_bal(problem: BALProblem, options: BALOptions | None = None) -> BALResult:
    """Adjust a BAL problem: all cameras and points at once, Levenberg-Marquardt.

    Parameters
    ----------
    problem : BALProblem
        Observations and start values.
    options : BALOptions, optional

    Returns
    -------
    BALResult

    Raises
    ------
    DegenerateGeometry
        A camera or point without observations, or residuals that are not finite at the start.
    """
    options = options or BALOptions()
    if options.blas_threads is None:
        return _adjust(problem, options)
    with threadpool_limits(limits=options.blas_threads, user_api="blas"):
        return _adjust(problem, options)


def _adjust(problem: BALProblem, options: BALOptions) -> BALResult:
    st = _Structure(problem)
    cameras = np.array(problem.cameras, dtype=np.float64)
    points = np.array(problem.points, dtype=np.float64)
    r, proj = st.residuals(cameras, points, jacobian=True)
    cost = 0.5 * float(np.sum(r * r))
    if not math.isfinite(cost):
        raise DegenerateGeometry("the residuals are not finite at the start values")
    initial = cost
    history = [cost]
    lam, nu = options.initial_damping, 2.0
    blocks = st.blocks(r, proj.d_camera, proj.d_point)
    iterations = 0
    converged = False
    reason = f"stopped after max_iterations = {options.max_iterations} solutions"
    while iterations < options.max_iterations:
        iterations += 1
        try:
            sol = solve_reduced(blocks, lam)
        except SingularBlock:
            lam, nu = lam * nu, 2.0 * nu
            if lam > 1e16:
                reason = "no damping makes the normal equations regular"
                break
            continue
        dc = sol.dc.reshape(-1, 9)
        trial_c, trial_p = cameras + dc, points + sol.dp
        r_t, _ = st.residuals(trial_c, trial_p, jacobian=False)
        cost_t = 0.5 * float(np.sum(r_t * r_t))
        # Predicted decrease of the linear model: ½·δᵀ(λ·diag(N)·δ + b) with b = −Jᵀr.
        diag_c = np.diag(blocks.U)
        diag_p = np.einsum("mii->mi", blocks.V)
        predicted = 0.5 * (
            float(sol.dc @ (lam * diag_c * sol.dc + blocks.bc))
            + float(np.sum(sol.dp * (lam * diag_p * sol.dp + blocks.bp)))
        )
        if math.isfinite(cost_t) and cost_t < cost:
            rho = (cost - cost_t) / predicted if predicted > 0 else 1.0
            decrease = (cost - cost_t) / cost
            cameras, points, cost = trial_c, trial_p, cost_t
            history.append(cost)
            lam = max(options.min_damping, lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3))
            nu = 2.0
            if decrease <= options.function_tolerance:
                converged = True
                reason = f"relative decrease of the cost {decrease:.2g} <= function_tolerance"
                break
            r, proj = st.residuals(cameras, points, jacobian=True)
            blocks = st.blocks(r, proj.d_camera, proj.d_point)
            continue
        if math.isfinite(cost_t) and cost_t <= cost * (1.0 + 1e-15) and lam <= 1e-6:
            converged, reason = True, "minimum reached to working precision"
            break
        lam, nu = lam * nu, 2.0 * nu
        if lam > 1e16:
            converged, reason = True, "no damped step lowers the cost: minimum reached"
            break
    adjusted = problem.with_parameters(cameras, points)
    n = len(problem.camera_index)
    rms = math.sqrt(2.0 * cost / (2 * n)) if n else 0.0
    return BALResult(adjusted, initial, cost, rms, iterations, converged, reason, tuple(history))
