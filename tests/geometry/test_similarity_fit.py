"""The least-squares adjustment of the similarity transform (Eq. 8.1-8.2, §8.4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from spg.errors import ConvergenceError, DegenerateGeometry, InputError, ShapeError
from spg.geometry import similarity_fit as sim
from spg.geometry.rotation import (
    matrix_from_axis_angle,
    matrix_from_rodrigues,
    rodrigues_from_matrix,
)
from spg.geometry.similarity import ScaleMode, Similarity, similarity_closed_form
from spg.geometry.similarity_fit import SimilarityFit, fit_similarity

finite = {"allow_nan": False, "allow_infinity": False}
SIGMA = 0.3  # mm


def reference_targets(rng: np.random.Generator, n: int = 8) -> np.ndarray:
    """Reference targets on a head: within ±90 mm of the centre, scan frame (mm)."""
    return rng.uniform(-90.0, 90.0, size=(n, 3)) + np.array([250.0, 250.0, 120.0])


def truth(angle_deg: float = 130.0) -> Similarity:
    R = matrix_from_axis_angle(math.radians(angle_deg) * np.array([0.48, -0.6, 0.64]))
    return Similarity(1.004, R, np.array([-210.0, 35.0, 1700.0]), "scan", "beam")


def fit(old: np.ndarray, new: np.ndarray, **kwargs: object) -> SimilarityFit:
    return fit_similarity(old, new, source="scan", target="beam", **kwargs)  # type: ignore[arg-type]


# --- exact recovery -----------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 20.0, 130.0, 179.0])
def test_noise_free_exact_recovery(angle: float) -> None:
    rng = np.random.default_rng(1)
    old = reference_targets(rng)
    T = truth(angle)
    result = fit(old, T.apply(old))
    assert result.scale == pytest.approx(T.scale, rel=1e-12)
    np.testing.assert_allclose(result.rotation, T.rotation, atol=1e-12)
    np.testing.assert_allclose(result.translation, T.translation, rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(
        result.rodrigues, rodrigues_from_matrix(T.rotation), rtol=1e-9, atol=1e-12
    )
    assert result.sigma0 < 1e-9
    assert result.mean_discrepancy < 1e-9
    assert result.dof == 3 * 8 - 7
    assert result.iterations >= 1
    assert result.suspects == ()
    assert result.source == "scan" and result.target == "beam"


def test_a_half_turn_is_fine_but_its_rodrigues_parameters_are_infinite() -> None:
    rng = np.random.default_rng(2)
    old = reference_targets(rng)
    T = Similarity(1.0, matrix_from_axis_angle([0.0, math.pi, 0.0]), np.zeros(3), "scan", "beam")
    noisy = T.apply(old) + rng.normal(0.0, SIGMA, old.shape)
    result = fit(old, noisy)
    np.testing.assert_allclose(result.rotation, T.rotation, atol=0.01)
    # The scan may be turned through 180° relative to the beam frame: the adjustment works on a
    # correction to the provisional rotation, only the reported (a, b, c) blow up.
    assert abs(result.rodrigues[1]) > 100
    assert result.rodrigues_std[1] > 100
    assert np.all(result.translation_std < 1.0)


def test_fixed_scale() -> None:
    rng = np.random.default_rng(3)
    old = reference_targets(rng)
    T = truth()
    new = T.apply(old) + rng.normal(0.0, SIGMA, old.shape)
    free = fit(old, new)
    held = fit(old, new, scale=ScaleMode.FIXED)
    assert held.scale == 1.0
    assert held.scale_std == 0.0
    assert held.scale_mode is ScaleMode.FIXED
    assert held.dof == 3 * 8 - 6
    assert len(held.parameters) == 6
    # The data have scale 1.004: holding it at 1 fits worse (as in the thesis' Fig. 9.5).
    assert held.mean_discrepancy > free.mean_discrepancy
    other = fit(old, new, scale=ScaleMode.FIXED, fixed_scale=1.004)
    assert other.scale == 1.004
    np.testing.assert_allclose(other.rotation, free.rotation, atol=1e-12)  # rotation ⟂ scale


def test_closed_form_is_the_least_squares_estimate() -> None:
    rng = np.random.default_rng(4)
    old = reference_targets(rng)
    new = truth().apply(old) + rng.normal(0.0, SIGMA, old.shape)
    full = fit(old, new)
    fast = similarity_closed_form(old, new, source="scan", target="beam")
    assert fast.scale == pytest.approx(full.scale, rel=1e-12)
    np.testing.assert_allclose(fast.rotation, full.rotation, atol=1e-12)
    np.testing.assert_allclose(fast.translation, full.translation, atol=1e-9)
    fixed = similarity_closed_form(old, new, source="a", target="b", scale=ScaleMode.FIXED)
    assert fixed.scale == 1.0
    np.testing.assert_allclose(fixed.rotation, full.rotation, atol=1e-12)


# --- statistics ---------------------------------------------------------------------------------


def test_residuals_and_sign() -> None:
    rng = np.random.default_rng(5)
    old = reference_targets(rng)
    new = truth().apply(old) + rng.normal(0.0, SIGMA, old.shape)
    result = fit(old, new)
    np.testing.assert_allclose(result.residuals, result.apply(old) - new, atol=1e-9)
    np.testing.assert_allclose(result.residuals.sum(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(result.discrepancies, np.linalg.norm(result.residuals, axis=1))
    assert result.mean_discrepancy == pytest.approx(result.discrepancies.mean())
    vtv = float(np.sum(result.residuals**2))
    assert result.sigma0 == pytest.approx(math.sqrt(vtv / result.dof))
    bumped = new.copy()
    bumped[0, 0] += 5.0  # observed X of point 0 too large
    assert fit(old, bumped).residuals[0, 0] < -2.0  # transformed − observed


def test_sigma0_estimates_the_noise() -> None:
    rng = np.random.default_rng(6)
    old = reference_targets(rng)
    T = truth()
    s2 = [
        fit(old, T.apply(old) + rng.normal(0.0, SIGMA, old.shape)).sigma0 ** 2 for _ in range(200)
    ]
    # 200 × 17 degrees of freedom: the pooled σ̂0 is within ±1.2 % (1σ) of σ.
    assert math.sqrt(np.mean(s2)) == pytest.approx(SIGMA, rel=0.05)


def test_reported_stds_cover_the_true_errors_at_the_nominal_rate() -> None:
    """Monte Carlo over scale, Rodrigues parameters, translation and a transformed tumour."""
    rng = np.random.default_rng(7)
    old = reference_targets(rng)
    T = truth(40.0)
    abc_true = rodrigues_from_matrix(T.rotation)
    tumour = np.array([[260.0, 230.0, 110.0], [340.0, 300.0, 60.0]])  # tumour, entry (scan)
    tumour_true = T.apply(tumour)
    z_prior, z_post = [], []
    d2 = []
    for _ in range(600):
        new = T.apply(old) + rng.normal(0.0, SIGMA, old.shape)
        for a_priori, bucket in ((SIGMA, z_prior), (None, z_post)):
            r = fit(old, new, a_priori_sigma=a_priori)
            moved = r.apply_with_std(tumour)
            errors = np.concatenate(
                [
                    [(r.scale - T.scale) / r.scale_std],
                    (r.rodrigues - abc_true) / r.rodrigues_std,
                    (r.translation - T.translation) / r.translation_std,
                    ((moved.points - tumour_true) / moved.std).ravel(),
                ]
            )
            bucket.append(errors)
            if a_priori is not None:
                e = moved.points[0] - tumour_true[0]
                d2.append(e @ np.linalg.solve(moved.covariance[0], e))
    prior = np.abs(np.array(z_prior))
    post = np.abs(np.array(z_post))
    n = prior.shape[0]
    tol = 4.0 * math.sqrt(0.68 * 0.32 / n)
    for k in range(prior.shape[1]):  # every quantity on its own
        assert np.mean(prior[:, k] <= 1.0) == pytest.approx(0.6827, abs=tol), k
    assert np.mean(prior <= 1.96) == pytest.approx(0.95, abs=0.015)
    # With σ̂0 (17 dof) the standardized errors follow Student's t with 17 dof.
    assert np.mean(post <= 1.0) == pytest.approx(2 * stats.t.cdf(1.0, 17) - 1, abs=0.03)
    assert np.mean(np.array(d2) <= stats.chi2.ppf(0.95, 3)) == pytest.approx(0.95, abs=0.03)


def test_apply_with_std() -> None:
    rng = np.random.default_rng(8)
    old = reference_targets(rng)
    new = truth().apply(old) + rng.normal(0.0, SIGMA, old.shape)
    r = fit(old, new)
    pts = np.vstack([r.centroid, r.centroid + np.array([300.0, 0.0, 0.0])])
    out = r.apply_with_std(pts)
    assert out.frame == "beam"
    np.testing.assert_allclose(out.points, r.apply(pts))
    # At the centroid only the translation of the reduced systems matters: σ/√N per axis.
    np.testing.assert_allclose(out.std[0], r.sigma0 / math.sqrt(8), rtol=1e-9)
    # Far from the targets the rotation and scale errors grow the uncertainty.
    assert np.all(out.std[1] > out.std[0])
    np.testing.assert_allclose(out.std, np.sqrt(np.einsum("nii->ni", out.covariance)))
    with pytest.raises(ValueError):
        out.points[0, 0] = 1.0


# --- gross errors -------------------------------------------------------------------------------


def test_swapped_targets_are_the_prime_suspects() -> None:
    """§8.4.2: a misidentified (swapped) reference target heads the suspects list."""
    rng = np.random.default_rng(9)
    old = reference_targets(rng)
    new = truth().apply(old) + rng.normal(0.0, SIGMA, old.shape)
    ids = [f"T{k}" for k in range(8)]
    swapped = new.copy()
    swapped[[2, 5]] = swapped[[5, 2]]
    r = fit(old, swapped, ids=ids, a_priori_sigma=SIGMA)
    assert r.suspects[0].id in {"T2", "T5"}
    assert {s.id for s in r.suspects[:2]} == {"T2", "T5"}
    assert abs(r.suspects[0].w) > r.snooping.critical
    assert r.suspects[0].axis in {"X", "Y", "Z"}
    # With σ̂0 alone the two blunders inflate σ̂0 and mask each other, but they still head the
    # ranking and σ̂0 is far above the 0.3 mm of the data.
    internal = fit(old, swapped, ids=ids)
    assert internal.sigma0 > 10 * SIGMA
    assert {s.id for s in internal.ranking[:2]} == {"T2", "T5"}
    # The correct naming has no suspects.
    assert fit(old, new, ids=ids, a_priori_sigma=SIGMA).suspects == ()


def test_one_gross_error_is_found_by_the_tau_test() -> None:
    rng = np.random.default_rng(10)
    old = reference_targets(rng)
    new = truth().apply(old) + rng.normal(0.0, SIGMA, old.shape)
    new[6] += [0.0, 6.0, 0.0]  # a 6 mm centring error on one target
    r = fit(old, new)
    assert r.suspects[0].index == 6
    assert r.suspects[0].id == "6"
    assert r.suspects[0].axis == "Y"
    assert "Pope" in r.snooping.test


# --- internals held against the public definitions ---------------------------------------------


def test_inner_loop_cayley_is_thompsons_formula() -> None:
    for g in ([0.0, 0.0, 0.0], [0.1, -0.2, 0.3], [2.0, 1.0, -3.0]):
        np.testing.assert_allclose(sim._cayley(np.array(g)), matrix_from_rodrigues(g), atol=1e-15)


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(11)
    old0 = rng.normal(0.0, 50.0, (5, 3))
    R0 = matrix_from_axis_angle([0.4, 1.0, -0.3])
    x = np.array([0.05, -0.02, 0.03, 1.01, 0.5, -0.4, 0.2])
    J = sim._jacobian(x, old0, R0, True, 1.0)
    for k in range(7):
        h = np.zeros(7)
        h[k] = 1e-6
        fd = (
            sim._model(x + h, old0, R0, True, 1.0) - sim._model(x - h, old0, R0, True, 1.0)
        ) / 2e-6
        np.testing.assert_allclose(J[:, k], fd.ravel(), rtol=1e-6, atol=1e-6)
    Jf = sim._jacobian(np.delete(x, 3), old0, R0, False, 1.01)
    np.testing.assert_allclose(Jf, np.delete(J, 3, axis=1), atol=1e-12)


def test_rodrigues_composition_and_its_derivative() -> None:
    R0 = matrix_from_axis_angle([0.3, -1.1, 0.8])
    g = np.array([0.02, -0.05, 0.01])
    abc, D = sim._rodrigues_and_jacobian(g, R0)
    np.testing.assert_allclose(
        abc, rodrigues_from_matrix(matrix_from_rodrigues(g) @ R0), rtol=1e-12
    )
    for k in range(3):
        h = np.zeros(3)
        h[k] = 1e-7
        up = rodrigues_from_matrix(matrix_from_rodrigues(g + h) @ R0)
        down = rodrigues_from_matrix(matrix_from_rodrigues(g - h) @ R0)
        np.testing.assert_allclose(D[:, k], (up - down) / 2e-7, rtol=1e-6, atol=1e-8)


# --- rejections ---------------------------------------------------------------------------------


def test_too_few_or_collinear_points() -> None:
    rng = np.random.default_rng(12)
    old = reference_targets(rng, 2)
    with pytest.raises(DegenerateGeometry, match="at least 3 points"):
        fit(old, old)
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(DegenerateGeometry, match="collinear"):
        fit(line, line + 1.0)
    with pytest.raises(DegenerateGeometry, match="collinear"):
        similarity_closed_form(line, line, source="a", target="b")
    same = np.ones((4, 3))
    with pytest.raises(DegenerateGeometry):
        fit(same, same)


def test_coplanar_points_are_fine() -> None:
    rng = np.random.default_rng(13)
    old = np.column_stack([rng.uniform(-50, 50, (6, 2)), np.zeros(6)])
    T = truth()
    r = fit(old, T.apply(old))
    np.testing.assert_allclose(r.rotation, T.rotation, atol=1e-10)


@pytest.mark.parametrize(
    ("old", "new"),
    [
        (np.zeros((4, 3)), np.zeros((5, 3))),
        (np.zeros((4, 2)), np.zeros((4, 2))),
        (np.full((4, 3), np.nan), np.zeros((4, 3))),
    ],
)
def test_bad_arrays(old: np.ndarray, new: np.ndarray) -> None:
    with pytest.raises(ShapeError):
        fit(old, new)


def test_bad_options() -> None:
    rng = np.random.default_rng(14)
    old = reference_targets(rng)
    new = truth().apply(old)
    with pytest.raises(InputError, match="ids"):
        fit(old, new, ids=["a", "b"])
    with pytest.raises(InputError, match="fixed_scale"):
        fit(old, new, scale=ScaleMode.FIXED, fixed_scale=0.0)
    with pytest.raises(InputError, match="a_priori_sigma"):
        fit(old, new, a_priori_sigma=-1.0)
    with pytest.raises(InputError, match="ScaleMode"):
        fit(old, new, scale="free")


def test_no_convergence_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(15)
    old = reference_targets(rng)
    new = truth().apply(old) + rng.normal(0, SIGMA, old.shape)
    real = sim.gauss_newton

    def stalled(*args: object, **kwargs: object) -> object:
        import dataclasses

        return dataclasses.replace(real(*args, **kwargs), converged=False)  # type: ignore[arg-type]

    monkeypatch.setattr(sim, "gauss_newton", stalled)
    with pytest.raises(ConvergenceError, match="did not converge"):
        fit(old, new)
