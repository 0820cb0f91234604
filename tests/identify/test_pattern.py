"""Naming 3-D points by the plan's pattern of distances, confirmed by a similarity (§8.4.2)."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import DegenerateGeometry, InputError, ShapeError
from spg.geometry.rotation import matrix_from_axis_angle
from spg.identify.matching import MatchSettings, match_targets
from spg.identify.pattern import (
    NamingFit,
    PatternSettings,
    check_naming,
    name_by_pattern,
)

from .scenes import build_scene, head_targets


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    axis = rng.normal(size=3)
    return matrix_from_axis_angle(axis / np.linalg.norm(axis) * rng.uniform(0.2, 3.0))


def _plan_of(
    beam: np.ndarray, rng: np.random.Generator, noise_mm: float = 0.5, scale: float = 1.006
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Scan coordinates of beam-frame targets: a random similarity plus CT noise."""
    R = _random_rotation(rng)
    t = rng.uniform(-300, 300, size=3)
    # beam = t + s·R·scan  ⇒  scan = Rᵀ(beam − t)/s
    scan = (beam - t) @ R / scale + rng.normal(scale=noise_mm, size=beam.shape)
    return scan, R, scale, t


IDS = [f"R{k}" for k in range(1, 9)]


@pytest.mark.parametrize("seed", range(6))
def test_names_a_scrambled_point_set(seed: int) -> None:
    rng = np.random.default_rng(seed)
    beam = head_targets(rng, 8)
    scan, R, s, t = _plan_of(beam, rng)
    order = rng.permutation(8)
    measured = beam[order] + rng.normal(scale=0.15, size=(8, 3))
    result = name_by_pattern(measured, IDS, scan)
    assert result.ok, result.reason
    assert result.names() == {p: IDS[order[p]] for p in range(8)}
    assert result.unmatched_points == () and result.missing_targets == ()
    assert result.fit is not None
    np.testing.assert_allclose(result.fit.rotation, R, atol=0.02)
    assert result.fit.scale == pytest.approx(s, abs=0.005)
    np.testing.assert_allclose(result.fit.translation, t, atol=3.0)
    assert result.fit.rms_mm < 1.5
    assert result.distance_rms_mm < 1.5
    assert result.fit.residuals_mm.shape == (8, 3)
    assert result.checked() is result


def test_hidden_targets_and_extra_points() -> None:
    rng = np.random.default_rng(42)
    beam = head_targets(rng, 8)
    scan, *_ = _plan_of(beam, rng, noise_mm=0.8)
    seen = [0, 2, 3, 4, 6, 7]  # R2 and R6 hidden
    extra = np.array([[150.0, 40.0, -20.0], [10.0, -140.0, 35.0]])  # phantoms
    measured = np.vstack([beam[seen], extra]) + rng.normal(scale=0.15, size=(8, 3))
    result = name_by_pattern(measured, IDS, scan)
    assert result.ok, result.reason
    assert result.names() == {p: IDS[k] for p, k in enumerate(seen)}
    assert result.missing_targets == ("R2", "R6")
    assert result.unmatched_points == (6, 7)


def test_a_swapped_id_plan_names_after_the_plan_and_catches_the_old_names() -> None:
    rng = np.random.default_rng(5)
    beam = head_targets(rng, 7)
    scan, *_ = _plan_of(beam, rng)
    ids = IDS[:7]
    swapped = ids.copy()
    swapped[1], swapped[4] = swapped[4], swapped[1]  # the plan file has R2 and R5 swapped
    result = name_by_pattern(beam, swapped, scan)
    assert result.ok
    assert result.names()[1] == "R5" and result.names()[4] == "R2"
    # the operator's (physical) names checked against the swapped plan: caught by residuals
    check = check_naming(beam, ids, swapped, scan)
    assert not check.ok
    assert "misidentification" in check.reason and "residual" in check.reason
    assert check.fit is not None and check.fit.max_residual_mm > 10
    with pytest.raises(DegenerateGeometry, match="naming failed"):
        check.checked()
    # and against the right plan the same names pass
    assert check_naming(beam, ids, ids, scan).ok


