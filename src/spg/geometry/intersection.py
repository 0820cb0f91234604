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
from spg.geometry.ray_normals import condition_numbers, solve_normals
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


def _observations(observations: ArrayLike, n_cameras: int) -> tuple[FloatArray, np.ndarray]:
    """``(C, N, 2)`` observations and the ``(C, N)`` mask of those seen (NaN = not seen)."""
    obs = as_array(observations, (n_cameras, None, 2), "observations", finite=False)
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


def _ideal(cameras: Sequence[ProjectiveCamera], obs: FloatArray, seen: np.ndarray) -> FloatArray:
    """``(N, C, 2)`` distortion-corrected observations, target-major; 0 where unseen.

    A camera whose ``distortion`` is ``None`` (a DLT without additional parameters) corrects
    nothing: its observations are used as they are, without a call.
    """
    n = obs.shape[1]
    ideal = np.zeros((n, obs.shape[0], 2))
    for c, cam in enumerate(cameras):
        rows = seen[c]
        if not rows.any():
            continue
        every = bool(rows.all())
        if getattr(cam, "distortion", False) is None:
            ideal[:, c] = obs[c] if every else np.where(rows[:, None], obs[c], 0.0)
        elif every:
            ideal[:, c] = as_array(cam.undistort(obs[c]), (n, 2), f"camera {c} undistort")
        else:
            ideal[rows, c] = as_array(
                cam.undistort(obs[c, rows]), (int(rows.sum()), 2), f"camera {c} undistort"
            )
    return ideal


# ---------------------------------------------------------------------------------------------
# the iteration (the normal equations are :mod:`spg.geometry.ray_normals`)


