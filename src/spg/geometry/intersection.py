"""Least-squares intersection of targets seen by two or more calibrated cameras (§8.1.5, §8.3).

Every camera is a :class:`~spg.geometry.camera.ProjectiveCamera`: its model is
``undistort(x_observed) ≅ P·[X, Y, Z, 1]ᵀ`` on image millimetres (Eq. 2.48-2.51).  A target is
intersected in two steps:

1. **Linear solution.**  Each ray gives two equations linear in the object point,
   ``(x·p3 − p1)·X̃ = 0`` and ``(y·p3 − p2)·X̃ = 0`` (``pk`` the rows of ``P``, ``X̃`` homogeneous),
   each row scaled to unit length so that every ray counts equally whatever its distance.
2. **Iterative solution in image space.**  Gauss-Newton on the image residuals
   ``v = computed − observed`` (ideal image mm) — the quantity the cameras actually measure, so
   σ̂0 is the image-coordinate precision that the calibration reports (Eq. 2.27) and the
   covariance of X, Y, Z is ``σ̂0²·N⁻¹``.

Why not :func:`spg.geometry.lsq.gauss_newton`?  The generic driver costs ~100 µs per target in
Python overhead; the 3-unknown normal equations written out here are vectorised over all targets
at once (:func:`intersect`), which positioning, the calibration and system checks and the
bundle's provisional points all use.  The mathematics is Eq. 2.24-2.28 with unit weights; the
linearised ray model and its normal equations are :mod:`spg.geometry.ray_normals`, which the
monitoring loop (§8.5) shares: it does not call this module per frame but takes the first
Gauss-Newton step of the same least squares from each target's desired position, with the step
operator prepared once (:class:`spg.geometry.monitoring.LinearisedIntersections`).

Frames: observations are *observed* image mm (pixel → image mm by Eq. 2.52-2.53 is the caller's
job); points are in the object frame of the cameras' calibration (the beam frame in the clinic).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import ConvergenceError, DegenerateGeometry, InputError, ShapeError
from spg.geometry.camera import ProjectiveCamera
from spg.geometry.lsq import DEFAULT_MAX_CONDITION
from spg.geometry.ray_normals import (
    condition_numbers,
    image_residuals,
    linear_solution,
    linearise,
    solve_normals,
)
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "Intersections",
    "TargetIntersection",
    "TargetStatus",
    "intersect",
    "intersect_target",
]


class TargetStatus(enum.Enum):
    """What became of one target in a batch intersection."""

    INTERSECTED = "intersected"
    """Two or more rays; the point and its statistics are valid."""
    NOT_SEEN = "not_seen"
    """No camera saw the target."""
    ONE_RAY = "one_ray"
    """Only one camera saw the target: a ray, not a point.  Reported, not intersected."""
    DEGENERATE = "degenerate"
    """The rays do not fix the point (parallel rays, a point in a principal plane)."""
    NOT_CONVERGED = "not_converged"
    """The iteration did not settle within ``max_iterations``."""


@dataclass(frozen=True)
class TargetIntersection:
    """The intersection of one target.

    Attributes
    ----------
    point : (3,) ndarray of float64
        X, Y, Z in mm (object frame).  NaN unless ``status`` is INTERSECTED.
    cofactor : (3, 3) ndarray of float64
        ``Qxx = N⁻¹``, mm² per mm² of image variance.
    covariance : (3, 3) ndarray of float64
        ``σ²·Qxx`` in mm², σ = σ̂0 or the a-priori image σ when one was given.
    std : (3,) ndarray of float64
        Standard deviations of X, Y, Z, mm.
    sigma0 : float
        A-posteriori standard deviation of unit weight, image mm (Eq. 2.27).
    dof : int
        Degrees of freedom ``2·rays − 3``.
    rays : int
        Number of cameras that saw the target.
    residuals : (C, 2) ndarray of float64
        ``v = computed − observed`` in ideal image mm per camera; NaN where unseen.
    iterations : int
        Gauss-Newton iterations after the linear solution.
    condition : float
        Condition number of the equilibrated normal matrix.
    status : TargetStatus
    """

    point: FloatArray
    cofactor: FloatArray
    covariance: FloatArray
    std: FloatArray
    sigma0: float
    dof: int
    rays: int
    residuals: FloatArray
    iterations: int
    condition: float
    status: TargetStatus

    @property
    def intersected(self) -> bool:
        """True when the point and its statistics are valid."""
        return self.status is TargetStatus.INTERSECTED


@dataclass(frozen=True)
class Intersections:
    """Batch intersection of N targets seen by C cameras.

    Attributes
    ----------
    points : (N, 3) ndarray of float64
        X, Y, Z in mm; NaN rows for targets that were not intersected.
    cofactor, covariance : (N, 3, 3) ndarray of float64
        As in :class:`TargetIntersection`, per target.
    std : (N, 3) ndarray of float64
        Standard deviations of X, Y, Z, mm.
    sigma0 : (N,) ndarray of float64
        σ̂0 per target, image mm.
    dof : (N,) ndarray of int
        ``2·rays − 3`` (0 for targets not intersected).
    rays : (N,) ndarray of int
        Cameras that saw each target.
    residuals : (C, N, 2) ndarray of float64
        ``v = computed − observed``, ideal image mm; NaN where unseen or not intersected.
    iterations : (N,) ndarray of int
    condition : (N,) ndarray of float64
    status : tuple of TargetStatus
    """

    points: FloatArray
    cofactor: FloatArray
    covariance: FloatArray
    std: FloatArray
    sigma0: FloatArray
    dof: np.ndarray
    rays: np.ndarray
    residuals: FloatArray
    iterations: np.ndarray
    condition: FloatArray
    status: tuple[TargetStatus, ...]

    def __len__(self) -> int:
        return len(self.status)

    @property
    def intersected(self) -> np.ndarray:
        """Boolean ``(N,)``: which targets were intersected."""
        return np.array([s is TargetStatus.INTERSECTED for s in self.status], dtype=bool)

    def target(self, n: int) -> TargetIntersection:
        """The result for target ``n`` alone."""
        return TargetIntersection(
            point=self.points[n],
            cofactor=self.cofactor[n],
            covariance=self.covariance[n],
            std=self.std[n],
            sigma0=float(self.sigma0[n]),
            dof=int(self.dof[n]),
            rays=int(self.rays[n]),
            residuals=self.residuals[:, n],
            iterations=int(self.iterations[n]),
            condition=float(self.condition[n]),
            status=self.status[n],
        )


# ---------------------------------------------------------------------------------------------
# input checks


def _projection_matrices(cameras: Sequence[ProjectiveCamera]) -> FloatArray:
    """``(C, 3, 4)`` stack of the cameras' P matrices; at least two cameras."""
    if len(cameras) < 2:
        raise DegenerateGeometry(f"intersection needs at least 2 cameras, got {len(cameras)}")
    stack = []
    for k, cam in enumerate(cameras):
        # Duck-typed rather than isinstance(ProjectiveCamera): a runtime Protocol check costs
        # ~10 µs per camera, which every call of intersect would pay.
        P = getattr(cam, "projection_matrix", None)
        if P is None or not callable(getattr(cam, "undistort", None)):
            raise InputError(
                f"camera {k} is a {type(cam).__name__}, not a ProjectiveCamera", field="cameras"
            )
        stack.append(as_array(P, (3, 4), f"camera {k} projection_matrix"))
    return np.stack(stack)


