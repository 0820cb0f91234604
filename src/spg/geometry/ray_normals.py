"""The linearised ray model of an intersection and its 3-unknown normal equations (Eq. 2.24-2.28).

One object point ``X`` seen by ``C`` cameras: each ray contributes two image coordinates, and
near ``X₀`` they change by ``J·(X − X₀)`` with ``J`` the ``(2, 3)`` derivative of the image
position.  With unit weights the Gauss-Newton step of the least-squares intersection is
``δ = N⁻¹·Jᵀ·r`` (Eq. 2.25), ``N = JᵀJ`` summed over the rays (Eq. 2.24) and ``r`` the image
residuals; ``N⁻¹`` is the cofactor matrix of the point (Eq. 2.26).

Both intersection paths are built on these equations:

* the batch (:func:`spg.geometry.intersection.intersect`, which positioning, the calibration and
  system checks of :mod:`spg.geometry.control_check` and the bundle's provisional points use)
  linearises the pinhole model on ideal image mm at every iteration and solves ``N·δ = Jᵀv`` for
  all targets at once — the equations of :func:`linear_solution` and :func:`linearise`, laid out
  with the targets last and solved in closed form (:mod:`spg.geometry.intersection_kernel`; the
  tests hold it equal to these functions and to :func:`solve_normals` and
  :func:`condition_numbers`);
* the monitoring path (:class:`spg.geometry.monitoring.LinearisedIntersections`) linearises once,
  at each target's desired position, on observed image mm, and keeps the step operator
  ``N⁻¹Jᵀ`` (:func:`step_operator`) so that a frame costs one ``3 × 2n`` product.

Array layout: ``J`` is ``(C, K, 2, 3)`` — cameras, targets, the two image coordinates, the three
object coordinates; ``mask`` ``(C, K, 1)`` is 1 where a camera saw the target and 0 elsewhere, so
an unseen ray contributes nothing.
"""

from __future__ import annotations

import numpy as np

from spg.errors import DegenerateGeometry
from spg.geometry.validate import FloatArray

__all__ = [
    "condition_numbers",
    "image_residuals",
    "linear_solution",
    "linearise",
    "normal_matrices",
    "solve_normals",
    "step_operator",
]


def normal_matrices(J: FloatArray) -> FloatArray:
    """``N = Σ_rays JᵀJ`` per target (Eq. 2.24, unit weights).

    Parameters
    ----------
    J : (C, K, 2, 3) ndarray
        Image derivatives, image mm per object mm (0 for unseen rays).

    Returns
    -------
    (K, 3, 3) ndarray
    """
    N: FloatArray = np.einsum("ckai,ckaj->kij", J, J)
    return N


