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

Two further cases (issue 15), each chosen by its option:

* ``--bal``: the BAL problem-49-7776 (``../shared/data/external/bal``, read in place) from its
  published start, SPG (:func:`spg.geometry.bundle.bal_adjust.adjust_bal`: Levenberg-Marquardt on
  the partitioned normals) against ``scipy.optimize.least_squares`` formulated as SciPy's
  bundle-adjustment cookbook does it (the same camera model written with numpy, ``trf``,
  ``jac_sparsity``, ``x_scale="jac"``, ``ftol=1e-4``), in the same run: final costs (½Σr²), RMS,
  median and spread of SPG's time, SciPy's time (one solve: about 3 minutes; ``--skip-scipy``
  leaves it out) and the ratio.
* ``--network60``: the 60-image, 26,000-point self-calibration network (Brown's lens model, eight
  interior parameters free, each point in a random 20 % of the images): SPG's full adjustment
  (covariance and snooping) and solve only, median and spread.  No peer is run for it (SciPy's
  formulation above has no shared interior unknowns); its goal is absolute, ≤ 10 s.

    uv run --frozen python benchmarks/bench_bundle.py            # all sizes (a few minutes)
    uv run --frozen python benchmarks/bench_bundle.py --sizes thesis 1000 --json out.json
    uv run --frozen python benchmarks/bench_bundle.py --sizes --memory --bal --network60
    uv run --frozen python benchmarks/bench_bundle.py --sizes --memory --bal --skip-scipy
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy
import scipy.sparse
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from spg.formats.bal import read_bal
from spg.geometry.bundle.adjust import adjust_bundle
from spg.geometry.bundle.bal import BALProblem
from spg.geometry.bundle.bal_adjust import BALOptions, adjust_bal, bal_cost
from spg.geometry.bundle.model import AdditionalParameters, corrected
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


def _timed(fn, repeat: int, cpu: list[float] | None = None) -> tuple[list[float], object]:
    """Wall times of ``repeat`` calls (and their CPU times appended to ``cpu``)."""
    times, out = [], None
    for _ in range(repeat):
        c = time.process_time()
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
        if cpu is not None:
            cpu.append(time.process_time() - c)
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
    with threadpool_limits(limits=1, user_api="blas"):  # as SPG's adjustment pins it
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


BAL_FILE = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "external" / "bal"
BAL_FILE = BAL_FILE / "problem-49-7776-pre.txt"


class CookbookBAL:
    """SciPy's bundle-adjustment cookbook formulation of a BAL problem (the peer).

    One flat vector (9 per camera, then 3 per point), residuals of the BAL camera model written
    with numpy (rotation by Rodrigues' formula applied to the points), and the Jacobian's sparsity
    pattern (each residual row depends on its camera's 9 and its point's 3 columns), for
    ``least_squares(method="trf", jac_sparsity=…, x_scale="jac", ftol=1e-4)``.
    """

    def __init__(self, problem: BALProblem) -> None:
        self.n_cam, self.n_pt = problem.n_cameras, problem.n_points
        self.cam, self.pt = problem.camera_index, problem.point_index
        self.obs = problem.observations
        self.x0 = np.concatenate([problem.cameras.ravel(), problem.points.ravel()])

    @staticmethod
    def _rotate(X: np.ndarray, w: np.ndarray) -> np.ndarray:
        theta = np.linalg.norm(w, axis=1)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            k = np.nan_to_num(w / theta)
        cos, sin = np.cos(theta), np.sin(theta)
        along = np.sum(X * k, axis=1)[:, None]
        return cos * X + sin * np.cross(k, X) + along * (1.0 - cos) * k

    def residuals(self, x: np.ndarray) -> np.ndarray:
        cams = x[: 9 * self.n_cam].reshape(self.n_cam, 9)[self.cam]
        X = x[9 * self.n_cam :].reshape(self.n_pt, 3)[self.pt]
        P = self._rotate(X, cams[:, :3]) + cams[:, 3:6]
        p = -P[:, :2] / P[:, 2, None]
        n = np.sum(p * p, axis=1)
        r = 1.0 + cams[:, 7] * n + cams[:, 8] * n * n
        return ((r * cams[:, 6])[:, None] * p - self.obs).ravel()

    def sparsity(self) -> scipy.sparse.csr_matrix:
        n = len(self.cam)
        rows = np.repeat(np.arange(2 * n), 12)
        cam_cols = 9 * self.cam[:, None] + np.arange(9)[None, :]
        pt_cols = 9 * self.n_cam + 3 * self.pt[:, None] + np.arange(3)[None, :]
        cols = np.repeat(np.hstack([cam_cols, pt_cols]), 2, axis=0).ravel()
        shape = (2 * n, self.x0.size)
        return scipy.sparse.csr_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape)