def _observations(observations: ArrayLike, n_cameras: int) -> tuple[FloatArray, np.ndarray]:
    """``(C, N, 2)`` observations and the ``(C, N)`` mask of those seen (NaN = not seen)."""
    obs = as_array(observations, (n_cameras, None, 2), "observations", finite=False)
    finite = np.isfinite(obs)
    seen: np.ndarray = np.asarray(finite.all(axis=-1))
    if np.any(np.isinf(obs)):
        raise ShapeError("observations contain infinite values (use NaN for 'not seen')")
    half = finite.any(axis=-1) & ~seen
    if np.any(half):
        c, n = (int(i[0]) for i in np.nonzero(half))
        raise ShapeError(f"observation of target {n} in camera {c} has only one coordinate")
    return obs, seen


def _ideal(cameras: Sequence[ProjectiveCamera], obs: FloatArray, seen: np.ndarray) -> FloatArray:
    """Distortion-corrected observations, 0 where unseen (the mask keeps them out)."""
    ideal = np.zeros_like(obs)
    for c, cam in enumerate(cameras):
        rows = seen[c]
        if rows.all():
            ideal[c] = as_array(cam.undistort(obs[c]), (obs.shape[1], 2), f"camera {c} undistort")
        elif rows.any():
            ideal[c, rows] = as_array(
                cam.undistort(obs[c, rows]), (int(rows.sum()), 2), f"camera {c} undistort"
            )
    return ideal


# ---------------------------------------------------------------------------------------------
# the iteration (the normal equations are :mod:`spg.geometry.ray_normals`)


