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
at once (:func:`intersect`; the batched kernel, with closed-form 3 × 3 solves from the adjugate
and no per-target loop, is :mod:`spg.geometry.intersection_kernel`), which positioning, the
calibration and system checks and the bundle's provisional points all use.  Where the native
library is loaded (:func:`spg.native.status`) the same equations run as one compiled call that
also gives the statistics (``src/spg/native/intersect.c``, bound by
:class:`~spg.geometry.intersection_kernel.NativeBatch`): at 40 targets the numpy kernel's cost
is its ~120 array calls, not their arithmetic.  The numpy kernel stays the reference the tests
hold the compiled one to, and the fallback.  The mathematics is
Eq. 2.24-2.28 with unit weights; the linearised ray model and its normal equations are
:mod:`spg.geometry.ray_normals`, which the monitoring loop (§8.5) shares: it does not call this
module per frame but takes the first Gauss-Newton step of the same least squares from each
target's desired position, with the step operator prepared once
(:class:`spg.geometry.monitoring.LinearisedIntersections`).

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
from spg.geometry.intersection_kernel import Kernel, NativeBatch, condition_numbers, native_batch
from spg.geometry.lsq import DEFAULT_MAX_CONDITION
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
        if not (isinstance(P, np.ndarray) and P.shape == (3, 4) and P.dtype == np.float64):
            P = as_array(P, (3, 4), f"camera {k} projection_matrix")
        stack.append(P)
    out = np.stack(stack)
    if not np.isfinite(out).all():  # one check for all cameras
        k = int(np.flatnonzero(~np.isfinite(out).all(axis=(1, 2)))[0])
        raise ShapeError(f"camera {k} projection_matrix contains non-finite values")
    return out


def _observations(observations: ArrayLike, n_cameras: int) -> tuple[FloatArray, np.ndarray | None]:
    """``(C, N, 2)`` observations and the ``(C, N)`` mask of those seen (NaN = not seen).

    The mask is ``None`` when every camera saw every target (one finite sum tells).
    """
    obs = as_array(observations, (n_cameras, None, 2), "observations", finite=False)
    if math.isfinite(float(obs.sum())):
        return obs, None
    finite = np.isfinite(obs)
    seen: np.ndarray = np.asarray(finite.all(axis=-1))
    if seen.all():
        return obs, seen
    if np.any(np.isinf(obs)):
        raise ShapeError("observations contain infinite values (use NaN for 'not seen')")
    half = finite.any(axis=-1) & ~seen
    if np.any(half):
        c, n = (int(i[0]) for i in np.nonzero(half))
        raise ShapeError(f"observation of target {n} in camera {c} has only one coordinate")
    return obs, seen


def _ideal(
    cameras: Sequence[ProjectiveCamera], obs: FloatArray, seen: np.ndarray | None
) -> FloatArray:
    """``(C, 2, N)`` distortion-corrected observations, component-major; 0 where unseen.

    A camera whose ``distortion`` is ``None`` (a DLT without additional parameters) corrects
    nothing: its observations are used as they are, without a call (and without a copy when
    every camera is such and saw every target).
    """
    plain = [getattr(cam, "distortion", False) is None for cam in cameras]
    if seen is None and all(plain):
        out: FloatArray = obs.transpose(0, 2, 1)
        return out
    C, n = obs.shape[:2]
    ideal = np.zeros((C, 2, n))
    for c, cam in enumerate(cameras):
        rows = None if seen is None else seen[c]
        if rows is not None and not rows.any():
            continue
        all_rows = rows is None or bool(rows.all())
        if plain[c]:
            ideal[c] = (obs[c] if rows is None else np.where(rows[:, None], obs[c], 0.0)).T
        elif all_rows:
            ideal[c] = as_array(cam.undistort(obs[c]), (n, 2), f"camera {c} undistort").T
        elif rows is not None:
            ideal[c][:, rows] = as_array(
                cam.undistort(obs[c, rows]), (int(rows.sum()), 2), f"camera {c} undistort"
            ).T
    return ideal


# ---------------------------------------------------------------------------------------------
# the solver (the batched kernel is :mod:`spg.geometry.intersection_kernel`; the normal
# equations are those of :mod:`spg.geometry.ray_normals`)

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
    return _intersect(
        cameras, observations, a_priori_sigma, max_iterations, tolerance, max_condition,
        native_batch(),
    )  # fmt: skip


