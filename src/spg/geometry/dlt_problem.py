"""The DLT adjustment in Hartley-normalised coordinates: linear solution, residuals, analytic
Jacobian and the rigorous transformation of the parameters back to object and image mm.

The problem that :func:`spg.geometry.dlt_calibration.calibrate_dlt` adjusts.  Object points are
reduced to their centroid and scaled to an RMS distance of √3, image points to theirs and √2
(Hartley, 1997), so the normal equations are well conditioned whatever the units and the origin
of the control; their condition number then measures the geometry alone.  In these coordinates
``b34 = 1`` is always possible (the centroid of points in front of a camera is not in its
principal plane).
"""

from __future__ import annotations

import math

import numpy as np

from spg.errors import DegenerateGeometry
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import b_of, projection_from_b
from spg.geometry.validate import FloatArray

__all__ = ["DLTProblem"]


# --- normalisation (Hartley): translate to the centroid, scale to unit RMS per coordinate ----

# Power of the image normalisation scale s in each coefficient: k1_raw = k1_norm·s², …
_POWER = {"k1": 2, "k2": 4, "k3": 6, "p1": 1, "p2": 1}
_COEFF_INDEX = {name: i for i, name in enumerate(BrownDistortion.NAMES)}


def _normaliser(points: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """``(T, centre, s)``: the similarity ``T·[p, 1] = [s·(p − centre), 1]`` (homogeneous)."""
    n, dim = points.shape
    centre = points.sum(axis=0) / n
    reduced = points - centre
    rms = math.sqrt(float(np.einsum("ij,ij->", reduced, reduced)) / n)
    if rms == 0.0:
        raise DegenerateGeometry("all points coincide")
    s = math.sqrt(dim) / rms
    T = np.eye(dim + 1)
    T[:dim, :dim] *= s
    T[:dim, dim] = -s * centre
    return T, centre, s


class DLTProblem:
    """The DLT adjustment in normalised coordinates: residuals and analytic Jacobian."""

    def __init__(self, control: FloatArray, image_mm: FloatArray, names: tuple[str, ...]):
        self.n = control.shape[0]
        self.T_obj, obj_centre, self.s_obj = _normaliser(control)
        self.T_img, img_centre, self.s_img = _normaliser(image_mm)
        self.Xh = np.ones((self.n, 4))
        self.Xh[:, :3] = (control - obj_centre) * self.s_obj
        self.X3 = self.Xh[:, :3]
        self.obs = (image_mm - img_centre) * self.s_img
        self.names = names
        self.k = len(names)
        self.radial = [int(n[1]) for n in names if n[0] == "k"]  # orders j of k_j·r^(2j)
        self.decentring = "p1" in names
        if self.decentring != ("p2" in names) or len(self.radial) + 2 * self.decentring != self.k:
            raise ValueError(f"unsupported coefficient set {names}")
        # Estimated coefficients are ordered like BrownDistortion.NAMES: k's first, then p1, p2.
        if list(names) != sorted(names, key=_COEFF_INDEX.__getitem__):
            raise ValueError(f"coefficients must be in the order {BrownDistortion.NAMES}")
        # Inverse similarity of the image normalisation: x = x_n / s + centre.
        self.T_img_inv = np.eye(3)
        self.T_img_inv[:2, :2] /= self.s_img
        self.T_img_inv[:2, 2] = img_centre
        # vec_r(A·X·B) = (A ⊗ Bᵀ)·vec_r(X): the linear map from normalised to raw P (the
        # Kronecker product written out: np.kron costs more than the rest of the set-up).
        A, B = self.T_img_inv, self.T_obj.T
        self.to_raw_matrix = (A[:, None, :, None] * B[None, :, None, :]).reshape(12, 12)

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
        # Eigen-decomposition of AᵀA instead of the SVD of A: the same null vector and
        # (s1/s11)² = λ1/λ11 directly, at a third of the cost; the normalisation keeps AᵀA well
        # conditioned, and Gauss-Newton refines the solution anyway.
        eigval, eigvec = np.linalg.eigh(A.T @ A)
        condition = float(eigval[-1] / eigval[1]) if eigval[1] > 0 else np.inf
        p = eigvec[:, 0]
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
        K = self.to_raw_matrix
        q = K @ P_n.ravel()
        if abs(q[11]) <= 1e-12 * float(np.abs(q).max()):
            raise DegenerateGeometry(
                "the object origin lies in the camera's principal plane: b34 cannot be 1"
            )
        b = q[:11] / q[11]
        G = np.zeros((11 + self.k, 11 + self.k))
        G[:11, :11] = (K[:11, :11] - b[:, None] * K[11, :11]) / q[11]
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

    def residual(self, theta: FloatArray) -> FloatArray:
        """``v = (projection − Δ(observed − pp)) − observed``, interleaved ``x1, y1, x2, …``."""
        x, y, _ = self._projection(theta)
        v = np.empty((self.n, 2))
        v[:, 0] = x - self.obs[:, 0]
        v[:, 1] = y - self.obs[:, 1]
        if self.k:
            pp, _ = self._principal_point(theta[:11])
            v -= self._distortion(self.obs - pp, theta[11:], derivatives=False)[0]
        return v.ravel()

    def _distortion(
        self, red: FloatArray, coefficients: FloatArray, *, derivatives: bool
    ) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
        """Δ of Eq. 2.45 at reduced ``(n, 2)`` coordinates, only for the estimated terms.

        With ``derivatives``, also ``∂Δ/∂coefficients`` as ``(2n, k)`` rows interleaved like the
        residuals and ``∂Δ/∂(x̄, ȳ)`` as ``(n, 2, 2)``.  Written term by term because numpy's
        per-call overhead, not arithmetic, dominates at 6-40 points.
        """
        x, y = red[:, 0], red[:, 1]
        r2 = x * x + y * y
        rho = np.zeros(self.n)
        drho = np.zeros(self.n)  # ∂ρ/∂(r²)
        power = np.ones(self.n)
        for j, k in zip(self.radial, coefficients, strict=False):
            drho += j * k * power
            power = power * r2
            rho += k * power
        delta = red * rho[:, None]
        if self.decentring:
            p1, p2 = coefficients[-2], coefficients[-1]
            xy2 = 2.0 * x * y
            delta[:, 0] += p1 * (r2 + 2.0 * x * x) + p2 * xy2
            delta[:, 1] += p1 * xy2 + p2 * (r2 + 2.0 * y * y)
        if not derivatives:
            return delta, None, None
        d_coeff = np.empty((self.n, 2, self.k))
        power = np.ones(self.n)
        for col, _ in enumerate(self.radial):
            power = power * r2
            d_coeff[:, :, col] = red * power[:, None]
        d_red = np.empty((self.n, 2, 2))
        cross = 2.0 * x * y * drho
        d_red[:, 0, 0] = rho + 2.0 * x * x * drho
        d_red[:, 1, 1] = rho + 2.0 * y * y * drho
        if self.decentring:
            p1, p2 = coefficients[-2], coefficients[-1]
            d_coeff[:, 0, -2] = r2 + 2.0 * x * x
            d_coeff[:, 1, -2] = 2.0 * x * y
            d_coeff[:, 0, -1] = 2.0 * x * y
            d_coeff[:, 1, -1] = r2 + 2.0 * y * y
            cross = cross + 2.0 * p1 * y + 2.0 * p2 * x
            d_red[:, 0, 0] += 6.0 * p1 * x + 2.0 * p2 * y
            d_red[:, 1, 1] += 2.0 * p1 * x + 6.0 * p2 * y
        d_red[:, 0, 1] = cross
        d_red[:, 1, 0] = cross
        return delta, d_coeff.reshape(2 * self.n, self.k), d_red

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
            _, d_coeff, d_red = self._distortion(self.obs - pp, theta[11:], derivatives=True)
            assert d_coeff is not None and d_red is not None
            J[:, 11:] = -d_coeff
            # v = … − Δ(obs − pp(β)): ∂v/∂β = +∂Δ/∂x̄ · ∂pp/∂β.
            J[:, :11] += (d_red @ dpp).reshape(2 * self.n, 11)
        return J
