"""Geometric correspondence between three calibrated cameras (§4.3.2)."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import InputError, ShapeError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.dlt import DLTCamera
from spg.identify.matching import AmbiguityKind, MatchResult, MatchSettings, match_targets

from .scenes import RASTER, Scene, build_scene, make_cameras


def _labels(scene: Scene, result: MatchResult) -> list[set[int]]:
    """The true target labels behind each matched point (−1 = spurious)."""
    return [
        {int(scene.truth[c][d]) for c, d in enumerate(p.detections) if d is not None}
        for p in result.points
    ]


def _assert_no_mixed_point(scene: Scene, result: MatchResult) -> None:
    for labels in _labels(scene, result):
        assert len(labels) == 1, f"a point mixes detections of targets {labels}"


@pytest.mark.parametrize("seed", range(4))
def test_clean_scene_all_targets_three_rays(seed: int) -> None:
    scene = build_scene(seed)
    result = match_targets(scene.cameras, scene.image_mm)
    assert len(result.points) == len(scene.targets)
    assert all(p.rays == 3 for p in result.points)
    # (targets nearly on one ray of a camera may show as resolved competitions)
    assert result.unresolved == ()
    assert result.unmatched == ((), (), ())
    for p, labels in zip(result.points, _labels(scene, result), strict=True):
        (t,) = labels
        assert np.linalg.norm(p.xyz - scene.targets[t]) < 0.5  # 0.1 px ≈ 0.13 mm a ray
        assert p.sigma0_mm < 0.004
        assert p.detections == tuple(scene.detection_of(c, t) for c in range(3))
    assert result.xyz.shape == (len(scene.targets), 3)
    assert result.sigma0_mm.shape == (len(scene.targets),)
    assert not result.points[0].xyz.flags.writeable


@pytest.mark.parametrize("seed", range(6))
def test_missing_views_and_spurious_detections(seed: int) -> None:
    scene = build_scene(seed, spurious=3, hidden={0: [0], 2: [1]})
    settings = MatchSettings(volume_centre_mm=(0.0, 0.0, 0.0), volume_radius_mm=150.0)
    result = match_targets(scene.cameras, scene.image_mm, settings)
    _assert_no_mixed_point(scene, result)
    found = {t for labels in _labels(scene, result) for t in labels}
    assert -1 not in found, "no phantom inside the volume"
    # every target seen three times is found with three rays
    for t in range(2, len(scene.targets)):
        assert t in found
    rays = {
        next(iter(lab)): p.rays
        for p, lab in zip(result.points, _labels(scene, result), strict=True)
    }
    assert all(rays[t] == 3 for t in range(2, len(scene.targets)))
    # the two-ray targets are either matched or reported ambiguous, never wrongly matched
    for t in (0, 1):
        if t in found:
            assert rays[t] == 2
        else:
            involved = {(c, d) for a in result.unresolved for c, d in a.detections}
            assert any(scene.truth[c][d] == t for c, d in involved)
    for cam, unmatched in enumerate(result.unmatched):
        spurious = set(np.flatnonzero(scene.truth[cam] == -1).tolist())
        assert spurious <= set(unmatched)


def test_over_many_scenes_no_true_detection_is_ever_mismatched() -> None:
    """Without a volume, spurious pairs may form phantoms — but never steal a true detection."""
    for seed in range(30):
        scene = build_scene(100 + seed, spurious=3, hidden={0: [0], 2: [1]})
        result = match_targets(scene.cameras, scene.image_mm)
        _assert_no_mixed_point(scene, result)


def test_detection_order_does_not_matter() -> None:
    scene = build_scene(7, spurious=2, hidden={1: [3]})
    a = match_targets(scene.cameras, scene.image_mm)
    rng = np.random.default_rng(0)
    perms = [rng.permutation(len(x)) for x in scene.image_mm]
    b = match_targets(scene.cameras, [x[p] for x, p in zip(scene.image_mm, perms, strict=True)])
    key_a = sorted(tuple(np.round(p.xyz, 6)) for p in a.points)
    key_b = sorted(tuple(np.round(p.xyz, 6)) for p in b.points)
    assert key_a == key_b


def _on_epipolar_plane(cams: list[Camera], target: np.ndarray, i: int, j: int) -> np.ndarray:
    """A second point 30 mm away in the plane through ``target`` and the centres of i and j."""
    ci, cj = cams[i].exterior.centre, cams[j].exterior.centre
    u = (ci - target) / np.linalg.norm(ci - target)
    w = cj - target
    w = w - (w @ u) * u
    w /= np.linalg.norm(w)
    return target + 30.0 * w


def test_two_ray_targets_in_one_epipolar_plane_are_reported_ambiguous() -> None:
    """The thesis' case: a second target of the second image lies in the epipolar plane of the
    first target; with only two rays each, neither can be matched with certainty."""
    cams = make_cameras()
    a = np.array([40.0, -20.0, 30.0])
    b = _on_epipolar_plane(cams, a, 0, 1)
    others = np.array([[60.0, 50.0, -40.0], [30.0, -60.0, -50.0], [70.0, 10.0, 60.0]])
    X = np.vstack([a, b, others])
    scene = build_scene(1, targets=X, cameras=cams, hidden={2: [0, 1]})
    result = match_targets(scene.cameras, scene.image_mm)
    _assert_no_mixed_point(scene, result)
    found = {t for labels in _labels(scene, result) for t in labels}
    assert found == {2, 3, 4}
    (amb,) = result.unresolved
    assert amb.kind is AmbiguityKind.TWO_RAY
    assert {int(scene.truth[c][d]) for c, d in amb.detections} == {0, 1}
    assert len(amb.detections) == 4
    # … whereas a third ray resolves it
    full = build_scene(1, targets=X, cameras=cams)
    resolved = match_targets(full.cameras, full.image_mm)
    _assert_no_mixed_point(full, resolved)
    assert len(resolved.points) == 5 and resolved.unresolved == ()


def test_a_spurious_detection_on_the_epipolar_line_blocks_a_two_ray_match() -> None:
    cams = make_cameras()
    base = build_scene(3, cameras=cams, hidden={2: [0]})
    t0 = base.targets[0]
    # a point far along camera 0's ray through target 0 projects onto its epipolar line in
    # camera 1: a reflection there could be target 0 just as well
    c0 = cams[0].exterior.centre
    decoy = t0 + 0.25 * (c0 - t0)
    extra = cams[1].project_pixel(decoy[None, :])
    scene = build_scene(3, cameras=cams, hidden={2: [0]}, extra_pixel={1: extra})
    result = match_targets(scene.cameras, scene.image_mm)
    _assert_no_mixed_point(scene, result)
    found = {t for labels in _labels(scene, result) for t in labels}
    assert 0 not in found
    assert found == set(range(1, len(scene.targets)))
    (amb,) = result.unresolved
    truths = sorted(int(scene.truth[c][d]) for c, d in amb.detections)
    assert truths == [-1, 0, 0]
    # without the decoy the same target is matched with two rays
    plain = match_targets(base.cameras, base.image_mm)
    assert any(p.rays == 2 for p in plain.points) and plain.unresolved == ()


def test_two_cameras_alone_match_by_pairs() -> None:
    scene = build_scene(5)
    result = match_targets(scene.cameras[:2], scene.image_mm[:2])
    _assert_no_mixed_point(scene, result)
    assert all(p.rays == 2 for p in result.points)
    assert all(len(p.detections) == 2 for p in result.points)
    matched = len(result.points) + sum(len(a.detections) for a in result.unresolved) // 2
    assert matched >= len(scene.targets) - 2


def test_four_cameras_prefer_four_rays_without_false_competitions() -> None:
    cams = make_cameras()
    cams.append(
        Camera(
            Interior(-25.0),
            Exterior.look_at((2400.0, -300.0, -1400.0), (0, 0, 0), (0, 0, 1)),
            RASTER,
        )
    )
    scene = build_scene(8, cameras=cams, hidden={3: [2]})
    result = match_targets(scene.cameras, scene.image_mm)
    _assert_no_mixed_point(scene, result)
    assert len(result.points) == len(scene.targets)
    assert sorted(p.rays for p in result.points) == [3] + [4] * (len(scene.targets) - 1)
    assert result.ambiguities == ()


def test_a_doubled_detection_is_a_resolved_competition() -> None:
    cams = make_cameras()
    base = build_scene(2, cameras=cams)
    d = base.detection_of(2, 4)
    assert d is not None
    twin = base.pixel[2][d][None, :] + 0.4  # a second blob 0.4 px from the first
    scene = build_scene(2, cameras=cams, extra_pixel={2: twin})
    result = match_targets(scene.cameras, scene.image_mm)
    assert len(result.points) == len(scene.targets)
    competing = [a for a in result.ambiguities if a.kind is AmbiguityKind.COMPETING]
    assert competing and result.unresolved == ()


def test_detections_seen_once_stay_unmatched() -> None:
    scene = build_scene(4, hidden={1: [0], 2: [0]})
    result = match_targets(scene.cameras, scene.image_mm)
    lone = scene.detection_of(0, 0)
    assert lone in result.unmatched[0]
    assert len(result.points) == len(scene.targets) - 1


def test_empty_images() -> None:
    cams = make_cameras()
    empty = [np.empty((0, 2))] * 3
    result = match_targets(cams, empty)
    assert result.points == () and result.unmatched == ((), (), ())
    assert result.xyz.shape == (0, 3)


def test_points_behind_the_cameras_are_not_candidates() -> None:
    """Two rays always meet somewhere; a meeting behind a camera is no target."""
    cams = make_cameras(distorted=False)[:2]
    X = np.array([[0.0, 0.0, 0.0]])
    behind = 2 * cams[0].exterior.centre - X  # mirrored through camera 0's centre
    a = cams[0].project(behind)  # the same image point as the mirror of X …
    b = cams[1].project(behind)
    result = match_targets(cams, [a, b])
    assert result.points == ()


def test_too_many_combinations_are_refused() -> None:
    scene = build_scene(0, spurious=30)
    with pytest.raises(InputError, match="combinations"):
        match_targets(
            scene.cameras, scene.image_mm, MatchSettings(epipolar_gate_mm=1.0, max_candidates=500)
        )


def test_bad_input_is_rejected() -> None:
    cams = make_cameras()
    with pytest.raises(InputError, match="two cameras"):
        match_targets(cams[:1], [np.zeros((1, 2))])
    with pytest.raises(InputError, match="detection sets"):
        match_targets(cams, [np.zeros((1, 2))] * 2)
    with pytest.raises(ShapeError):
        match_targets(cams, [np.zeros((1, 3))] * 3)
    with pytest.raises(InputError, match="epipolar_gate_mm"):
        MatchSettings(epipolar_gate_mm=0.0)
    with pytest.raises(InputError, match="sigma0_max_mm"):
        MatchSettings(sigma0_max_mm=-1.0)
    with pytest.raises(InputError, match="max_candidates"):
        MatchSettings(max_candidates=0)
    with pytest.raises(InputError, match="both"):
        MatchSettings(volume_radius_mm=100.0)
    with pytest.raises(InputError, match="volume_radius_mm"):
        MatchSettings(volume_centre_mm=(0.0, 0.0, 0.0), volume_radius_mm=-5.0)


def test_dlt_cameras_match_like_collinearity_cameras() -> None:
    scene = build_scene(12, spurious=1, hidden={2: [5]})
    dlt = [DLTCamera.from_camera(c) for c in scene.cameras]
    a = match_targets(scene.cameras, scene.image_mm)
    b = match_targets(dlt, scene.image_mm)
    assert [p.detections for p in a.points] == [p.detections for p in b.points]
    np.testing.assert_allclose(a.xyz, b.xyz, atol=1e-6)
