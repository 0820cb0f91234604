"""Benchmark: DLT calibration of one camera from 12 control points (issue 2: well under 1 ms).

Measures, in one run on the same problem (12 targets of the control frame, 0.002 mm noise):

* ``calibrate_dlt`` end to end (linear solution, normalised Gauss-Newton, covariance, snooping),
  without distortion and with k1;
* the iterative solve alone: :func:`spg.geometry.lsq.gauss_newton` versus
  ``scipy.optimize.least_squares`` (``lm`` and ``trf``) on the same residuals, analytic Jacobian
  and provisional values — the peer ratio.  (OpenCV's ``calibrateCamera`` solves a different
  model and is not comparable.)

Prints median and spread (interquartile range, 5th-95th percentile) in microseconds and one
JSON object with run metadata.  Usage: ``uv run --frozen python benchmarks/bench_dlt.py``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from importlib.resources import files

import numpy as np
import scipy
from scipy.optimize import least_squares

from _timing import timeit
from spg.formats.points import parse_points
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import DistortionModel
from spg.geometry.dlt_calibration import calibrate_dlt
from spg.geometry.dlt_problem import DLTProblem
from spg.geometry.lsq import gauss_newton

TWELVE = ["1", "2", "3", "4", "11", "12", "13", "14", "31", "32", "33", "34"]


def main() -> None:
    repeat = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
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
    meta = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    print(
        json.dumps(
            {
                "benchmark": "dlt",
                "results": results,
                "ratio_vs_scipy_lm": ratio_lm,
                "ratio_vs_scipy_trf": ratio_trf,
                "meta": meta,
            }
        )
    )


if __name__ == "__main__":
    main()