class _Rays:
    """The cameras' pinhole model on ideal image mm, laid out target-major for matrix products.

    ``A`` ``(C, 3, 3)`` and ``t`` ``(C, 3)`` are the parts of ``P = [A | t]``; a point's
    homogeneous images are one ``(K, 3) @ (3, 3C)`` product.  ``ideal`` ``(K, C, 2)`` and
    ``mask`` ``(K, C, 1)`` (1 seen, 0 not) are the observations of the targets being solved.
    """

    def __init__(self, P: FloatArray, ideal: FloatArray, mask: FloatArray) -> None:
        self.C = P.shape[0]
        self.A = P[:, :, :3]
        self.t = P[:, :, 3]
        self.AT = np.ascontiguousarray(self.A.reshape(3 * self.C, 3).T)  # (3, 3C)
        self.tr = self.t.reshape(3 * self.C)
        self.ideal = ideal
        self.mask = mask

    def subset(self, rows: np.ndarray) -> _Rays:
        out = object.__new__(_Rays)
        out.__dict__.update(self.__dict__)
        out.ideal = self.ideal[rows]
        out.mask = self.mask[rows]
        return out

    def linear(self) -> FloatArray:
        """The linear intersection ``(K, 3)``; NaN rows where singular.

        The equations of :func:`spg.geometry.ray_normals.linear_solution`, each row scaled to
        unit length so that every ray counts equally whatever its distance.
        """
        ideal, A, t = self.ideal, self.A, self.t
        a = ideal[..., None] * A[:, None, 2, :] - A[:, :2, :]  # (K, C, 2, 3)
        b = t[:, :2] - ideal * t[:, None, 2]  # (K, C, 2)
        scale = self.mask / np.sqrt(np.einsum("kcai,kcai->kca", a, a))
        K = ideal.shape[0]
        a = (a * scale[..., None]).reshape(K, 2 * self.C, 3)
        aT = a.transpose(0, 2, 1)
        return solve_normals(aT @ a, (aT @ (b * scale).reshape(K, 2 * self.C, 1))[..., 0])

    def residuals(self, X: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``v = computed − observed`` ``(K, C, 2)`` at ``X``, the images and their depths."""
        h = (X @ self.AT + self.tr).reshape(X.shape[0], self.C, 3)
        w = h[..., 2:3]
        uv = h[..., :2] / w
        return (uv - self.ideal) * self.mask, uv, w

    def linearise(self, X: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Residuals ``v`` ``(K, C, 2)``, normals ``N`` ``(K, 3, 3)`` and ``g = Jᵀv`` ``(K, 3)``.

        The pinhole model linearised at ``X`` (Eq. 2.24-2.28), as
        :func:`spg.geometry.ray_normals.linearise` but target-major.
        """
        v, uv, w = self.residuals(X)
        A = self.A
        # ∂(p_a·X̃ / p3·X̃)/∂X = (p_a − u_a·p3) / (p3·X̃), a = 1, 2.
        J = (A[:, :2, :] - uv[..., None] * A[:, None, 2, :]) * (self.mask / w)[..., None]
        K = X.shape[0]
        Jr = J.reshape(K, 2 * self.C, 3)
        JT = Jr.transpose(0, 2, 1)
        return v, JT @ Jr, (JT @ v.reshape(K, 2 * self.C, 1))[..., 0]


def _gauss_newton(
    rays: _Rays,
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
    todo = np.flatnonzero(alive)
    for _ in range(max_iterations):
        if todo.size == 0:
            break
        whole = todo.size == K
        v, N, g = rays.linearise(X) if whole else rays.subset(todo).linearise(X[todo])
        delta = solve_normals(N, g)  # Eq. 2.25: N·δ = Aᵀ·v, x ← x − δ
        finite = np.isfinite(delta).all(axis=1) & np.isfinite(v).all(axis=(1, 2))
        if whole:
            N_last = N
            X -= delta
            Xt = X
        else:
            N_last[todo] = N
            X[todo] -= delta
            Xt = X[todo]
        iterations[todo] += 1
        step = np.sqrt(np.einsum("ki,ki->k", delta, delta))
        limit = tolerance * (1.0 + np.sqrt(np.einsum("ki,ki->k", Xt, Xt)))
        done = finite & (_remaining(step, previous[todo]) <= limit)
        converged[todo] = done
        previous[todo] = step
        if not finite.all():
            alive[todo[~finite]] = False
        todo = todo[finite & ~done]
    return X, iterations, alive, converged, N_last


def _remaining(step: FloatArray, previous: FloatArray) -> FloatArray:
    """Estimated distance to the solution after a step of length ``step``.

    Gauss-Newton steps contract geometrically near the solution (quadratically for zero
    residuals), with ratio ``ρ = step/previous``; the error left after the step is then about
    ``step·ρ/(1 − ρ)``.  Used as the convergence test it saves the final confirming iteration
    that a plain ``step ≤ tolerance`` test needs (a third of the cost of an intersection),
    while stating the same accuracy.  Without a contracting history the step itself is used.
    """
    rho = step / previous  # the caller ignores divisions by 0 and inf/inf (np.errstate)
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
        ideal = _ideal(cameras, obs, seen)  # (N, C, 2)
        sn = seen.T if all_seen else seen.T[idx]  # (K, C)
        if not all_seen:
            ideal = ideal[idx]
        model = _Rays(P, ideal, sn[..., None].astype(np.float64))
        with np.errstate(divide="ignore", invalid="ignore"):
            X = model.linear()
            X, its, alive, converged, N = _gauss_newton(model, X, max_iterations, tolerance)
        iterations[idx] = its
        live = np.flatnonzero(alive)
        if live.size:
            cond = condition_numbers(N if live.size == idx.size else N[live])
            condition[idx[live]] = cond
            good = cond <= max_condition
            sel = live[good]
            if sel.size:
                k = idx[sel]
                every = sel.size == idx.size
                part = model if every else model.subset(sel)
                vs = part.residuals(X if every else X[sel])[0]  # (K', C, 2)
                cofactor[k] = np.linalg.inv(N if every else N[sel])  # Eq. 2.26
                sigma0[k] = np.sqrt(np.einsum("kca,kca->k", vs, vs) / (2 * rays[k] - 3))
                residuals[:, k] = np.where(part.mask > 0, vs, np.nan).transpose(1, 0, 2)
                points[k] = X if every else X[sel]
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
        status=tuple(map(_STATUS.__getitem__, code.tolist())),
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
