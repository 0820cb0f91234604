"""The two computations of a monitored frame after centring (§8.5): each target's intersection and
the non-iterative transform that carries the tumour and entry points.

Intersection, linearised at the expected position
-------------------------------------------------
§8.5 intersects each reference target and compares it with "the desired position".  The
least-squares intersection (§8.1.5, :mod:`spg.geometry.intersection`) minimises the image
residuals ``v = x(X) − x_observed`` by Gauss-Newton: from a starting point ``X₀``,
``δ = (JᵀJ)⁻¹·Jᵀ·(x_observed − x(X₀))`` (Eq. 2.24-2.25, unit weights, image mm), with ``J``
the ``(2n, 3)`` derivative of the ``n`` cameras' observed image positions.  In monitoring the
starting point is known in advance — the target's position at the end of positioning — and the
target is within a few millimetres of it or the beam goes off.  So ``J`` and ``(JᵀJ)⁻¹Jᵀ`` are
computed once per target (:func:`spg.geometry.ray_normals.step_operator`, the normal equations
that the batch intersection solves too), and each frame costs one ``3 × 2n`` product: the first
Gauss-Newton step from the desired position, which *is* the displacement the thesis compares with
the tolerance.

How good is one step?  Its error is the projection's curvature over the step, relative size
``|δ|/distance``: for a 2 mm movement seen from 3 m about 2 mm · 2/3000 ≈ 1 µm, three orders
below the centring noise (tested against :func:`spg.geometry.intersection.intersect`).  Lens
distortion is inside ``J`` and ``x(X₀)`` (the observed image positions), so no undistortion is
needed per frame.

Every target is evaluated at once (:meth:`LinearisedIntersections.solve`, one batched product
that also gives each ray's residual after the intersection); the loop then decides as §8.5 (iii)
does, target by target in processing order (the first failing target is the one named).  A
scalar form (:meth:`LinearisedIntersections.locate`) is kept as the reference the tests compare
with.

Ray consistency
---------------
:class:`RayConsistency` gates the change of each ray's residual from a baseline taken at the
start of monitoring, with a gate derived from the noise measured then (issue 13; see there).

Tumour and entry point (closed form)
------------------------------------
After the last target, the rigid transform that carries the targets' reference positions onto
their current ones is solved in closed form (Umeyama 1991 / Kabsch, the same estimate as
:func:`spg.geometry.similarity.similarity_closed_form` with the scale held at 1 — a head does not
change size, and a free scale would only add noise; the rotation by Horn's quaternion form in
plain floats, equal to the 3×3 SVD's to 1e-13), and applied to the tumour
and entry points' reference positions.  Their displacements are checked against the tolerance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.camera import ProjectiveCamera
from spg.geometry.ray_normals import step_operator
from spg.geometry.rotation import proper_rotation, proper_rotation_floats
from spg.geometry.validate import FloatArray, as_array
from spg.geometry.windows import RayWindow, observation_jacobian

__all__ = ["LinearisedIntersections", "PointTransfer", "RayConsistency"]

# Largest accepted condition number of a target's equilibrated normal matrix JᵀJ
# (:func:`spg.geometry.ray_normals.condition_numbers`; beyond it the rays are nearly parallel).
_MAX_CONDITION = 1e8


class LinearisedIntersections:
    """Per-target displacement from the image residuals of its rays (see the module notes).

    Parameters
    ----------
    cameras : sequence of ProjectiveCamera
        The calibrated cameras, rig order.
    points_mm : (K, 3) ndarray
        Reference positions of the targets, beam mm.
    rays : sequence of RayWindow
        The trusted rays, in the order of the centring residuals.
    targets : sequence of int
        The monitored targets, in processing order.

    Raises
    ------
    DegenerateGeometry
        When a target's rays do not fix its position.
    """

    __slots__ = (
        "_Q",
        "_rows",
        "_sq",
        "_x",
        "_x_column",
        "_y",
        "displacement",
        "distance_sq",
        "dx",
        "dy",
        "dz",
        "kernel_uv",
        "ray_slots",
        "residual",
        "targets",
    )

    def __init__(
        self,
        cameras: Sequence[ProjectiveCamera],
        points_mm: FloatArray,
        rays: Sequence[RayWindow],
        targets: Sequence[int],
    ) -> None:
        X = as_array(points_mm, (None, 3), "points_mm")
        self.targets = tuple(int(k) for k in targets)
        rows: list[tuple[tuple[int, float, float, float, float, float, float], ...]] = []
        operators: list[tuple[FloatArray, FloatArray]] = []
        for k in self.targets:
            mine = [i for i, r in enumerate(rays) if r.target == k]
            if len(mine) < 2:
                raise InputError(f"target {k} has {len(mine)} ray(s); 2 are needed", field="rays")
            J = np.stack([observation_jacobian(cameras[rays[i].camera], X[k])[1] for i in mine])
            M = step_operator(J, _MAX_CONDITION, f"target {k}")  # (3, 2n): Eq. 2.25
            operators.append((J, M))
            rows.append(
                tuple(
                    (
                        i,
                        float(M[0, 2 * j]),
                        float(M[1, 2 * j]),
                        float(M[2, 2 * j]),
                        float(M[0, 2 * j + 1]),
                        float(M[1, 2 * j + 1]),
                        float(M[2, 2 * j + 1]),
                    )
                    for j, i in enumerate(mine)
                )
            )
        self._rows = tuple(rows)
        self.dx = self.dy = self.dz = 0.0
        # The vectorised form (:meth:`solve`): every target padded to ``n`` rays, padding rows
        # pointing at the centring's zero row ``R``; per target the (3 + 2n, 2n) operator
        # [M; I − J·M] gives the step and the image residuals of its rays at once.
        K = len(self.targets)
        R = len(rays)
        n_max = max(len(r) for r in rows)
        self.ray_slots = np.full((K, n_max), R, dtype=np.intp)
        """``(K, n)`` the centring rows (rays) of each target; ``R`` marks an empty slot."""
        Q = np.zeros((K, 3 + 2 * n_max, 2 * n_max))
        for n, (J, M) in enumerate(operators):
            mine = [row[0] for row in rows[n]]
            self.ray_slots[n, : len(mine)] = mine
            m = 2 * len(mine)
            Q[n, :3, :m] = M
            Q[n, 3 : 3 + m, :m] = np.eye(m) - J.reshape(m, 3) @ M
        self._Q = Q
        self._x = np.zeros((K, n_max, 2))
        self._x_column = self._x.reshape(K, 2 * n_max, 1)
        self._y = np.zeros((K, 3 + 2 * n_max, 1))
        self.displacement = self._y[:, :3, 0]
        """``(K, 3)`` after :meth:`solve`: each target's displacement, mm (NaN: a bad ray)."""
        self.residual = self._y[:, 3:, 0]
        """``(K, 2n)`` after :meth:`solve`: each ray's image residual after the intersection,
        observed − fitted image mm (x, y per slot; 0 in empty slots)."""
        self.distance_sq = np.empty(K)
        """``(K,)`` after :meth:`solve`: squared displacement lengths, mm²."""
        self._sq = np.empty((K, 3))
        self.kernel_uv: FloatArray | None = None
        """The ``uv`` buffer a native frame kernel has just solved for (its results are in
        the buffers), or None: :meth:`solve` of that very buffer then only consumes the mark
        (:mod:`spg.imaging.monitor_kernel`)."""

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def operators(self) -> FloatArray:
        """``(K, 3 + 2n, 2n)`` per target ``[M; I − J·M]`` (:meth:`solve`'s operator; the
        array itself, for a native kernel that writes :attr:`stacked`).
        """
        return self._Q

    @property
    def stacked(self) -> FloatArray:
        """``(K, 3 + 2n, 1)`` the buffer that :attr:`displacement` (its first 3 rows) and
        :attr:`residual` (the rest) view; the array itself.
        """
        return self._y

    def solve(self, uv: FloatArray) -> None:
        """Every monitored target's displacement at once (§8.5 (iii), vectorised).

        The same Gauss-Newton step as :meth:`locate` (Eq. 2.24-2.25) for all targets in one
        batched product, and with it the image residuals of every ray after the intersection
        (``(I − J·M)·x``, for the ray-consistency check).  A NaN in a ray's ``uv`` (an absent or
        edge window, :class:`~spg.imaging.window_centring.WindowCentring`) makes its target's
        displacement NaN, so that the tolerance test written ``not d² <= tol²`` holds.

        Parameters
        ----------
        uv : (R + 1, 2) ndarray
            Per ray the observed − predicted image mm; the last row zero (empty slots).

        Notes
        -----
        Fills :attr:`displacement`, :attr:`distance_sq` and :attr:`residual`; allocates nothing.
        When a native frame kernel has already done so for this very ``uv`` buffer
        (:attr:`kernel_uv`), the mark is consumed and nothing is recomputed.
        """
        if uv is self.kernel_uv:
            self.kernel_uv = None
            return
        uv.take(self.ray_slots, axis=0, out=self._x)  # the methods, not np.take: no wrapper
        np.matmul(self._Q, self._x_column, out=self._y)
        np.multiply(self.displacement, self.displacement, out=self._sq)
        np.add.reduce(self._sq, axis=1, out=self.distance_sq)

    def rays_of(self, n: int) -> tuple[int, ...]:
        """Moment rows (rays) of the ``n``-th monitored target."""
        return tuple(row[0] for row in self._rows[n])

    def locate(self, n: int, moments: Sequence[Sequence[float]]) -> int:
        """Centre and intersect the ``n``-th monitored target (§8.5 (iii)).

        Parameters
        ----------
        n : int
            Position in :attr:`targets`.
        moments : sequence of (m0, m1, m2, m3)
            Every ray's window moments (:meth:`WindowCentring.measure`).

        Returns
        -------
        int
            −1 when the target was located: its displacement from the reference position is
            then in :attr:`dx`, :attr:`dy`, :attr:`dz` (mm).  Otherwise the ray whose window is
            empty or has weight on its border (:func:`ray_status` says which); nothing further
            is computed.
        """
        dx = dy = dz = 0.0
        for i, a0, a1, a2, b0, b1, b2 in self._rows[n]:
            m0, m1, m2, m3 = moments[i]
            if m0 == 0.0 or m3 > 0.0:  # §8.5: zero sum ⇒ beam off without further calculation
                return i
            u = m1 / m0  # observed − predicted image mm (weighted centre of gravity, §4.3.1)
            v = m2 / m0
            dx += a0 * u + b0 * v
            dy += a1 * u + b1 * v
            dz += a2 * u + b2 * v
        self.dx = dx
        self.dy = dy
        self.dz = dz
        return -1


