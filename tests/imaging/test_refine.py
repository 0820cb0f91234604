"""Least-squares Gaussian refinement and the Cramér-Rao bound."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

from spg.errors import InputError, ShapeError
from spg.imaging.refine import NoiseModel, cramer_rao_bound, refine_gaussian
from spg.imaging.threshold import Polarity


def integrated_gaussian(shape, centre, sigma, volume, background):
    def axis(n, c, s):
        j = np.arange(n)
        return ndtr((j + 0.5 - c) / s) - ndtr((j - 0.5 - c) / s)

    gy = axis(shape[0], centre[1], sigma[1])
    gx = axis(shape[0] if len(shape) == 1 else shape[1], centre[0], sigma[0])
    return background + volume * gy[:, None] * gx[None, :]


def test_noise_free_gaussian_is_recovered_exactly() -> None:
    mu = integrated_gaussian((21, 23), (11.37, 9.81), (1.1, 1.6), 2500.0, 12.0)
    image = np.rint(mu).astype(np.uint8)
    fit = refine_gaussian(image, [[11.0, 10.0]], 6)
    assert fit.accepted[0]
    np.testing.assert_allclose(fit.xy[0], [11.37, 9.81], atol=0.01)
    np.testing.assert_allclose(fit.sigma[0], [1.1, 1.6], atol=0.02)
    np.testing.assert_allclose(fit.background[0], 12.0, atol=0.3)


def test_noisy_fit_scatter_is_near_the_bound() -> None:
    rng = np.random.default_rng(8)
    noise = NoiseModel(e_per_dn=20.0, read_noise_dn=1.0, black_level_dn=5.0)
    truth = np.array([10.3, 10.6])
    mu = integrated_gaussian((21, 21), truth, (1.0, 1.0), 1500.0, 25.0)
    errors = []
    for _ in range(120):
        image = np.clip(np.rint(mu + rng.normal(0, np.sqrt(noise.variance(mu)))), 0, 255)
        fit = refine_gaussian(image.astype(np.uint8), [[10.0, 11.0]], 6, noise=noise)
        assert fit.accepted[0]
        errors.append(fit.xy[0] - truth)
    rmse = np.sqrt(np.mean(np.square(errors), axis=0))
    # The bound for this model, from its analytic Jacobian (6 parameters).
    eps = 1e-4
    cols = []
    for i in range(6):
        p = np.array([*truth, 1.0, 1.0, 1500.0, 25.0])
        hi, lo = p.copy(), p.copy()
        hi[i] += eps
        lo[i] -= eps
        f = lambda q: integrated_gaussian((21, 21), q[:2], q[2:4], q[4], q[5]).ravel()  # noqa: E731
        cols.append((f(hi) - f(lo)) / (2 * eps))
    bound = cramer_rao_bound(np.column_stack(cols), noise.variance(mu.ravel()))[:2]
    assert np.all(rmse < 1.35 * bound) and np.all(rmse > 0.7 * bound)


def test_dark_targets_and_saturated_pixels() -> None:
    mu = integrated_gaussian((15, 15), (7.2, 6.8), (1.0, 1.0), 1200.0, 20.0)
    image = np.clip(np.rint(mu), 0, 255).astype(np.uint8)
    dark = refine_gaussian(255 - image, [[7, 7]], 5, polarity=Polarity.DARK)
    bright = refine_gaussian(image, [[7, 7]], 5)
    np.testing.assert_allclose(dark.xy, bright.xy, atol=1e-6)
    np.testing.assert_allclose(dark.background, 255 - bright.background, atol=1e-6)
    hot = np.clip(np.rint(integrated_gaussian((15, 15), (7.2, 6.8), (1.2, 1.2), 4000, 20)), 0, 255)
    assert (hot == 255).sum() > 3
    fit = refine_gaussian(hot.astype(np.uint8), [[7, 7]], 5, noise=NoiseModel(30.0, 1.0))
    assert fit.accepted[0]
    np.testing.assert_allclose(fit.xy[0], [7.2, 6.8], atol=0.03)


def test_a_window_with_no_spot_is_not_accepted_and_keeps_its_start() -> None:
    flat = np.full((20, 20), 30, np.uint8)
    fit = refine_gaussian(flat, [[9.6, 10.2]], 4)
    assert not fit.accepted[0]
    np.testing.assert_array_equal(fit.xy[0], [9.6, 10.2])
    assert np.all(np.isnan(fit.sigma[0]))


def test_refine_arguments_are_checked() -> None:
    image = np.zeros((20, 20), np.uint8)
    with pytest.raises(ShapeError):
        refine_gaussian(image, [1, 2], 3)
    with pytest.raises(InputError, match="half_sizes"):
        refine_gaussian(image, [[5, 5]], 1)
    with pytest.raises(InputError, match=r"centres\[0\]"):
        refine_gaussian(image, [[25, 5]], 3)
    with pytest.raises(InputError, match="e_per_dn"):
        NoiseModel(0.0, 1.0)
    with pytest.raises(InputError, match="read_noise_dn"):
        NoiseModel(1.0, -1.0)
    empty = refine_gaussian(image, np.zeros((0, 2)), 3)
    assert empty.xy.shape == (0, 2)


def test_cramer_rao_bound_of_a_linear_model() -> None:
    # μᵢ = θ·xᵢ with variance σ²: the bound is σ / √Σx².
    x = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(cramer_rao_bound(x[:, None], np.full(4, 0.25)), [0.5 / np.sqrt(30)])
    with pytest.raises(InputError, match="singular"):
        cramer_rao_bound(np.column_stack([x, 2 * x]), np.ones(4))
    with pytest.raises(InputError, match="positive"):
        cramer_rao_bound(x[:, None], np.zeros(4))
    with pytest.raises(ShapeError):
        cramer_rao_bound(x, np.ones(4))
