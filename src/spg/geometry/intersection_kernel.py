"""The batched Gauss-Newton kernel of :func:`spg.geometry.intersection.intersect` (Eq. 2.24-2.28).

The equations are those of :mod:`spg.geometry.ray_normals` (the tests hold the two equal), laid
out *component-major with the targets last* so that every step is a handful of whole-array
operations on all ``K`` targets at once, whatever ``K``:

* image quantities are ``(C, 2, K)`` — camera, image coordinate (x, y), target;
* the image derivatives ``J`` are ``(2C, 3, K)`` — ray coordinate, object coordinate, target;
* a 3 × 3 normal matrix per target is ``(3, 3, K)``, a point or step ``(3, K)``.

The 3 × 3 systems are solved in closed form from the adjugate (``N⁻¹ = adj N / det N``): one
gather of the cofactors for all targets instead of a LAPACK call per batch, and the same
cofactors give the inverse ``Qxx = N⁻¹`` (Eq. 2.26) that the statistics need.  A system whose
determinant is zero gives non-finite rows, which the callers treat as singular.

Targets that have converged are frozen (their point, normals and iteration count no longer
change) while the others go on, so every target's result is what it would be alone.

The same equations, in the same order, are compiled as ``spg_intersect_batch`` in
``src/spg/native/intersect.c``: one call per batch that also gives the statistics
(:class:`NativeBatch`, used by :func:`~spg.geometry.intersection.intersect` whenever
:func:`spg.native.library` is loaded).  This numpy kernel stays the reference the tests hold it
to and the fallback without the library.
"""

from __future__ import annotations

import ctypes
import operator
from functools import cache

import numpy as np

from spg import native
from spg.errors import ShapeError
from spg.geometry.validate import FloatArray

__all__ = [
    "Kernel",
    "NativeBatch",
    "Solution",
    "adjugate",
    "condition_numbers",
    "native_batch",
    "remaining",
    "solve3",
]

# The normals are built as one (4, 4, K) moment matrix M = Σ_rays [J | v]ᵀ[J | v]: N = M[:3, :3],
# Jᵀv = M[:3, 3] and vᵀv = M[3, 3].  Flat indices into its (16, K) view:
_I, _J = np.divmod(np.arange(9), 3)
# Cofactor C_ij = N[i+1, j+1]·N[i+2, j+2] − N[i+1, j+2]·N[i+2, j+1] (indices mod 3); the
# adjugate is its transpose, adj_ij = C_ji: the four factors of all nine, gathered at once.
_ADJ = np.concatenate(
    [
        4 * ((_J + 1) % 3) + (_I + 1) % 3,
        4 * ((_J + 2) % 3) + (_I + 2) % 3,
        4 * ((_J + 1) % 3) + (_I + 2) % 3,
        4 * ((_J + 2) % 3) + (_I + 1) % 3,
    ]
)
_G = np.array([3, 7, 11])  # M[:3, 3] = Jᵀv
_DIAG = np.array([0, 5, 10])  # N_ii


