"""The DLT adjustment in Hartley-normalised coordinates: linear solution, residuals, analytic
Jacobian and the rigorous transformation of the parameters back to object and image mm.

Private to :mod:`spg.geometry.dlt`.  Object points are reduced to their centroid and scaled to an
RMS distance of √3, image points to theirs and √2 (Hartley, 1997), so the normal equations are
well conditioned whatever the units and the origin of the control; their condition number then
measures the geometry alone.  In these coordinates ``b34 = 1`` is always possible (the centroid of
points in front of a camera is not in its principal plane).
"""

from __future__ import annotations

import numpy as np

from spg.errors import DegenerateGeometry
from spg.geometry._validate import FloatArray
from spg.geometry.distortion import BrownDistortion

__all__ = ["DLTProblem", "b_of", "projection_from_b"]


def projection_from_b(b: FloatArray) -> FloatArray:
    """The ``(3, 4)`` matrix ``P`` of the 11 DLT parameters (``b34 = 1``)."""
    return np.array(
        [
            [b[0], b[1], b[2], b[3]],
            [b[4], b[5], b[6], b[7]],
            [b[8], b[9], b[10], 1.0],
        ]
    )


def b_of(P: FloatArray) -> FloatArray:
    """The 11 parameters of a ``(3, 4)`` matrix already normalised to ``P34 = 1``."""
    return np.concatenate([P[0], P[1], P[2, :3]])


# --- normalisation (Hartley): translate to the centroid, scale to unit RMS per coordinate ----

# Power of the image normalisation scale s in each coefficient: k1_raw = k1_norm·s², …
_POWER = {"k1": 2, "k2": 4, "k3": 6, "p1": 1, "p2": 1}
_COEFF_INDEX = {name: i for i, name in enumerate(BrownDistortion.NAMES)}


def _normaliser(points: FloatArray) -> tuple[FloatArray, float]:
    """``(T, s)``: the similarity ``T`` (homogeneous) with ``T·[p, 1] = [s·(p − p̄), 1]``."""
    dim = points.shape[1]
    centre = points.mean(axis=0)
    rms = float(np.sqrt(((points - centre) ** 2).sum(axis=1).mean()))
    if rms == 0.0:
        raise DegenerateGeometry("all points coincide")
    s = np.sqrt(dim) / rms
    T = np.eye(dim + 1)
    T[:dim, :dim] *= s
    T[:dim, dim] = -s * centre
    return T, s