class PointTransfer:
    """Displacement of fixed points (tumour, entry) from the targets' displacements (§8.5).

    Parameters
    ----------
    reference_mm : (K, 3) ndarray
        Reference positions of the monitored targets, beam mm (K ≥ 3, not collinear).
    points_mm : (P, 3) ndarray
        Reference positions of the points carried along (tumour, entry), beam mm.

    Raises
    ------
    DegenerateGeometry
        Fewer than three targets, or collinear ones.

    Notes
    -----
    With both point sets reduced to the reference centroid, the cross-covariance of current and
    reference positions is ``H = Σ(ref⁰ + d − d̄)·ref⁰ᵀ = H₀ + Dᵀ·ref⁰`` (``Σref⁰ = 0``), so a
    frame costs one ``3 × K × 4`` product (``H`` and the mean ``d̄``) and the closed-form
    rotation of ``H`` in plain floats; the points move by ``d̄ + (R − I)·p⁰``.
    """

    def __init__(self, reference_mm: FloatArray, points_mm: FloatArray) -> None:
        ref = as_array(reference_mm, (None, 3), "reference_mm")
        pts = as_array(points_mm, (None, 3), "points_mm")
        if ref.shape[0] < 3:
            raise DegenerateGeometry(
                f"the tumour and entry points need at least 3 monitored targets, got {len(ref)}"
            )
        centroid = ref.mean(axis=0)
        self._ref0 = ref - centroid  # reduced to the centre of gravity (Eq. 8.2)
        sv = np.linalg.svd(self._ref0, compute_uv=False)
        if sv[1] <= 1e-6 * max(sv[0], 1e-300):
            raise DegenerateGeometry("the monitored targets are collinear")
        K = ref.shape[0]
        self._H0 = self._ref0.T @ self._ref0
        self._H0_rows = tuple(float(v) for v in self._H0.reshape(-1))
        self._trace_H0 = float(np.trace(self._H0))  # Horn's λ of H₀ (no rotation)
        # One product gives the cross-covariance's change and the mean displacement:
        # Dᵀ·[ref⁰ | 1/K] (3 × 4).
        self._A = np.hstack([self._ref0, np.full((K, 1), 1.0 / K)])
        self._HM = np.empty((3, 4))
        self._p0 = [tuple(float(v) for v in p) for p in pts - centroid]
        self._r: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        self.mean_mm = (0.0, 0.0, 0.0)
        """The last :meth:`update`'s mean displacement of the targets ``(x, y, z)``, mm."""
        self.kernel_fit: tuple[FloatArray, FloatArray] | None = None
        """``(displacement buffer, fit)`` a native frame kernel has just fitted (the fit:
        fitted?, R by rows, mean, the points' lengths), or None: :meth:`update` of that very
        buffer then takes it (:mod:`spg.imaging.monitor_kernel`)."""

    @property
    def plan(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """What a native kernel needs to do :meth:`update`: ``(K, 4)`` ``[ref⁰ | 1/K]``,
        ``(10,)`` ``H₀`` by rows then its trace, ``(P, 3)`` the points' ``p⁰`` (new arrays).
        """
        return (
            np.ascontiguousarray(self._A),
            np.array([*self._H0_rows, self._trace_H0]),
            np.array(self._p0, dtype=np.float64).reshape(-1, 3),
        )

    @property
    def rotation(self) -> FloatArray:
        """The last fitted rotation (3, 3) (a copy)."""
        return np.array(self._r).reshape(3, 3)

    def update(self, displacement_mm: FloatArray) -> list[float]:
        """Fit the rigid motion to the targets' displacements and carry the points along.

        The rotation is :func:`~spg.geometry.rotation.proper_rotation_floats` (Horn's
        quaternion form in plain floats, no LAPACK call), or the SVD of
        :func:`~spg.geometry.rotation.proper_rotation` where that form declines.

        Parameters
        ----------
        displacement_mm : (K, 3) ndarray
            Current − reference position of each monitored target, mm.

        Returns
        -------
        list of float
            ``(P,)`` displacement lengths of the points, mm.
        """
        fit = self.kernel_fit
        if fit is not None:
            self.kernel_fit = None
            if displacement_mm is fit[0]:  # fitted by the native kernel for this frame
                values = fit[1].tolist()
                if values[0] == 1.0:  # else Horn's form declined: the SVD below
                    self._r = tuple(values[1:10])
                    self.mean_mm = (values[10], values[11], values[12])
                    return values[13:]
        # Cross-covariance new⁰ᵀ·old⁰ = H₀ + Dᵀ·ref⁰ (Umeyama 1991) and the mean d̄.
        (h0, h1, h2, mean_x), (h3, h4, h5, mean_y), (h6, h7, h8, mean_z) = np.matmul(
            displacement_mm.T, self._A, out=self._HM
        ).tolist()
        g0, g1, g2, g3, g4, g5, g6, g7, g8 = self._H0_rows
        H = (h0 + g0, h1 + g1, h2 + g2, h3 + g3, h4 + g4, h5 + g5, h6 + g6, h7 + g7, h8 + g8)
        change = (h0 * h0 + h1 * h1 + h2 * h2 + h3 * h3 + h4 * h4 + h5 * h5) + (
            h6 * h6 + h7 * h7 + h8 * h8
        )
        quick = proper_rotation_floats(*H, bound=self._trace_H0 + 2.0 * math.sqrt(change))
        r: tuple[float, ...] = (
            quick
            if quick is not None  # else the same Umeyama rotation by the SVD
            else tuple(proper_rotation(np.array(H).reshape(3, 3))[0].reshape(-1).tolist())
        )
        self._r = r
        self.mean_mm = (mean_x, mean_y, mean_z)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
        out = []
        for x, y, z in self._p0:  # d̄ + (R − I)·p⁰
            vx = mean_x + r00 * x + r01 * y + r02 * z - x
            vy = mean_y + r10 * x + r11 * y + r12 * z - y
            vz = mean_z + r20 * x + r21 * y + r22 * z - z
            out.append(math.sqrt(vx * vx + vy * vy + vz * vz))
        return out


class RayConsistency:
    """Per-target ray consistency: each ray's residual compared with its own baseline.

    After the intersection every ray of a target keeps an image residual (observed − fitted,
    :attr:`LinearisedIntersections.residual`).  At rest these are not zero — calibration and
    positioning errors leave about 0.5 px — but they are steady, so a fixed gate on them would
    have to be wider than the tolerance itself (docs/MONITORING.md).  What a one-camera
    disturbance changes (a partial occlusion, a reflection merging into one window, a bumped
    camera) is the residual *of that ray* relative to the others: a whole-patient movement moves
    every ray consistently and leaves the residuals as they were (to the linearisation's second
    order, well below a hundredth of a pixel at the tolerance).

    The baseline is the mean residual of each ray over the first ``baseline_frames`` healthy
    frames of monitoring (the patient is where positioning left them), and the ray's noise
    ``σ̂`` the RMS of its residual's deviation from that mean (both axes together).  A ray is
    inconsistent when its residual has moved from the baseline by more than

        gate = max(gate_sigma · σ̂, floor)

    ``floor`` (image mm, from ``floor_px``) covers what the noise of a still patient in a few
    frames does not show: the centroid's pixel-locking bias changes by up to ≈ 0.06 px as a
    target moves across a pixel (sub-tolerance breathing), and σ̂ from a short baseline can be
    low.

    Parameters
    ----------
    valid : (K, n) ndarray of bool
        Which ray slots of :attr:`LinearisedIntersections.ray_slots` hold a ray.
    floor_mm : (K, n) ndarray
        The gate's floor per slot, image mm.
    baseline_frames : int
        Frames in the baseline (≥ 2).
    gate_sigma : float
        The gate in units of the measured noise.
    """

    def __init__(
        self,
        valid: np.ndarray,
        floor_mm: np.ndarray,
        baseline_frames: int,
        gate_sigma: float,
    ) -> None:
        if int(baseline_frames) != baseline_frames or baseline_frames < 2:
            raise InputError(f"must be an integer ≥ 2, got {baseline_frames}", field="frames")
        if not (math.isfinite(gate_sigma) and gate_sigma > 0):
            raise InputError(f"must be positive, got {gate_sigma}", field="gate_sigma")
        K, n = valid.shape
        self._valid = valid.astype(bool)
        self._floor = np.where(self._valid, floor_mm, 0.0)
        self.baseline_frames = int(baseline_frames)
        self.gate_sigma = float(gate_sigma)
        self._samples = np.zeros((self.baseline_frames, K, n, 2))
        self.count = 0
        self.baseline_mm = np.zeros((K, n, 2))
        """``(K, n, 2)`` each ray's baseline residual, image mm (after the baseline)."""
        self.sigma_mm = np.zeros((K, n))
        """``(K, n)`` each ray's measured noise σ̂, image mm (after the baseline)."""
        self.gate_mm = np.full((K, n), math.inf)
        """``(K, n)`` each ray's gate, image mm (after the baseline; ∞ in empty slots)."""
        self._inv_gate_sq = np.zeros((K, n))
        self._d = np.empty((K, n, 2))
        self._sq = np.empty((K, n, 2))
        self._sq_x = self._sq[:, :, 0]  # views made once, not per frame
        self._sq_y = self._sq[:, :, 1]
        self._score = np.empty((K, n))
        self._source: FloatArray | None = None
        self._source_view = self._d
        self.ready = False

    def add(self, residual: FloatArray) -> bool:
        """Add one healthy frame's ``(K, 2n)`` residuals to the baseline; True once complete."""
        self._samples[self.count] = residual.reshape(self._samples.shape[1:])
        self.count += 1
        if self.count == self.baseline_frames:
            samples = self._samples
            self.baseline_mm = samples.mean(axis=0)
            deviation = samples - self.baseline_mm
            # RMS length of the deviation (both axes), unbiased.
            var = (deviation * deviation).sum(axis=(0, 3)) / (self.baseline_frames - 1)
            self.sigma_mm = np.where(self._valid, np.sqrt(var), 0.0)
            gate = np.where(
                self._valid, np.maximum(self.gate_sigma * self.sigma_mm, self._floor), 1.0
            )
            self.gate_mm = np.where(self._valid, gate, math.inf)
            self._inv_gate_sq = np.where(self._valid, 1.0 / (gate * gate), 0.0)
            self.ready = True
        return self.ready

    def consistent(self, residual: FloatArray) -> bool:
        """True when every ray's residual is within its gate of its baseline (the hot path).

        A NaN residual is inconsistent.  The per-slot score (squared change over squared gate)
        stays in :attr:`score` for :meth:`worst`.
        """
        d = self._d
        if residual is not self._source:  # the same buffer frame after frame: its view once
            self._source = residual
            self._source_view = residual.reshape(d.shape)
        np.subtract(self._source_view, self.baseline_mm, out=d)
        np.multiply(d, d, out=self._sq)
        np.add(self._sq_x, self._sq_y, out=self._score)
        self._score *= self._inv_gate_sq
        return bool(np.maximum.reduce(self._score, axis=None) <= 1.0)

    @property
    def score(self) -> FloatArray:
        """``(K, n)`` after :meth:`consistent`: (change / gate)² per slot."""
        return self._score

    def worst(self) -> tuple[int, int, float, float]:
        """After :meth:`consistent`: ``(target n, slot, change mm, gate mm)`` of the worst ray."""
        score = np.where(np.isnan(self._score), math.inf, self._score)
        n, slot = np.unravel_index(int(np.argmax(score)), score.shape)
        change = float(np.sqrt(self._sq[n, slot].sum()))
        return int(n), int(slot), change, float(self.gate_mm[n, slot])
