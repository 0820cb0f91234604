"""Monitoring windows: the Fig. 8.5 sizes, which rays are trusted, and the batched centring
(:mod:`spg.imaging.window_centring`)."""

from __future__ import annotations

import numpy as np
import pytest

from spg.errors import InputError, ShapeError
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.dlt import DLTCamera
from spg.geometry.pixel import PixelGeometry
from spg.geometry.windows import WindowSettings, plan_windows
from spg.imaging.centroid import block_moments
from spg.imaging.threshold import Polarity
from spg.imaging.window_centring import CentringStatus, WindowCentring, ray_status
from tests.workflow.test_monitoring_scene import IDS, NAMES, TARGETS, make_cameras

CAMERAS = make_cameras()


def thesis_camera(distance_mm: float = 3000.0) -> DLTCamera:
    """§8.5's example: 13 mm lens, 3 m away; pixels of 11.7 µm × 7.8 µm (so that 35 µm is
    "± 3 horizontal" and "± 4.5 vertical" pixels)."""
    pixel = PixelGeometry.centred(0.0117, 0.0078, 512, 512)
    cam = Camera(Interior(c=-13.0), Exterior.look_at((0, 0, distance_mm), (0, 0, 0)), pixel)
    return DLTCamera.from_camera(cam)


def test_fig_8_5_figures():
    cam = thesis_camera()
    layout = plan_windows(
        [cam, cam], ("a", "b"), np.zeros((1, 3)), np.array([8.0]), 2.0, target_names=("T",)
    )
    ray = layout.rays[0]
    # 8 mm at 3 m through 13 mm: 34.7 µm on the chip (thesis: "thirty-five microns").
    on_chip_um = 2 * ray.target_half_px * np.array([0.0117, 0.0078]) * 1e3
    assert on_chip_um == pytest.approx([34.67, 34.67], rel=1e-3)
    # … which is 2.96 columns and 4.44 rows; a 2 mm movement is 8.7 µm: 0.74 and 1.11 pixels.
    assert 2 * ray.target_half_px == pytest.approx([2.963, 4.444], rel=1e-3)
    assert ray.movement_px == pytest.approx([0.741, 1.111], rel=1e-3)
    # half = ceil(target/2 + flooding + movement) + margin: 9 × 11 pixels (the thesis: "± 7 by
    # 5 … a slightly larger window"; it measured with 9 × 9, §9.4).
    assert ray.half_px.tolist() == [4, 5]


def test_window_grows_with_tolerance_flooding_and_margin():
    cam = thesis_camera()

    def half(tol, **kw):
        layout = plan_windows(
            [cam, cam],
            ("a", "b"),
            np.zeros((1, 3)),
            np.array([8.0]),
            tol,
            settings=WindowSettings(**kw),
        )
        return layout.rays[0].half_px.tolist()

    assert half(2.0) == [4, 5]
    assert half(6.0) == [6, 8]
    assert half(2.0, flooding_px=2.0) == [6, 7]
    assert half(2.0, margin_px=3) == [6, 7]
    assert half(2.0, margin_px=0, flooding_px=0.0) == [3, 4]


def test_every_ray_of_the_scene_is_trusted():
    layout = plan_windows(CAMERAS, NAMES, TARGETS, np.full(8, 8.0), 2.0, target_names=IDS)
    assert layout.monitored == tuple(range(8)) and layout.excluded == ()
    assert all(r.usable for r in layout.rays)
    assert [r.camera for r in layout.rays] == sorted(r.camera for r in layout.rays)
    assert len(layout.rays_of(3)) == 3


def test_untrusted_rays_say_why():
    seen = np.ones((3, 8), dtype=bool)
    seen[0, 1] = False
    close = TARGETS.copy()
    close[3] = close[2] + np.array([6.0, 0.0, 0.0])  # R4 right next to R3
    edge = np.array([[1000.0, 0.0, 0.0]])  # far out: beyond the image edge
    layout = plan_windows(
        CAMERAS,
        NAMES,
        np.vstack([close, edge]),
        np.full(9, 8.0),
        2.0,
        seen=np.hstack([seen, np.ones((3, 1), bool)]),
        target_names=(*IDS, "R9"),
    )
    reasons = {(r.camera, IDS[r.target] if r.target < 8 else "R9"): r.reason for r in layout.rays}
    assert reasons[(0, "R2")] == "not seen at the end of positioning"
    assert reasons[(0, "R3")] == "R4 comes within the window"
    assert reasons[(1, "R4")] == "R3 comes within the window"
    assert reasons[(0, "R9")] in (
        "window reaches past the image edge",
        "does not project into the image",
    )
    excluded = dict(layout.excluded)
    assert set(excluded) == {2, 3, 8}
    assert "0 trusted ray(s), 2 needed" in excluded[2]
    assert layout.monitored == (0, 1, 4, 5, 6, 7)


