"""Calibration of a DLT camera from control points (§2.3, §8.1.5, Eq. 2.50-2.51).

:func:`calibrate_dlt` solves the linear DLT, then adjusts the 11 parameters with the chosen
lens-distortion terms by Gauss-Newton on the image residuals (:mod:`spg.geometry.dlt_problem`),
tests the residuals by data snooping and, when asked, removes the worst gross error and
adjusts again.  The camera model it estimates is :class:`spg.geometry.dlt.DLTCamera`.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import ConvergenceError, DegenerateGeometry, InputError
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import B_NAMES, DistortionModel, DLTCamera
from spg.geometry.dlt_problem import DLTProblem
from spg.geometry.lsq import SingularNormals, gauss_newton
from spg.geometry.pixel import PixelGeometry
from spg.geometry.snooping import Suspect, snoop
from spg.geometry.validate import FloatArray, as_array

__all__ = ["DLTCalibration", "calibrate_dlt"]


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
    3. Data snooping (:func:`spg.geometry.snooping.snoop`): Pope's τ-test with σ̂0, or Baarda's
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
    point_ids = tuple(map(str, ids if ids is not None else range(1, n + 1)))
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
        every = len(active) == n  # the first pass: no copies of the points
        outcome = _adjust(
            X if every else X[active],
            x if every else x[active],
            distortion,
            initial,
            pixel,
            max_iterations=max_iterations,
            tolerance=tolerance,
            max_condition=max_condition,
            alpha=alpha,
            a_priori_sigma=a_priori_sigma,
        )
        used = point_ids if every else tuple(point_ids[i] for i in active)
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
    std = np.sqrt(outcome.covariance.diagonal())
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = outcome.covariance / (std[:, None] * std)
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
        parameters=dict(zip(names, outcome.values.tolist(), strict=True)),
        std=dict(zip(names, std.tolist(), strict=True)),
        correlation=correlation,
        ids=used,
        residuals=outcome.residuals,
        w=outcome.w,
        sigma0=outcome.sigma0,
        dof=outcome.dof,
        iterations=outcome.iterations,
        condition=outcome.condition,
        suspects=tuple(
            Suspect(index=i, id=used[i], w=w, axis=axis) for i, w, axis in outcome.suspects
        ),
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
    # DLTCamera keeps its own read-only copy of b.
    if not model.names:
        return DLTCamera(values[:11], None, pixel)
    coefficients = dict(zip(model.names, values[11:].tolist(), strict=True))
    return DLTCamera(values[:11], BrownDistortion(**coefficients), pixel)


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