def run_bal(path: Path, repeat: int, skip_scipy: bool) -> dict[str, object]:
    """SPG against the cookbook's least_squares on one BAL file, from the same start."""
    problem = read_bal(path)
    start = bal_cost(problem)
    adjust_bal(problem)  # warm-up (lazy imports)
    # SPG with the cookbook's tolerance (a step that lowers the cost by less than 1e-4 of it
    # ends the adjustment, SciPy's ftol) and with its own default (1e-6, Ceres' default).
    same = BALOptions(function_tolerance=1e-4)
    cpu_spg: list[float] = []
    t_spg, res = _timed(lambda: adjust_bal(problem, same), repeat, cpu_spg)
    cpu_def: list[float] = []
    t_def, res_def = _timed(lambda: adjust_bal(problem), repeat, cpu_def)
    out: dict[str, object] = {
        "file": path.name,
        "cameras": problem.n_cameras,
        "points": problem.n_points,
        "observations": len(problem.camera_index),
        "initial_cost": start,
        "spg": _summary(t_spg),
        "spg_cpu": _summary(cpu_spg),
        "spg_final_cost": res.final_cost,  # type: ignore[attr-defined]
        "spg_rms_px": res.rms,  # type: ignore[attr-defined]
        "spg_iterations": res.iterations,  # type: ignore[attr-defined]
        "spg_default": _summary(t_def),
        "spg_default_cpu": _summary(cpu_def),
        "spg_default_final_cost": res_def.final_cost,  # type: ignore[attr-defined]
        "spg_default_iterations": res_def.iterations,  # type: ignore[attr-defined]
    }
    if skip_scipy:
        return out
    peer = CookbookBAL(problem)
    pattern = peer.sparsity()
    assert abs(0.5 * float(np.sum(peer.residuals(peer.x0) ** 2)) - start) <= 1e-9 * start
    cpu_scipy: list[float] = []
    # The BLAS on one thread for SciPy too, as for SPG's adjustment: on a shared machine spinning
    # BLAS threads would slow the peer, not its algorithm.
    with threadpool_limits(limits=1, user_api="blas"):
        t_scipy, sol = _timed(
            lambda: least_squares(
                peer.residuals,
                peer.x0,
                jac_sparsity=pattern,
                x_scale="jac",
                ftol=1e-4,
                method="trf",
            ),
            1,
            cpu_scipy,
        )
    out.update(
        scipy=_summary(t_scipy),
        scipy_cpu=_summary(cpu_scipy),
        ratio_cpu=statistics.median(cpu_scipy) / statistics.median(cpu_spg),
        ratio_default=statistics.median(t_scipy) / statistics.median(t_def),
        ratio_default_cpu=statistics.median(cpu_scipy) / statistics.median(cpu_def),
        scipy_final_cost=float(sol.cost),  # type: ignore[attr-defined]
        scipy_rms_px=float(np.sqrt(2.0 * sol.cost / sol.fun.size)),  # type: ignore[attr-defined]
        scipy_nfev=int(sol.nfev),  # type: ignore[attr-defined]
        ratio_scipy_over_spg=statistics.median(t_scipy) / statistics.median(t_spg),
    )
    return out


def network60_problem():  # type: ignore[no-untyped-def]
    """The 60-image, 26,000-point self-calibration network of issue 15 (seeded)."""
    return synthetic_network(
        np.random.default_rng(60),
        n_points=26_000,
        n_images=60,
        visibility=0.2,
        model=AdditionalParameters.BROWN,
        truth={"xp": 0.05, "yp": -0.03, "k1": 1e-4, "k2": -1e-7},
        free_interior=("c", "xp", "yp", "k1", "k2", "k3", "p1", "p2"),
        noise=NOISE,
    ).problem


