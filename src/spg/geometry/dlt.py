"""The direct linear transformation (DLT) camera and its calibration (Eq. 2.50-2.51, §2.3, §8.1.5).

The DLT relates object points ``X, Y, Z`` (mm) to image points ``x, y`` (image mm) by 11
parameters ``b11 … b33``::

    x + Δx = (b11·X + b12·Y + b13·Z + b14) / (b31·X + b32·Y + b33·Z + 1)      (Eq. 2.50)
    y + Δy = (b21·X + b22·Y + b23·Z + b24) / (b31·X + b32·Y + b33·Z + 1)      (Eq. 2.51)

i.e. a 3×4 projective matrix ``P`` with ``b34 = 1`` acting on the *corrected* image coordinates.
The corrections ``Δ`` are Brown's lens distortion (Eq. 2.45, :mod:`spg.geometry.distortion`)
evaluated at the observed coordinates reduced to the principal point implied by the DLT::

    xp = (b11·b31 + b12·b32 + b13·b33) / (b31² + b32² + b33²)
    yp = (b21·b31 + b22·b32 + b23·b33) / (b31² + b32² + b33²)

Interior and exterior orientation follow from ``P = λ·K·[R | −R·C]`` with::

    K = [[c, c·skew, xp], [0, c·aspect, yp], [0, 0, 1]]

in the sign convention of :mod:`spg.geometry.camera` (``c < 0``, the camera looking along −z').
"""

from __future__ import annotations

import contextlib
import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import ConvergenceError, DegenerateGeometry, InputError
from spg.geometry._dlt_problem import DLTProblem, projection_from_b
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.lsq import SingularNormals, gauss_newton, snoop
from spg.geometry.pixel import PixelGeometry
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "B_NAMES",
    "DLTCalibration",
    "DLTCamera",
    "DLTDecomposition",
    "DistortionModel",
    "Suspect",
    "calibrate_dlt",
    "projection_from_b",
]

#: The DLT parameter names in the order of the parameter vector ``b``.
B_NAMES = ("b11", "b12", "b13", "b14", "b21", "b22", "b23", "b24", "b31", "b32", "b33")


class DistortionModel(enum.Enum):
    """Which additional parameters (Eq. 2.45) a DLT calibration estimates."""

    NONE = "none"
    K1 = "k1"
    K1K2 = "k1k2"
    K1K2K3 = "k1k2k3"
    BROWN = "brown"
    FULL = "full"

    @property
    def names(self) -> tuple[str, ...]:
        """The estimated coefficients.

        ``brown`` is radial k1, k2 with decentring p1, p2; ``full`` adds k3.
        """
        return _MODEL_NAMES[self]

    @classmethod
    def from_names(cls, names: tuple[str, ...] | list[str]) -> DistortionModel:
        """The model that estimates exactly ``names`` (in any order)."""
        wanted = set(names)
        for model, model_names in _MODEL_NAMES.items():
            if set(model_names) == wanted:
                return model
        raise InputError(
            f"no distortion model estimates exactly {sorted(wanted)}; models: "
            + ", ".join(f"{m.value} {list(n)}" for m, n in _MODEL_NAMES.items()),
            field="parameters",
        )


_MODEL_NAMES: dict[DistortionModel, tuple[str, ...]] = {
    DistortionModel.NONE: (),
    DistortionModel.K1: ("k1",),
    DistortionModel.K1K2: ("k1", "k2"),
    DistortionModel.K1K2K3: ("k1", "k2", "k3"),
    DistortionModel.BROWN: ("k1", "k2", "p1", "p2"),
    DistortionModel.FULL: ("k1", "k2", "k3", "p1", "p2"),
}


@dataclass(frozen=True)
class DLTDecomposition:
    """Interior and exterior orientation implied by a DLT.

    Attributes
    ----------
    camera : Camera
        Principal distance ``c`` (mm, negative), principal point ``xp, yp`` (image mm), the DLT's
        distortion and pixel raster, and the exterior orientation ``Xc, Yc, Zc`` (mm) and
        ``ω, κ, φ`` (radians).  A collinearity camera has ``aspect = 1`` and ``skew = 0``; with
        other values its :meth:`~spg.geometry.camera.Camera.project` approximates the DLT.
    aspect : float
        Ratio of the principal distances in y and x (1 for square image mm).
    skew : float
        Shear of the image axes: ``K12 = c·skew`` (0 for perpendicular axes).
    """

    camera: Camera
    aspect: float
    skew: float


