"""End to end on rendered images: the control frame detected, centred, and calibrated back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from spg.geometry.camera import Camera
from spg.geometry.dlt import DistortionModel
from spg.geometry.dlt_calibration import calibrate_dlt
from spg.imaging.centroid import block_moments
from spg.imaging.detect import DetectOptions, _moments, detect
from spg.imaging.distractors import random_distractors
from spg.imaging.refine import RefineMethod
from spg.imaging.search import SearchMethod, SizeGate
from spg.imaging.synth import Discs, Rendering, RenderSettings, render, target_boxes
from spg.imaging.threshold import Polarity, ThresholdMethod

GATE = SizeGate(2, 2, 12, 12)


def match(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Index of the nearest truth for each found centre (asserting one-to-one)."""
    d = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2)
    nearest = d.argmin(axis=1)
    assert len(set(nearest.tolist())) == len(nearest)
    return nearest


@pytest.fixture(scope="module")
def frame_render(frame_camera: Camera, control_frame: Discs) -> Rendering:
    return render(frame_camera, control_frame, rng=np.random.default_rng(40))


def test_every_visible_control_target_is_found_by_every_search(frame_render: Rendering) -> None:
    truth = frame_render.truth
    assert truth.visible.sum() == 20  # the front and right faces
    thesis = detect(
        frame_render.image, DetectOptions(threshold=50, gate=GATE, method=SearchMethod.CHAINCODE)
    )
    assert len(thesis.targets) == 20
    for method in (SearchMethod.COMPONENTS, SearchMethod.CONTOURS):
        fast = detect(frame_render.image, DetectOptions(threshold=50, gate=GATE, method=method))
        np.testing.assert_array_equal(thesis.targets.boxes, fast.targets.boxes)
        np.testing.assert_array_equal(thesis.targets.xy, fast.targets.xy)
        assert not np.any(fast.targets.flags)


def test_centres_agree_with_the_camera_model_projection(
    frame_render: Rendering, frame_camera: Camera, control_frame: Discs
) -> None:
    vis = frame_render.truth.visible
    projected = frame_camera.project_pixel(control_frame.centres[vis])
    cog = detect(frame_render.image, DetectOptions(threshold=50, gate=GATE))
    err = cog.targets.xy - projected[match(cog.targets.xy, projected)]
    assert np.abs(err).max() < 0.15 and np.abs(err.mean(axis=0)).max() < 0.05
    noise = RenderSettings().sensor.noise_model()
    fit = detect(
        frame_render.image,
        DetectOptions(threshold=50, gate=GATE, refine=RefineMethod.GAUSSIAN, noise=noise),
    )
    assert fit.targets.refined.all()
    np.testing.assert_array_equal(fit.targets.xy_cog, cog.targets.xy)
    err_fit = fit.targets.xy - projected[match(fit.targets.xy, projected)]
    assert np.sqrt(np.mean(err_fit**2)) < 0.6 * np.sqrt(np.mean(err**2))
    assert np.abs(err_fit).max() < 0.06


def test_a_rendered_control_frame_calibrates_back_to_its_camera(
    frame_render: Rendering, frame_camera: Camera, control_frame: Discs
) -> None:
    vis = np.flatnonzero(frame_render.truth.visible)
    projected = frame_camera.project_pixel(control_frame.centres[vis])
    found = detect(
        frame_render.image,
        DetectOptions(
            threshold=50,
            gate=GATE,
            refine=RefineMethod.GAUSSIAN,
            noise=RenderSettings().sensor.noise_model(),
        ),
    )
    which = vis[match(found.targets.xy, projected)]
    assert frame_camera.pixel is not None
    image_mm = frame_camera.pixel.to_image_mm(found.targets.xy)
    cal = calibrate_dlt(
        control_frame.centres[which],
        image_mm,
        [control_frame.ids[i] for i in which],
        distortion=DistortionModel.BROWN,
        pixel=frame_camera.pixel,
    )
    assert cal.accepted, cal.reason
    assert cal.sigma0 < 0.0005  # image mm: a few hundredths of a pixel
    assert cal.camera is not None
    # The calibrated camera reproduces the rendering camera over the whole control frame.
    everything = control_frame.centres
    np.testing.assert_allclose(
        cal.camera.project_pixel(everything), frame_camera.project_pixel(everything), atol=0.1
    )
    centre = cal.camera.decompose().camera.exterior.centre
    assert np.linalg.norm(centre - frame_camera.exterior.centre) < 15.0  # mm at 3 m


