"""Optional least-squares refinement of target centres (beyond the thesis' §4.3.1).

The thesis centres by the weighted centre of gravity.  For the best precision this module fits,
in a window around that centre, an axis-aligned Gaussian integrated over each pixel's area::

    μ(col, row) = b + A · Gx(col) · Gy(row),
    Gx(col) = Φ((col + ½ − x0)/σx) − Φ((col − ½ − x0)/σx)           (Φ: normal CDF)

with six unknowns (x0, y0, σx, σy, A, b) by Levenberg-Marquardt, for all K targets at once
(batched normal equations, no per-target Python loop).  With a :class:`NoiseModel` the fit is
weighted by the inverse variance of each pixel under the current model (photon noise + read
noise + quantisation), which makes it the maximum-likelihood estimate to first order, and
saturated pixels are left out.  A fit that does not converge, lands more than ``max_shift``
pixels from its start, or finds no spot standing 3 σ above the noise is not used: the target
keeps its centre of gravity and is reported as not refined.

:func:`cramer_rao_bound` gives the lower bound on the standard deviation of any unbiased
estimate from the Fisher information ``F = Jᵀ·diag(1/σ²)·J`` (the benchmark prints it beside
the measured scatter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from spg.errors import InputError, ShapeError
from spg.imaging._checks import GreyImage, as_grey
from spg.imaging.methods import RefineMethod
from spg.imaging.threshold import Polarity

__all__ = ["GaussianFit", "NoiseModel", "RefineMethod", "cramer_rao_bound", "refine_gaussian"]

FloatArray = NDArray[np.float64]
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


@dataclass(frozen=True)
class NoiseModel:
    """Pixel noise in grey levels: ``σ² = read² + max(μ − black, 0)/gain + 1/12``.

    Parameters
    ----------
    e_per_dn : float
        Conversion gain, electrons per grey level (photon noise in DN² is signal/gain).
    read_noise_dn : float
        Read noise, grey levels (1 σ).
    black_level_dn : float
        Grey level of zero signal.
    """

    e_per_dn: float
    read_noise_dn: float
    black_level_dn: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.e_per_dn) or self.e_per_dn <= 0:
            raise InputError(f"must be positive, got {self.e_per_dn}", field="e_per_dn")
        if not math.isfinite(self.read_noise_dn) or self.read_noise_dn < 0:
            raise InputError(f"must be ≥ 0, got {self.read_noise_dn}", field="read_noise_dn")
        if not math.isfinite(self.black_level_dn):
            raise InputError("must be finite", field="black_level_dn")

    def variance(self, mean_dn: FloatArray) -> FloatArray:
        """Variance (DN²) of a pixel whose expected grey value is ``mean_dn``."""
        signal = np.maximum(mean_dn - self.black_level_dn, 0.0)
        return self.read_noise_dn**2 + signal / self.e_per_dn + 1.0 / 12.0


@dataclass(frozen=True)
class GaussianFit:
    """Result of :func:`refine_gaussian` for K targets.

    Attributes
    ----------
    xy : (K, 2) float64
        Refined centres (column, row) where ``accepted``, else the starting centres.
    sigma : (K, 2) float64
        Fitted ``(σx, σy)``, pixels (NaN where not accepted).
    amplitude, background : (K,) float64
        Fitted volume A (grey levels × pixels) and background b (grey levels).
    accepted : (K,) bool
        Whether the fit converged and passed the checks.
    iterations : (K,) int64
    rms : (K,) float64
        Root-mean-square residual of the fit, grey levels (weighted residual if a noise model
        was given: then ≈ 1 for a correct model).
    """

    xy: FloatArray
    sigma: FloatArray
    amplitude: FloatArray
    background: FloatArray
    accepted: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    rms: FloatArray


def _axis_terms(
    coords: FloatArray, centre: FloatArray, sigma: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Pixel-integrated Gaussian along one axis and its derivatives, each ``(K, n)``."""
    s = sigma[:, None]
    up = (coords + 0.5 - centre[:, None]) / s
    um = (coords - 0.5 - centre[:, None]) / s
    g = ndtr(up) - ndtr(um)
    pp = np.exp(-0.5 * up * up) * _INV_SQRT_2PI
    pm = np.exp(-0.5 * um * um) * _INV_SQRT_2PI
    d_centre = (pm - pp) / s
    d_sigma = (um * pm - up * pp) / s
    return g, d_centre, d_sigma


