"""Accuracy and speed of target detection, centring and rendering (issue 4).

Run: ``uv run --frozen python benchmarks/bench_imaging.py [--quick] [--json OUT.json]``

Accuracy (rendered images with known truth)
  * detection: every target found and no distractor, on scenes with random distractors;
  * centroid bias (mean error) of the thesis' weighted centre of gravity, and its RMSE;
  * Gaussian refinement RMSE beside the Cramér-Rao bound across an SNR sweep;
  * OpenCV's SimpleBlobDetector on the same images: time and centroid error, with ratios.
Speed (median and 10-90 % spread)
  * full-image search + centring, 512 × 512 with 12 targets and 2048 × 2048 with 100;
  * windowed centring of 24 windows (§8.5);
  * the simulator's renderer: three 512 × 512 frames.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.pixel import PixelGeometry
from spg.geometry.windows import RayWindow, WindowLayout
from spg.imaging.detect import DetectOptions, detect
from spg.imaging.distractors import random_distractors
from spg.imaging.refine import RefineMethod, cramer_rao_bound
from spg.imaging.search import SearchMethod, SizeGate
from spg.imaging.synth import (
    Discs,
    FrameRenderer,
    Lighting,
    RenderQuality,
    RenderSettings,
    render,
    target_boxes,
)
from spg.imaging.window_centring import WindowCentring

GATE = SizeGate(2, 2, 12, 12)
THRESHOLD = 60
RESULTS: dict[str, Any] = {}


def timed(fn: Callable[[], object], repeat: int, warmup: int = 3) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    t = np.array(times) * 1e3
    return {
        "median_ms": float(np.median(t)),
        "p10_ms": float(np.percentile(t, 10)),
        "p90_ms": float(np.percentile(t, 90)),
        "n": repeat,
    }


def show_time(name: str, stats: dict[str, float], goal_ms: float | None = None) -> None:
    goal = (
        ""
        if goal_ms is None
        else f"   goal ≤ {goal_ms:g} ms: {'met' if stats['median_ms'] <= goal_ms else 'MISSED'}"
    )
    print(
        f"  {name:<52s} median {stats['median_ms']:8.3f} ms  "
        f"(p10 {stats['p10_ms']:.3f}, p90 {stats['p90_ms']:.3f}, n={stats['n']}){goal}"
    )
    RESULTS.setdefault("timings", {})[name] = {**stats, "goal_ms": goal_ms}


def camera(width: int, height: int, distance: float = 3000.0, seed: int = 0) -> Camera:
    """The thesis' camera (§8.5): c = 13 mm, 11.7 × 7.8 µm pixels, slight distortion."""
    rng = np.random.default_rng(seed)
    eye = np.array([rng.uniform(-300, 300), rng.uniform(-200, 200), distance])
    pixel = PixelGeometry.centred(0.0117, 0.0078, width, height)
    return Camera(
        Interior(-13.0, 0.02, -0.01, BrownDistortion(k1=1e-3)),
        Exterior.look_at(eye, [0, 0, 0]),
        pixel,
    )


def scatter(cam: Camera, n: int, rng: np.random.Generator, spread: float = 0.8) -> Discs:
    """``n`` tilted 8 mm targets on a jittered grid filling ``spread`` of the field of view."""
    assert cam.pixel is not None
    cols = int(np.ceil(np.sqrt(n * cam.pixel.width / cam.pixel.height)))
    rows = int(np.ceil(n / cols))
    half_w = 0.5 * cam.pixel.width * cam.pixel.sh * 3000.0 / 13.0 * spread
    half_h = 0.5 * cam.pixel.height * cam.pixel.sv * 3000.0 / 13.0 * spread
    gx, gy = np.meshgrid(np.linspace(-half_w, half_w, cols), np.linspace(-half_h, half_h, rows))
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])[:n]
    step = min(2 * half_w / max(cols - 1, 1), 2 * half_h / max(rows - 1, 1))
    pts[:, :2] += rng.uniform(-0.25 * step, 0.25 * step, (n, 2))
    pts[:, 2] = rng.uniform(-100, 100, n)
    towards = cam.exterior.centre - pts
    towards /= np.linalg.norm(towards, axis=1, keepdims=True)
    tilt = rng.normal(0, 0.35, (n, 3))
    normals = towards + tilt - (tilt * towards).sum(axis=1, keepdims=True) * towards
    return Discs([f"t{i}" for i in range(n)], pts, normals, np.full(n, 8.0))