def adjugate(M: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The adjugate ``(3, 3, K)`` and determinant ``(K,)`` of the ``N`` block of ``(16, K)`` ``M``.

    ``N⁻¹ = adj N / det N``; :func:`solve3` uses it for the steps and the statistics for the
    cofactor matrix ``Qxx = N⁻¹`` (Eq. 2.26).
    """
    f = M.take(_ADJ, 0).reshape(4, 3, 3, -1)
    adj = f[0] * f[1]
    adj -= f[2] * f[3]
    t = M[:3] * adj[:, 0]  # N_0j·C_0j (the first column of adj is the first row of C)
    return adj, t[0] + t[1] + t[2]


def solve3(adj: FloatArray, det: FloatArray, rhs: FloatArray) -> FloatArray:
    """``x = adj·rhs / det`` ``(3, K)`` for every target; non-finite where ``det`` is 0."""
    x: FloatArray = (adj * rhs).sum(axis=1) / det
    return x


def condition_numbers(M: FloatArray, alive: np.ndarray) -> FloatArray:
    """Condition numbers of the equilibrated normal matrices in ``(16, K)`` ``M``.

    The quantity of :func:`spg.geometry.ray_normals.condition_numbers` — the ratio of the extreme
    eigenvalues of ``D⁻¹·N·D⁻¹``, ``D = sqrt(diag N)``; inf where singular — for the targets
    that are ``alive`` (finite throughout), NaN for the others.
    """
    d = np.sqrt(M.take(_DIAG, 0))  # (3, K); NaN where a diagonal is negative
    inv = 1.0 / d
    Ns = M.reshape(4, 4, -1)[:3, :3] * (inv[:, None] * inv[None])  # (3, 3, K)
    fixed = alive & (d.min(axis=0) > 0)  # False where NaN
    whole = bool(fixed.all())
    if not whole:
        Ns[..., ~fixed] = 0.0
    ev = np.linalg.eigvalsh(Ns.transpose(2, 0, 1))
    cond: FloatArray = ev[:, 2] / ev[:, 0]
    if whole and bool((ev[:, 0] > 0).all()):
        return cond
    cond[~(ev[:, 0] > 0) | ~fixed] = np.inf
    cond[~alive] = np.nan
    return cond


class Solution:
    """What :meth:`Kernel.iterate` leaves: points, iterations, alive/converged and the normals.

    Attributes
    ----------
    X : (3, K) ndarray
        Points, mm.
    iterations : (K,) ndarray of int
    alive : (K,) ndarray of bool
        Finite throughout.
    converged : (K,) ndarray of bool
    M : (16, K) ndarray
        The moment matrix of each target's last linearisation (its ``N`` block the normals;
        NaN where never linearised).
    adj, det : (3, 3, K) and (K,) ndarray
        Adjugate and determinant of those normals (:func:`adjugate`).
    """

    __slots__ = ("M", "X", "adj", "alive", "converged", "det", "iterations")

    def __init__(
        self,
        X: FloatArray,
        iterations: np.ndarray,
        alive: np.ndarray,
        converged: np.ndarray,
        M: FloatArray,
        adj: FloatArray,
        det: FloatArray,
    ) -> None:
        self.X = X
        self.iterations = iterations
        self.alive = alive
        self.converged = converged
        self.M = M
        self.adj = adj
        self.det = det


class Kernel:
    """The pinhole model of ``C`` cameras on ideal image mm and the observations of ``K`` targets.

    Parameters
    ----------
    P : (C, 3, 4) ndarray
        Projection matrices onto ideal image mm.
    ideal : (C, 2, K) ndarray
        Distortion-corrected observations, image mm; 0 where unseen.
    mask : (C, 1, K) ndarray or None
        1 where a camera saw the target, 0 elsewhere; None when every camera saw every target.
    """

    def __init__(self, P: FloatArray, ideal: FloatArray, mask: FloatArray | None) -> None:
        C = P.shape[0]
        K = ideal.shape[2]
        self.C = C
        self.ideal = ideal
        self.mask = mask
        self.pa = P[:, :2, :3, None]  # (C, 2, 3, 1): rows p1, p2 (object part)
        self.p3 = P[:, None, 2, :3, None]  # (C, 1, 3, 1): row p3
        self.A = P[:, :, :3].reshape(3 * C, 3)
        self.t = P[:, :, 3].reshape(3 * C, 1)
        self.ta = P[:, :2, 3, None]  # (C, 2, 1)
        self.t3 = P[:, None, 2, 3, None]  # (C, 1, 1)
        # [J | v] of every ray coordinate: (C, 2, 4, K), (2C, 4, K) for the moments.
        self.rows = np.empty((C, 2, 4, K))
        self.flat = self.rows.reshape(2 * C, 4, K)
        self.tmp = np.empty((C, 2, 3, K))

    def _moments(self) -> FloatArray:
        """``M = Σ [J | v]ᵀ[J | v]`` ``(16, K)`` of the rows as they stand."""
        M: FloatArray = np.einsum("rik,rjk->ijk", self.flat, self.flat, optimize=False)
        return M.reshape(16, -1)

    def linear(self) -> FloatArray:
        """The linear intersection ``(3, K)``; non-finite columns where singular.

        Each ray gives ``(x·p3 − p1)·X̃ = 0`` and ``(y·p3 − p2)·X̃ = 0``
        (:func:`spg.geometry.ray_normals.linear_solution`), each row scaled to unit length so that
        every ray counts equally whatever its distance.
        """
        ideal, rows = self.ideal, self.rows
        a = rows[:, :, :3]
        np.multiply(ideal[:, :, None, :], self.p3, out=a)
        a -= self.pa  # (C, 2, 3, K)
        np.multiply(ideal, self.t3, out=rows[:, :, 3])
        np.subtract(self.ta, rows[:, :, 3], out=rows[:, :, 3])  # b = t_a − x·t3
        scale = 1.0 / np.sqrt(np.einsum("caik,caik->cak", a, a, optimize=False))
        if self.mask is not None:
            scale *= self.mask
        rows *= scale[:, :, None, :]
        M = self._moments()
        adj, det = adjugate(M)
        return solve3(adj, det, M.take(_G, 0))

    def project(self, X: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Images ``(C, 2, K)`` and depths ``(C, 1, K)`` of the points ``X`` ``(3, K)``."""
        h = (self.A @ X + self.t).reshape(self.C, 3, -1)
        w = h[:, 2:3]
        return h[:, :2] / w, w

    def residuals(self, X: FloatArray) -> FloatArray:
        """``v = computed − observed`` ``(C, 2, K)`` at ``X`` (Eq. 2.28); 0 where unseen."""
        v: FloatArray = self.project(X)[0] - self.ideal
        if self.mask is not None:
            v *= self.mask
        return v

    def linearise(self, X: FloatArray) -> FloatArray:
        """The moments ``(16, K)`` of the pinhole model linearised at ``X`` (Eq. 2.24-2.28).

        ``N = M[:3, :3]``, ``Jᵀv = M[:3, 3]`` and ``vᵀv = M[3, 3]`` with
        ``v`` the residuals and ``J`` their derivatives, as
        :func:`spg.geometry.ray_normals.linearise`.
        """
        uv, w = self.project(X)
        rows, tmp = self.rows, self.tmp
        v = rows[:, :, 3]
        np.subtract(uv, self.ideal, out=v)
        # ∂(p_a·X̃ / p3·X̃)/∂X = (p_a − u_a·p3) / (p3·X̃), a = 1, 2.
        np.multiply(uv[:, :, None, :], self.p3, out=tmp)
        np.subtract(self.pa, tmp, out=tmp)
        scale = 1.0 / w if self.mask is None else self.mask / w
        np.multiply(tmp, scale[:, :, None, :], out=rows[:, :, :3])
        if self.mask is not None:
            v *= self.mask
        return self._moments()

    def iterate(self, X: FloatArray, max_iterations: int, tolerance: float) -> Solution:
        """Gauss-Newton for all targets from ``X`` ``(3, K)`` (updated in place).

        Convergence when the estimated distance left to the solution (:func:`remaining`) is at
        most ``tolerance·(1 + |X|)``.  The returned normals are those of the last linearisation,
        one sub-tolerance step before the returned point (they differ from the normals there by
        a relative O(step/distance), below 1e-9).
        """
        K = X.shape[1]
        alive: np.ndarray = np.isfinite(X.sum(axis=0))
        converged = np.zeros(K, dtype=bool)
        iterations = np.zeros(K, dtype=int)
        previous = np.full(K, np.inf)  # the last step length per target
        M_last = np.full((16, K), np.nan)
        adj_last = np.full((3, 3, K), np.nan)
        det_last = np.full(K, np.nan)
        todo = alive.copy()
        every = bool(todo.all())
        for it in range(max_iterations):
            if not every and not todo.any():
                break
            M = self.linearise(X)
            adj, det = adjugate(M)
            delta = solve3(adj, det, M.take(_G, 0))  # Eq. 2.25: N·δ = Aᵀ·v, x ← x − δ
            # Finite step and residuals (vᵀv = M[3, 3]) — a sum is finite only if all its terms are.
            finite = np.isfinite(delta.sum(axis=0) + M[15])
            step = np.sqrt(np.einsum("ik,ik->k", delta, delta, optimize=False))
            if every:
                M_last, adj_last, det_last = M, adj, det
                X -= delta
                iterations += 1
            else:
                np.copyto(M_last, M, where=todo)
                np.copyto(adj_last, adj, where=todo)
                np.copyto(det_last, det, where=todo)
                np.subtract(X, delta, out=X, where=todo)
                iterations += todo
            limit = tolerance * (1.0 + np.sqrt(np.einsum("ik,ik->k", X, X, optimize=False)))
            if it:
                # ρ = step/previous; for every target still iterating ``previous`` is finite and
                # above its limit, so this is remaining() in fewer operations.
                rho = step / previous
                left = step * rho / (1.0 - rho)
                np.copyto(left, step, where=rho >= 0.5)
            else:
                left = step  # no contracting history yet (remaining() with previous = inf)
            done = finite & (left <= limit)
            if every:
                converged = done
                previous = step
                alive &= finite
                todo = finite & ~done
            else:
                np.copyto(converged, done, where=todo)
                np.copyto(previous, step, where=todo)
                alive &= finite | ~todo
                todo &= finite & ~done
            every = bool(todo.all())
        return Solution(X, iterations, alive, converged, M_last, adj_last, det_last)