def _model(p: FloatArray, cols: FloatArray, rows: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Model ``(K, h, w)`` and Jacobian ``(K, h, w, 6)`` for parameters ``p`` ``(K, 6)``."""
    gx, dgx, dsx = _axis_terms(cols, p[:, 0], p[:, 2])
    gy, dgy, dsy = _axis_terms(rows, p[:, 1], p[:, 3])
    a = p[:, 4][:, None, None]
    shape = p.shape[0], rows.shape[1], cols.shape[1]
    outer = gy[:, :, None] * gx[:, None, :]
    mu = p[:, 5][:, None, None] + a * outer
    jac = np.empty((*shape, 6))
    jac[..., 0] = a * gy[:, :, None] * dgx[:, None, :]
    jac[..., 1] = a * dgy[:, :, None] * gx[:, None, :]
    jac[..., 2] = a * gy[:, :, None] * dsx[:, None, :]
    jac[..., 3] = a * dsy[:, :, None] * gx[:, None, :]
    jac[..., 4] = outer
    jac[..., 5] = 1.0
    return mu, jac


def refine_gaussian(
    image: GreyImage,
    centres: ArrayLike,
    half_sizes: ArrayLike,
    *,
    noise: NoiseModel | None = None,
    polarity: Polarity = Polarity.BRIGHT,
    max_iter: int = 30,
    max_shift: float = 1.5,
) -> GaussianFit:
    """Fit a pixel-integrated Gaussian around each starting centre (see the module notes).

    Parameters
    ----------
    image : (H, W) uint8
    centres : (K, 2) array_like
        Starting centres (column, row), e.g. the weighted centres of gravity.
    half_sizes : int, (2,) or (K, 2)
        Half window sizes ``(half_width, half_height)``, whole pixels, ≥ 2; the window should
        hold the whole target and a ring of background.
    noise : NoiseModel, optional
        Weights the fit by inverse variance and leaves out saturated pixels.
    polarity : Polarity
        Dark targets are fitted on the inverted image.
    max_iter : int
        Levenberg-Marquardt iterations.
    max_shift : float
        A fit ending further than this from its start (pixels) is not accepted.
    """
    grey = as_grey(image)
    c = np.asarray(centres, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or not np.all(np.isfinite(c)):
        raise ShapeError(f"centres must be a finite (K, 2) array, got shape {c.shape}")
    k = c.shape[0]
    hs_raw = np.broadcast_to(np.asarray(half_sizes), (k, 2)) if k else np.zeros((0, 2))
    if hs_raw.size and (not np.all(hs_raw == np.round(hs_raw)) or np.any(hs_raw < 2)):
        raise InputError("must be whole pixels ≥ 2", field="half_sizes")
    hs: NDArray[np.int64] = np.asarray(hs_raw, dtype=np.int64)
    empty = np.zeros((k, 2))
    if k == 0:
        z = np.zeros(0)
        return GaussianFit(empty, empty, z, z, np.zeros(0, bool), np.zeros(0, np.int64), z)
    h_img, w_img = grey.shape
    outside = (
        (c[:, 0] < -0.5) | (c[:, 0] > w_img - 0.5) | (c[:, 1] < -0.5) | (c[:, 1] > h_img - 0.5)
    )
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        raise InputError(
            f"({c[i, 0]:.2f}, {c[i, 1]:.2f}) lies outside the image", field=f"centres[{i}]"
        )
    oriented = grey if polarity is Polarity.BRIGHT else 255 - grey
    hw, hh = int(hs[:, 0].max()), int(hs[:, 1].max())
    centre_px = np.rint(c).astype(np.int64)
    cols_i = centre_px[:, 0:1] + np.arange(-hw, hw + 1)
    rows_i = centre_px[:, 1:2] + np.arange(-hh, hh + 1)
    ok_c = (np.abs(cols_i - centre_px[:, 0:1]) <= hs[:, 0:1]) & (cols_i >= 0) & (cols_i < w_img)
    ok_r = (np.abs(rows_i - centre_px[:, 1:2]) <= hs[:, 1:2]) & (rows_i >= 0) & (rows_i < h_img)
    vals = oriented[
        np.clip(rows_i, 0, h_img - 1)[:, :, None], np.clip(cols_i, 0, w_img - 1)[:, None, :]
    ].astype(np.float64)
    mask = (ok_r[:, :, None] & ok_c[:, None, :]).astype(np.float64)
    if noise is not None:
        mask *= vals < 255  # saturated pixels carry no shape information
    cols, rows = cols_i.astype(np.float64), rows_i.astype(np.float64)

    p = _initial(vals, mask, cols, rows, c, hs)
    lam = np.full(k, 1e-3)
    active = np.ones(k, dtype=bool)
    iterations = np.zeros(k, dtype=np.int64)
    mu, jac = _model(p, cols, rows)
    weights = _weights(mu, mask, noise)
    cost = np.einsum("khw,khw->k", weights, (vals - mu) ** 2)
    eye = np.eye(6)
    for _ in range(max_iter):
        if not active.any():
            break
        iterations += active
        r = vals - mu
        jw = jac * weights[..., None]
        normal = np.einsum("khwi,khwj->kij", jw, jac)
        grad = np.einsum("khwi,khw->ki", jw, r)
        damp = normal + lam[:, None, None] * (normal * eye)
        damp += 1e-12 * eye
        try:
            step = np.linalg.solve(damp, grad[..., None])[..., 0]
        except np.linalg.LinAlgError:  # some window determines no shape: solve one by one
            step = np.stack(
                [np.linalg.lstsq(a, g, rcond=None)[0] for a, g in zip(damp, grad, strict=True)]
            )
        step[~active] = 0.0
        trial = p + step
        valid = (trial[:, 2] > 0.05) & (trial[:, 3] > 0.05) & np.all(np.isfinite(trial), axis=1)
        trial[~valid] = p[~valid]
        mu_t, jac_t = _model(trial, cols, rows)
        cost_t = np.einsum("khw,khw->k", weights, (vals - mu_t) ** 2)
        better = valid & (cost_t <= cost) & active
        p[better] = trial[better]
        mu[better] = mu_t[better]
        jac[better] = jac_t[better]
        lam = np.where(better, lam / 3.0, lam * 4.0)
        small = np.max(np.abs(step[:, :2]), axis=1) < 1e-5
        stalled = lam > 1e8
        if noise is not None:
            weights[better] = _weights(mu[better], mask[better], noise)
        cost = np.einsum("khw,khw->k", weights, (vals - mu) ** 2)
        active &= ~((better & small) | stalled)
    converged = ~active
    n_used = mask.sum(axis=(1, 2))
    rms = np.sqrt(cost / np.maximum(n_used - 6, 1))
    shift = np.hypot(p[:, 0] - c[:, 0], p[:, 1] - c[:, 1])
    # The spot must stand out of the noise: peak height at least 3 σ (and 1 grey level).
    height = np.max(mu - p[:, 5][:, None, None], axis=(1, 2))
    if noise is None:
        sigma_noise = rms
    else:
        sigma_noise = np.sqrt(noise.variance(p[:, 5]))
    significant = (height >= 1.0) & (height >= 3.0 * sigma_noise)
    accepted = (
        significant
        & converged
        & np.all(np.isfinite(p), axis=1)
        & (shift <= max_shift)
        & (p[:, 2] > 0.1)
        & (p[:, 3] > 0.1)
        & (p[:, 2] < 2 * hs[:, 0])
        & (p[:, 3] < 2 * hs[:, 1])
        & (p[:, 4] > 0)
    )
    xy = np.where(accepted[:, None], p[:, :2], c)
    sigma = np.where(accepted[:, None], p[:, 2:4], np.nan)
    amp = np.where(accepted, p[:, 4], np.nan)
    background = p[:, 5] if polarity is Polarity.BRIGHT else 255 - p[:, 5]
    background = np.where(accepted, background, np.nan)
    return GaussianFit(xy, sigma, amp, background, accepted, iterations, rms)


def _weights(mu: FloatArray, mask: FloatArray, noise: NoiseModel | None) -> FloatArray:
    if noise is None:
        return mask.copy()
    return mask / noise.variance(mu)


def _initial(
    vals: FloatArray,
    mask: FloatArray,
    cols: FloatArray,
    rows: FloatArray,
    centres: FloatArray,
    hs: NDArray[np.int64],
) -> FloatArray:
    """Starting parameters from the window's moments."""
    k = vals.shape[0]
    p = np.empty((k, 6))
    background = np.zeros(k)
    usable = mask.reshape(k, -1).any(axis=1)
    if usable.any():
        masked = np.where(mask[usable] > 0, vals[usable], np.nan).reshape(int(usable.sum()), -1)
        background[usable] = np.nanpercentile(masked, 20, axis=1)
    w = np.maximum(vals - background[:, None, None], 0.0) * (mask > 0)
    s = np.maximum(w.sum(axis=(1, 2)), 1e-9)
    dx = cols - centres[:, 0:1]
    dy = rows - centres[:, 1:2]
    var_x = np.einsum("kj,kj->k", w.sum(axis=1), dx * dx) / s - 1.0 / 12.0
    var_y = np.einsum("ki,ki->k", w.sum(axis=2), dy * dy) / s - 1.0 / 12.0
    p[:, 0:2] = centres
    p[:, 2] = np.clip(np.sqrt(np.maximum(var_x, 0.0)), 0.4, np.maximum(hs[:, 0], 1))
    p[:, 3] = np.clip(np.sqrt(np.maximum(var_y, 0.0)), 0.4, np.maximum(hs[:, 1], 1))
    p[:, 4] = np.maximum(s, 1.0)
    p[:, 5] = background
    return p


def cramer_rao_bound(jacobian: ArrayLike, variance: ArrayLike) -> FloatArray:
    """Cramér-Rao lower bound on the standard deviations of p parameters, ``(p,)``.

    Parameters
    ----------
    jacobian : (n, p) array_like
        ∂μᵢ/∂θⱼ of the expected pixel values with respect to the parameters (nuisance
        parameters such as brightness and background included, so the bound accounts for them).
    variance : (n,) array_like
        Variance of each pixel.

    Raises
    ------
    InputError
        When the Fisher information is singular (a parameter the pixels do not determine).
    """
    j = np.asarray(jacobian, dtype=np.float64)
    v = np.asarray(variance, dtype=np.float64)
    if j.ndim != 2 or v.shape != (j.shape[0],):
        raise ShapeError(f"need jacobian (n, p) and variance (n,), got {j.shape}, {v.shape}")
    if np.any(v <= 0) or not np.all(np.isfinite(v)):
        raise InputError("variances must be positive and finite", field="variance")
    fisher = j.T @ (j / v[:, None])
    try:
        cov = np.linalg.inv(fisher)
    except np.linalg.LinAlgError:
        raise InputError("the Fisher information is singular", field="jacobian") from None
    diag = np.diag(cov)
    if np.any(diag <= 0) or not np.all(np.isfinite(diag)):
        raise InputError("the Fisher information is singular", field="jacobian")
    return np.sqrt(diag)