class DLTProblem:
    """The DLT adjustment in normalised coordinates: residuals and analytic Jacobian."""

    def __init__(self, control: FloatArray, image_mm: FloatArray, names: tuple[str, ...]):
        self.n = control.shape[0]
        self.T_obj, self.s_obj = _normaliser(control)
        self.T_img, self.s_img = _normaliser(image_mm)
        self.X3 = (control - control.mean(axis=0)) * self.s_obj
        self.Xh = np.column_stack([self.X3, np.ones(self.n)])
        self.obs = (image_mm - image_mm.mean(axis=0)) * self.s_img
        self.names = names
        self.k = len(names)
        self.coeff_cols = [_COEFF_INDEX[n] for n in names]
        self.T_img_inv = np.linalg.inv(self.T_img)

    # --- linear solution ---------------------------------------------------------------

    def linear(self) -> tuple[FloatArray | None, float]:
        """Normalised ``b`` of the homogeneous linear DLT (SVD) and its condition ``(s1/s11)²``.

        ``b`` is ``None`` when the solution cannot be normalised to ``b34 = 1`` (the centroid of
        the control in the camera's principal plane); with degenerate control the condition is
        huge and ``b`` arbitrary.
        """
        n, Xh = self.n, self.Xh
        A = np.zeros((2 * n, 12))
        A[0::2, 0:4] = Xh
        A[0::2, 8:12] = -self.obs[:, :1] * Xh
        A[1::2, 4:8] = Xh
        A[1::2, 8:12] = -self.obs[:, 1:] * Xh
        _, s, vt = np.linalg.svd(A, full_matrices=False)
        condition = float((s[0] / s[10]) ** 2) if s[10] > 0 else np.inf
        p = vt[-1]
        if abs(p[11]) < 1e-9:
            return None, condition
        return b_of((p / p[11]).reshape(3, 4)), condition

    def condition(self, jacobian: FloatArray) -> float:
        """Condition number of the normal matrix ``JᵀJ`` in normalised coordinates.

        Not equilibrated: the normalisation already makes the unknowns commensurable, and
        column scaling would hide a control field that is thin in one direction.
        """
        ev = np.linalg.eigvalsh(jacobian.T @ jacobian)
        return float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf

    # --- raw ↔ normalised --------------------------------------------------------------

    def to_raw(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Raw parameters ``[b, coefficients]`` and the Jacobian ``∂raw/∂theta``."""
        P_n = projection_from_b(theta[:11])
        K = np.kron(self.T_img_inv, self.T_obj.T)  # vec_r(A·X·B) = (A ⊗ Bᵀ)·vec_r(X)
        q = K @ P_n.ravel()
        if abs(q[11]) <= 1e-12 * float(np.abs(q).max()):
            raise DegenerateGeometry(
                "the object origin lies in the camera's principal plane: b34 cannot be 1"
            )
        b = q[:11] / q[11]
        G = np.zeros((11 + self.k, 11 + self.k))
        G[:11, :11] = (K[:11, :11] - np.outer(b, K[11, :11])) / q[11]
        powers = np.array([float(self.s_img ** _POWER[n]) for n in self.names])
        G[11:, 11:] = np.diag(powers)
        return np.concatenate([b, theta[11:] * powers]), G

    def from_raw(self, b: FloatArray, coefficients: FloatArray) -> FloatArray:
        """Normalised ``theta`` of raw parameters (provisional values from a previous run)."""
        P = self.T_img @ projection_from_b(b) @ np.linalg.inv(self.T_obj)
        if abs(P[2, 3]) <= 1e-12 * float(np.abs(P).max()):
            raise DegenerateGeometry("the initial camera sees the control centroid at infinity")
        powers = np.array([float(self.s_img ** _POWER[n]) for n in self.names])
        return np.concatenate([b_of(P / P[2, 3]), coefficients / powers])

    # --- the model (Eq. 2.50-2.51 with Eq. 2.45) ----------------------------------------

    def _projection(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        beta = theta[:11]
        u0 = self.Xh @ beta[0:4]
        u1 = self.Xh @ beta[4:8]
        u2 = self.X3 @ beta[8:11] + 1.0
        return u0 / u2, u1 / u2, u2

    def _principal_point(self, beta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(2,)`` principal point and its ``(2, 11)`` derivatives."""
        m1, m2, m3 = beta[0:3], beta[4:7], beta[8:11]
        n3 = float(m3 @ m3)
        pp = np.array([m1 @ m3, m2 @ m3]) / n3
        dpp = np.zeros((2, 11))
        dpp[0, 0:3] = m3 / n3
        dpp[0, 8:11] = (m1 - 2.0 * pp[0] * m3) / n3
        dpp[1, 4:7] = m3 / n3
        dpp[1, 8:11] = (m2 - 2.0 * pp[1] * m3) / n3
        return pp, dpp

    def _coefficients(self, theta: FloatArray) -> FloatArray:
        c = np.zeros(5)
        c[self.coeff_cols] = theta[11:]
        return c

    def residual(self, theta: FloatArray) -> FloatArray:
        """``v = (projection − Δ(observed − pp)) − observed``, interleaved ``x1, y1, x2, …``."""
        x, y, _ = self._projection(theta)
        v = np.empty((self.n, 2))
        v[:, 0] = x - self.obs[:, 0]
        v[:, 1] = y - self.obs[:, 1]
        if self.k:
            pp, _ = self._principal_point(theta[:11])
            delta, _, _ = _brown(self.obs - pp, self._coefficients(theta))
            v -= delta
        return v.ravel()

    def jacobian(self, theta: FloatArray) -> FloatArray:
        """``(2n, 11 + k)`` derivatives of :meth:`residual`."""
        x, y, u2 = self._projection(theta)
        J = np.zeros((2 * self.n, 11 + self.k))
        Xw = self.Xh / u2[:, None]
        J[0::2, 0:4] = Xw
        J[1::2, 4:8] = Xw
        J[0::2, 8:11] = -x[:, None] * Xw[:, :3]
        J[1::2, 8:11] = -y[:, None] * Xw[:, :3]
        if self.k:
            pp, dpp = self._principal_point(theta[:11])
            _, d_coeff, d_red = _brown(self.obs - pp, self._coefficients(theta))
            J[:, 11:] = -d_coeff[:, :, self.coeff_cols].reshape(2 * self.n, self.k)
            # v = … − Δ(obs − pp(β)): ∂v/∂β = +∂Δ/∂x̄ · ∂pp/∂β.
            J[:, :11] += (d_red @ dpp).reshape(2 * self.n, 11)
        return J


def _brown(red: FloatArray, c: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Δ of Eq. 2.45 at reduced ``(N, 2)`` coordinates and its derivatives.

    Returns ``Δ (N, 2)``, ``∂Δ/∂[k1 k2 k3 p1 p2] (N, 2, 5)`` and ``∂Δ/∂(x̄, ȳ) (N, 2, 2)``.
    """
    k1, k2, k3, p1, p2 = c
    x, y = red[:, 0], red[:, 1]
    r2 = x * x + y * y
    rho = r2 * (k1 + r2 * (k2 + r2 * k3))
    drho = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # ∂ρ/∂(r²)
    n = red.shape[0]
    delta = np.empty((n, 2))
    delta[:, 0] = x * rho + p1 * (r2 + 2 * x * x) + 2 * p2 * x * y
    delta[:, 1] = y * rho + 2 * p1 * x * y + p2 * (r2 + 2 * y * y)
    dc = np.empty((n, 2, 5))
    dc[:, 0, 0], dc[:, 1, 0] = x * r2, y * r2
    dc[:, 0, 1], dc[:, 1, 1] = x * r2**2, y * r2**2
    dc[:, 0, 2], dc[:, 1, 2] = x * r2**3, y * r2**3
    dc[:, 0, 3], dc[:, 1, 3] = r2 + 2 * x * x, 2 * x * y
    dc[:, 0, 4], dc[:, 1, 4] = 2 * x * y, r2 + 2 * y * y
    dr = np.empty((n, 2, 2))
    cross = 2 * x * y * drho + 2 * p1 * y + 2 * p2 * x
    dr[:, 0, 0] = rho + 2 * x * x * drho + 6 * p1 * x + 2 * p2 * y
    dr[:, 0, 1] = cross
    dr[:, 1, 0] = cross
    dr[:, 1, 1] = rho + 2 * y * y * drho + 2 * p1 * x + 6 * p2 * y
    return delta, dc, dr
