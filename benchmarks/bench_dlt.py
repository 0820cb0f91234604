"""Benchmark: DLT calibration of one camera from 12 control points (issue 2: well under 1 ms).

Measures, in one run on the same problem (12 targets of the control frame, 0.002 mm noise):

* ``calibrate_dlt`` end to end (linear solution, normalised Gauss-Newton, covariance, snooping),
  without distortion and with k1;
* the iterative solve alone: :func:`spg.geometry.lsq.gauss_newton` versus
  ``scipy.optimize.least_squares`` (``lm`` and ``trf``) on the same residuals, analytic Jacobian
  and provisional values — the peer ratio;
* issue 15: ``calibrate_dlt`` on all 40 targets of the control frame with its full statistics
  (σ̂0, covariance, standardized residuals, data snooping) against ``cv2.calibrateCamera`` with
  ``CALIB_USE_INTRINSIC_GUESS`` on the same 40 points in pixels (one view, distortion fixed at
  zero as in the DLT without additional parameters; it returns the RMS reprojection error, no
  covariance) and ``cv2.calibrateCameraExtended`` (also the parameters' standard deviations),
  timed in turn in the same rounds (``benchmarks/_paired.py``), ratio per round.  The models
  differ (OpenCV: fx, fy, cx, cy and 6 exterior parameters; the DLT: 11), the task is the same:
  one camera from 40 known points.

Prints median and spread (interquartile range, 5th-95th percentile) in microseconds and one
JSON object with run metadata.  Usage: ``uv run --frozen python benchmarks/bench_dlt.py``.
"""

from __future__ import annotations

import json
import os
import platform
from importlib.resources import files

import cv2
import numpy as np
import scipy
from scipy.optimize import least_squares

from _paired import paired, ratio
from _timing import repeat_argument, timeit
from spg.formats.points import parse_points
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import DistortionModel
from spg.geometry.dlt_calibration import calibrate_dlt
from spg.geometry.dlt_problem import DLTProblem
from spg.geometry.lsq import gauss_newton

#: Pixel pitch of the simulated sensor for OpenCV, mm, and its size in pixels.
PITCH_MM = 0.01
SENSOR = (1600, 1200)


def forty_point_cases(rounds: int) -> tuple[dict[str, dict], dict[str, float], dict[str, float]]:
    """``calibrate_dlt`` on 40 points with statistics against OpenCV's calibration (issue 15)."""
    frame = parse_points(files("spg.data").joinpath("control_frame_40.txt").read_text(), 3)
    X, ids = frame.values, list(frame.ids)
    centre = X.mean(axis=0)
    exterior = Exterior.look_at(centre + np.array([-900.0, 500.0, 2600.0]), centre)
    rng = np.random.default_rng(3)
    camera = Camera(Interior(-16.0, 0.05, -0.03), exterior)
    x_mm = camera.project(X) + rng.normal(0, 0.002, (len(X), 2))
    # The same observations in pixels (column right, row down) for OpenCV.
    cx, cy = SENSOR[0] / 2.0, SENSOR[1] / 2.0
    px = np.column_stack([cx + x_mm[:, 0] / PITCH_MM, cy - x_mm[:, 1] / PITCH_MM])
    obj = [X.astype(np.float32)]
    img = [px.astype(np.float32)]
    f_px = 16.0 / PITCH_MM
    K0 = np.array([[f_px * 1.02, 0.0, cx], [0.0, f_px * 1.02, cy], [0.0, 0.0, 1.0]])
    flags = (
        cv2.CALIB_USE_INTRINSIC_GUESS
        | cv2.CALIB_ZERO_TANGENT_DIST
        | cv2.CALIB_FIX_K1
        | cv2.CALIB_FIX_K2
        | cv2.CALIB_FIX_K3
    )

    def opencv() -> object:
        return cv2.calibrateCamera(obj, img, SENSOR, K0.copy(), np.zeros(5), flags=flags)

    def opencv_extended() -> object:
        return cv2.calibrateCameraExtended(obj, img, SENSOR, K0.copy(), np.zeros(5), flags=flags)

    ours = calibrate_dlt(X, x_mm, ids)
    rms_px = float(opencv()[0])
    cases = {
        "calibrate_dlt_40_stats": lambda: calibrate_dlt(X, x_mm, ids),
        "cv2_calibrateCamera_40": opencv,
        "cv2_calibrateCameraExtended_40": opencv_extended,
    }
    stats, samples = paired(cases, rounds)
    ratios = {
        "calibrate_dlt 40 / cv2.calibrateCamera 40": ratio(
            samples, "calibrate_dlt_40_stats", "cv2_calibrateCamera_40"
        ),
        "calibrate_dlt 40 / cv2.calibrateCameraExtended 40": ratio(
            samples, "calibrate_dlt_40_stats", "cv2_calibrateCameraExtended_40"
        ),
    }
    # Both fit the data to its noise: σ̂0 (image mm) and OpenCV's RMS error (pixels → mm).
    fit = {"dlt_sigma0_mm": ours.sigma0, "opencv_rms_mm": rms_px * PITCH_MM}
    return stats, ratios, fit