def condition_numbers(N: FloatArray) -> FloatArray:
    """Condition numbers of the equilibrated ``(K, 3, 3)`` normal matrices (inf if singular).

    Equilibration (``D⁻¹·N·D⁻¹``, ``D = sqrt(diag N)``) keeps the measure free of the units and
    of the point's distance: only the geometry of the rays — how far from parallel — counts.
    """
    d = np.sqrt(np.maximum(np.einsum("kii->ki", N), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        Ns = N / (d[:, :, None] * d[:, None, :])
        Ns = np.where(np.isfinite(Ns), Ns, 0.0)
        ev = np.linalg.eigvalsh(Ns)
        cond = np.where(ev[:, 0] > 0, ev[:, -1] / ev[:, 0], np.inf)
    out: FloatArray = np.where(d.min(axis=1) > 0, cond, np.inf)
    return out


def solve_normals(N: FloatArray, rhs: FloatArray) -> FloatArray:
    """Solve ``(K, 3, 3)·x = (K, 3)``; NaN rows where a system is singular."""
    try:
        x: FloatArray = np.linalg.solve(N, rhs[..., None])[..., 0].astype(np.float64, copy=False)
        return x
    except np.linalg.LinAlgError:
        out = np.full(rhs.shape, np.nan)
        for k in range(N.shape[0]):
            try:
                out[k] = np.linalg.solve(N[k], rhs[k])
            except np.linalg.LinAlgError:
                continue
        return out


def step_operator(J: FloatArray, max_condition: float, name: str) -> FloatArray:
    """The Gauss-Newton step operator ``M = N⁻¹·Jᵀ`` of one target (Eq. 2.25).

    Parameters
    ----------
    J : (n, 2, 3) ndarray
        The image derivatives of the target's ``n`` rays, image mm per mm.
    max_condition : float
        Largest accepted condition number (:func:`condition_numbers`) of ``N = JᵀJ``.
    name : str
        What the point is ("target 3"), for the error message.

    Returns
    -------
    (3, 2n) ndarray
        ``δ = M·r`` for the ``2n`` image residuals ``r`` (x, y of ray 0, then ray 1, …), mm.

    Raises
    ------
    DegenerateGeometry
        When the rays do not fix the point (nearly parallel rays); the message gives the
        condition number.
    """
    rows = J.reshape(-1, 3)
    N = normal_matrices(J[:, None])  # (1, 3, 3): n rays × one target
    condition = float(condition_numbers(N)[0])
    if not condition <= max_condition:
        raise DegenerateGeometry(
            f"the rays of {name} do not fix its position (condition {condition:.3g})"
        )
    # N·m_r = j_r for every row r of J gives the columns of N⁻¹Jᵀ.
    return solve_normals(np.broadcast_to(N, (len(rows), 3, 3)), rows).T


def linear_solution(P: FloatArray, ideal: FloatArray, mask: FloatArray) -> FloatArray:
    """The linear intersection ``(K, 3)`` from ``(C, 3, 4)`` P matrices; NaN rows where singular.

    Each ray gives ``(x·p3 − p1)·X̃ = 0`` and ``(y·p3 − p2)·X̃ = 0`` (``pk`` the rows of ``P``),
    each row scaled to unit length so that every ray counts equally whatever its distance.
    """
    # Rows a = x·p3 − p1, y·p3 − p2 (object part) and right-hand side b = p14 − x·p34, …
    a = ideal[..., None] * P[:, None, None, 2, :3] - P[:, None, :2, :3]  # (C, K, 2, 3)
    b = P[:, None, :2, 3] - ideal * P[:, None, None, 2, 3]  # (C, K, 2)
    # … each scaled to unit length so that every ray counts equally (0 for unseen rays).
    scale = mask / np.sqrt(np.einsum("ckai,ckai->cka", a, a))
    a = a * scale[..., None]
    b = b * scale
    return solve_normals(normal_matrices(a), np.einsum("ckai,cka->ki", a, b))


def image_residuals(
    P: FloatArray, X: FloatArray, ideal: FloatArray, mask: FloatArray
) -> FloatArray:
    """Residuals ``v = computed − observed`` ``(C, K, 2)`` at ``X`` ``(K, 3)`` (Eq. 2.28)."""
    h = np.einsum("cij,kj->cki", P[:, :, :3], X) + P[:, None, :, 3]
    out: FloatArray = (h[..., :2] / h[..., 2:3] - ideal) * mask
    return out


def linearise(
    P: FloatArray, X: FloatArray, ideal: FloatArray, mask: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The pinhole model linearised at ``X``: residuals ``v``, normals ``N`` and ``Jᵀv``.

    Parameters
    ----------
    P : (C, 3, 4) ndarray
        Projection matrices onto ideal image mm.
    X : (K, 3) ndarray
        Object points, mm.
    ideal : (C, K, 2) ndarray
        Distortion-corrected observations, image mm.
    mask : (C, K, 1) ndarray
        1 where seen, 0 elsewhere.

    Returns
    -------
    v : (C, K, 2) ndarray
        ``computed − observed``, image mm (Eq. 2.28).
    N : (K, 3, 3) ndarray
        Normal matrices (Eq. 2.24).
    g : (K, 3) ndarray
        ``Jᵀv``: the step is ``N⁻¹g`` (Eq. 2.25, ``X ← X − δ``).
    """
    h = np.einsum("cij,kj->cki", P[:, :, :3], X) + P[:, None, :, 3]  # (C, K, 3)
    w = h[..., 2:3]
    uv = h[..., :2] / w
    v = (uv - ideal) * mask  # Eq. 2.28: computed − observed
    # ∂(p_a·X̃ / p3·X̃)/∂X = (p_a − u_a·p3) / (p3·X̃), a = 1, 2.
    J = (P[:, None, :2, :3] - uv[..., None] * P[:, None, None, 2, :3]) * (mask / w)[..., None]
    return v, normal_matrices(J), np.einsum("ckai,cka->ki", J, v)