def _gauss_newton(
    P: FloatArray,
    ideal: FloatArray,
    mask: FloatArray,
    X: FloatArray,
    max_iterations: int,
    tolerance: float,
) -> tuple[FloatArray, np.ndarray, np.ndarray, np.ndarray, FloatArray]:
    """Iterate K targets together from ``X``.

    Returns ``X``, iterations, ``alive`` (finite throughout), ``converged`` and the normals
    ``(K, 3, 3)`` of the last linearisation, one sub-tolerance step before the returned point
    (they differ from the normals there by a relative O(step/distance), below 1e-9).
    """
    K = X.shape[0]
    alive: np.ndarray = np.asarray(np.isfinite(X).all(axis=1))
    converged = np.zeros(K, dtype=bool)
    iterations = np.zeros(K, dtype=int)
    previous = np.full(K, np.inf)  # the last step length per target
    N_last = np.full((K, 3, 3), np.nan)
    for _ in range(max_iterations):
        todo = np.flatnonzero(alive & ~converged)
        if todo.size == 0:
            break
        if todo.size == K:
            v, N, g = linearise(P, X, ideal, mask)
        else:
            v, N, g = linearise(P, X[todo], ideal[:, todo], mask[:, todo])
        delta = solve_normals(N, g)  # Eq. 2.25: N·δ = Aᵀ·v, x ← x − δ
        finite = np.isfinite(delta).all(axis=1) & np.isfinite(v).all(axis=(0, 2))
        N_last[todo] = N
        X[todo] -= delta
        iterations[todo] += 1
        Xt = X[todo]
        step = np.sqrt(np.einsum("ki,ki->k", delta, delta))
        limit = tolerance * (1.0 + np.sqrt(np.einsum("ki,ki->k", Xt, Xt)))
        converged[todo] = finite & (_remaining(step, previous[todo]) <= limit)
        previous[todo] = step
        if not finite.all():
            alive[todo[~finite]] = False
    return X, iterations, alive, converged, N_last


