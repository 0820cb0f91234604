"""Benchmark: intersection of 8 targets from 3 cameras and a similarity transform of 8 points.

Issue 2 asks for each to be well under 1 ms, because the monitoring loop (§8.5) runs them on
every video frame.  Measured in one run on the same synthetic problems:

Intersection (3 DLT cameras at the NAC stations about 3 m away, 8 targets, 0.001 mm noise):

* ``intersect`` — the batch form (all 8 targets at once, statuses, covariances);
  (the monitoring loop's per-target path, :class:`spg.geometry.monitoring.LinearisedIntersections`,
  is measured inside the loop by ``bench_monitoring.py``);
* the peer: ``scipy.optimize.least_squares`` (``lm``, analytic Jacobian) on the same image-space
  residuals from the same linear solution, 8 targets one after the other.

Intersection of 40 targets with full statistics against the independent peers (issue 15), timed
in turn in the same rounds (``benchmarks/_paired.py``), the ratios per round:

* ``intersect`` 40 × 3 cameras (point, covariance, σ̂0, residuals, condition, status per target)
  and 40 × 2, on the kernel it runs (the compiled one of ``src/spg/native/intersect.c`` when
  ``spg.native.status()`` says "loaded", printed with the figures), and 40 × 3 on the numpy
  reference path as well;
* a vectorised numpy N-view triangulation as its best user would write it (the homogeneous
  ``(x·p3 − p1, y·p3 − p2)`` rows of every view stacked per target, one batched SVD, no
  statistics), 40 × 3;
* ``cv2.triangulatePoints`` (OpenCV's two-view DLT, no statistics), 40 × 2.

Similarity (8 reference targets, 0.3 mm noise, a 130° rotation):

* ``fit_similarity`` — closed form, Gauss-Newton, covariance, propagated stds, data snooping;
* ``similarity_closed_form`` — the non-iterative monitoring transform (§8.5);
* the bare solve, :func:`spg.geometry.lsq.gauss_newton` on the 7-parameter residuals;
* peers: ``scipy.optimize.least_squares`` (``lm``) on the same residuals from the same
  provisional values (a solve only, no statistics), and
  ``scipy.spatial.transform.Rotation.align_vectors`` (Kabsch, rotation only) for the closed form.

Prints median and spread (interquartile range, 5th-95th percentile) in microseconds, the ratios
to the peers, and one JSON object with run metadata.
Usage: ``uv run --frozen python benchmarks/bench_core.py [runs]``.
"""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Callable

import cv2
import numpy as np
import scipy
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from _paired import paired, ratio
from _timing import numpy_kernels, repeat_argument, timeit
from spg import native
from spg.geometry import similarity_fit as sim
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import DLTCamera
from spg.geometry.intersection import Intersections, intersect
from spg.geometry.lsq import gauss_newton
from spg.geometry.ray_normals import linear_solution
from spg.geometry.rotation import matrix_from_axis_angle
from spg.geometry.similarity import similarity_closed_form, umeyama
from spg.geometry.similarity_fit import fit_similarity

STATIONS = (
    ([0.0, 2121.0, 2121.0], (0.0, 0.0, -1.0)),
    ([3000.0, 0.0, 0.0], (0.0, 1.0, 0.0)),
    ([0.0, 100.0, -3000.0], (0.0, 1.0, 0.0)),
)


