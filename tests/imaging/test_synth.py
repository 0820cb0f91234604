"""The target renderer: geometry through the camera model, photometry, sensor, fast path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from spg.errors import InputError
from spg.geometry.camera import Camera
from spg.geometry.distortion import BrownDistortion
from spg.imaging.photometry import bloom
from spg.imaging.synth import (
    Discs,
    FrameRenderer,
    Lighting,
    Optics,
    RenderQuality,
    RenderSettings,
    Sensor,
    render,
    target_boxes,
)

from .conftest import thesis_camera

NO_NOISE = RenderSettings(noise=False, lighting=Lighting(ambient_dn=0.0))


def scatter_scene(distortion: BrownDistortion | None = None) -> tuple[Camera, Discs]:
    """Twenty tilted targets on a grid (apart from each other), 3 m from the camera."""
    cam = thesis_camera(np.array([150.0, 80.0, 3000.0]), np.zeros(3), distortion)
    rng = np.random.default_rng(21)
    gx, gy = np.meshgrid(np.linspace(-450, 450, 5), np.linspace(-250, 250, 4))
    centres = np.column_stack([gx.ravel(), gy.ravel(), rng.uniform(-80, 80, 20)])
    centres[:, :2] += rng.uniform(-20, 20, (20, 2))
    normals = rng.normal(0, 0.5, (20, 3))
    normals[:, 2] = 1.0
    return cam, Discs([f"t{i}" for i in range(20)], centres, normals, np.full(20, 8.0))


def cog_of_expected(rendering) -> np.ndarray:
    """Un-thresholded centre of gravity of each target's own block of the noise-free image."""
    t = rendering.truth
    out = []
    signal = rendering.expected_dn - 8.0
    for x0, y0, w, h in t.boxes[t.visible]:
        p = signal[y0 : y0 + h, x0 : x0 + w]
        yy, xx = np.mgrid[y0 : y0 + h, x0 : x0 + w]
        out.append([(p * xx).sum() / p.sum(), (p * yy).sum() / p.sum()])
    return np.array(out)


@pytest.mark.parametrize("distortion", [None, BrownDistortion(k1=2e-3, k2=1e-5, p1=1e-4)])
@pytest.mark.parametrize(
    ("quality", "supersample", "tolerance"),
    [(RenderQuality.EXACT, 8, 0.003), (RenderQuality.FAST, 4, 0.006)],
)
def test_image_centre_of_gravity_is_the_ellipse_centre(
    distortion: BrownDistortion | None, quality: RenderQuality, supersample: int, tolerance: float
) -> None:
    cam, discs = scatter_scene(distortion)
    settings = dataclasses.replace(NO_NOISE, quality=quality, supersample=supersample)
    r = render(cam, discs, settings, keep_expected=True)
    assert r.truth.visible.all()
    err = cog_of_expected(r) - r.truth.ellipse_px
    assert np.abs(err).max() < tolerance
    # The truth is the camera model's own projection, up to the tiny perspective bias.
    np.testing.assert_allclose(r.truth.ellipse_px, cam.project_pixel(discs.centres), atol=0.01)


def test_fast_and_exact_agree() -> None:
    cam, discs = scatter_scene(BrownDistortion(k1=2e-3))
    exact = render(cam, discs, NO_NOISE, keep_expected=True)
    fast_settings = dataclasses.replace(NO_NOISE, quality=RenderQuality.FAST, supersample=4)
    fast = render(cam, discs, fast_settings, keep_expected=True)
    np.testing.assert_allclose(cog_of_expected(fast), cog_of_expected(exact), atol=0.005)
    assert exact.expected_dn is not None and fast.expected_dn is not None
    assert np.abs(fast.expected_dn - exact.expected_dn).max() < 2.0


def test_same_seed_same_frame_other_seed_other_noise() -> None:
    cam, discs = scatter_scene()
    a = render(cam, discs, rng=np.random.default_rng(5))
    b = render(cam, discs, rng=np.random.default_rng(5))
    c = render(cam, discs, rng=np.random.default_rng(6))
    np.testing.assert_array_equal(a.image, b.image)
    assert np.any(a.image != c.image)


def test_brightness_falls_with_distance_squared_and_field_angle() -> None:
    cam = thesis_camera(np.array([0.0, 0.0, 3000.0]), np.zeros(3))
    near_far = Discs(["near", "far"], [[0, 0, 0], [0, 0, -1500.0]], [[0, 0, 1]] * 2, [8.0, 8.0])
    plain = RenderSettings(
        noise=False, optics=Optics(falloff_exponent=0.0), lighting=Lighting(retro_exponent=0.0)
    )
    level = render(cam, near_far, plain).truth.level_e
    assert level[0] / level[1] == pytest.approx((4500 / 3000) ** 2)
    assert level[0] == pytest.approx(200.0 * 40.0)
    side = Discs(["axis", "edge"], [[0, 0, 0], [400, 0, 0]], [[0, 0, 1]] * 2, [8.0, 8.0])
    cos4 = render(cam, side, dataclasses.replace(plain, optics=Optics())).truth.level_e
    cos_field = 3000 / np.hypot(3000, 400)
    tilt = render(cam, side, plain).truth.level_e
    assert cos4[1] / cos4[0] == pytest.approx(cos_field**4 * tilt[1] / tilt[0], rel=1e-9)