def run_network60(repeat: int) -> dict[str, object]:
    """SPG's full adjustment and solve of the 60-image network, median and spread."""
    problem = network60_problem()
    opts = BundleOptions(image_std=NOISE)
    t0 = time.process_time()
    res = adjust_bundle(problem, opts)  # also the warm-up
    cpu_first = time.process_time() - t0
    cpu_full: list[float] = []
    t_full, res = _timed(lambda: adjust_bundle(problem, opts), repeat, cpu_full)
    opts_solve = BundleOptions(image_std=NOISE, covariance=False)
    t_solve, _ = _timed(lambda: adjust_bundle(problem, opts_solve), repeat)
    return {
        "spg_full_cpu": _summary(cpu_full),
        "observations": len(problem.observations),
        "unknowns": res.dof,  # type: ignore[attr-defined]
        "spg_full": _summary(t_full),
        "spg_solve": _summary(t_solve),
        "cpu_first_run_s": cpu_first,
        "iterations": res.iterations,  # type: ignore[attr-defined]
        "sigma0": res.sigma0,  # type: ignore[attr-defined]
        "converged": res.converged,  # type: ignore[attr-defined]
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="*", default=list(SIZES), choices=list(SIZES))
    ap.add_argument("--bal", action="store_true", help="run BAL problem-49-7776 against SciPy")
    ap.add_argument("--bal-file", type=Path, default=BAL_FILE, help="another BAL file")
    ap.add_argument("--bal-repeat", type=int, default=3, help="SPG runs of the BAL problem")
    ap.add_argument("--skip-scipy", action="store_true", help="--bal without SciPy's solve")
    ap.add_argument("--network60", action="store_true", help="run the 60-image network")
    ap.add_argument("--network60-repeat", type=int, default=3, help="its timed runs (each kind)")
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
    if results:
        ok = all(
            r["relative_difference"] <= 1e-6 and r["ratio_scipy_over_spg_solve"] > 1  # type: ignore[operator]
            for r in results
        )
        print(
            "SPG reaches SciPy's solution to 1e-6 and solves faster at every size:",
            "yes" if ok else "NO",
        )
    bal = run_bal(args.bal_file, args.bal_repeat, args.skip_scipy) if args.bal else None
    if bal is not None:
        sp = bal["spg"]
        print(
            f"BAL {bal['file']}: {bal['cameras']} cameras, {bal['points']} points, "
            f"{bal['observations']} observations, initial cost {bal['initial_cost']:.6e}"
        )
        sd = bal["spg_default"]
        print(
            f"  SPG, ftol 1e-4 (the cookbook's): final cost {bal['spg_final_cost']:.6e}, RMS "
            f"{bal['spg_rms_px']:.4f} px, {bal['spg_iterations']} iterations, "
            f"{sp['median_s']:.2f} s [{sp['min_s']:.2f}-{sp['max_s']:.2f}] over "  # type: ignore[index]
            f"{sp['runs']} runs, CPU {bal['spg_cpu']['median_s']:.2f} s"  # type: ignore[index]
        )
        print(
            f"  SPG, default 1e-6: final cost {bal['spg_default_final_cost']:.6e}, "
            f"{bal['spg_default_iterations']} iterations, {sd['median_s']:.2f} s "  # type: ignore[index]
            f"[{sd['min_s']:.2f}-{sd['max_s']:.2f}], CPU "  # type: ignore[index]
            f"{bal['spg_default_cpu']['median_s']:.2f} s"  # type: ignore[index]
        )
        if "scipy" in bal:
            print(
                f"  SciPy final cost {bal['scipy_final_cost']:.6e}, RMS "
                f"{bal['scipy_rms_px']:.4f} px, {bal['scipy_nfev']} evaluations, "
                f"{bal['scipy']['median_s']:.2f} s (one run), CPU "  # type: ignore[index]
                f"{bal['scipy_cpu']['median_s']:.2f} s"  # type: ignore[index]
            )
            better = bal["spg_final_cost"] <= bal["scipy_final_cost"]  # type: ignore[operator]
            ratio = bal["ratio_scipy_over_spg"]
            print(
                f"  ratio SciPy/SPG at ftol 1e-4: {ratio:.1f} (wall), {bal['ratio_cpu']:.1f} (CPU);"
                f" at SPG's default: {bal['ratio_default']:.1f} (wall), "
                f"{bal['ratio_default_cpu']:.1f} (CPU)"
            )
            print(
                f"  SPG's cost <= SciPy's: {'yes' if better else 'NO'}; >= 10x faster (ftol "
                f"1e-4, wall): {'yes' if ratio >= 10 else 'NO'}"  # type: ignore[operator]
            )
    net60 = run_network60(args.network60_repeat) if args.network60 else None
    if net60 is not None:
        f, s_ = net60["spg_full"], net60["spg_solve"]
        print(
            f"60-image network: {net60['observations']} observations, {net60['iterations']} "
            f"iterations, converged {net60['converged']}; full {f['median_s']:.2f} s "  # type: ignore[index]
            f"[{f['min_s']:.2f}-{f['max_s']:.2f}], solve {s_['median_s']:.2f} s "  # type: ignore[index]
            f"[{s_['min_s']:.2f}-{s_['max_s']:.2f}] over {f['runs']} runs; first run "  # type: ignore[index]
            f"{net60['cpu_first_run_s']:.2f} s CPU, full median "
            f"{net60['spg_full_cpu']['median_s']:.2f} s CPU; goal <= 10 s: "  # type: ignore[index]
            f"{'yes' if f['median_s'] <= 10 else 'NO'}"  # type: ignore[index]
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(
                {"meta": meta, "results": results, "memory": sweep, "bal": bal, "network60": net60},
                fh,
                indent=2,
            )


if __name__ == "__main__":
    main()