def nearest(found: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if len(found) == 0:
        return np.zeros(0, int), np.zeros(0)
    d = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2)
    return d.argmin(axis=1), d.min(axis=1)


# ---------------------------------------------------------------------------------------------


def bench_detection(frames: int) -> None:
    print("\nDetection on rendered frames with random distractors (threshold 60, gate 2-12 px)")
    found_all = missed = false = 0
    total = 0
    rng = np.random.default_rng(100)
    for k in range(frames):
        cam = camera(512, 512, seed=k)
        discs = scatter(cam, 16, rng)
        boxes = target_boxes(cam, discs)
        distractors = random_distractors(rng, 512, 512, avoid=boxes[boxes[:, 2] > 0])
        r = render(cam, discs, distractors=distractors, rng=rng)
        truth = r.truth.ellipse_px[r.truth.visible]
        det = detect(r.image, DetectOptions(threshold=THRESHOLD, gate=GATE))
        idx, dist = nearest(det.targets.xy, truth)
        good = dist < 0.5
        total += len(truth)
        found_all += len(set(idx[good].tolist()))
        false += int((~good).sum())
        missed += len(truth) - len(set(idx[good].tolist()))
    print(
        f"  {frames} frames, {total} targets: found {found_all}, missed {missed}, "
        f"false detections {false}"
    )
    RESULTS["detection"] = {
        "frames": frames,
        "targets": total,
        "found": found_all,
        "missed": missed,
        "false": false,
    }


def bench_bias(frames: int) -> None:
    print(
        "\nCentroid bias of the weighted centre of gravity (§4.3.1): rendered targets, "
        "random phases"
    )
    rng = np.random.default_rng(7)
    errors = {m: [] for m in ("cog", "gaussian")}
    noise = RenderSettings().sensor.noise_model()
    for k in range(frames):
        cam = camera(512, 512, seed=100 + k)
        discs = scatter(cam, 20, rng)
        r = render(cam, discs, rng=rng)
        truth = r.truth.ellipse_px[r.truth.visible]
        det = detect(
            r.image,
            DetectOptions(
                threshold=THRESHOLD, gate=GATE, refine=RefineMethod.GAUSSIAN, noise=noise
            ),
        )
        for name, xy in (("cog", det.targets.xy_cog), ("gaussian", det.targets.xy)):
            idx, dist = nearest(xy, truth)
            ok = dist < 0.5
            errors[name].append(xy[ok] - truth[idx[ok]])
    for name, chunks in errors.items():
        e = np.concatenate(chunks)
        mean = e.mean(axis=0)
        sem = e.std(axis=0, ddof=1) / np.sqrt(len(e))
        rmse = np.sqrt((e**2).mean(axis=0))
        flag = "met" if np.all(np.abs(mean) < 0.01) else "MISSED"
        print(
            f"  {name:<9s} n={len(e):4d}  bias x {mean[0]:+.4f} ± {sem[0]:.4f}, "
            f"y {mean[1]:+.4f} ± {sem[1]:.4f} px"
            f"   RMSE x {rmse[0]:.4f}, y {rmse[1]:.4f} px   (goal |bias| < 0.01 px: {flag})"
        )
        RESULTS.setdefault("bias", {})[name] = {
            "n": len(e),
            "bias_px": mean.tolist(),
            "sem_px": sem.tolist(),
            "rmse_px": rmse.tolist(),
        }


def _single_camera(cx: float, cy: float) -> Camera:
    pixel = PixelGeometry(0.0117, 0.0078, cx, cy, 48, 48)
    return Camera(Interior(-13.0), Exterior.look_at([0, 0, 3000], [0, 0, 0]), pixel)