def intersection_cases(repeat: int, distortion: bool) -> tuple[dict[str, dict], float]:
    rng = np.random.default_rng(0)
    lens = BrownDistortion(k1=5e-3) if distortion else None
    cams = [
        DLTCamera.from_camera(
            Camera(Interior(-13.0, 0.02, -0.01, lens), Exterior.look_at(c, [0, 0, 0], up))
        )
        for c, up in STATIONS
    ]
    targets = rng.uniform(-150.0, 150.0, (8, 3))
    obs = np.stack([c.project(targets) for c in cams]) + rng.normal(0.0, 0.001, (3, 8, 2))
    ideal = np.stack([c.undistort(obs[k]) for k, c in enumerate(cams)])  # (3, 8, 2)
    P = np.stack([c.projection_matrix for c in cams])
    batch = intersect(cams, obs)

    def residual_jacobian(n: int) -> tuple[Callable, Callable]:
        xy = ideal[:, n]

        def residual(x: np.ndarray) -> np.ndarray:
            h = P[:, :, :3] @ x + P[:, :, 3]
            return (h[:, :2] / h[:, 2:] - xy).ravel()

        def jacobian(x: np.ndarray) -> np.ndarray:
            h = P[:, :, :3] @ x + P[:, :, 3]
            uv = h[:, :2] / h[:, 2:]
            J = (P[:, :2, :3] - uv[:, :, None] * P[:, None, 2, :3]) / h[:, 2, None, None]
            return J.reshape(-1, 3)

        return residual, jacobian

    problems = [residual_jacobian(n) for n in range(8)]
    # Every solver starts from the same linear solution (what intersect() starts from).
    x0 = linear_solution(P, ideal, np.ones((3, 8, 1)))

    def scipy_all() -> list[np.ndarray]:
        return [least_squares(f, x0[n], jac=j, method="lm").x for n, (f, j) in enumerate(problems)]

    agree = float(np.max(np.abs(np.array(scipy_all()) - batch.points)))
    tag = "k1" if distortion else "ideal"
    return {
        f"intersect_batch_8x3_{tag}": timeit(lambda: intersect(cams, obs), repeat),
        f"scipy_lm_8x3_{tag}": timeit(scipy_all, max(50, repeat // 10)),
    }, agree


def numpy_triangulate(P: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The peer: ``(N, 3)`` points from ``(C, 3, 4)`` P and ``(C, N, 2)`` ideal image points."""
    rows = xy[..., None] * P[:, None, 2, None, :] - P[:, None, :2, :]  # (C, N, 2, 4)
    A = rows.transpose(1, 0, 2, 3).reshape(xy.shape[1], -1, 4)
    h = np.linalg.svd(A)[2][:, -1]
    return h[:, :3] / h[:, 3:]


def peer_intersection_cases(
    rounds: int,
) -> tuple[dict[str, dict], dict[str, float], float, float]:
    """40 targets, 3 cameras: ``intersect`` with statistics against numpy and OpenCV."""
    rng = np.random.default_rng(2)
    cams = [
        DLTCamera.from_camera(
            Camera(Interior(-13.0, 0.02, -0.01), Exterior.look_at(c, [0, 0, 0], up))
        )
        for c, up in STATIONS
    ]
    targets = rng.uniform(-150.0, 150.0, (40, 3))
    obs = np.stack([c.project(targets) for c in cams]) + rng.normal(0.0, 0.001, (3, 40, 2))
    P = np.stack([c.projection_matrix for c in cams])
    P0, P1 = P[0], P[1]
    x0, x1 = np.ascontiguousarray(obs[0].T), np.ascontiguousarray(obs[1].T)
    two = cams[:2]
    obs2 = obs[:2]

    def cv2_two() -> np.ndarray:
        h = cv2.triangulatePoints(P0, P1, x0, x1)
        return (h[:3] / h[3]).T

    ours3 = intersect(cams, obs)
    ours2 = intersect(two, obs2)
    # The same points (the peers minimise algebraic, not image, residuals: near, not equal).
    agree = max(
        float(np.max(np.abs(numpy_triangulate(P, obs) - ours3.points))),
        float(np.max(np.abs(cv2_two() - ours2.points))),
    )

    def numpy_path() -> Intersections:
        with numpy_kernels():
            return intersect(cams, obs)

    # The kernel that ran against the numpy reference path: the same results to rounding.
    reference = numpy_path()
    paths = max(
        float(np.max(np.abs(reference.points - ours3.points))),
        float(np.max(np.abs(reference.covariance - ours3.covariance) / reference.covariance.max())),
    )

    cases = {
        "intersect_stats_40x3": lambda: intersect(cams, obs),
        "intersect_stats_40x3_numpy": numpy_path,
        "numpy_svd_triangulation_40x3": lambda: numpy_triangulate(P, obs),
        "intersect_stats_40x2": lambda: intersect(two, obs2),
        "cv2_triangulatePoints_40x2": cv2_two,
    }
    stats, samples = paired(cases, rounds)
    ratios = {
        "intersect 40x3 / numpy SVD 40x3": ratio(
            samples, "intersect_stats_40x3", "numpy_svd_triangulation_40x3"
        ),
        "intersect 40x3 numpy path / numpy SVD 40x3": ratio(
            samples, "intersect_stats_40x3_numpy", "numpy_svd_triangulation_40x3"
        ),
        "intersect 40x2 / cv2.triangulatePoints 40x2": ratio(
            samples, "intersect_stats_40x2", "cv2_triangulatePoints_40x2"
        ),
        "intersect 40x3 / cv2.triangulatePoints 40x2": ratio(
            samples, "intersect_stats_40x3", "cv2_triangulatePoints_40x2"
        ),
    }
    return stats, ratios, agree, paths


def similarity_cases(repeat: int) -> tuple[dict[str, dict], float]:
    rng = np.random.default_rng(1)
    old = rng.uniform(-90.0, 90.0, (8, 3))
    R = matrix_from_axis_angle(np.radians(130.0) * np.array([0.48, -0.6, 0.64]))
    new = np.array([-210.0, 35.0, 1700.0]) + 1.004 * old @ R.T + rng.normal(0.0, 0.3, old.shape)
    a0, b0 = old - old.mean(axis=0), new - new.mean(axis=0)
    s0, R0 = umeyama(a0, b0, None)
    x0 = np.array([0.0, 0.0, 0.0, s0, 0.0, 0.0, 0.0])

    def residual(x: np.ndarray) -> np.ndarray:
        return (sim._model(x, a0, R0, True, 1.0) - b0).ravel()

    def jacobian(x: np.ndarray) -> np.ndarray:
        return sim._jacobian(x, a0, R0, True, 1.0)

    def scipy_lm() -> object:
        return least_squares(residual, x0, jac=jacobian, method="lm")

    def ours_solve() -> object:
        return gauss_newton(residual, jacobian, x0)

    def kabsch() -> object:
        return Rotation.align_vectors(b0, a0)

    fit = fit_similarity(old, new, source="scan", target="beam")
    ref = least_squares(residual, x0, jac=jacobian, method="lm").x
    agree = float(np.max(np.abs(ref - fit.parameters)))
    return {
        "fit_similarity_8": timeit(
            lambda: fit_similarity(old, new, source="scan", target="beam"), repeat
        ),
        "similarity_closed_form_8": timeit(
            lambda: similarity_closed_form(old, new, source="scan", target="beam"), repeat
        ),
        "gauss_newton_similarity_8": timeit(ours_solve, repeat),
        "scipy_lm_similarity_8": timeit(scipy_lm, repeat),
        "scipy_align_vectors_8": timeit(kabsch, repeat),
    }, agree


def main() -> None:
    repeat = repeat_argument(__doc__, 2000)
    results: dict[str, dict] = {}
    ideal, agree_i = intersection_cases(repeat, distortion=False)
    lens, agree_k = intersection_cases(repeat, distortion=True)
    simil, agree_s = similarity_cases(repeat)
    peers, peer_ratios, agree_p, paths = peer_intersection_cases(repeat)
    results.update(ideal)
    results.update(lens)
    results.update(simil)
    results.update(peers)

    def ratio(peer: str, ours: str) -> float:
        return results[peer]["median_us"] / results[ours]["median_us"]

    pairs = {
        "scipy_lm / intersect_batch (ideal)": ("scipy_lm_8x3_ideal", "intersect_batch_8x3_ideal"),
        "scipy_lm / intersect_batch (k1)": ("scipy_lm_8x3_k1", "intersect_batch_8x3_k1"),
        "scipy_lm / fit_similarity (all stats)": ("scipy_lm_similarity_8", "fit_similarity_8"),
        "scipy_lm / lsq.gauss_newton (solve)": (
            "scipy_lm_similarity_8",
            "gauss_newton_similarity_8",
        ),
        "align_vectors / closed_form": ("scipy_align_vectors_8", "similarity_closed_form_8"),
    }
    ratios = {name: ratio(*pair) for name, pair in pairs.items()}
    print("Intersection (8 targets x 3 cameras) and similarity (8 points), microseconds")
    print(f"{'case':30s} {'median':>9s} {'IQR':>8s} {'p05':>8s} {'p95':>8s} {'runs':>6s}")
    for name, r in results.items():
        print(
            f"{name:30s} {r['median_us']:9.1f} {r['iqr_us']:8.1f} "
            f"{r['p05_us']:8.1f} {r['p95_us']:8.1f} {r['runs']:6d}"
        )
    for name, value in ratios.items():
        print(f"{name:40s} {value:6.2f}x")
    state = native.status()
    kernel = "native (intersect.c)" if state.available else f"numpy ({state.reason})"
    print(f"intersect ran on the {kernel} kernel")
    print("ours / peer, median of the per-round ratios (below 1: SPG faster; goal <= 1):")
    for name, value in peer_ratios.items():
        print(f"  {name:46s} {value:6.2f}")
    print(f"  peers' points within {agree_p:.1e} mm of intersect's")
    print(f"  numpy path within {paths:.1e} (points mm, covariances relative) of the kernel run")
    print(
        f"same solutions: intersection {max(agree_i, agree_k):.1e} mm, "
        f"similarity parameters {agree_s:.1e}"
    )
    meta = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    load = os.getloadavg()[0]
    meta["load_1min"] = load
    meta["native"] = state.reason
    print(f"load average (1 min) {load:.1f} on {os.cpu_count()} cores")
    out = {"results": results, "ratios": ratios, "peer_ratios": peer_ratios, "meta": meta}
    print(json.dumps({"benchmark": "core", **out}))


if __name__ == "__main__":
    main()
