"""Diagnosis of a singular bundle adjustment: which datum element or which unknowns are missing.

A bundle network's observations are invariant under a 7-parameter similarity transformation of
object space (3 translations, 3 rotations, 1 scale): the control — fixed or weighted object
coordinates (§2.2 (iii)) or exterior orientations — must remove all seven.  When it does not,
the normal matrix is singular and its null space contains these *datum* directions.

The reduced camera-side matrix ``S`` (Eq. 2.40) inherits the null space of ``N`` (a null vector
``(ẋ, ẍ)`` of ``N`` has ``ẍ = −V⁻¹·Wᵀ·ẋ`` and ``S·ẋ = 0``), so the analysis runs on ``S``: its
equilibrated eigen-decomposition gives the (near-)null space; the seven similarity directions,
expressed as changes of the camera-side unknowns (perspective centres move and rotate, angles
turn, interior parameters are unchanged), are projected onto it.  What lies in the null space is
reported as a missing datum element, what remains as undetermined unknowns by name — never as a
singular-matrix traceback.
"""

from __future__ import annotations

import contextlib

import numpy as np

from spg.geometry.bundle.layout import Layout, State
from spg.geometry.bundle.model import rotations_and_axes
from spg.geometry.validate import FloatArray

__all__ = ["DATUM_ELEMENTS", "describe_singular_points", "describe_singular_system"]

#: The seven similarity (datum) elements, in the order of the analysis.
DATUM_ELEMENTS = (
    "translation in X",
    "translation in Y",
    "translation in Z",
    "rotation about X",
    "rotation about Y",
    "rotation about Z",
    "scale",
)


def describe_singular_points(layout: Layout, which: np.ndarray) -> str:
    """Why the 3×3 blocks of points ``which`` (solver indices) are singular."""
    names = layout.problem.points.names
    rays = np.diff(layout.ptr)
    parts = []
    for i in which[:5]:
        name = names[layout.active[i]]
        if rays[i] < 2:
            parts.append(f"{name} (one ray)")
        else:
            parts.append(f"{name} ({rays[i]} nearly parallel rays or a ray through the centre)")
    more = len(which) - 5
    tail = f" and {more} more" if more > 0 else ""
    return (
        "the coordinates of point(s) " + ", ".join(parts) + tail + " are not determined: each "
        "point needs two well-intersecting rays or control"
    )


def _similarity_directions(layout: Layout, state: State) -> FloatArray:
    """``(C, 7)`` changes of the camera-side unknowns under the 7 similarity elements."""
    C = layout.n_camera
    G = np.zeros((C, 7))
    g0 = state.points.mean(axis=0)
    R, axes = rotations_and_axes(state.exterior)
    # Size of the network: rotations and scale move centres by about this much.
    radius = float(np.sqrt(np.mean(np.sum((state.points - g0) ** 2, axis=1)))) or 1.0
    for j in range(state.exterior.shape[0]):
        idx = layout.ext_index[j]
        if np.all(idx < 0):
            continue
        centre = state.exterior[j, :3]
        d = np.zeros((6, 7))
        d[:3, :3] = np.eye(3)
        A = axes[j].T  # columns a_ω, a_κ, a_φ
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1.0
            d[:3, 3 + k] = np.cross(e, centre - g0) / radius
            # The world turns by Ω ≈ I + ε[e]×; the image keeps its rays when R' = R·Ωᵀ,
            # i.e. Σ dθ·a_θ = −R·e (see rotations_and_axes).
            if layout.local_rotation[j]:
                d[3:, 3 + k] = -R[j] @ e / radius  # incremental rotation δ directly
            else:
                # At gimbal lock the angles are left out of the datum direction.
                with contextlib.suppress(np.linalg.LinAlgError):
                    d[3:, 3 + k] = np.linalg.solve(A, -R[j] @ e) / radius
        d[:3, 6] = (centre - g0) / radius
        m = idx >= 0
        G[idx[m]] = d[m]
    return G


def describe_singular_system(
    layout: Layout, state: State, S: FloatArray, max_condition: float
) -> str:
    """Explain why the reduced camera-side matrix ``S`` is (nearly) singular.

    Parameters
    ----------
    layout : Layout
    state : State
        The values at which ``S`` was formed.
    S : (C, C) ndarray
        The undamped reduced matrix.
    max_condition : float
        The condition limit that was exceeded.

    Returns
    -------
    str
        A message naming the missing datum elements and/or the undetermined unknowns.
    """
    names = layout.camera_names
    d = np.sqrt(np.clip(np.diag(S), 0.0, None))
    dead = np.flatnonzero(~(d > 0))
    if dead.size:
        listed = ", ".join(names[i] for i in dead[:6])
        return f"unknown(s) {listed} have no influence on any observation"
    Ss = S / np.outer(d, d)
    eigval, eigvec = np.linalg.eigh(Ss)
    lmax = float(eigval[-1])
    null = eigval < lmax / max_condition
    condition = lmax / eigval[0] if eigval[0] > 0 else float("inf")
    Q = eigvec[:, null]
    if Q.shape[1] == 0:  # ill-conditioned without a clear null space: report the weakest
        Q = eigvec[:, :1]
    G = _similarity_directions(layout, state) * d[:, None]  # in equilibrated coordinates
    norms = np.linalg.norm(G, axis=0)
    live = norms > 1e-12 * max(1.0, float(norms.max(initial=0.0)))
    parts: list[str] = []
    n_datum = 0
    if live.any():
        Gn = G[:, live] / norms[live]
        fraction = np.zeros(7)
        fraction[live] = np.linalg.norm(Q.T @ Gn, axis=0)
        basis, _ = np.linalg.qr(Gn)
        sv = np.linalg.svd(Q.T @ basis, compute_uv=False)
        n_datum = int(np.sum(sv > 0.95))
        if n_datum:
            missing = [
                DATUM_ELEMENTS[k] + ("" if fraction[k] > 0.9 else " (in part)")
                for k in np.argsort(-fraction)
                if fraction[k] > 0.3
            ]
            parts.append(
                f"datum defect: the control leaves {n_datum} of the 7 datum elements of the "
                f"network undefined ({', '.join(missing)}); fix or weight at least two full "
                "control points and one more coordinate (§2.2 (iii)), or enough exterior "
                "orientations"
            )
        rest = Q - basis @ (basis.T @ Q) if n_datum else Q
    else:
        rest = Q
    u, s, _ = np.linalg.svd(rest, full_matrices=False)
    other = []
    for k in range(u.shape[1]):
        if s[k] < 0.5:
            break
        top = np.argsort(-np.abs(u[:, k]))[:5]
        other.append(" + ".join(names[i] for i in top if abs(u[i, k]) > 0.2 * abs(u[top[0], k])))
    if other:
        parts.append(
            "unknowns not determined by the observations (strongly dependent): "
            + "; ".join(other[:4])
        )
    if not parts:
        parts.append("the geometry does not determine the unknowns")
    return f"{'; '.join(parts)} (condition number {condition:.3g} > {max_condition:.3g})"