def _crb(disc: Discs, settings: RenderSettings, cx: float, cy: float) -> np.ndarray:
    """Bound on (x, y) for unknown position, brightness and background (shape known)."""
    quiet = dataclasses.replace(settings, noise=False)
    d = 1e-3

    def mu(ccx: float, ccy: float, refl: float = 1.0) -> np.ndarray:
        discs = dataclasses.replace(disc, reflectance=np.array([refl]))
        out = render(_single_camera(ccx, ccy), discs, quiet, keep_expected=True).expected_dn
        assert out is not None
        return out.astype(np.float64).ravel()

    m = mu(cx, cy)
    jac = np.column_stack(
        [
            (mu(cx + d, cy) - mu(cx - d, cy)) / (2 * d),
            (mu(cx, cy + d) - mu(cx, cy - d)) / (2 * d),
            m - mu(cx, cy, 0.0),  # ∂μ/∂(brightness factor)
            np.ones_like(m),  # ∂μ/∂(background)
        ]
    )
    return cramer_rao_bound(jac, settings.sensor.noise_model().variance(m))[:2]


def bench_crb(trials: int) -> None:
    print("\nGaussian refinement vs the Cramér-Rao bound (one 8 mm target at 3 m, tilted 17°)")
    print("  level  peak    CRB x   CRB y   RMSE x  RMSE y  ratio x ratio y  CoG RMSE  (pixels)")
    disc = Discs(["a"], np.zeros((1, 3)), np.array([[0.0, 0.3, 1.0]]), np.array([8.0]))
    for level in (25, 50, 100, 200):
        settings = RenderSettings(lighting=Lighting(target_level_dn=level))
        noise = settings.sensor.noise_model()
        rng = np.random.default_rng(level)
        fit_err, cog_err, bounds, peaks = [], [], [], []
        for trial in range(trials):
            cx, cy = 24 + rng.uniform(-0.5, 0.5), 24 + rng.uniform(-0.5, 0.5)
            r = render(_single_camera(cx, cy), disc, settings, rng=rng)
            truth = r.truth.ellipse_px[0]
            if trial < 8:
                bounds.append(_crb(disc, settings, cx, cy))
            t = int(8 + 6 + 0.25 * level)
            det = detect(
                r.image,
                DetectOptions(threshold=t, gate=GATE, refine=RefineMethod.GAUSSIAN, noise=noise),
            )
            if len(det.targets) != 1 or not det.targets.refined[0]:
                continue
            peaks.append(det.targets.peak[0])
            fit_err.append(det.targets.xy[0] - truth)
            cog_err.append(det.targets.xy_cog[0] - truth)
        crb = np.sqrt(np.mean(np.square(bounds), axis=0))
        rmse = np.sqrt(np.mean(np.square(fit_err), axis=0))
        cog = np.sqrt(np.mean(np.square(cog_err)))
        ratio = rmse / crb
        print(
            f"  {level:5d} {np.median(peaks):5.0f}  {crb[0]:7.4f} {crb[1]:7.4f}  "
            f"{rmse[0]:7.4f} {rmse[1]:7.4f}  "
            f"{ratio[0]:7.2f} {ratio[1]:7.2f}  {cog:8.4f}   (n={len(fit_err)}; goal ratio ≤ 1.2: "
            f"{'met' if np.all(ratio <= 1.2) else 'MISSED'})"
        )
        RESULTS.setdefault("crb", []).append(
            {
                "level_dn": level,
                "peak_dn": float(np.median(peaks)),
                "crb_px": crb.tolist(),
                "rmse_px": rmse.tolist(),
                "ratio": ratio.tolist(),
                "cog_rmse_px": float(cog),
                "n": len(fit_err),
            }
        )
    print(
        f"  (an RMSE from n trials scatters by about ±{100 / np.sqrt(2 * trials):.0f} %: "
        "ratios below 1 are that)"
    )