TWELVE = ["1", "2", "3", "4", "11", "12", "13", "14", "31", "32", "33", "34"]


def main() -> None:
    repeat = repeat_argument(__doc__, 2000)
    frame = parse_points(files("spg.data").joinpath("control_frame_40.txt").read_text(), 3)
    centre = frame.values.mean(axis=0)
    table = frame.subset(TWELVE)
    X, ids = table.values, list(table.ids)
    exterior = Exterior.look_at(centre + np.array([-900.0, 500.0, 2600.0]), centre)
    rng = np.random.default_rng(0)
    plain = Camera(Interior(-16.0, 0.05, -0.03), exterior)
    x_plain = plain.project(X) + rng.normal(0, 0.002, (12, 2))
    lens = Camera(Interior(-16.0, 0.05, -0.03, BrownDistortion(k1=3e-4)), exterior)
    x_lens = lens.project(X) + rng.normal(0, 0.002, (12, 2))

    problem = DLTProblem(X, x_plain, ())
    theta0, _ = problem.linear()
    assert theta0 is not None

    def ours() -> object:
        return gauss_newton(problem.residual, problem.jacobian, theta0)

    def scipy_lm() -> object:
        return least_squares(problem.residual, theta0, jac=problem.jacobian, method="lm")

    def scipy_trf() -> object:
        return least_squares(problem.residual, theta0, jac=problem.jacobian, method="trf")

    # Same answer before timing anything.
    ref = scipy_lm()
    got = ours()
    agree = float(np.max(np.abs(got.x - ref.x)) / np.max(np.abs(ref.x)))  # type: ignore[attr-defined]

    results = {
        "calibrate_dlt_12_none": timeit(lambda: calibrate_dlt(X, x_plain, ids), repeat),
        "calibrate_dlt_12_k1": timeit(
            lambda: calibrate_dlt(X, x_lens, ids, distortion=DistortionModel.K1), repeat
        ),
        "solve_gauss_newton": timeit(ours, repeat),
        "solve_scipy_least_squares_lm": timeit(scipy_lm, repeat),
        "solve_scipy_least_squares_trf": timeit(scipy_trf, repeat),
    }
    forty, peer_ratios, fit = forty_point_cases(max(200, repeat // 2))
    results.update(forty)
    ratio_lm = (
        results["solve_gauss_newton"]["median_us"]
        / results["solve_scipy_least_squares_lm"]["median_us"]
    )
    ratio_trf = (
        results["solve_gauss_newton"]["median_us"]
        / results["solve_scipy_least_squares_trf"]["median_us"]
    )

    print(f"DLT calibration, 12 points, {repeat} runs each (microseconds)")
    print(f"{'case':34s} {'median':>9s} {'IQR':>8s} {'p05':>8s} {'p95':>8s}")
    for name, r in results.items():
        print(
            f"{name:34s} {r['median_us']:9.1f} {r['iqr_us']:8.1f} "
            f"{r['p05_us']:8.1f} {r['p95_us']:8.1f}"
        )
    print(f"gauss_newton / scipy lm  = {ratio_lm:.2f}   (same solution to {agree:.1e} relative)")
    print(f"gauss_newton / scipy trf = {ratio_trf:.2f}")
    print("ours / peer, median of the per-round ratios (below 1: SPG faster; goal <= 1):")
    for name, value in peer_ratios.items():
        print(f"  {name:52s} {value:6.2f}")
    print(
        f"  fits: DLT sigma0 {fit['dlt_sigma0_mm']:.5f} mm, "
        f"OpenCV RMS {fit['opencv_rms_mm']:.5f} mm"
    )
    meta = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "opencv": cv2.__version__,
        "load_1min": os.getloadavg()[0],
    }
    print(f"load average (1 min) {meta['load_1min']:.1f} on {os.cpu_count()} cores")
    print(
        json.dumps(
            {
                "benchmark": "dlt",
                "results": results,
                "ratio_vs_scipy_lm": ratio_lm,
                "ratio_vs_scipy_trf": ratio_trf,
                "peer_ratios": peer_ratios,
                "fit": fit,
                "meta": meta,
            }
        )
    )


if __name__ == "__main__":
    main()