def test_chair_target_in_a_window_is_a_neighbour():
    chair = TARGETS[5:6] + np.array([0.0, 7.0, 0.0])
    layout = plan_windows(
        CAMERAS, NAMES, TARGETS, np.full(8, 8.0), 2.0, neighbours_mm=chair, target_names=IDS
    )
    assert any(
        r.reason == "neighbour 0 comes within the window" for r in layout.rays if r.target == 5
    )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"flooding_px": -1.0}, "flooding_px"),
        ({"margin_px": 0.5}, "margin_px"),
        ({"min_rays": 1}, "min_rays"),
        ({"max_half_px": 0}, "max_half_px"),
    ],
)
def test_window_settings_refuse_bad_values(kwargs, field):
    with pytest.raises(InputError) as err:
        WindowSettings(**kwargs)
    assert err.value.field == field


def test_plan_refusals():
    with pytest.raises(InputError, match="would be"):
        plan_windows(CAMERAS, NAMES, TARGETS, np.full(8, 200.0), 2.0)
    with pytest.raises(InputError, match="pixel geometry"):
        raw = DLTCamera(CAMERAS[0].b)
        plan_windows([raw, *CAMERAS[1:]], NAMES, TARGETS, np.full(8, 8.0), 2.0)
    with pytest.raises(InputError, match="positive"):
        plan_windows(CAMERAS, NAMES, TARGETS, np.full(8, 8.0), 0.0)
    with pytest.raises(ShapeError):
        plan_windows(CAMERAS, NAMES, TARGETS, np.full(8, 8.0), 2.0, seen=np.ones((2, 8), bool))


# ------------------------------------------------------------------------------ centring


def blob_image(centres_px, peak=180.0, background=20, sx=1.6, sy=2.1):
    rows, cols = np.mgrid[0:512, 0:512]
    image = np.full((512, 512), float(background))
    for u, v in centres_px:
        image += peak * np.exp(-0.5 * (((cols - u) / sx) ** 2 + ((rows - v) / sy) ** 2))
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def scene_images(offset_px=(0.0, 0.0)):
    return [blob_image(cam.project_pixel(TARGETS) + np.asarray(offset_px)) for cam in CAMERAS]


def test_moments_are_the_thesis_centre_of_gravity():
    layout = plan_windows(CAMERAS, NAMES, TARGETS, np.full(8, 8.0), 2.0)
    centring = WindowCentring(layout, (60, 70, 80))
    images = scene_images((0.37, -0.61))
    moments = centring.measure(images)
    for ray, m in zip(centring.rays, moments, strict=True):
        # The same window centred by the imaging library's §4.3.1 block routine.
        (cx, cy), (hw, hh) = np.rint(ray.predicted_px).astype(int), ray.half_px
        box = [[cx - hw, cy - hh, 2 * hw + 1, 2 * hh + 1]]
        ref = block_moments(images[ray.camera], box, (60, 70, 80)[ray.camera])
        sh, sv = layout.pixel_scales[ray.camera]
        dx = (ref.xy[0, 0] - ray.predicted_px[0]) * sh
        dy = (ray.predicted_px[1] - ref.xy[0, 1]) * sv
        assert m[0] == pytest.approx(ref.sum[0], rel=1e-12)
        assert m[1] / m[0] == pytest.approx(dx, abs=1e-12)
        assert m[2] / m[0] == pytest.approx(dy, abs=1e-12)
        assert m[3] == 0.0
        assert ray_status(m) is CentringStatus.OK
    # The blobs are where they were put: 0.37 columns right, 0.61 rows up.
    rx = np.array([m[1] / m[0] for m in moments]) / np.array(
        [layout.pixel_scales[r.camera][0] for r in centring.rays]
    )
    assert np.median(rx) == pytest.approx(0.37, abs=0.05)


