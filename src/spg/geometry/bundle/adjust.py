"""Self-calibrating bundle adjustment (§2.2, §2.2.1, §2.2.2).

:func:`adjust_bundle` solves the collinearity equations with additional parameters (Eq. 2.16-2.19,
2.48-2.49, :mod:`spg.geometry.bundle.model`) for all free interior, exterior and object-point
unknowns at once, by Gauss-Newton on the partitioned normal equations
(:mod:`spg.geometry.bundle.normals`) with Levenberg-Marquardt damping whenever a Gauss-Newton step
does not lower ``vᵀPv``.  Provisional values that are missing are computed first
(:mod:`spg.geometry.bundle.provisional`: space resection, intersection).

Minimising ``vᵀPv`` with ``P = σ0²/σ²`` per image coordinate and per weighted parameter, the
iteration stops when an undamped step lowers the cost by less than ``threshold`` of it, or the
residuals have reached the precision at which they can be computed.  Singular normal equations at
the provisional values — a datum defect, a point on one ray, an unknown nothing observes — are
reported as :class:`~spg.errors.DegenerateGeometry` naming what is missing
(:mod:`spg.geometry.bundle.datum`).  A point block that is only ill-conditioned there (two or more
nearly parallel rays), or that becomes singular after a step, is damped instead
(Levenberg-Marquardt, ``λ·diag(N)``), never refused.  The BLAS is pinned to
``BundleOptions.blas_threads`` threads for the adjustment (threadpoolctl).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from spg.errors import DegenerateGeometry
from spg.geometry.bundle.datum import describe_singular_points, describe_singular_system
from spg.geometry.bundle.layout import Layout, State
from spg.geometry.bundle.model import (
    EXTERIOR_NAMES,
    INTERIOR_NAMES,
    N_INTERIOR,
    linearise,
    rotations_and_axes,
)
from spg.geometry.bundle.normals import (
    NormalBlocks,
    ReducedSolution,
    SingularBlock,
    solve_reduced,
)
from spg.geometry.bundle.problem import BundleOptions, BundleProblem
from spg.geometry.bundle.provisional import provisional_values
from spg.geometry.bundle.result import (
    BundleResult,
    CameraEstimate,
    ImageEstimate,
    ObservationSuspect,
    PointEstimates,
)
from spg.geometry.bundle.stats import Precision, precision
from spg.geometry.camera import Exterior
from spg.geometry.validate import FloatArray

__all__ = ["adjust_bundle"]

# Observations are evaluated in chunks of this many for the camera-side block U.
_OBS_CHUNK = 32_768


@dataclass(frozen=True)
class _Linear:
    """Weighted linearisation of all observations at one state."""

    e_w: FloatArray  # (n, 2) √p·v
    Jp: FloatArray  # (n, 2, 3) √p·∂v/∂X, fixed coordinates zeroed
    Jc: FloatArray  # (n, 2, k) √p·∂v/∂(local camera-side unknowns)
    depth: FloatArray  # (n,)


def _residuals(
    layout: Layout, state: State, *, jacobian: bool
) -> tuple[FloatArray, _Linear | None]:
    """Weighted residuals (and design-matrix blocks) of all observations, chunk by chunk.

    The model is evaluated with the full interior template per observation; chunking keeps those
    wide temporaries bounded, so the memory that stays is the compact blocks only.
    """
    R, axes = rotations_and_axes(state.exterior)
    axes[layout.local_rotation] = np.eye(3)  # ∂q/∂δ = e × q for incremental rotations
    n = len(layout.obs_image)
    k = 6 + layout.k_int
    e_w = np.empty((n, 2))
    Jp = np.empty((n, 2, 3)) if jacobian else np.empty((0, 2, 3))
    Jc = np.empty((n, 2, k)) if jacobian else np.empty((0, 2, k))
    depth = np.empty(n)
    for a in range(0, n, _OBS_CHUNK):
        b = min(a + _OBS_CHUNK, n)
        img = layout.obs_image[a:b]
        cam = layout.obs_camera[a:b]
        lin = linearise(
            layout.xy[a:b],
            state.interior[cam],
            state.points[layout.obs_point[a:b]],
            state.exterior[img, :3],
            R[img],
            axes[img],
            jacobian=jacobian,
            lens=layout.lens,
        )
        sw = layout.sqrt_w[a:b]
        e_w[a:b] = lin.misclosure * sw
        depth[a:b] = lin.depth
        if not jacobian:
            continue
        Jp[a:b] = (
            lin.d_point * sw[:, :, None] * (~layout.point_fixed[layout.obs_point[a:b]])[:, None, :]
        )
        d_int = np.concatenate([lin.d_interior, np.zeros((b - a, 2, 1))], axis=2)
        sel = layout.int_select[cam][:, None, :]
        Jint = np.take_along_axis(d_int, np.broadcast_to(sel, (b - a, 2, sel.shape[2])), axis=2)
        Jc[a:b, :, :6] = lin.d_exterior * sw[:, :, None]
        Jc[a:b, :, 6:] = Jint * sw[:, :, None]
    if not jacobian:
        return e_w, None
    return e_w, _Linear(e_w, Jp, Jc, depth)


def _cost(layout: Layout, state: State, e_w: FloatArray) -> float:
    cost = float(np.sum(e_w * e_w))
    if layout.prior_idx.size:
        dv = layout.camera_values(state)[layout.prior_idx] - layout.prior_val
        cost += float(np.sum(layout.prior_w * dv * dv))
    if layout.point_weighted.any():
        dp = state.points - layout.point_prior
        cost += float(np.sum(layout.point_w * dp * dp))
    return cost


def _blocks(layout: Layout, state: State, lin: _Linear) -> NormalBlocks:
    C = layout.n_camera
    ptr = layout.ptr
    Jp, Jc, e_w = lin.Jp, lin.Jc, lin.e_w
    JpT = Jp.transpose(0, 2, 1)
    V = np.add.reduceat(np.matmul(JpT, Jp), ptr[:-1], axis=0)
    bp = -np.add.reduceat(np.matmul(JpT, e_w[:, :, None])[:, :, 0], ptr[:-1], axis=0)
    diag = np.einsum("mii->mi", V)  # a writable view of the diagonals
    diag += np.where(layout.point_fixed, 1.0, layout.point_w)
    bp -= layout.point_w * (state.points - layout.point_prior)
    JcT = Jc.transpose(0, 2, 1)
    W = np.matmul(JcT, Jp)
    # U and its right-hand side image by image (all observations of an image share their
    # camera-side rows): one BLAS product over the image's stacked design-matrix rows, then one
    # scatter per image.
    k = Jc.shape[2]
    by_image, bounds, image_G = layout.image_order()
    Jc2 = Jc[by_image].reshape(-1, k)
    e2 = e_w[by_image].reshape(-1)
    U_img = np.empty((len(image_G), k, k))
    g_img = np.empty((len(image_G), k))
    for j in range(len(image_G)):
        J = Jc2[2 * bounds[j] : 2 * bounds[j + 1]]
        U_img[j] = J.T @ J
        g_img[j] = J.T @ e2[2 * bounds[j] : 2 * bounds[j + 1]]
    flat = image_G[:, :, None] * (C + 1) + image_G[:, None, :]
    size = (C + 1) * (C + 1)
    U = np.asarray(np.bincount(flat.ravel(), weights=U_img.ravel(), minlength=size), np.float64)
    bc = -np.asarray(np.bincount(image_G.ravel(), weights=g_img.ravel(), minlength=C + 1), float)
    Um = U.reshape(C + 1, C + 1)[:C, :C].copy()
    b_ = bc[:C].copy()
    if layout.prior_idx.size:
        Um[layout.prior_idx, layout.prior_idx] += layout.prior_w
        dv = layout.camera_values(state)[layout.prior_idx] - layout.prior_val
        b_[layout.prior_idx] -= layout.prior_w * dv
    return NormalBlocks(V, bp, Um, b_, W, layout.G, ptr, layout.obs_point, layout.plan())


def _check_datum(
    layout: Layout, state: State, blocks: NormalBlocks, options: BundleOptions
) -> ReducedSolution | None:
    """The undamped solution; DegenerateGeometry with a diagnosis if the normals are singular.

    ``None`` when only point blocks of two or more rays are singular: those are damped.
    """
    try:
        sol = solve_reduced(blocks, 0.0)
    except SingularBlock as exc:
        if exc.kind == "point":
            rays = np.diff(layout.ptr)[exc.which]
            if np.all(rays >= 2):
                return None
            raise DegenerateGeometry(describe_singular_points(layout, exc.which)) from None
        raise DegenerateGeometry(
            describe_singular_system(layout, state, _reduced_matrix(blocks), options.max_condition)
        ) from None
    if sol.factor is not None:
        condition = sol.factor.condition
        if not condition <= options.max_condition:
            raise DegenerateGeometry(
                describe_singular_system(layout, state, sol.S, options.max_condition)
            )
    return sol


def _reduced_matrix(blocks: NormalBlocks) -> FloatArray:
    """``S`` even when its Cholesky factorisation fails (for the diagnosis)."""
    from spg.geometry.bundle.normals import _block_cholesky_inverse, dense_chunk, point_chunks

    Linv = _block_cholesky_inverse(blocks.V)
    Y = np.matmul(blocks.W, Linv[blocks.obs_point].transpose(0, 2, 1))
    S = blocks.U.copy()
    C = blocks.n_camera
    for lo, hi in point_chunks(blocks.V.shape[0], C):
        a, b = blocks.ptr[lo], blocks.ptr[hi]
        Yd = dense_chunk(Y[a:b], blocks.G[a:b], blocks.obs_point[a:b], lo, hi, C)
        S -= Yd @ Yd.T
    return S


def _floor(layout: Layout, state: State, relative: float) -> float:
    """``vᵀPv`` of residuals of ``relative·|c|`` mm on every image coordinate.

    Computed image coordinates carry rounding errors of about 1e-16 of the object coordinates
    scaled to the image, far below 1e-13·|c|; residuals that small are zero for every purpose.
    """
    scale = float(np.max(np.abs(state.interior[:, 0]))) * relative
    return float(np.sum((layout.sqrt_w * scale) ** 2))


def adjust_bundle(problem: BundleProblem, options: BundleOptions | None = None) -> BundleResult:
    """Adjust a bundle of images (§2.2): all free parameters at once, by least squares.

    Parameters
    ----------
    problem : BundleProblem
        Cameras, images, points (with their free/fixed/weighted states) and observations.
        Missing exterior orientations and point coordinates are computed first
        (:func:`~spg.geometry.bundle.provisional.provisional_values`).
    options : BundleOptions, optional

    Returns
    -------
    BundleResult
        ``converged`` and ``reason`` say how the iteration ended; statistics are evaluated at the
        returned estimates.

    Raises
    ------
    DegenerateGeometry
        A datum defect or any other singularity of the normal equations, with a message naming
        the missing datum elements, points or unknowns; or provisional values that cannot be
        found.
    InputError
        Inconsistent input.
    """
    options = options or BundleOptions()
    if options.blas_threads is None:
        return _adjust(problem, options)
    with threadpool_limits(limits=options.blas_threads, user_api="blas"):
        return _adjust(problem, options)


def _adjust(problem: BundleProblem, options: BundleOptions) -> BundleResult:
    problem = provisional_values(problem)
    layout = Layout(problem, options)
    state = layout.initial_state()
    e_w, lin = _residuals(layout, state, jacobian=True)
    assert lin is not None
    cost = _cost(layout, state, e_w)
    if not math.isfinite(cost):
        raise DegenerateGeometry("the residuals are not finite at the provisional values")
    history = [cost]
    floor = _floor(layout, state, 1e-13)
    soft_floor = _floor(layout, state, 1e-9)
    lam = 0.0
    iterations = 0
    converged = False
    reason = f"stopped after max_iterations = {options.max_iterations} solutions"
    blocks = _blocks(layout, state, lin)
    # The undamped solution of ``blocks``, where one is at hand (for the statistics).
    undamped: ReducedSolution | None = None
    first: ReducedSolution | None = _check_datum(layout, state, blocks, options)
    if first is None:  # ill-conditioned point blocks at the start: begin damped
        lam = 1e-4
    while iterations < options.max_iterations:
        if cost <= floor:
            converged, reason = True, "the residuals vanish (to working precision)"
            break
        try:
            sol = first if first is not None else solve_reduced(blocks, lam)
            first = None
            undamped = sol if lam == 0.0 else None
        except SingularBlock as exc:
            # A step made a block singular (the datum was checked at the provisional values):
            # damp it, as Levenberg-Marquardt does, rather than refuse.
            if exc.kind != "point" and lam == 0.0:
                _check_datum(layout, state, blocks, options)
            lam = max(1e-4, lam * 10.0)
            iterations += 1
            if lam > 1e12:
                reason = "no damping makes the normal equations regular"
                break
            continue
        iterations += 1
        trial = layout.apply(state, sol.dc, sol.dp)
        e_trial, _ = _residuals(layout, trial, jacobian=False)
        cost_trial = _cost(layout, trial, e_trial)
        if math.isfinite(cost_trial) and cost_trial < cost:
            decrease = (cost - cost_trial) / cost
            undamped_step, lam_used = lam == 0.0, lam
            state, cost = trial, cost_trial
            history.append(cost)
            lam = lam / 10.0 if lam > 1e-7 else 0.0
            # Converged on an undamped step, or a lightly damped one (a point block that stays
            # singular keeps λ from reaching zero).
            if (undamped_step or lam_used <= 1e-4) and decrease <= options.threshold:
                converged, reason = True, f"relative decrease of vTPv {decrease:.2g} <= threshold"
                # The normals of the previous estimate serve the statistics: they differ from
                # those of this one by the last correction, which moved vTPv by less than the
                # threshold (the design matrix by far less than 1e-9 of itself).  The
                # residuals are this estimate's.
                e_w = e_trial
                lin = _Linear(e_trial, lin.Jp, lin.Jc, lin.depth)
                break
            e_w, lin = _residuals(layout, state, jacobian=True)
            assert lin is not None
            blocks = _blocks(layout, state, lin)
            undamped = None
            continue
        if (
            lam == 0.0
            and math.isfinite(cost_trial)
            and (cost_trial <= cost * (1 + 1e-9) or cost <= soft_floor)
        ):
            converged, reason = True, "minimum reached to working precision"
            break
        lam = max(1e-4, lam * 10.0)
        if lam > 1e12:
            reason = "no damped step lowers vTPv: the model or its provisional values are wrong"
            break
    # ``lin`` and ``blocks`` are the linearisation at the returned estimate, or (after a last,
    # converged step) at the one before it; ``e_w`` is the returned estimate's residuals.
    return _result(
        layout,
        state,
        blocks,
        lin,
        undamped,
        problem,
        options,
        converged,
        reason,
        iterations,
        history,
    )


def _result(
    layout: Layout,
    state: State,
    blocks: NormalBlocks,
    lin: _Linear,
    solved: ReducedSolution | None,
    problem: BundleProblem,
    options: BundleOptions,
    converged: bool,
    reason: str,
    iterations: int,
    history: list[float],
) -> BundleResult:
    cost = _cost(layout, state, lin.e_w)
    dof = layout.dof
    sigma0 = math.sqrt(cost / dof) if dof > 0 else math.nan
    n_obs = len(layout.order)
    n_pts = len(problem.points)
    condition = math.nan
    prec: Precision | None = None
    if options.covariance:
        try:
            sol = solved if solved is not None else solve_reduced(blocks, 0.0)
        except SingularBlock as exc:
            _check_datum(layout, state, blocks, options)
            # Only ill-conditioned point blocks: the estimates exist, their precision does not.
            raise DegenerateGeometry(
                describe_singular_points(layout, exc.which)
                + "; their precision cannot be computed (adjust with covariance off for the "
                "estimates alone)"
            ) from None
        if sol.factor is None:
            Q_cc, condition = np.zeros((0, 0)), 1.0
        else:
            Q_cc, condition = sol.factor.inverse(), sol.factor.condition
        if not condition <= options.max_condition:
            raise DegenerateGeometry(
                describe_singular_system(layout, state, sol.S, options.max_condition)
            )
        prec = precision(layout, blocks, sol, lin.Jc, lin.Jp, lin.e_w, Q_cc, sigma0, options)
    var = sigma0**2 if dof > 0 else math.nan

    # --- cameras -------------------------------------------------------------------------
    cameras = []
    for ci, cam in enumerate(problem.cameras):
        idx = layout.int_index[ci]
        values = {n: float(state.interior[ci, INTERIOR_NAMES.index(n)]) for n in cam.names}
        free = tuple(n for n in cam.names if idx[INTERIOR_NAMES.index(n)] >= 0)
        gi = np.array([idx[INTERIOR_NAMES.index(n)] for n in free], dtype=np.int64)
        std, corr = _std_corr(prec, gi, var)
        std_d = {n: 0.0 for n in cam.names}
        std_d.update({n: float(s) for n, s in zip(free, std, strict=True)})
        cameras.append(CameraEstimate(cam.name, cam.model, cam.affinity, values, std_d, free, corr))

    # --- images ---------------------------------------------------------------------------
    image_obs = np.bincount(problem.observations.image, minlength=len(problem.images))
    images = []
    for j, im in enumerate(problem.images):
        ci = int(layout.cam_of_image[j])
        eidx = layout.ext_index[j]
        efree = [k for k in range(6) if eidx[k] >= 0]
        ifree = [k for k in range(N_INTERIOR) if layout.int_index[ci, k] >= 0]
        gi = np.array(
            [eidx[k] for k in efree] + [layout.int_index[ci, k] for k in ifree], dtype=np.int64
        )
        names = tuple(EXTERIOR_NAMES[k] for k in efree) + tuple(INTERIOR_NAMES[k] for k in ifree)
        T = np.eye(gi.size)
        ang = [i for i, k in enumerate(efree) if k >= 3]
        if len(ang) == 3:
            T[np.ix_(ang, ang)] = layout.angle_jacobian(state, j)
        std, corr = _std_corr(prec, gi, var, T)
        std_d = {n: 0.0 for n in EXTERIOR_NAMES}
        std_d.update({EXTERIOR_NAMES[k]: float(std[i]) for i, k in enumerate(efree)})
        ext = Exterior(*(float(v) for v in state.exterior[j]))
        images.append(ImageEstimate(im.name, im.camera, ext, std_d, names, corr, int(image_obs[j])))

    # --- points ---------------------------------------------------------------------------
    xyz = np.array(problem.points.xyz, copy=True)
    xyz[layout.active] = state.points
    cov = np.zeros((n_pts, 3, 3))
    if prec is not None:
        cov[layout.active] = var * prec.Q_pp
    else:
        cov[layout.active] = np.nan
    std_p = np.sqrt(np.clip(np.einsum("mii->mi", cov), 0.0, None))
    std_p[np.isnan(np.einsum("mii->mi", cov))] = np.nan
    if prec is not None and np.all(np.isfinite(cov)):
        ev, evec = np.linalg.eigh(cov)
        axes = np.sqrt(np.clip(ev[:, ::-1], 0.0, None))
        directions = evec[:, :, ::-1]
    else:
        axes = np.full((n_pts, 3), np.nan)
        directions = np.full((n_pts, 3, 3), np.nan)
    points = PointEstimates(
        names=problem.points.names,
        xyz=xyz,
        std=std_p,
        covariance=cov,
        axes=axes,
        directions=directions,
        rays=np.bincount(problem.observations.point, minlength=n_pts),
        fixed=np.array(problem.points.fixed, copy=True),
    )

    # --- observations (back to the problem's order) --------------------------------------------
    inv = layout.order
    residuals = np.empty((n_obs, 2))
    residuals[inv] = lin.e_w / layout.sqrt_w
    standardized = np.full((n_obs, 2), np.nan)
    redundancy = np.full((n_obs, 2), np.nan)
    suspects: list[ObservationSuspect] = []
    test, critical, prior_r = "not computed (covariance off)", math.inf, math.nan
    if prec is not None:
        standardized[inv] = prec.w
        redundancy[inv] = prec.redundancy
        test, critical, prior_r = prec.test, prec.critical, prec.prior_redundancy
        flat = np.abs(standardized).ravel()
        order = np.argsort(-flat, kind="stable")
        obs = problem.observations
        for f in order:
            if not flat[f] > critical:
                break
            k, axis = divmod(int(f), 2)
            suspects.append(
                ObservationSuspect(
                    image=problem.images[obs.image[k]].name,
                    point=problem.points.names[obs.point[k]],
                    coordinate="xy"[axis],
                    w=float(standardized[k, axis]),
                    v=float(residuals[k, axis]),
                )
            )
    for a in (residuals, standardized, redundancy, xyz, std_p, cov, axes, directions):
        a.setflags(write=False)
    return BundleResult(
        converged=converged,
        reason=reason,
        iterations=iterations,
        sigma0=sigma0,
        sigma0_apriori=options.image_std,
        dof=dof,
        cost_history=tuple(history),
        cameras=tuple(cameras),
        images=tuple(images),
        points=points,
        residuals=residuals,
        standardized=standardized,
        redundancy=redundancy,
        prior_redundancy=prior_r,
        suspects=tuple(suspects),
        test=test,
        critical=critical,
        condition=condition,
        problem=problem,
    )


def _std_corr(
    prec: Precision | None, gi: np.ndarray, var: float, T: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Standard deviations and correlations of camera-side unknowns ``gi`` (mapped by ``T``)."""
    if prec is None or gi.size == 0:
        return np.full(gi.size, np.nan), np.full((gi.size, gi.size), np.nan)
    Q = prec.Q_cc[np.ix_(gi, gi)]
    if T is not None:
        with np.errstate(all="ignore"):
            Q = T @ Q @ T.T
    q = np.sqrt(np.diag(Q))
    with np.errstate(all="ignore"):
        corr = Q / np.outer(q, q)
    return np.sqrt(var) * q, corr