def _intersect(
    cameras: Sequence[ProjectiveCamera],
    observations: ArrayLike,
    a_priori_sigma: float | None,
    max_iterations: int,
    tolerance: float,
    max_condition: float,
    batch: NativeBatch | None,
) -> Intersections:
    """:func:`intersect` on the compiled kernel ``batch``, or on numpy when it is None."""
    P = _projection_matrices(cameras)
    C = P.shape[0]
    obs, seen = _observations(observations, C)
    if a_priori_sigma is not None and not (math.isfinite(a_priori_sigma) and a_priori_sigma > 0):
        raise InputError(f"must be positive, got {a_priori_sigma}", field="a_priori_sigma")
    if batch is not None:
        return _intersect_native(
            batch, cameras, P, obs, seen, a_priori_sigma, max_iterations, tolerance,
            max_condition,
        )  # fmt: skip
    n = obs.shape[1]
    rays = np.full(n, C) if seen is None else seen.sum(axis=0)
    idx = None if seen is None else np.flatnonzero(rays >= 2)
    if idx is None or idx.size == n:  # every target has two rays or more
        solved = _solve(cameras, P, obs, seen, rays, max_iterations, tolerance, max_condition)
        code, points, cofactor, sigma0, residuals, iterations, condition = solved
    else:
        assert seen is not None
        code = np.full(n, _DEGENERATE)
        code[rays == 0] = _NOT_SEEN
        code[rays == 1] = _ONE_RAY
        points = np.full((n, 3), np.nan)
        cofactor = np.full((n, 3, 3), np.nan)
        residuals = np.full((C, n, 2), np.nan)
        iterations = np.zeros(n, dtype=int)
        condition = np.full(n, np.nan)
        sigma0 = np.full(n, np.nan)
        if idx.size:
            part = _solve(
                cameras, P, obs[:, idx], seen[:, idx], rays[idx],
                max_iterations, tolerance, max_condition,
            )  # fmt: skip
            code[idx], points[idx], cofactor[idx], sigma0[idx] = part[:4]
            residuals[:, idx], iterations[idx], condition[idx] = part[4:]

    valid = code == _INTERSECTED
    if valid.all():
        dof = 2 * rays - 3
        status = (TargetStatus.INTERSECTED,) * n
    else:
        points[~valid] = np.nan
        cofactor[~valid] = np.nan
        sigma0[~valid] = np.nan
        residuals[:, ~valid] = np.nan
        dof = np.where(valid, 2 * rays - 3, 0)
        status = tuple(map(_STATUS.__getitem__, code.tolist()))
    scale2 = sigma0**2 if a_priori_sigma is None else np.full(n, float(a_priori_sigma) ** 2)
    covariance = cofactor * scale2[:, None, None]
    std = np.sqrt(covariance.reshape(n, 9)[:, ::4])  # the diagonals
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
        status=status,
    )


def _solve(
    cameras: Sequence[ProjectiveCamera],
    P: FloatArray,
    obs: FloatArray,
    seen: np.ndarray | None,
    rays: np.ndarray,
    max_iterations: int,
    tolerance: float,
    max_condition: float,
) -> tuple[np.ndarray, FloatArray, FloatArray, FloatArray, FloatArray, np.ndarray, FloatArray]:
    """Intersect K targets that have two rays or more, all at once.

    ``obs`` ``(C, K, 2)`` and ``seen`` ``(C, K)`` are theirs (``seen`` None: every camera saw
    every one).  Returns the status codes ``(K,)``, points ``(K, 3)``, cofactors
    ``(K, 3, 3)``, σ̂0 ``(K,)``, residuals ``(C, K, 2)`` (NaN where unseen), iterations and
    condition numbers ``(K,)``; the points and statistics of targets not INTERSECTED are
    overwritten by the caller.
    """
    if seen is not None and bool(seen.all()):
        seen = None
    ideal = _ideal(cameras, obs, seen)  # (C, 2, K)
    mask = None if seen is None else seen[:, None, :].astype(np.float64)
    kernel = Kernel(P, ideal, mask)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        sol = kernel.iterate(kernel.linear(), max_iterations, tolerance)
        condition = condition_numbers(sol.M, sol.alive)
        cofactor = sol.adj / sol.det  # Eq. 2.26: Qxx = N⁻¹, (3, 3, K)
        v = kernel.residuals(sol.X)  # (C, 2, K), Eq. 2.28
        sigma0 = np.sqrt(np.einsum("cak,cak->k", v, v, optimize=False) / (2 * rays - 3))
    ok = condition <= max_condition  # False where NaN (not alive)
    if ok.all() and sol.converged.all():
        code = np.zeros(ok.shape, dtype=int)  # all _INTERSECTED
    else:
        code = np.full(ok.shape, _DEGENERATE)
        code[ok & sol.converged] = _INTERSECTED
        code[ok & ~sol.converged] = _NOT_CONVERGED
    if mask is not None:
        v = np.where(mask > 0, v, np.nan)
    return (
        code,
        np.ascontiguousarray(sol.X.T),
        np.ascontiguousarray(cofactor.transpose(2, 0, 1)),
        sigma0,
        np.ascontiguousarray(v.transpose(0, 2, 1)),
        sol.iterations,
        condition,
    )


