"""Partitioned normal equations of the bundle adjustment (§2.2.1).

The unknowns split into the *camera side* (interior parameters of the cameras and exterior
orientations of the images, the single-dot part of Eq. 2.29) and the *points* (double-dot part).
The normal matrix has the structure of Fig. 2.2::

    N = [[U,  W ],      U: camera side (dense, small)
         [Wᵀ, V ]]      V: block diagonal, one 3×3 block per point

and the point blocks are reduced out (the Schur complement, Eq. 2.40, 2.44)::

    S = U − W·V⁻¹·Wᵀ,    S·ẋ = ċ − W·V⁻¹·c̈,    ẍ_i = V_i⁻¹·(c̈_i − W_iᵀ·ẋ)

Storage is per observation: the design-matrix blocks of one observation are ``(2, 3)`` for its
point and ``(2, k)`` for its image's free exterior and its camera's free interior parameters, so
memory grows linearly with the number of observations.  With ``V_i = L_i·L_iᵀ`` (Cholesky) and
``Y_i = W_i·L_i⁻ᵀ`` the reduction is ``S = U − Σ Y_i·Y_iᵀ``; it is accumulated over chunks of
points as a dense rank-update (BLAS ``syrk``), so the work is linear in the number of points and
quadratic in the number of camera-side unknowns, and the transient memory is one chunk.

Where the reduced system is sparse — each point seen by few images, each image with few unknowns
of its own, as in a BAL problem — the dense chunks are mostly zeros, and ``S`` is accumulated
from *pairs of observations of one point* instead: ``Y_o·Y_o'ᵀ`` belongs to the rows of image
``o`` and the columns of image ``o'``, so the blocks are summed per pair of images (sorted once;
one BLAS product per pair of images) and only those sums are scattered into ``S``.
:func:`reduction_plan` chooses between the two from their operation counts (``Σ nᵢ²·k²``
against ``C²·3M``); both give the same ``S`` to rounding.

Fixed point coordinates have their design-matrix columns zeroed and a unit diagonal in ``V``,
which is the same as deleting them (§2.2.1, last paragraph); fixed camera-side parameters are not
unknowns at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spg.geometry.validate import FloatArray

__all__ = [
    "NormalBlocks",
    "ReducedSolution",
    "ReductionPlan",
    "SPDFactor",
    "dense_chunk",
    "factor_spd",
    "point_chunks",
    "reduction_plan",
    "solve_reduced",
]

# Floats in one dense chunk of Y (8 MB): wide enough for BLAS to run at full speed.
_CHUNK_FLOATS = 1_000_000
# Floats of pair blocks k×k computed at once on the pair path (16 MB).
_PAIR_FLOATS = 2_000_000
# An entry of a dense BLAS syrk costs about this many times less than one of the pair path's
# small batched products with its gathers, sums and scatter (measured with one BLAS thread: about
# 8 ns against 0.5 ns on the 2-core machine, 14 camera-side columns per observation).
_PAIR_PENALTY = 16.0


@dataclass(frozen=True)
class _PairChunk:
    first: np.ndarray  # (n,) observations, sorted by (group of first, group of second)
    second: np.ndarray  # (n,)
    bounds: np.ndarray  # (g + 1,) where each group pair's run begins (and the chunk's end)
    index: np.ndarray  # (g, k, k) flat index into the padded (C + 1)² matrix


@dataclass(frozen=True)
class ReductionPlan:
    """How ``Σ Y·Yᵀ`` is accumulated for one structure of observations (see the module notes).

    Attributes
    ----------
    dense : bool
        Dense chunks with BLAS ``syrk`` (``True``) or pairs of observations (``False``).
    pairs : tuple
        Chunks of observation pairs ``o < o'`` of one point (pair path only).
    singles : tuple
        Chunks of the observations themselves, ``o = o'`` (pair path only).
    """

    dense: bool
    pairs: tuple[_PairChunk, ...] = ()
    singles: tuple[_PairChunk, ...] = ()


def _chunks(
    first: np.ndarray,
    second: np.ndarray,
    key_first: np.ndarray,
    key_second: np.ndarray,
    group_G: np.ndarray,
    n_groups: int,
    n_camera: int,
) -> tuple[_PairChunk, ...]:
    """Sort pairs by their group pair and cut them into chunks with their reduction indices."""
    key = key_first * n_groups + key_second
    order = np.argsort(key, kind="stable")
    first, second, key = first[order], second[order], key[order]
    k = group_G.shape[1]
    per = max(1, _PAIR_FLOATS // (k * k))
    out = []
    for a in range(0, len(key), per):
        kc = key[a : a + per]
        n = len(kc)
        new_group = np.r_[True, kc[1:] != kc[:-1]]
        starts = np.flatnonzero(new_group)
        ga, gb = np.divmod(kc[starts], n_groups)
        index = group_G[ga][:, :, None] * (n_camera + 1) + group_G[gb][:, None, :]
        bounds = np.r_[starts, n].astype(np.int64)
        out.append(_PairChunk(first[a : a + per], second[a : a + per], bounds, index))
    return tuple(out)


def reduction_plan(
    ptr: np.ndarray, G: np.ndarray, group: np.ndarray, n_camera: int
) -> ReductionPlan:
    """Choose and prepare the accumulation of the reduced matrix for one observation structure.

    Parameters
    ----------
    ptr : (M + 1,) ndarray of int
        Observations of point ``i`` are ``ptr[i]:ptr[i + 1]``.
    G : (N, k) ndarray of int
        Camera-side rows of each observation (``n_camera`` = not an unknown).
    group : (N,) ndarray of int
        The image of each observation: observations of one image share their rows ``G``.
    n_camera : int
        Number of camera-side unknowns ``C``.

    Returns
    -------
    ReductionPlan
    """
    counts = np.diff(ptr)
    n_obs, k = G.shape
    pair_cost = float(np.sum(counts * (counts + 1) // 2)) * k * k * _PAIR_PENALTY
    dense_cost = 0.5 * n_camera * n_camera * 3.0 * len(counts)
    if n_obs == 0 or n_camera == 0 or pair_cost >= dense_cost:
        return ReductionPlan(True)
    n_groups = int(group.max()) + 1
    group_G = np.full((n_groups, k), n_camera, dtype=np.int64)
    group_G[group] = G
    if not np.array_equal(group_G[group], G):
        raise ValueError("observations of one group must share their camera-side rows")
    point = np.repeat(np.arange(len(counts)), counts)
    obs = np.arange(n_obs)
    later = counts[point] - 1 - (obs - ptr[point])  # observations after o of the same point
    first = np.repeat(obs, later)
    offset = np.arange(len(first)) - np.repeat(np.cumsum(later) - later, later)
    second = first + 1 + offset
    pairs = _chunks(first, second, group[first], group[second], group_G, n_groups, n_camera)
    singles = _chunks(obs, obs, group, group, group_G, n_groups, n_camera)
    return ReductionPlan(False, pairs, singles)


def _pair_sum(Y: FloatArray, chunks: tuple[_PairChunk, ...], n_camera: int) -> FloatArray:
    """``Σ Y_o·Y_o'ᵀ`` over the chunks' pairs, scattered into a padded ``(C + 1)²`` matrix.

    The pairs of one group pair are contiguous: their sum is one BLAS product of the stacked
    ``(3·n, k)`` blocks, ``Fᵀ·S`` — a loop over pairs of images, not over points or observations.
    """
    size = (n_camera + 1) * (n_camera + 1)
    k = Y.shape[1]
    Yt = np.ascontiguousarray(Y.transpose(0, 2, 1))  # (N, 3, k): rows (observation, axis)
    acc = np.zeros(size)
    for ch in chunks:
        F = np.take(Yt, ch.first, axis=0).reshape(-1, k)
        S = np.take(Yt, ch.second, axis=0).reshape(-1, k)
        b = 3 * ch.bounds
        sums = np.empty((len(ch.bounds) - 1, k, k))
        for g in range(len(sums)):
            sums[g] = F[b[g] : b[g + 1]].T @ S[b[g] : b[g + 1]]
        acc += np.bincount(ch.index.ravel(), weights=sums.ravel(), minlength=size)
    return acc.reshape(n_camera + 1, n_camera + 1)


@dataclass(frozen=True)
class NormalBlocks:
    """The undamped normal-equation blocks of one linearisation.

    Attributes
    ----------
    V : (M, 3, 3) ndarray
        Point blocks (with unit diagonals for fixed coordinates).
    bp : (M, 3) ndarray
        Point part of the right-hand side ``c̈ = −Aᵀ·P·v``.
    U : (C, C) ndarray
        Camera-side block.
    bc : (C,) ndarray
        Camera-side right-hand side ``ċ``.
    W : (N, k, 3) ndarray
        Per-observation mixed blocks ``Jcᵀ·P·Jp``.
    G : (N, k) ndarray of int
        Global camera-side index of each local column (``C`` = not an unknown).
    ptr : (M + 1,) ndarray of int
        Observations of point ``i`` are ``ptr[i]:ptr[i + 1]`` (observations sorted by point).
    obs_point : (N,) ndarray of int
        Point of each observation.
    plan : ReductionPlan, optional
        How to accumulate the reduced matrix (dense chunks when not given).
    """

    V: FloatArray
    bp: FloatArray
    U: FloatArray
    bc: FloatArray
    W: FloatArray
    G: np.ndarray
    ptr: np.ndarray
    obs_point: np.ndarray
    plan: ReductionPlan | None = None

    @property
    def n_camera(self) -> int:
        """Number of camera-side unknowns."""
        return int(self.U.shape[0])


def point_chunks(n_points: int, n_camera: int) -> list[tuple[int, int]]:
    """Ranges of points whose dense ``Y`` chunk stays within the memory budget."""
    per = max(1, _CHUNK_FLOATS // (3 * (n_camera + 1)))
    return [(a, min(a + per, n_points)) for a in range(0, n_points, per)]


def dense_chunk(
    Y: FloatArray, G: np.ndarray, obs_point: np.ndarray, lo: int, hi: int, n_camera: int
) -> FloatArray:
    """Scatter per-observation ``(k, 3)`` blocks of points ``lo:hi`` into a dense array.

    Parameters
    ----------
    Y : (n, k, 3) ndarray
        Blocks of the observations of points ``lo:hi`` (contiguous, sorted by point).
    G : (n, k) ndarray of int
        Their camera-side rows (``n_camera`` = discard).
    obs_point : (n,) ndarray of int
        Their points.
    lo, hi : int
        The point range.
    n_camera : int
        Number of camera-side unknowns.

    Returns
    -------
    (n_camera, 3·(hi − lo)) ndarray
        Blocks of the same point and row are summed (the interior rows of a point's images).
    """
    ncol = 3 * (hi - lo)
    cols = 3 * (obs_point - lo)[:, None] + np.arange(3)[None, :]  # (n, 3)
    flat = G[:, :, None] * ncol + cols[:, None, :]  # (n, k, 3)
    dense: FloatArray = np.bincount(
        flat.ravel(), weights=Y.ravel(), minlength=(n_camera + 1) * ncol
    ).astype(np.float64, copy=False)
    return dense.reshape(n_camera + 1, ncol)[:n_camera]


@dataclass(frozen=True)
class SPDFactor:
    """Cholesky factor of an equilibrated symmetric positive-definite matrix.

    ``S = D·Ss·D`` with ``D = diag(d)`` and ``Ss = RᵀR``; ``condition`` is LAPACK's estimate
    (``dpocon``, 1-norm) of the condition number of ``Ss``.
    """

    R: FloatArray
    d: FloatArray
    condition: float

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``S⁻¹·rhs``."""
        from scipy.linalg import lapack  # SciPy only when a bundle is adjusted

        x, _ = lapack.dpotrs(self.R, rhs / self.d, lower=0)
        return np.asarray(x / self.d, dtype=np.float64)

    def inverse(self) -> FloatArray:
        """``S⁻¹``.

        By triangular solves on the identity rather than LAPACK's ``potri``: OpenBLAS's
        ``lauum`` inside ``potri`` stalls for up to 0.2 s on a busy machine even for a 36×36
        matrix, the solves do not.
        """
        from scipy.linalg import lapack  # SciPy only when a bundle is adjusted

        Qs, _ = lapack.dpotrs(self.R, np.eye(self.R.shape[0]), lower=0)
        Qs = 0.5 * (Qs + Qs.T)
        return np.asarray(Qs / np.outer(self.d, self.d), dtype=np.float64)


def factor_spd(S: FloatArray) -> SPDFactor:
    """Equilibrate and factor ``S``; raises :class:`SingularBlock` when it is not definite."""
    d = np.sqrt(np.diag(S))
    if not np.all(d > 0) or not np.all(np.isfinite(d)):
        raise SingularBlock("camera", np.flatnonzero(~(d > 0)))
    Ss = S / np.outer(d, d)
    from scipy.linalg import lapack  # SciPy only when a bundle is adjusted

    R, info = lapack.dpotrf(Ss, lower=0, clean=1)
    if info != 0:
        raise SingularBlock("camera", np.zeros(0, dtype=np.int64))
    rcond, _ = lapack.dpocon(R, float(np.abs(Ss).sum(axis=0).max()))
    condition = 1.0 / rcond if rcond > 0 else math.inf
    return SPDFactor(np.asarray(R, dtype=np.float64), d, condition)


@dataclass(frozen=True)
class ReducedSolution:
    """One solution of the (damped) partitioned normal equations.

    Attributes
    ----------
    dc : (C,) ndarray
        Camera-side corrections ẋ.
    dp : (M, 3) ndarray
        Point corrections ẍ.
    Linv : (M, 3, 3) ndarray
        Inverse Cholesky factors of the (damped) point blocks, ``V_i⁻¹ = Linv_iᵀ·Linv_i``.
    Y : (N, k, 3) ndarray
        Per-observation ``W_o·L_i⁻ᵀ``.
    S : (C, C) ndarray
        The reduced camera-side matrix (Eq. 2.40 before inversion), damped as solved.
    factor : SPDFactor or None
        Its Cholesky factor (``None`` without camera-side unknowns).
    """

    dc: FloatArray
    dp: FloatArray
    Linv: FloatArray
    Y: FloatArray
    S: FloatArray
    factor: SPDFactor | None


class SingularBlock(Exception):
    """A point block or the reduced matrix is not positive definite (carries the culprits)."""

    def __init__(self, kind: str, which: np.ndarray) -> None:
        super().__init__(kind)
        self.kind = kind
        self.which = which


def _block_cholesky_inverse(V: FloatArray) -> FloatArray:
    """Batched ``L⁻¹`` of ``V_i = L_i·L_iᵀ``; raises :class:`SingularBlock` naming the points."""
    d = np.sqrt(np.einsum("mii->mi", V))
    with np.errstate(divide="ignore", invalid="ignore"):
        Vs = V / (d[:, :, None] * d[:, None, :])
    ok = np.all(np.isfinite(Vs), axis=(1, 2)) & np.all(d > 0, axis=1)
    if ok.all():
        ev = np.linalg.eigvalsh(Vs)
        ok = ev[:, 0] > 1e-12
    if not ok.all():
        raise SingularBlock("point", np.flatnonzero(~ok))
    Ls = np.linalg.cholesky(Vs)
    Lsinv = np.linalg.inv(Ls)
    # V = D·Vs·D, so L = D·Ls and L⁻¹ = Ls⁻¹·D⁻¹.
    return np.asarray(Lsinv / d[:, None, :], dtype=np.float64)


def solve_reduced(blocks: NormalBlocks, lam: float) -> ReducedSolution:
    """Solve the partitioned normal equations with Marquardt damping ``λ·diag(N)``.

    Parameters
    ----------
    blocks : NormalBlocks
    lam : float
        Damping factor (0 for Gauss-Newton).

    Returns
    -------
    ReducedSolution

    Raises
    ------
    SingularBlock
        When a point block or the reduced matrix is not positive definite.
    """
    V = blocks.V
    if lam > 0.0:
        V = V + lam * np.einsum("mij,ij->mij", V, np.eye(3))
    Linv = _block_cholesky_inverse(V)
    pt = blocks.obs_point
    Y = np.matmul(blocks.W, Linv[pt].transpose(0, 2, 1))  # W_o·L⁻ᵀ
    z = np.einsum("mij,mj->mi", Linv, blocks.bp)  # L⁻¹·c̈
    C = blocks.n_camera
    if C == 0:
        dp = np.einsum("mji,mj->mi", Linv, z)
        return ReducedSolution(np.zeros(0), dp, Linv, Y, np.zeros((0, 0)), None)
    S = blocks.U.copy()
    if lam > 0.0:
        S[np.diag_indices(C)] *= 1.0 + lam
    rhs = blocks.bc.copy()
    plan = blocks.plan
    if plan is not None and not plan.dense:
        A = _pair_sum(Y, plan.pairs, C)
        D = _pair_sum(Y, plan.singles, C)
        S -= (D + A + A.T)[:C, :C]
        g = np.einsum("nkj,nj->nk", Y, z[pt])
        rhs -= np.bincount(blocks.G.ravel(), weights=g.ravel(), minlength=C + 1)[:C]
    else:
        from scipy.linalg.blas import dsyrk  # SciPy only when a bundle is adjusted

        upper = np.zeros((C, C), order="F")
        for lo, hi in point_chunks(V.shape[0], C):
            a, b = blocks.ptr[lo], blocks.ptr[hi]
            Yd = dense_chunk(Y[a:b], blocks.G[a:b], pt[a:b], lo, hi, C)
            upper = dsyrk(1.0, Yd, beta=1.0, c=upper, overwrite_c=True)
            rhs -= Yd @ z[lo:hi].ravel()
        upper = np.triu(upper)
        S -= upper + np.triu(upper, 1).T
    factor = factor_spd(S)
    dc = factor.solve(rhs)
    dc_pad = np.append(dc, 0.0)
    t = np.einsum("nkj,nk->nj", Y, dc_pad[blocks.G])
    T = np.add.reduceat(t, blocks.ptr[:-1], axis=0)
    dp = np.einsum("mji,mj->mi", Linv, z - T)  # Eq. 2.44 with the damped blocks
    return ReducedSolution(dc, dp, Linv, Y, S, factor)
