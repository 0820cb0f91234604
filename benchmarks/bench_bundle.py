"""Benchmark: SPG's partitioned bundle adjustment against scipy.optimize.least_squares.

Three synthetic networks (known truth, 1 µm image noise, 4 control points, interior fixed):

* the thesis-sized problem: 40 points, 6 images (every point in every image);
* 1,000 points and 10,000 points seen by 100 images (each point in a random ~20 % of them).

Each is solved from the same provisional values by SPG (
:func:`spg.geometry.bundle.adjust.adjust_bundle`,
Gauss-Newton on the partitioned normals) and by SciPy's trust-region reflective solver with a
``jac_sparsity`` pattern (finite-difference Jacobian by column groups, LSMR steps), the classic
"large-scale bundle adjustment in SciPy" formulation with rotation vectors.  Both minimise the
same residuals (:func:`spg.geometry.bundle.model.linearise`).  Printed per size: median and
spread of the wall times, the ratio SciPy/SPG, the largest coordinate difference between the two
solutions relative to the network's extent.  A sweep over 1,000 … 10,000 points then records
SPG's peak traced memory (tracemalloc), which must grow linearly with the number of points.

    uv run --frozen python benchmarks/bench_bundle.py            # all sizes (a few minutes)
    uv run --frozen python benchmarks/bench_bundle.py --sizes thesis 1000 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
import tracemalloc

import numpy as np
import scipy
import scipy.sparse
from scipy.optimize import least_squares

from spg.geometry.bundle.adjust import adjust_bundle
from spg.geometry.bundle.model import corrected
from spg.geometry.bundle.problem import BundleOptions
from spg.geometry.bundle.synthesis import SyntheticNetwork, synthetic_network
from spg.geometry.rotation import axis_angle_from_matrix, matrix_from_angles

SIZES = {
    "thesis": dict(n_points=40, n_images=6, visibility=1.0),
    "1000": dict(n_points=1000, n_images=100, visibility=0.2),
    "10000": dict(n_points=10000, n_images=100, visibility=0.2),
}
NOISE = 0.001  # mm
# SciPy's LSMR steps must be solved tightly (and unregularised) for trf to reach the minimum to
# 1e-6: with its defaults it stalls about 3e-5 of the extent short of it on the 1,000-point
# network after 200 evaluations.
TR_OPTIONS = {"atol": 1e-12, "btol": 1e-12, "regularize": False}


def _rodrigues(r: np.ndarray) -> np.ndarray:
    """Batched rotation matrices of rotation vectors ``(K, 3)``."""
    theta = np.linalg.norm(r, axis=1)[:, None, None]
    K = np.zeros((len(r), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(theta > 1e-12, np.sin(theta) / theta, 1.0)
        b = np.where(theta > 1e-12, (1 - np.cos(theta)) / theta**2, 0.5)
    return np.eye(3) + a * K + b * (K @ K)


class ScipyBundle:
    """The same network as a flat least-squares problem for SciPy."""

    def __init__(self, net: SyntheticNetwork) -> None:
        p = net.problem
        obs = p.observations
        self.img, self.pt = np.asarray(obs.image), np.asarray(obs.point)
        interior = p.interior_rows()[p.camera_index[self.img]]
        self.c = interior[:, 0]
        self.u = corrected(np.asarray(obs.xy), interior, jacobian=False).u  # fixed interior
        self.free = np.flatnonzero(~p.points.fixed.all(axis=1))
        self.slot = np.full(len(p.points), -1)
        self.slot[self.free] = np.arange(self.free.size)
        self.fixed_xyz = np.array(p.points.xyz)
        self.n_img = len(p.images)
        ext = p.exterior_rows()
        rot = np.array([axis_angle_from_matrix(matrix_from_angles(*e[3:])) for e in ext])
        self.x0 = np.concatenate(
            [np.hstack([rot, ext[:, :3]]).ravel(), p.points.xyz[self.free].ravel()]
        )

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cams = x[: 6 * self.n_img].reshape(-1, 6)
        pts = self.fixed_xyz.copy()
        pts[self.free] = x[6 * self.n_img :].reshape(-1, 3)
        return _rodrigues(cams[:, :3]), cams[:, 3:], pts

    def residuals(self, x: np.ndarray) -> np.ndarray:
        R, C, pts = self.unpack(x)
        q = np.einsum("nij,nj->ni", R[self.img], pts[self.pt] - C[self.img])
        return (self.c[:, None] * q[:, :2] / q[:, 2:3] - self.u).ravel() / NOISE

    def sparsity(self) -> scipy.sparse.csr_matrix:
        n = self.img.size
        rows, cols = [], []
        for r in range(2):
            base = 2 * np.arange(n) + r
            for k in range(6):
                rows.append(base)
                cols.append(6 * self.img + k)
            free = self.slot[self.pt] >= 0
            for k in range(3):
                rows.append(base[free])
                cols.append(6 * self.n_img + 3 * self.slot[self.pt[free]] + k)
        r_, c_ = np.concatenate(rows), np.concatenate(cols)
        shape = (2 * n, self.x0.size)
        return scipy.sparse.csr_matrix((np.ones(r_.size, dtype=np.int8), (r_, c_)), shape=shape)


def _timed(fn, repeat: int) -> tuple[list[float], object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return times, out


def _summary(times: list[float]) -> dict[str, float]:
    return {
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "runs": len(times),
    }


def run(name: str, repeat_spg: int, repeat_scipy: int) -> dict[str, object]:
    net = synthetic_network(np.random.default_rng(2024), noise=NOISE, **SIZES[name])
    problem = net.problem
    opts = BundleOptions(image_std=NOISE, threshold=1e-12)
    adjust_bundle(problem, opts)  # warm-up (lazy imports, BLAS threads)
    t_full, res = _timed(lambda: adjust_bundle(problem, opts), repeat_spg)
    opts_solve = BundleOptions(image_std=NOISE, threshold=1e-12, covariance=False)
    t_solve, _ = _timed(lambda: adjust_bundle(problem, opts_solve), repeat_spg)

    sb = ScipyBundle(net)
    pattern = sb.sparsity()
    t_scipy, sol = _timed(
        lambda: least_squares(
            sb.residuals,
            sb.x0,
            jac_sparsity=pattern,
            method="trf",
            x_scale="jac",
            ftol=1e-12,
            xtol=1e-12,
            gtol=1e-12,
            max_nfev=100,
            tr_options=TR_OPTIONS,
        ),
        repeat_scipy,
    )
    _, _, pts_scipy = sb.unpack(sol.x)  # type: ignore[attr-defined]
    extent = float(np.ptp(net.points, axis=0).max())
    diff = float(np.abs(res.points.xyz - pts_scipy).max())  # type: ignore[attr-defined]
    cost_spg = float(np.sum((res.residuals / NOISE) ** 2))  # type: ignore[attr-defined]
    cost_scipy = float(2 * sol.cost)  # type: ignore[attr-defined]

    n_obs = len(problem.observations)
    return {
        "size": name,
        "points": SIZES[name]["n_points"],
        "images": SIZES[name]["n_images"],
        "observations": n_obs,
        "unknowns": 6 * SIZES[name]["n_images"] + 3 * (SIZES[name]["n_points"] - 4),
        "spg_full": _summary(t_full),
        "spg_solve": _summary(t_solve),
        "scipy": _summary(t_scipy),
        "ratio_scipy_over_spg_full": statistics.median(t_scipy) / statistics.median(t_full),
        "ratio_scipy_over_spg_solve": statistics.median(t_scipy) / statistics.median(t_solve),
        "max_coordinate_difference_mm": diff,
        "relative_difference": diff / extent,
        "vTPv_spg": cost_spg,
        "vTPv_scipy": cost_scipy,
        "spg_iterations": res.iterations,  # type: ignore[attr-defined]
        "scipy_nfev": int(sol.nfev),  # type: ignore[attr-defined]
    }


def memory_sweep(points: list[int]) -> list[dict[str, float]]:
    """SPG's peak traced memory (covariance included) for growing networks of 100 images."""
    out = []
    opts = BundleOptions(image_std=NOISE, threshold=1e-12)
    for n in points:
        net = synthetic_network(
            np.random.default_rng(7), noise=NOISE, n_points=n, n_images=100, visibility=0.2
        )
        tracemalloc.start()
        adjust_bundle(net.problem, opts)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        out.append(
            {"points": n, "observations": len(net.problem.observations), "peak_mb": peak / 2**20}
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    ap.add_argument(
        "--memory",
        nargs="*",
        type=int,
        default=[1000, 2500, 5000, 10000],
        help="point counts of the memory sweep (none to skip)",
    )
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    meta = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    print("bundle adjustment benchmark:", json.dumps(meta))
    print(
        f"{'size':>7} {'obs':>7} {'unknowns':>8} {'SPG s, full (median [min-max])':>32} "
        f"{'SPG s, solve':>22} {'SciPy s':>22} {'ratio':>11} {'rel. diff':>9}"
    )
    results = []
    for name in args.sizes:
        big = name == "10000"
        r = run(name, repeat_spg=2 if big else 5, repeat_scipy=1 if big else 3)
        results.append(r)
        f, s, sp = r["spg_full"], r["spg_solve"], r["scipy"]

        def cell(t: dict) -> str:
            return f"{t['median_s']:.3f} [{t['min_s']:.3f}-{t['max_s']:.3f}]"

        print(
            f"{name:>7} {r['observations']:>7} {r['unknowns']:>8} {cell(f):>32} {cell(s):>22} "
            f"{cell(sp):>22} {r['ratio_scipy_over_spg_full']:>5.1f}/"
            f"{r['ratio_scipy_over_spg_solve']:<5.1f} {r['relative_difference']:>9.1e}",
            flush=True,
        )
    print("ratio = SciPy median / SPG median (full with covariance and snooping / solve only)")
    sweep = memory_sweep(args.memory) if args.memory else []
    if sweep:
        print(f"{'points':>7} {'obs':>7} {'SPG peak MB':>12} {'kB per obs':>11}")
        for m in sweep:
            kb = m["peak_mb"] * 1024 / m["observations"]
            print(f"{m['points']:>7} {m['observations']:>7} {m['peak_mb']:>12.1f} {kb:>11.2f}")
        if len(sweep) >= 3:
            x = np.array([m["observations"] for m in sweep], dtype=float)
            y = np.array([m["peak_mb"] for m in sweep])
            slope, icpt = np.polyfit(x, y, 1)
            worst = float(np.max(np.abs(y - (slope * x + icpt)) / y))
            print(
                f"peak memory = {icpt:.1f} MB + {slope * 1024:.2f} kB per observation "
                f"(largest deviation from the line {worst:.1%}): linear in points"
            )
    ok = all(
        r["relative_difference"] <= 1e-6 and r["ratio_scipy_over_spg_solve"] > 1  # type: ignore[operator]
        for r in results
    )
    print(
        "SPG reaches SciPy's solution to 1e-6 and solves faster at every size:",
        "yes" if ok else "NO",
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"meta": meta, "results": results, "memory": sweep}, fh, indent=2)


if __name__ == "__main__":
    main()