def _blob_detector() -> cv2.SimpleBlobDetector:
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor = True
    p.blobColor = 255
    p.minThreshold = THRESHOLD
    p.maxThreshold = 250
    p.thresholdStep = 10
    p.minRepeatability = 2
    p.minDistBetweenBlobs = 2
    p.filterByArea = True
    p.minArea = 3
    p.maxArea = 144
    p.filterByCircularity = False
    p.filterByConvexity = False
    p.filterByInertia = False
    return cv2.SimpleBlobDetector_create(p)


def bench_blob_detector(frames: int) -> None:
    print(
        "\nSide by side with OpenCV SimpleBlobDetector on the same images (512 × 512, 16 targets)"
    )
    rng = np.random.default_rng(55)
    blob = _blob_detector()
    errs: dict[str, list[np.ndarray]] = {"spg": [], "spg+gauss": [], "opencv": []}
    t_spg, t_gauss, t_cv = [], [], []
    counts = {k: 0 for k in errs}
    total = 0
    noise = RenderSettings().sensor.noise_model()
    for k in range(frames):
        cam = camera(512, 512, seed=300 + k)
        discs = scatter(cam, 16, rng)
        r = render(cam, discs, rng=rng)
        truth = r.truth.ellipse_px[r.truth.visible]
        total += len(truth)
        opts = DetectOptions(threshold=THRESHOLD, gate=GATE)
        gopts = dataclasses.replace(opts, refine=RefineMethod.GAUSSIAN, noise=noise)
        image = r.image
        t_spg.append(timed(lambda i=image, o=opts: detect(i, o), 20, 2)["median_ms"])
        t_gauss.append(timed(lambda i=image, o=gopts: detect(i, o), 10, 2)["median_ms"])
        t_cv.append(timed(lambda i=image: blob.detect(i), 20, 2)["median_ms"])
        results = {
            "spg": detect(r.image, opts).targets.xy,
            "spg+gauss": detect(r.image, gopts).targets.xy,
            "opencv": np.array([kp.pt for kp in blob.detect(r.image)]).reshape(-1, 2),
        }
        for name, xy in results.items():
            idx, dist = nearest(xy, truth)
            ok = dist < 1.0
            counts[name] += len(set(idx[ok].tolist()))
            errs[name].append(xy[ok] - truth[idx[ok]])
    # cv2's keypoints use the same pixel-centre convention (integer = pixel centre).
    times = {"spg": np.median(t_spg), "spg+gauss": np.median(t_gauss), "opencv": np.median(t_cv)}
    rms = {k: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for k, v in errs.items()}
    for name in errs:
        print(
            f"  {name:<10s} time {times[name]:7.3f} ms/image   centroid RMSE {rms[name]:.4f} px   "
            f"found {counts[name]}/{total}"
        )
    print(
        f"  ratio opencv/spg: time {times['opencv'] / times['spg']:.1f}×, "
        f"error {rms['opencv'] / rms['spg']:.1f}× "
        f"(opencv/spg+gauss error {rms['opencv'] / rms['spg+gauss']:.1f}×)"
    )
    RESULTS["simple_blob_detector"] = {
        "time_ms": times,
        "rmse_px": rms,
        "found": counts,
        "targets": total,
    }


# ---------------------------------------------------------------------------------------------


def bench_search_speed(repeat: int) -> None:
    print("\nFull-image search + centring (threshold given, no refinement)")
    # The 2048 × 2048 chip is the same size as the 512 × 512 one, with pixels a quarter as big
    # (so the targets are 4 × larger in pixels, as on a modern sensor behind the same lens).
    for size, n, goal in ((512, 12, 1.0), (2048, 100, 10.0)):
        rng = np.random.default_rng(size)
        scale = size / 512
        pixel = PixelGeometry.centred(0.0117 / scale, 0.0078 / scale, size, size)
        cam = Camera(Interior(-13.0), Exterior.look_at([0, 0, 3000], [0, 0, 0]), pixel)
        discs = scatter(cam, n, rng)
        settings = RenderSettings(quality=RenderQuality.FAST, supersample=4)
        r = render(cam, discs, settings, rng=rng)
        gate = SizeGate(2, 2, int(12 * scale), int(12 * scale))
        for method in SearchMethod:
            opts = DetectOptions(threshold=THRESHOLD, gate=gate, method=method)
            k = len(detect(r.image, opts).targets)
            show_time(
                f"{size}×{size}, {n} targets, {method.value} (found {k})",
                timed(lambda i=r.image, o=opts: detect(i, o), repeat),
                goal,
            )