def remaining(step: FloatArray, previous: FloatArray) -> FloatArray:
    """Estimated distance to the solution after a step of length ``step``.

    Gauss-Newton steps contract geometrically near the solution (quadratically for zero
    residuals), with ratio ``ρ = step/previous``; the error left after the step is then about
    ``step·ρ/(1 − ρ)``.  Used as the convergence test it saves the final confirming iteration
    that a plain ``step ≤ tolerance`` test needs (a third of the cost of an intersection),
    while stating the same accuracy.  Without a contracting history (the first step, whose
    ``previous`` is inf) the step itself is used.
    """
    rho = step / previous  # the caller ignores divisions by 0 and inf/inf (np.errstate)
    estimate = step * rho / (1.0 - rho)
    out: FloatArray = np.minimum(estimate, step)
    np.copyto(out, step, where=~((rho < 0.5) & np.isfinite(estimate) & np.isfinite(previous)))
    return out


class NativeBatch:
    """The compiled batch intersection with statistics (``spg_intersect_batch``, intersect.c).

    One call intersects every target: the linear solution, Gauss-Newton with this module's
    convergence test (Eq. 2.24-2.25, 2.28), ``Qxx = N⁻¹`` (Eq. 2.26), σ̂0 (Eq. 2.27), the
    covariance and standard deviations, the residuals and the condition number, in the operation
    order of :class:`Kernel` (equal to about 1e-15 relative; the condition numbers to about
    ``eps·condition``, the accuracy of any eigensolver, since numpy's are LAPACK's).

    Parameters
    ----------
    lib : ctypes.CDLL
        The loaded native library (:func:`spg.native.library`).
    """

    __slots__ = ("_fn",)

    def __init__(self, lib: ctypes.CDLL) -> None:
        fn = lib.spg_intersect_batch
        i64, f64, ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
        fn.argtypes = [i64, i64, ptr, ptr, ptr, i64, f64, f64, f64, ptr, ptr, ptr]
        fn.restype = ctypes.c_int
        self._fn = fn

    def __call__(
        self,
        P: FloatArray,
        ideal: FloatArray,
        seen: np.ndarray | None,
        max_iterations: int,
        tolerance: float,
        max_condition: float,
        a_priori_sigma: float | None,
    ) -> tuple[FloatArray, np.ndarray]:
        """Intersect; the results packed as ``intersect.c`` describes them.

        Parameters
        ----------
        P : (C, 3, 4) ndarray of float64, C-contiguous
        ideal : (C, K, 2) ndarray of float64, C-contiguous
            Distortion-corrected observations, image mm; read only where ``seen``.
        seen : (C, K) ndarray of bool, C-contiguous, or None
            Which camera saw which target; None when every camera saw every target.
        max_iterations, tolerance, max_condition : as :func:`~spg.geometry.intersection.intersect`
        a_priori_sigma : float or None
            The image σ for the covariance; None: each target's σ̂0.

        Returns
        -------
        out : (K·(26 + 2C),) ndarray of float64
            points (K, 3), cofactor (K, 3, 3), covariance (K, 3, 3), std (K, 3), σ̂0 (K),
            condition (K), residuals (C, K, 2), one after the other.
        iout : (4·K,) ndarray of int64
            status code (TargetStatus order), dof, rays, iterations, (K) each.

        Raises
        ------
        ShapeError
            An array of the wrong dtype, shape or layout: not C-contiguous or not aligned (it
            would be read out of bounds, or through a misaligned pointer).
        """
        if ideal.ndim != 3 or ideal.shape[2] != 2:
            raise ShapeError(
                "native intersection: ideal must be a C-contiguous float64 array of shape "
                f"(C, K, 2), got {ideal.dtype.name} {ideal.shape}"
            )
        C, K = ideal.shape[0], ideal.shape[1]
        _check(P, np.float64, (C, 3, 4), "P")
        _check(ideal, np.float64, (C, K, 2), "ideal")
        if seen is not None:
            _check(seen, np.bool_, (C, K), "seen")
        if C < 2:
            raise ShapeError(f"intersection needs at least 2 cameras, got {C}")
        # One buffer, so one address look-up (each costs microseconds): the results, the
        # int64 results, then the kernel's scratch.
        size = K * (26 + 2 * C)
        buffer = np.empty(size + 4 * K + 5 * C)
        base = buffer.ctypes.data
        rc = self._fn(
            C,
            K,
            P.ctypes.data,
            ideal.ctypes.data,
            None if seen is None else seen.ctypes.data,
            min(operator.index(max_iterations), 1 << 62),  # range()'s TypeError for a float
            float(tolerance),
            float(max_condition),
            0.0 if a_priori_sigma is None else float(a_priori_sigma),
            base + 8 * (size + 4 * K),
            base,
            base + 8 * size,
        )
        if rc != 0:  # pragma: no cover - the checks above exclude every refused argument
            raise RuntimeError(f"spg_intersect_batch refused its arguments ({rc})")
        return buffer[:size], buffer[size : size + 4 * K].view(np.int64)


def _check(a: np.ndarray, dtype: type, shape: tuple[int, ...], name: str) -> None:
    if a.dtype != dtype or a.shape != shape or not (a.flags.c_contiguous and a.flags.aligned):
        raise ShapeError(
            f"native intersection: {name} must be a C-contiguous {np.dtype(dtype).name} array "
            f"of shape {shape}, got {a.dtype.name} {a.shape}"
            f"{'' if a.flags.c_contiguous else ' (not C-contiguous)'}"
            f"{'' if a.flags.aligned else ' (not aligned)'}"
        )


@cache
def _binding(lib: ctypes.CDLL) -> NativeBatch:
    return NativeBatch(lib)


def native_batch() -> NativeBatch | None:
    """The compiled batch intersection, or None when the native library is not loaded."""
    lib = native.library()
    return None if lib is None else _binding(lib)