def test_a_symmetric_pattern_is_reported_ambiguous() -> None:
    """A square with a point above its centre: every 90° turn fits equally well."""
    square = np.array([[50.0, 0, 0], [0, 50.0, 0], [-50.0, 0, 0], [0, -50.0, 0], [0, 0, 60.0]])
    rng = np.random.default_rng(9)
    scan, *_ = _plan_of(square, rng, noise_mm=0.3)
    measured = square + rng.normal(scale=0.15, size=square.shape)
    result = name_by_pattern(measured, IDS[:5], scan)
    assert not result.ok
    assert "ambiguous" in result.reason
    assert result.alternative is not None and result.alternative != result.pairs
    assert result.alternative_rms_mm < 2.0
    with pytest.raises(DegenerateGeometry, match="ambiguous"):
        result.checked()


def test_a_mirror_symmetric_pattern_is_named_by_the_proper_rotation() -> None:
    """Left/right temples and cheeks: mirror images share the distance matrix, but a mirror is
    no rotation, so the similarity fit tells the two namings apart."""
    head = np.array(
        [
            [0.0, 95.0, 10.0],  # nose bridge
            [-70.0, 40.0, 45.0],  # left temple
            [70.0, 40.0, 45.0],  # right temple
            [-55.0, 60.0, -30.0],  # left cheek
            [55.0, 60.0, -30.0],  # right cheek
            [0.0, 10.0, 95.0],  # crown
        ]
    )
    rng = np.random.default_rng(2)
    scan, *_ = _plan_of(head, rng, noise_mm=0.5)
    measured = head + rng.normal(scale=0.15, size=head.shape)
    result = name_by_pattern(measured, IDS[:6], scan)
    assert result.ok, result.reason
    assert result.names() == {k: IDS[k] for k in range(6)}


def test_noise_beyond_the_tolerances_gives_no_naming() -> None:
    rng = np.random.default_rng(3)
    beam = head_targets(rng, 6)
    scan, *_ = _plan_of(beam, rng)
    junk = rng.uniform(-100, 100, size=(6, 3))
    result = name_by_pattern(junk, IDS[:6], scan)
    assert not result.ok and result.pairs == () and result.fit is None
    assert "no assignment" in result.reason
    assert np.isnan(result.distance_rms_mm)


def test_a_scale_outside_the_tolerance_is_refused() -> None:
    rng = np.random.default_rng(4)
    beam = head_targets(rng, 6)
    scan, *_ = _plan_of(beam, rng, noise_mm=0.0, scale=1.05)
    assert not name_by_pattern(beam, IDS[:6], scan).ok
    loose = PatternSettings(scale_tolerance=0.1, distance_tolerance_mm=12.0)
    assert name_by_pattern(beam, IDS[:6], scan, loose).ok
    check = check_naming(beam, IDS[:6], IDS[:6], scan)
    assert not check.ok and "scale" in check.reason


def test_too_few_points_or_targets() -> None:
    rng = np.random.default_rng(6)
    beam = head_targets(rng, 6)
    scan, *_ = _plan_of(beam, rng)
    r = name_by_pattern(beam[:3], IDS[:6], scan)
    assert not r.ok and "at least 4" in r.reason
    three = name_by_pattern(beam[:3], IDS[:6], scan, PatternSettings(min_matches=3))
    assert three.ok and three.names() == {0: "R1", 1: "R2", 2: "R3"}
    assert three.alternative is not None and three.alternative_rms_mm > 2 * three.fit.rms_mm


def test_a_search_that_grows_too_large_gives_up() -> None:
    rng = np.random.default_rng(8)
    beam = head_targets(rng, 8)
    scan, *_ = _plan_of(beam, rng)
    r = name_by_pattern(beam, IDS, scan, PatternSettings(max_nodes=10))
    assert not r.ok and "exceeded 10 nodes" in r.reason