def bench_windows(repeat: int) -> None:
    print("\nWindowed centring (§8.5): 24 windows of 9 × 9 pixels on a 512 × 512 frame")
    rng = np.random.default_rng(24)
    cam = camera(512, 512, seed=24)
    assert cam.pixel is not None
    discs = scatter(cam, 24, rng)
    r = render(cam, discs, RenderSettings(quality=RenderQuality.FAST, supersample=4), rng=rng)
    predicted = r.truth.ellipse_px + rng.normal(0, 0.5, (24, 2))
    predicted_mm = cam.pixel.to_image_mm(predicted)
    rays = tuple(
        RayWindow(
            camera=0,
            target=k,
            predicted_px=predicted[k],
            predicted_mm=predicted_mm[k],
            target_half_px=np.array([2.0, 2.0]),
            movement_px=np.array([1.0, 1.0]),
            half_px=np.array([4, 4], dtype=np.int64),
            usable=True,
        )
        for k in range(24)
    )
    layout = WindowLayout(
        rays, ((512, 512),), ((cam.pixel.sh, cam.pixel.sv),), tuple(range(24)), ()
    )
    centring = WindowCentring(layout, [THRESHOLD])
    show_time(
        "WindowCentring.measure (the monitoring loop's centring)",
        timed(lambda: centring.measure([r.image]), repeat * 20),
        0.1,
    )
    m = np.array(centring.measure([r.image]))
    sh, sv = cam.pixel.sh, cam.pixel.sv
    found = predicted + np.column_stack([m[:, 1] / m[:, 0] / sh, -m[:, 2] / m[:, 0] / sv])
    print(
        f"  all present: {bool(np.all(m[:, 0] > 0))}; "
        f"max |centre − truth| {np.abs(found - r.truth.ellipse_px).max():.3f} px"
    )


def bench_render(repeat: int) -> None:
    print(
        "\nRenderer: three 512 × 512 frames (the simulator's fast path), 8 targets each, "
        "with distractors"
    )
    rng = np.random.default_rng(3)
    cams = [camera(512, 512, seed=s) for s in (1, 2, 3)]
    discs = [scatter(c, 8, rng, spread=0.3) for c in cams]
    for s in (2, 4):
        settings = RenderSettings(quality=RenderQuality.FAST, supersample=s)
        renderers = []
        for c, d in zip(cams, discs, strict=True):
            boxes = target_boxes(c, d, settings)
            renderers.append(
                FrameRenderer(
                    c,
                    settings,
                    random_distractors(rng, 512, 512, avoid=boxes[boxes[:, 2] > 0]),
                    rng,
                )
            )

        def three(renderers: list[FrameRenderer] = renderers) -> None:
            for f, d in zip(renderers, discs, strict=True):
                f.render(d, rng)

        show_time(f"FrameRenderer, FAST, supersample {s}: three frames", timed(three, repeat), None)
    full = RenderSettings()
    show_time(
        "render(), EXACT, supersample 8: one complete frame",
        timed(lambda: render(cams[0], discs[0], full, rng=rng), max(repeat // 5, 5)),
        None,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer frames and repeats")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args()
    q = args.quick
    RESULTS["meta"] = {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "opencv_threads": cv2.getNumThreads(),
        "quick": q,
    }
    print(
        f"bench_imaging: Python {RESULTS['meta']['python']}, numpy {np.__version__}, "
        f"OpenCV {cv2.__version__}, {os.cpu_count()} CPUs"
    )
    bench_search_speed(30 if q else 100)
    bench_windows(30 if q else 100)
    bench_render(10 if q else 40)
    bench_detection(5 if q else 20)
    bench_bias(8 if q else 30)
    bench_crb(60 if q else 200)
    bench_blob_detector(4 if q else 10)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(RESULTS, fh, indent=2)


if __name__ == "__main__":
    main()