def _intersect_native(
    batch: NativeBatch,
    cameras: Sequence[ProjectiveCamera],
    P: FloatArray,
    obs: FloatArray,
    seen: np.ndarray | None,
    a_priori_sigma: float | None,
    max_iterations: int,
    tolerance: float,
    max_condition: float,
) -> Intersections:
    """:func:`intersect`'s results from one call of the compiled kernel (``intersect.c``).

    The same equations as :func:`_solve` and :mod:`spg.geometry.intersection_kernel`, per target
    in C; the statuses, statistics and the rows of rejected targets follow :func:`intersect`.
    """
    C, n = obs.shape[:2]
    out, iout = batch(
        P, _ideal_rows(cameras, obs, seen), seen, max_iterations, tolerance, max_condition,
        a_priori_sigma,
    )  # fmt: skip
    out.setflags(write=False)  # and so every view of it below
    iout.setflags(write=False)
    code, dof, rays, iterations = iout.reshape(4, n)
    status = (
        (TargetStatus.INTERSECTED,) * n
        if not code.any()
        else tuple(map(_STATUS.__getitem__, code.tolist()))
    )
    return Intersections(
        points=out[: 3 * n].reshape(n, 3),
        cofactor=out[3 * n : 12 * n].reshape(n, 3, 3),
        covariance=out[12 * n : 21 * n].reshape(n, 3, 3),
        std=out[21 * n : 24 * n].reshape(n, 3),
        sigma0=out[24 * n : 25 * n],
        dof=dof,
        rays=rays,
        residuals=out[26 * n :].reshape(C, n, 2),
        iterations=iterations,
        condition=out[25 * n : 26 * n],
        status=status,
    )


def _ideal_rows(
    cameras: Sequence[ProjectiveCamera], obs: FloatArray, seen: np.ndarray | None
) -> FloatArray:
    """``(C, N, 2)`` C-contiguous distortion-corrected observations for the compiled kernel.

    Unseen entries are left as they are (the kernel reads only what was seen).  Each camera
    with distortion undistorts the observations of the targets it saw that have two rays or
    more — the same rows, in the same order, as :func:`_ideal` on the numpy path, so that the
    results and any error raised by ``undistort`` are the same.
    """
    plain = [getattr(cam, "distortion", False) is None for cam in cameras]
    if all(plain):
        out: FloatArray = obs if obs.flags.c_contiguous else np.ascontiguousarray(obs)
        return out
    ideal = np.array(obs, dtype=np.float64, order="C")
    use = None if seen is None else seen & (seen.sum(axis=0) >= 2)
    for c, cam in enumerate(cameras):
        if plain[c]:
            continue
        rows = None if use is None else use[c]
        if rows is None or bool(rows.all()):
            ideal[c] = as_array(cam.undistort(obs[c]), obs.shape[1:], f"camera {c} undistort")
        elif rows.any():
            ideal[c, rows] = as_array(
                cam.undistort(obs[c, rows]), (int(rows.sum()), 2), f"camera {c} undistort"
            )
    return ideal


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