def test_end_to_end_from_three_images() -> None:
    """Images → matching (§4.3.2) → pattern naming → beam_from_scan."""
    scene = build_scene(21, n_targets=7, spurious=2, hidden={1: [3]})
    matched = match_targets(
        scene.cameras,
        scene.image_mm,
        MatchSettings(volume_centre_mm=(0.0, 0.0, 0.0), volume_radius_mm=150.0),
    )
    rng = np.random.default_rng(21)
    scan, *_ = _plan_of(scene.targets, rng, noise_mm=0.5)
    ids = IDS[:7]
    result = name_by_pattern(matched.xyz, ids, scan)
    assert result.ok, result.reason
    for p, name in result.names().items():
        truth = {
            int(scene.truth[c][d])
            for c, d in enumerate(matched.points[p].detections)
            if d is not None
        }
        assert truth == {ids.index(name)}


def test_naming_fit_recovers_a_known_transform() -> None:
    rng = np.random.default_rng(1)
    scan = rng.uniform(-80, 80, size=(6, 3))
    R = _random_rotation(rng)
    t = np.array([10.0, -20.0, 300.0])
    beam = t + 0.98 * scan @ R.T
    fit = NamingFit.of(scan, beam)
    np.testing.assert_allclose(fit.rotation, R, atol=1e-12)
    np.testing.assert_allclose(fit.translation, t, atol=1e-9)
    assert fit.scale == pytest.approx(0.98)
    assert fit.rms_mm < 1e-9 and fit.max_residual_mm < 1e-9
    np.testing.assert_allclose(fit.apply(scan), beam, atol=1e-9)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    assert not fit.rotation.flags.writeable


def test_naming_fit_never_returns_a_reflection() -> None:
    rng = np.random.default_rng(2)
    scan = rng.uniform(-80, 80, size=(6, 3))
    mirrored = scan * np.array([-1.0, 1.0, 1.0])
    fit = NamingFit.of(scan, mirrored)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    assert fit.max_residual_mm > 10


def test_naming_fit_rejects_degenerate_input() -> None:
    line = np.outer(np.arange(4.0), [1.0, 2.0, 3.0])
    with pytest.raises(DegenerateGeometry, match="collinear"):
        NamingFit.of(line, line)
    with pytest.raises(InputError, match="≥ 3"):
        NamingFit.of(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="beam points"):
        NamingFit.of(np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(ShapeError):
        NamingFit.of(np.zeros((3, 2)), np.zeros((3, 2)))


def test_sigma0_of_the_fit() -> None:
    rng = np.random.default_rng(3)
    scan = rng.uniform(-80, 80, size=(8, 3))
    beam = scan + rng.normal(scale=0.5, size=scan.shape)
    fit = NamingFit.of(scan, beam)
    assert 0.2 < fit.sigma0_mm < 1.0


def test_bad_input_is_rejected() -> None:
    pts = np.zeros((4, 3))
    with pytest.raises(InputError, match="duplicate"):
        name_by_pattern(pts, ["a", "a", "b", "c"], pts)
    with pytest.raises(InputError, match="ids for"):
        name_by_pattern(pts, ["a", "b"], pts)
    with pytest.raises(InputError, match="non-empty"):
        name_by_pattern(pts, ["a", "", "b", "c"], pts)
    with pytest.raises(InputError, match="not in the plan"):
        check_naming(pts, ["a", "b", "c", "x"], ["a", "b", "c", "d"], pts)
    with pytest.raises(InputError, match="named twice"):
        check_naming(pts, ["a", "b", "c", "c"], ["a", "b", "c", "d"], pts)
    with pytest.raises(InputError, match="at least 4"):
        check_naming(pts[:3], ["a", "b", "c"], ["a", "b", "c", "d"], pts)
    with pytest.raises(InputError, match="ids for"):
        check_naming(pts, ["a", "b", "c"], ["a", "b", "c", "d"], pts)
    for bad in (
        {"distance_tolerance_mm": 0.0},
        {"max_residual_mm": -1.0},
        {"scale_tolerance": 0.7},
        {"min_matches": 2},
        {"ambiguity_ratio": 0.5},
        {"max_nodes": 0},
    ):
        with pytest.raises(InputError):
            PatternSettings(**bad)  # type: ignore[arg-type]