def test_distractors_are_not_detected_at_a_sensible_threshold(
    frame_camera: Camera, control_frame: Discs
) -> None:
    rng = np.random.default_rng(9)
    boxes = target_boxes(frame_camera, control_frame)
    distractors = random_distractors(rng, 512, 512, avoid=boxes[boxes[:, 2] > 0])
    kinds = {type(d).__name__ for d in distractors}
    assert kinds == {"DiffuseSurface", "GlossyReflection", "SunPatch"}
    r = render(frame_camera, control_frame, distractors=distractors, rng=rng)
    found = detect(r.image, DetectOptions(threshold=60, gate=GATE))
    truth = r.truth.ellipse_px[r.truth.visible]
    assert len(found.targets) == len(truth) == 20
    distance = np.linalg.norm(found.targets.xy[:, None] - truth[None], axis=2)
    assert distance.min(axis=1).max() < 0.2  # every detection is a target: no distractor
    assert len(found.rejected) >= 2  # the sun patch and the glossy streaks, too large


def test_auto_threshold_and_dark_polarity(frame_render: Rendering) -> None:
    auto = detect(frame_render.image, DetectOptions(gate=GATE))
    assert auto.threshold_source == "plateau" and len(auto.targets) == 20
    otsu = detect(frame_render.image, DetectOptions(gate=GATE, auto=ThresholdMethod.OTSU))
    assert otsu.threshold_source == "otsu"
    bright = detect(frame_render.image, DetectOptions(threshold=60, gate=GATE))
    dark = detect(
        255 - frame_render.image, DetectOptions(threshold=195, gate=GATE, polarity=Polarity.DARK)
    )
    np.testing.assert_array_equal(dark.targets.boxes, bright.targets.boxes)
    np.testing.assert_allclose(dark.targets.xy, bright.targets.xy)
    assert (dark.targets.peak == 255 - bright.targets.peak).all()


def test_detection_json_form(frame_render: Rendering) -> None:
    d = detect(frame_render.image, DetectOptions(threshold=50, gate=GATE)).as_dict()
    assert d["threshold"] == 50 and d["method"] == "components" and len(d["targets"]) == 20
    record = d["targets"][0]
    assert set(record) >= {"x", "y", "width", "height", "area", "sum", "peak", "flags"}


def test_options_are_validated() -> None:
    from spg.errors import InputError

    with pytest.raises(InputError, match="threshold"):
        DetectOptions(threshold=256)
    with pytest.raises(InputError, match="8-bit"):
        detect(np.zeros((4, 4), np.float64), DetectOptions(threshold=3))
    assert dataclasses.replace(DetectOptions(), threshold=7).threshold == 7


def test_many_targets_with_a_few_large_blocks_are_centred_as_one_stack_would() -> None:
    # From 256 targets on, detect() centres the blocks above the 90th percentile of size apart
    # (so that a few large blocks do not pad every other): the figures must not change.
    rng = np.random.default_rng(7)
    grey = rng.integers(0, 256, (600, 800), dtype=np.uint8)
    k = 400
    w = rng.integers(4, 13, k)
    h = rng.integers(4, 13, k)
    w[:20], h[:20] = 40, 30  # the large ones
    boxes = np.column_stack(
        [rng.integers(0, 800 - 40, k), rng.integers(0, 600 - 30, k), w, h]
    ).astype(np.int64)
    for polarity in Polarity:
        one = block_moments(grey, boxes, 128, polarity)
        grouped = _moments(grey, boxes, 128, polarity)
        np.testing.assert_array_equal(grouped.xy, one.xy)
        np.testing.assert_array_equal(grouped.sum, one.sum)
        np.testing.assert_array_equal(grouped.area, one.area)
        np.testing.assert_array_equal(grouped.peak, one.peak)