def test_large_windows_sum_in_double_precision_alike():
    """Windows whose sums could pass 2²⁴ are summed in float64: same moments as the §4.3.1
    block routine, bright and dark."""
    wide = WindowSettings(margin_px=20)
    layout = plan_windows(CAMERAS, NAMES, TARGETS[:1], np.full(1, 8.0), 2.0, settings=wide)
    centring = WindowCentring(layout, (60, 70, 80))
    assert centring._dtype is np.float64  # the bound 255·h·w·half passes 2²⁴
    images = [blob_image(cam.project_pixel(TARGETS[:1]) + 0.3) for cam in CAMERAS]
    moments = centring.measure(images)
    for ray, m in zip(centring.rays, moments, strict=True):
        (cx, cy), (hw, hh) = np.rint(ray.predicted_px).astype(int), ray.half_px
        box = [[cx - hw, cy - hh, 2 * hw + 1, 2 * hh + 1]]
        ref = block_moments(images[ray.camera], box, (60, 70, 80)[ray.camera])
        assert m[0] == pytest.approx(ref.sum[0], rel=1e-12)
        sh, _ = layout.pixel_scales[ray.camera]
        assert m[1] / m[0] == pytest.approx((ref.xy[0, 0] - ray.predicted_px[0]) * sh, abs=1e-12)
        assert m[3] == 0.0
    dark = WindowCentring(layout, (195, 185, 175), Polarity.DARK).measure([255 - i for i in images])
    np.testing.assert_allclose(np.array(dark), np.array(moments), rtol=1e-12)


def test_empty_and_edge_windows():
    layout = plan_windows(CAMERAS, NAMES, TARGETS, np.full(8, 8.0), 2.0)
    centring = WindowCentring(layout, (60, 60, 60))
    dark = [np.full((512, 512), 20, np.uint8)] * 3
    assert all(ray_status(m) is CentringStatus.ABSENT for m in centring.measure(dark))
    far = scene_images((6.0, 0.0))  # beyond the half width: on the border
    statuses = {ray_status(m) for m in centring.measure(far)}
    assert CentringStatus.AT_EDGE in statuses


def test_dark_targets_centre_the_same():
    layout = plan_windows(CAMERAS, NAMES, TARGETS, np.full(8, 8.0), 2.0)
    bright = scene_images((0.2, 0.3))
    dark = [255 - im for im in bright]
    a = WindowCentring(layout, (60, 60, 60)).measure(bright)
    b = WindowCentring(layout, (195, 195, 195), Polarity.DARK).measure(dark)
    np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12)


def test_centring_refusals():
    layout = plan_windows(CAMERAS, NAMES, TARGETS, np.full(8, 8.0), 2.0)
    with pytest.raises(InputError, match="thresholds"):
        WindowCentring(layout, (60, 60))
    with pytest.raises(InputError, match="0-255"):
        WindowCentring(layout, (60, 60, 256))
    centring = WindowCentring(layout, (60, 60, 60))
    with pytest.raises(ShapeError, match="uint8 expected"):
        centring.measure([np.zeros((512, 512), np.uint8)] * 2 + [np.zeros((10, 10), np.uint8)])


@pytest.mark.parametrize("polarity", [Polarity.BRIGHT, Polarity.DARK])
def test_border_weights_alike_by_ring_columns_and_by_dot_product(monkeypatch, polarity):
    """Windows of mixed sizes, with weight on some borders: the border weight from the ring
    columns of the moments' product (the default) and from the per-ray dot product (beyond
    the ring-column limit) are the same sums, bit for bit, as are the centroids."""
    import spg.imaging.window_centring as window_centring

    diameters = np.array([6.0, 8.0, 10.0, 8.0, 12.0, 8.0, 6.0, 9.0])
    layout = plan_windows(CAMERAS, NAMES, TARGETS, diameters, 2.0)
    thresholds = (60, 70, 80) if polarity is Polarity.BRIGHT else (195, 185, 175)
    frames = [scene_images((0.4, -0.3)), scene_images((4.5, 0.0)), scene_images((0.0, -5.5))]
    if polarity is Polarity.DARK:
        frames = [[255 - image for image in frame] for frame in frames]
    by_columns = WindowCentring(layout, thresholds, polarity)
    assert by_columns._ring_mask is None and by_columns._pick is not None  # several rings
    monkeypatch.setattr(window_centring, "_MAX_RING_COLUMNS", 1)
    by_dot = WindowCentring(layout, thresholds, polarity)
    assert by_dot._ring_mask is not None
    statuses = set()
    for images in frames:
        a = np.array(by_columns.measure(images))
        b = np.array(by_dot.measure(images))
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(by_columns.uv, by_dot.uv)
        statuses |= {ray_status(m) for m in a}
    assert {CentringStatus.OK, CentringStatus.AT_EDGE} <= statuses