def _remaining(step: FloatArray, previous: FloatArray) -> FloatArray:
    """Estimated distance to the solution after a step of length ``step``.

    Gauss-Newton steps contract geometrically near the solution (quadratically for zero
    residuals), with ratio ``ρ = step/previous``; the error left after the step is then about
    ``step·ρ/(1 − ρ)``.  Used as the convergence test it saves the final confirming iteration
    that a plain ``step ≤ tolerance`` test needs (a third of the cost of an intersection),
    while stating the same accuracy.  Without a contracting history the step itself is used.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = step / previous
        estimate = step * rho / (1.0 - rho)
    usable = (rho < 0.5) & np.isfinite(previous) & np.isfinite(estimate)
    return np.where(usable, np.minimum(estimate, step), step)


# Integer codes used inside the vectorised solver, in TargetStatus order.
_STATUS = tuple(TargetStatus)
_INTERSECTED, _NOT_SEEN, _ONE_RAY, _DEGENERATE, _NOT_CONVERGED = range(5)


def intersect(
    cameras: Sequence[ProjectiveCamera],
    observations: ArrayLike,
    *,
    a_priori_sigma: float | None = None,
    max_iterations: int = 10,
    tolerance: float = 1e-10,
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> Intersections:
    """Intersect N targets from C cameras by least squares in image space (§8.1.5, §8.3).

    Parameters
    ----------
    cameras : sequence of ProjectiveCamera
        C ≥ 2 calibrated cameras.
    observations : (C, N, 2) array_like
        Observed (not yet undistorted) image coordinates, mm; NaN for "not seen".
    a_priori_sigma : float, optional
        Image-coordinate standard deviation, mm.  When given the covariance is ``σ²·N⁻¹`` with
        this σ; otherwise with the target's own σ̂0 (as the thesis does).
    max_iterations : int, optional
        Most Gauss-Newton iterations after the linear solution.
    tolerance : float, optional
        Convergence when a step moves the point by less than ``tolerance·(1 + |X|)`` mm.
    max_condition : float, optional
        Largest accepted condition number of the equilibrated normal matrix; beyond it the
        target is DEGENERATE.

    Returns
    -------
    Intersections
        One entry per target; see :class:`TargetStatus` for targets that were not intersected.

    Raises
    ------
    DegenerateGeometry
        Fewer than two cameras.
    ShapeError
        Wrong shapes, infinite values or an observation with one NaN coordinate.
    """
    P = _projection_matrices(cameras)
    C = P.shape[0]
    obs, seen = _observations(observations, C)
    if a_priori_sigma is not None and not (math.isfinite(a_priori_sigma) and a_priori_sigma > 0):
        raise InputError(f"must be positive, got {a_priori_sigma}", field="a_priori_sigma")
    n = obs.shape[1]
    rays = seen.sum(axis=0)
    code = np.full(n, _DEGENERATE)
    code[rays == 0] = _NOT_SEEN
    code[rays == 1] = _ONE_RAY
    points = np.full((n, 3), np.nan)
    cofactor = np.full((n, 3, 3), np.nan)
    residuals = np.full((C, n, 2), np.nan)
    iterations = np.zeros(n, dtype=int)
    condition = np.full(n, np.nan)
    sigma0 = np.full(n, np.nan)

    idx = np.flatnonzero(rays >= 2)
    if idx.size:
        all_seen = idx.size == n
        ideal = _ideal(cameras, obs, seen)
        sn = seen if all_seen else seen[:, idx]
        if not all_seen:
            ideal = ideal[:, idx]
        mask = sn[..., None].astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            X = linear_solution(P, ideal, mask)
            X, its, alive, converged, N = _gauss_newton(
                P, ideal, mask, X, max_iterations, tolerance
            )
        iterations[idx] = its
        live = np.flatnonzero(alive)
        if live.size:
            cond = condition_numbers(N[live])
            condition[idx[live]] = cond
            good = cond <= max_condition
            sel = live[good]
            if sel.size:
                k = idx[sel]
                vs = image_residuals(P, X[sel], ideal[:, sel], mask[:, sel])
                cofactor[k] = np.linalg.inv(N[sel])  # Eq. 2.26
                sigma0[k] = np.sqrt(np.einsum("cka,cka->k", vs, vs) / (2 * rays[k] - 3))
                residuals[:, k] = np.where(sn[:, sel, None], vs, np.nan)
                points[k] = X[sel]
                code[k] = np.where(converged[sel], _INTERSECTED, _NOT_CONVERGED)

    valid = code == _INTERSECTED
    if not valid.all():
        points[~valid] = np.nan
        cofactor[~valid] = np.nan
        sigma0[~valid] = np.nan
        residuals[:, ~valid] = np.nan
    dof = np.where(valid, 2 * rays - 3, 0)
    scale2 = sigma0**2 if a_priori_sigma is None else np.full(n, float(a_priori_sigma) ** 2)
    covariance = cofactor * scale2[:, None, None]
    std = np.sqrt(np.einsum("kii->ki", covariance))
    for a in (points, cofactor, covariance, std, sigma0, dof, rays, residuals, iterations):
        a.setflags(write=False)
    condition.setflags(write=False)
    return Intersections(
        points=points,
        cofactor=cofactor,
        covariance=covariance,
        std=std,
        sigma0=sigma0,
        dof=dof,
        rays=rays,
        residuals=residuals,
        iterations=iterations,
        condition=condition,
        status=tuple(_STATUS[c] for c in code),
    )


def intersect_target(
    cameras: Sequence[ProjectiveCamera],
    image_mm: ArrayLike,
    *,
    a_priori_sigma: float | None = None,
    max_iterations: int = 10,
    tolerance: float = 1e-10,
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> TargetIntersection:
    """Intersect one target seen by C cameras; see :func:`intersect` for the parameters.

    Parameters
    ----------
    cameras : sequence of ProjectiveCamera
    image_mm : (C, 2) array_like
        Observed image coordinates, mm; a NaN row for a camera that did not see the target.

    Returns
    -------
    TargetIntersection
        Always INTERSECTED: every other outcome raises.

    Raises
    ------
    DegenerateGeometry
        Fewer than two rays, or rays that do not fix the point.
    ConvergenceError
        When the iteration does not converge.
    """
    obs = as_array(image_mm, (len(cameras), 2), "image_mm", finite=False)
    result = intersect(
        cameras,
        obs[:, None, :],
        a_priori_sigma=a_priori_sigma,
        max_iterations=max_iterations,
        tolerance=tolerance,
        max_condition=max_condition,
    ).target(0)
    if result.status is TargetStatus.INTERSECTED:
        return result
    if result.status is TargetStatus.NOT_CONVERGED:
        raise ConvergenceError(f"the intersection did not converge in {max_iterations} iterations")
    if result.status is TargetStatus.DEGENERATE:
        raise DegenerateGeometry(
            f"the rays do not fix the point: condition number {result.condition:.3g}"
        )
    raise DegenerateGeometry(f"the target was seen by {result.rays} camera(s); 2 are needed")