def test_targets_not_seen_are_not_drawn() -> None:
    cam = thesis_camera(np.array([0.0, 0.0, 3000.0]), np.zeros(3))
    discs = Discs(
        ["ok", "away", "behind", "outside", "edge"],
        [[0, 0, 0], [50, 0, 0], [0, 0, 4000.0], [3000, 0, 0], [-688, 0, 0]],
        [[0, 0, 1], [0, 0, -1], [0, 0, 1], [0, 0, 1], [0, 0, 1]],
        np.full(5, 8.0),
    )
    r = render(cam, discs, RenderSettings(noise=False))
    assert r.truth.visible.tolist() == [True, False, False, False, True]
    assert target_boxes(cam, discs)[1].tolist() == [0, 0, 0, 0]
    edge = r.truth.boxes[4]
    assert edge[0] < 0  # the block reaches past the left edge and is clipped when drawn
    assert r.image[:, :3].max() > 100


def test_blooming_conserves_charge_and_spreads_along_columns() -> None:
    e = np.zeros((20, 5))
    e[10, 2] = 5.5
    bloom(e, 1.0)
    assert e.sum() == pytest.approx(5.5) and e.max() <= 1.0 + 1e-12
    assert np.count_nonzero(e[:, 2]) >= 5 and np.count_nonzero(e[:, [0, 1, 3, 4]]) == 0
    cam = thesis_camera(np.array([0.0, 0.0, 3000.0]), np.zeros(3))
    disc = Discs(["hot"], [[0, 0, 0]], [[0, 0, 1]], [8.0])
    hot = RenderSettings(noise=False, lighting=Lighting(target_level_dn=2000.0))
    flooded = render(cam, disc, hot).image
    clean = render(cam, disc, dataclasses.replace(hot, sensor=Sensor(blooming=False))).image
    assert flooded.max() == 255
    rows = lambda img: np.count_nonzero((img > 128).any(axis=1))  # noqa: E731
    cols = lambda img: np.count_nonzero((img > 128).any(axis=0))  # noqa: E731
    assert rows(flooded) > rows(clean) and cols(flooded) == cols(clean)


def test_noise_statistics_of_a_flat_background() -> None:
    cam = thesis_camera(np.array([0.0, 0.0, 3000.0]), np.zeros(3))
    none = Discs(["far"], [[0, 0, -90000.0]], [[0, 0, 1]], [1.0])
    settings = RenderSettings(optics=Optics(falloff_exponent=0.0), lighting=Lighting(ambient_dn=50))
    img = render(cam, none, settings, rng=np.random.default_rng(0)).image.astype(float)
    assert img.mean() == pytest.approx(58.0, abs=0.05)
    want = (50 * 40 + 20**2) / 40**2 + 1 / 12
    assert img.var() == pytest.approx(want, rel=0.05)


def test_frame_renderer_matches_render_without_noise() -> None:
    cam, discs = scatter_scene(BrownDistortion(k1=1e-3))
    settings = RenderSettings(noise=False, quality=RenderQuality.FAST, supersample=4)
    fast = FrameRenderer(cam, settings)
    full = render(cam, discs, settings)
    frame = fast.render(discs)
    np.testing.assert_array_equal(frame.image, full.image)
    np.testing.assert_allclose(frame.truth.ellipse_px, full.truth.ellipse_px)
    moved = discs.moved(discs.centres + np.array([2.0, 0.0, 0.0]))
    np.testing.assert_array_equal(fast.render(moved).image, render(cam, moved, settings).image)
    # The scratch canvas is clean between frames.
    np.testing.assert_array_equal(fast.render(discs).image, full.image)


def test_frame_renderer_noise_is_deterministic_per_seed() -> None:
    cam, discs = scatter_scene()
    a = FrameRenderer(cam, rng=np.random.default_rng(1)).render(discs, np.random.default_rng(2))
    b = FrameRenderer(cam, rng=np.random.default_rng(1)).render(discs, np.random.default_rng(2))
    np.testing.assert_array_equal(a.image, b.image)
    with pytest.raises(InputError, match="rng"):
        FrameRenderer(cam)
    with pytest.raises(InputError, match="rng"):
        FrameRenderer(cam, rng=np.random.default_rng(1)).render(discs)
    with pytest.raises(InputError, match="bank_size"):
        FrameRenderer(cam, rng=np.random.default_rng(1), bank_size=0)


def test_bad_scenes_and_settings_are_rejected() -> None:
    cam, discs = scatter_scene()
    with pytest.raises(InputError, match="rng"):
        render(cam, discs)
    with pytest.raises(InputError, match="pixel"):
        render(Camera(cam.interior, cam.exterior), discs, RenderSettings(noise=False))
    with pytest.raises(InputError, match="unique"):
        Discs(["a", "a"], np.zeros((2, 3)), [[0, 0, 1]] * 2, [8, 8])
    with pytest.raises(InputError, match="normal"):
        Discs(["a"], np.zeros((1, 3)), [[0, 0, 0]], [8])
    with pytest.raises(InputError, match="diameters"):
        Discs(["a"], np.zeros((1, 3)), [[0, 0, 1]], [-1])
    with pytest.raises(InputError, match="supersample"):
        RenderSettings(supersample=0)
    with pytest.raises(InputError, match="psf_sigma_px"):
        Optics(psf_sigma_px=-1)
    with pytest.raises(InputError, match="e_per_dn"):
        Sensor(e_per_dn=0)
    with pytest.raises(InputError, match="reference_distance_mm"):
        Lighting(reference_distance_mm=0)


def test_discs_facing_a_point() -> None:
    d = Discs.facing(["a", "b"], [[0, 0, 0], [100, 0, 0]], 8.0, [0, 0, 1000])
    np.testing.assert_allclose(d.normals[0], [0, 0, 1])
    assert d.normals[1] @ [-100, 0, 1000] == pytest.approx(np.hypot(100, 1000))