@dataclass(frozen=True, eq=False)
class DLTCamera:
    """A DLT-calibrated camera (Eq. 2.50-2.51), a :class:`~spg.geometry.camera.ProjectiveCamera`.

    Parameters
    ----------
    b : (11,) array_like
        ``b11 … b33`` in the order of :data:`B_NAMES`; object mm to image mm.
    distortion : BrownDistortion, optional
        Corrections Δ (Eq. 2.45) about the principal point implied by ``b``.
    pixel : PixelGeometry, optional
        The raster mapping image mm to pixels (Eq. 2.52-2.53).

    Raises
    ------
    InputError
        When ``b`` is not 11 finite numbers or does not describe a perspective camera
        (``b31 = b32 = b33 = 0`` or a singular left 3×3 block).

    Notes
    -----
    Instances compare by identity (``eq=False``): they hold arrays.
    """

    b: FloatArray
    distortion: BrownDistortion | None = None
    pixel: PixelGeometry | None = None
    _P: FloatArray = field(init=False, repr=False)
    _pp: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b = as_array(self.b, (11,), "b").copy()
        P = projection_from_b(b)
        M = P[:, :3]
        n3 = float(M[2] @ M[2])
        scale = float(np.abs(M).max())
        if n3 == 0.0 or abs(float(np.linalg.det(M))) <= 1e-12 * scale**2 * np.sqrt(n3):
            raise InputError(
                "these parameters do not describe a perspective camera "
                "(b31 = b32 = b33 = 0 or a singular 3×3 block)",
                field="b",
            )
        pp = np.array([M[0] @ M[2], M[1] @ M[2]]) / n3
        for a in (b, P, pp):
            a.setflags(write=False)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "_P", P)
        object.__setattr__(self, "_pp", pp)
        if self.distortion is not None and self.distortion.is_zero:
            object.__setattr__(self, "distortion", None)

    # --- construction --------------------------------------------------------------------

    @classmethod
    def from_camera(cls, camera: Camera) -> DLTCamera:
        """The DLT of a collinearity camera, with its lens distortion and pixel raster."""
        return cls(camera.dlt_parameters(), camera.interior.distortion, camera.pixel)

    @classmethod
    def from_projection_matrix(
        cls,
        P: ArrayLike,
        distortion: BrownDistortion | None = None,
        pixel: PixelGeometry | None = None,
    ) -> DLTCamera:
        """From any ``(3, 4)`` projective matrix, normalised here to ``P34 = 1``.

        Raises
        ------
        DegenerateGeometry
            When ``P34 ≈ 0``: the object origin lies in the camera's principal plane and the
            DLT's normalisation is impossible.
        """
        P_ = as_array(P, (3, 4), "P")
        if abs(P_[2, 3]) <= 1e-12 * float(np.abs(P_).max()):
            raise DegenerateGeometry(
                "the object origin lies in the camera's principal plane: b34 cannot be 1"
            )
        P_ = P_ / P_[2, 3]
        return cls(np.concatenate([P_[0], P_[1], P_[2, :3]]), distortion, pixel)

    # --- the ProjectiveCamera protocol --------------------------------------------------

    @property
    def projection_matrix(self) -> FloatArray:
        """``(3, 4)`` P with ``P34 = b34 = 1`` (read-only)."""
        return self._P

    @property
    def principal_point(self) -> FloatArray:
        """``(2,)`` principal point ``(xp, yp)`` implied by the DLT, image mm."""
        return self._pp

    def undistort(self, image_mm: FloatArray) -> FloatArray:
        """``(N, 2)`` observed image mm → corrected ``x + Δ(x − xp)`` (Eq. 2.50-2.51)."""
        xy = as_array(image_mm, (None, 2), "image_mm")
        if self.distortion is None:
            return xy.copy()
        return xy + self.distortion.correction(xy - self._pp)

    def project(self, points: FloatArray) -> FloatArray:
        """``(N, 3)`` object mm → ``(N, 2)`` observed image mm (Eq. 2.50-2.51, distortion applied).

        Points in the camera's vanishing plane (denominator 0) give non-finite coordinates.
        """
        ideal = self.project_ideal(points)
        if self.distortion is None:
            return ideal
        return self.distortion.distort(ideal - self._pp) + self._pp

    def project_ideal(self, points: FloatArray) -> FloatArray:
        """``(N, 3)`` object mm → ``(N, 2)`` corrected (distortion-free) image mm."""
        p = as_array(points, (None, 3), "points")
        P = self._P
        u = p @ P[:, :3].T + P[:, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            return u[:, :2] / u[:, 2:3]

    def project_pixel(self, points: FloatArray) -> FloatArray:
        """``(N, 3)`` object mm → ``(N, 2)`` pixel ``(column, row)``."""
        if self.pixel is None:
            raise InputError("this camera has no pixel geometry", field="pixel")
        return self.pixel.to_pixel(self.project(points))

    # --- parameters ------------------------------------------------------------------------

    def parameters(self, model: DistortionModel | None = None) -> dict[str, float]:
        """``{b11: …, …, b33: …}`` plus the distortion coefficients of ``model``.

        Without ``model`` every non-zero coefficient of :attr:`distortion` is included.
        """
        out = {name: float(v) for name, v in zip(B_NAMES, self.b, strict=True)}
        d = self.distortion or BrownDistortion()
        names = (
            model.names
            if model is not None
            else tuple(n for n in BrownDistortion.NAMES if getattr(d, n) != 0.0)
        )
        out.update({n: float(getattr(d, n)) for n in names})
        return out

    # --- decomposition -------------------------------------------------------------------

    def decompose(self) -> DLTDecomposition:
        """Interior (xp, yp, c, aspect, skew) and exterior (Xc, Yc, Zc, ω, κ, φ) orientation.

        Solves ``M = λ·K·R`` for the left 3×3 block ``M`` of ``P`` in closed form (an RQ
        decomposition): ``r3 = m3/λ`` with ``|λ| = |m3|``, ``xp = m1·m3/|m3|²``,
        ``yp = m2·m3/|m3|²``, then ``r2`` and ``r1`` by Gram-Schmidt.  Of the four sign choices
        that reproduce ``P`` exactly, the one with ``c < 0`` (camera looking along −z', see
        :mod:`spg.geometry.camera`), ``aspect > 0`` and a proper rotation (det R = +1) is
        returned.  The perspective centre is ``C = −M⁻¹·p4``.

        Returns
        -------
        DLTDecomposition
        """
        P = self._P
        M, p4 = P[:, :3], P[:, 3]
        m1, m2, m3 = M
        norm3 = float(np.linalg.norm(m3))
        xp, yp = self._pp
        for sign in (1.0, -1.0):
            lam = sign * norm3
            r3 = m3 / lam
            u2 = m2 / lam - yp * r3  # = c·aspect·r2
            u1 = m1 / lam - xp * r3  # = c·r1 + c·skew·r2
            c_aspect = -float(np.linalg.norm(u2))  # c < 0 and aspect > 0
            r2 = u2 / c_aspect
            c_skew = float(u1 @ r2)
            w1 = u1 - c_skew * r2
            c = -float(np.linalg.norm(w1))
            r1 = w1 / c
            R = np.vstack([r1, r2, r3])
            if np.linalg.det(R) > 0:
                break
        centre = -np.linalg.solve(M, p4)
        exterior = Exterior.from_matrix(np.asarray(centre, dtype=np.float64), R)
        interior = Interior(c=c, xp=float(xp), yp=float(yp), distortion=self.distortion)
        return DLTDecomposition(
            camera=Camera(interior, exterior, self.pixel),
            aspect=c_aspect / c,
            skew=c_skew / c,
        )


# =============================================================================================
# calibration (§2.3, §8.1.5)


@dataclass(frozen=True)
class Suspect:
    """An observation that data snooping flags: point ``id``, axis ``"x"`` or ``"y"``, ``w``."""

    id: str
    w: float
    axis: str


@dataclass(frozen=True)
class DLTCalibration:
    """The outcome of :func:`calibrate_dlt`; ``accepted`` and ``reason`` are always honest.

    Attributes
    ----------
    accepted : bool
        True only when the adjustment converged on non-degenerate control with
        ``sigma0 <= sigma0_limit``.
    reason : str
        Why it was rejected (empty when accepted).
    camera : DLTCamera or None
        The estimate (also for most rejections, for inspection); ``None`` when none exists.
    distortion : DistortionModel
        The additional parameters that were estimated.
    parameters, std : dict of str to float
        ``b11 … b33`` and the estimated ``k1 … p2`` with their standard deviations
        ``sqrt(diag(σ̂0²·N⁻¹))`` (units: image mm per object mm etc., k1 mm⁻², p1 mm⁻¹).
    correlation : (U, U) ndarray of float64
        Correlation of the parameters in the order of ``parameters``.
    ids : tuple of str
        The points used in the final adjustment (after any removal).
    residuals : (n, 2) ndarray of float64
        ``v = computed − observed`` image mm per point of ``ids`` (computed = the DLT projection
        minus the correction Δ at the observed point, Eq. 2.50-2.51).
    w : (n, 2) ndarray of float64
        Standardized residuals (data snooping) per point and axis.
    sigma0 : float
        A-posteriori standard deviation of unit weight, image mm (Eq. 2.27; equal weights).
    dof : int
        Degrees of freedom ``2n − U``.
    iterations : int
        Linearisations of the final adjustment.
    condition : float
        Condition number of the normal matrix of the adjustment in Hartley-normalised
        coordinates (so it measures the geometry, not units or origin); for a rejection before
        the adjustment the equivalent ``(s1/s11)²`` of the linear DLT design matrix.
    suspects : tuple of Suspect
        Observations with ``|w|`` above ``critical``, largest first.
    gross_errors : tuple of str
        Points judged gross errors: each removed point (it was the worst suspect of its
        round), or — without removal — the point of the worst remaining suspect.
    removed : tuple of str
        Points removed by ``remove_gross_errors``, in order.
    test : str
        The snooping test with its significance level and critical value.
    critical : float
        Critical value of ``|w|``.
    provisional : str
        Where the final adjustment started: ``"initial"`` (the given parameters, §8.1.5) or
        ``"linear"`` (the linear DLT solution).
    """

    accepted: bool
    reason: str
    camera: DLTCamera | None
    distortion: DistortionModel
    parameters: dict[str, float]
    std: dict[str, float]
    correlation: FloatArray
    ids: tuple[str, ...]
    residuals: FloatArray
    w: FloatArray
    sigma0: float
    dof: int
    iterations: int
    condition: float
    suspects: tuple[Suspect, ...]
    gross_errors: tuple[str, ...]
    removed: tuple[str, ...]
    test: str
    critical: float
    provisional: str


# --- the calibration -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Fit:
    camera: DLTCamera
    values: FloatArray  # raw [b, coefficients]
    covariance: FloatArray
    residuals: FloatArray  # (n, 2) image mm
    w: FloatArray  # (n, 2)
    sigma0: float
    dof: int
    iterations: int
    condition: float
    suspects: tuple[tuple[int, float, str], ...]  # (point index, w, axis)
    test: str
    critical: float
    provisional: str


@dataclass(frozen=True)
class _Failure:
    reason: str
    condition: float
    camera: DLTCamera | None = None
    residuals: FloatArray | None = None


def calibrate_dlt(
    control: ArrayLike,
    image_mm: ArrayLike,
    ids: list[str] | tuple[str, ...] | None = None,
    *,
    distortion: DistortionModel = DistortionModel.NONE,
    initial: DLTCamera | None = None,
    pixel: PixelGeometry | None = None,
    sigma0_limit: float = 0.010,
    max_iterations: int = 50,
    tolerance: float = 1e-10,
    max_condition: float = 1e6,
    remove_gross_errors: bool = False,
    max_removed: int | None = None,
    alpha: float = 0.001,
    a_priori_sigma: float | None = None,
) -> DLTCalibration:
    """Calibrate one camera by the DLT (Eq. 2.50-2.51) from control points and their images.

    1. A linear solution (homogeneous, SVD, Hartley-normalised coordinates) gives provisional
       values and the condition number that exposes (near-)coplanar or otherwise degenerate
       control.
    2. Iterative least squares on the image residuals (Gauss-Newton with Levenberg-Marquardt
       fallback, :func:`spg.geometry.lsq.gauss_newton`), starting from ``initial`` when given —
       the previous calibration of the station, as in §8.1.5 — and from the linear solution
       otherwise or when that start fails to converge.  Equal weights (Fig. 9.3).  The
       adjustment runs in normalised coordinates; parameters and their covariance are
       transformed back rigorously.
    3. Data snooping (:func:`spg.geometry.lsq.snoop`): Pope's τ-test with σ̂0, or Baarda's
       w-test when ``a_priori_sigma`` is given, at ``alpha`` per observation.  With
       ``remove_gross_errors`` the point of the worst suspect is removed and the camera
       re-adjusted until no suspect remains.

    Parameters
    ----------
    control : (N, 3) array_like
        Object coordinates of the control points, mm.
    image_mm : (N, 2) array_like
        Their observed image coordinates, mm (Eq. 2.52-2.53).
    ids : sequence of str, optional
        Point ids (default ``"1" … "N"``); must be unique.
    distortion : DistortionModel, optional
        Additional parameters to estimate (default none).
    initial : DLTCamera, optional
        Provisional values (§8.1.5); its coefficients of ``distortion`` are used, others are 0.
    pixel : PixelGeometry, optional
        Attached to the resulting camera.
    sigma0_limit : float, optional
        Largest acceptable σ̂0, image mm (default 0.010, §8.1.5).
    max_iterations, tolerance : optional
        Passed to :func:`~spg.geometry.lsq.gauss_newton`.
    max_condition : float, optional
        Largest acceptable condition number of the normal equations in normalised coordinates
        (linear DLT and adjustment).  The default 1e6 rejects control whose out-of-plane spread
        is below about 0.1 % of its extent, and distortion models these points cannot carry.
    remove_gross_errors : bool, optional
        Remove the worst suspect and re-adjust until none remains.
    max_removed : int, optional
        Stop removing after this many points (no limit by default).
    alpha : float, optional
        Significance level α0 of the snooping test per observation (default 0.001).
    a_priori_sigma : float, optional
        A-priori σ of an image coordinate, mm; selects Baarda's w-test.

    Returns
    -------
    DLTCalibration
        Rejections (``accepted=False`` with a ``reason``): too few points for the unknowns
        (fewer than 6 without distortion), degenerate control (condition number reported), no
        convergence, σ̂0 above ``sigma0_limit``.

    Raises
    ------
    ShapeError
        For arrays of the wrong shape or non-finite values.
    InputError
        For ids that are not unique or do not match the points.
    """
    X = as_array(control, (None, 3), "control")
    n = X.shape[0]
    x = as_array(image_mm, (n, 2), "image_mm")
    point_ids = (
        tuple(str(i) for i in ids) if ids is not None else tuple(str(i + 1) for i in range(n))
    )
    if len(point_ids) != n:
        raise InputError(f"{len(point_ids)} ids for {n} points", field="ids")
    if len(set(point_ids)) != n:
        dup = sorted({i for i in point_ids if point_ids.count(i) > 1})
        raise InputError(f"duplicate id(s) {', '.join(dup)}", field="ids")
    if not sigma0_limit > 0:
        raise InputError(f"must be positive, got {sigma0_limit}", field="sigma0_limit")
    if not isinstance(distortion, DistortionModel):
        raise InputError(f"must be a DistortionModel, got {distortion!r}", field="distortion")

    active = list(range(n))
    removed: list[str] = []
    while True:
        outcome = _adjust(
            X[active],
            x[active],
            distortion,
            initial,
            pixel,
            max_iterations=max_iterations,
            tolerance=tolerance,
            max_condition=max_condition,
            alpha=alpha,
            a_priori_sigma=a_priori_sigma,
        )
        used = tuple(point_ids[i] for i in active)
        if isinstance(outcome, _Failure):
            reason = outcome.reason
            if removed:
                reason += f" (after removing {', '.join(removed)})"
            return _rejected(reason, outcome, distortion, used, removed)
        may_remove = max_removed is None or len(removed) < max_removed
        if remove_gross_errors and outcome.suspects and may_remove:
            worst = outcome.suspects[0][0]
            removed.append(used[worst])
            del active[worst]
            continue
        break

    gross = tuple(removed) if removed else ()
    if outcome.suspects:
        worst_id = used[outcome.suspects[0][0]]
        gross = (*gross, worst_id) if worst_id not in gross else gross
    names = B_NAMES + distortion.names
    std = np.sqrt(np.diag(outcome.covariance))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = outcome.covariance / np.outer(std, std)
    accepted, reason = True, ""
    if not outcome.sigma0 <= sigma0_limit:
        accepted = False
        reason = (
            f"sigma0 {outcome.sigma0:.4f} mm exceeds the limit {sigma0_limit:.4f} mm: repeat the "
            "image capture and identification (§8.1.5)"
        )
    for a in (correlation, outcome.residuals, outcome.w):
        a.setflags(write=False)
    return DLTCalibration(
        accepted=accepted,
        reason=reason,
        camera=outcome.camera,
        distortion=distortion,
        parameters={k: float(v) for k, v in zip(names, outcome.values, strict=True)},
        std={k: float(v) for k, v in zip(names, std, strict=True)},
        correlation=correlation,
        ids=used,
        residuals=outcome.residuals,
        w=outcome.w,
        sigma0=outcome.sigma0,
        dof=outcome.dof,
        iterations=outcome.iterations,
        condition=outcome.condition,
        suspects=tuple(Suspect(used[i], w, axis) for i, w, axis in outcome.suspects),
        gross_errors=gross,
        removed=tuple(removed),
        test=outcome.test,
        critical=outcome.critical,
        provisional=outcome.provisional,
    )


def _rejected(
    reason: str,
    failure: _Failure,
    distortion: DistortionModel,
    used: tuple[str, ...],
    removed: list[str],
) -> DLTCalibration:
    camera = failure.camera
    parameters = camera.parameters(distortion) if camera is not None else {}
    u = len(parameters)
    nan = float("nan")
    empty = np.full((u, u), nan)
    empty.setflags(write=False)
    return DLTCalibration(
        accepted=False,
        reason=reason,
        camera=camera,
        distortion=distortion,
        parameters=parameters,
        std={k: nan for k in parameters},
        correlation=empty,
        ids=used,
        residuals=np.full((len(used), 2), nan) if failure.residuals is None else failure.residuals,
        w=np.zeros((len(used), 2)),
        sigma0=nan,
        dof=2 * len(used) - 11 - len(distortion.names),
        iterations=0,
        condition=failure.condition,
        suspects=(),
        gross_errors=tuple(removed),
        removed=tuple(removed),
        test="",
        critical=nan,
        provisional="",
    )


def _adjust(
    X: FloatArray,
    x: FloatArray,
    model: DistortionModel,
    initial: DLTCamera | None,
    pixel: PixelGeometry | None,
    *,
    max_iterations: int,
    tolerance: float,
    max_condition: float,
    alpha: float,
    a_priori_sigma: float | None,
) -> _Fit | _Failure:
    """One adjustment of the points given; a :class:`_Failure` for every rejection path."""
    n = X.shape[0]
    u = 11 + len(model.names)
    needed = max(6, (u + 2) // 2)  # at least one degree of freedom, and 6 for the DLT itself
    if n < needed:
        extra = f" with distortion model {model.value!r}" if model.names else ""
        return _Failure(
            f"only {n} control point(s): the DLT{extra} needs at least {needed}", np.nan
        )
    try:
        problem = DLTProblem(X, x, model.names)
    except DegenerateGeometry as exc:
        return _Failure(f"degenerate control: {exc}", np.inf)
    beta_lin, condition = problem.linear()
    if not condition <= max_condition:
        return _Failure(_degenerate_reason(X, condition, max_condition), condition)
    if beta_lin is None:
        return _Failure(
            "degenerate geometry: the centroid of the control lies in the camera's principal plane",
            condition,
        )
    theta_lin = np.concatenate([beta_lin, np.zeros(problem.k)])
    starts: list[tuple[str, FloatArray]] = []
    if initial is not None:
        d = initial.distortion or BrownDistortion()
        coefficients = np.array([getattr(d, name) for name in model.names])
        # An unusable previous calibration: start from the linear solution alone.
        with contextlib.suppress(DegenerateGeometry):
            starts.append(("initial", problem.from_raw(initial.b, coefficients)))
    starts.append(("linear", theta_lin))

    failure = ""
    provisional = ""
    for start, theta0 in starts:
        try:
            result = gauss_newton(
                problem.residual,
                problem.jacobian,
                theta0,
                max_iterations=max_iterations,
                tolerance=tolerance,
                max_condition=np.inf,
            )
        except SingularNormals as exc:
            return _Failure(f"degenerate geometry: {exc}", exc.condition)
        except (ConvergenceError, DegenerateGeometry) as exc:
            failure = f"no convergence: {exc}"
            continue
        if not result.converged:
            failure = f"no convergence in {max_iterations} iterations"
            continue
        provisional = start
        break
    else:
        return _Failure(failure, condition)

    try:
        values, G = problem.to_raw(result.x)
        camera = _camera(values, model, pixel)
    except (DegenerateGeometry, InputError) as exc:
        return _Failure(f"degenerate result: {exc}", result.condition)
    residuals = result.residuals.reshape(n, 2) / problem.s_img
    condition = problem.condition(result.jacobian)
    if not condition <= max_condition:
        return _Failure(
            "the parameters are not determined by this control: condition number "
            f"{condition:.3g} of the normal equations exceeds {max_condition:.3g}"
            + (" (too many distortion parameters for these points?)" if model.names else ""),
            condition,
            camera,
            residuals,
        )
    covariance = G @ result.covariance @ G.T
    snooping = snoop(
        result.jacobian,
        result.residuals,
        None,
        result.sigma0,
        alpha=alpha,
        a_priori_sigma=None if a_priori_sigma is None else a_priori_sigma * problem.s_img,
        cofactor=result.cofactor,
    )
    suspects = tuple((i // 2, float(snooping.w[i]), "xy"[i % 2]) for i in snooping.suspects)
    return _Fit(
        camera=camera,
        values=values,
        covariance=covariance,
        residuals=residuals,
        w=np.asarray(snooping.w).reshape(n, 2),
        sigma0=result.sigma0 / problem.s_img,
        dof=result.dof,
        iterations=result.iterations,
        condition=condition,
        suspects=suspects,
        test=_test_description(snooping.critical, alpha, a_priori_sigma, result.dof),
        critical=snooping.critical,
        provisional=provisional,
    )


def _test_description(critical: float, alpha: float, a_priori_sigma: float | None, dof: int) -> str:
    if a_priori_sigma is not None:
        return (
            f"Baarda w-test, a-priori sigma {a_priori_sigma:.6g} mm, alpha0 {alpha:g} two-sided, "
            f"critical |w| {critical:.3f}"
        )
    return (
        f"Pope tau-test with the a-posteriori sigma0, f {dof}, alpha0 {alpha:g} two-sided, "
        f"critical |tau| {critical:.3f}"
    )


def _camera(values: FloatArray, model: DistortionModel, pixel: PixelGeometry | None) -> DLTCamera:
    coefficients = dict(zip(model.names, values[11:], strict=True))
    distortion = BrownDistortion(**{k: float(v) for k, v in coefficients.items()})
    return DLTCamera(values[:11].copy(), distortion if coefficients else None, pixel)


def _degenerate_reason(X: FloatArray, condition: float, max_condition: float) -> str:
    """Explain a degenerate linear DLT, naming coplanarity when that is the cause."""
    centred = X - X.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    flat = sv[2] / sv[0] if sv[0] > 0 else 0.0
    what = (
        f"the control points are (nearly) coplanar (out-of-plane spread {flat:.2%} of their extent)"
        if flat < 0.05
        else "the control points do not determine the DLT"
    )
    return f"{what}: condition number {condition:.3g} exceeds {max_condition:.3g}"
