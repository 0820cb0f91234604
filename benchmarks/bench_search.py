"""Full-image search and centring against plain OpenCV labelling (issue 15).

For each image size from 512² to 4096² (rendered targets with known centres) this times, in the
same rounds, in turn (``benchmarks/_paired.py``), so that a change of load hits each alike:

* SPG: :func:`spg.imaging.detect.detect` with the threshold given, the default search
  (component labelling by runs, the §4.3.1 weighted centres taken in the same pass) and the
  size gate — with the native one-pass kernel when the library is loaded (the header prints
  :func:`spg.native.status`);
* SPG's numpy path (``spg numpy``: the same ``detect`` with the native kernel withheld), the
  reference the kernel replaces;
* SPG's ``CONTOURS`` path (``cv2.findContours`` borders, then each extent centred), for
  comparison with the default;
* the peer: ``cv2.threshold`` + ``cv2.connectedComponents`` + ``np.bincount`` weighted centroids
  over the foreground pixels only, as its best user would write it;
* ``cv2.connectedComponentsWithStats`` with its own centroids — slow in some OpenCV builds, which
  is why SPG avoids it; the row shows if that changes.

Each prints the median and interquartile range (ms), the RMSE of the centres against the truth
(px), the peer ÷ SPG and numpy ÷ SPG time ratios (medians of the per-round ratios) and, for SPG,
the time per megapixel (linear cost means a flat column).
Run: ``uv run python benchmarks/bench_search.py [--repeat N] [--sizes 512,2048]``.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable

import cv2
import numpy as np

from _paired import paired, ratio
from _timing import numpy_kernels
from bench_imaging import nearest, scatter
from spg import native
from spg.geometry.camera import Camera, Exterior, Interior
from spg.geometry.pixel import PixelGeometry
from spg.imaging.detect import DetectOptions, detect
from spg.imaging.search import SearchMethod, SizeGate
from spg.imaging.synth import RenderQuality, RenderSettings, render

THRESHOLD = 60
TARGETS = {512: 16, 1024: 100, 2048: 400, 4096: 1600}


def _scene(size: int) -> tuple[np.ndarray, np.ndarray, SizeGate]:
    rng = np.random.default_rng(size)
    # Pixels shrink with the size up to 2048² (targets 4 × larger in pixels, as on a modern
    # sensor behind the same lens); beyond it the chip grows, so 4096² has 2048²'s targets and
    # density over four times the area.
    scale = min(size / 512, 4.0)
    pixel = PixelGeometry.centred(0.0117 / scale, 0.0078 / scale, size, size)
    cam = Camera(Interior(-13.0), Exterior.look_at([0, 0, 3000], [0, 0, 0]), pixel)
    discs = scatter(cam, TARGETS[size], rng)
    r = render(cam, discs, RenderSettings(quality=RenderQuality.FAST, supersample=2), rng=rng)
    gate = SizeGate(2, 2, int(12 * scale), int(12 * scale))
    return r.image, r.truth.ellipse_px, gate


def _peer(grey: np.ndarray, min_area: int) -> Callable[[], np.ndarray]:
    width = grey.shape[1]

    def run() -> np.ndarray:
        _, binary = cv2.threshold(grey, THRESHOLD - 1, 255, cv2.THRESH_BINARY)
        n, labels = cv2.connectedComponents(binary, connectivity=8, ltype=cv2.CV_32S)
        # Only the foreground pixels take part: bincount over their labels.
        idx = np.flatnonzero(labels)
        lab = labels.ravel()[idx]
        w = np.subtract(grey.ravel()[idx], THRESHOLD - 1, dtype=np.float64)
        ys, xs = np.divmod(idx, width)
        s = np.bincount(lab, weights=w, minlength=n)[1:]
        sx = np.bincount(lab, weights=w * xs, minlength=n)[1:]
        sy = np.bincount(lab, weights=w * ys, minlength=n)[1:]
        keep = np.bincount(lab, minlength=n)[1:] >= min_area
        return np.column_stack([sx[keep] / s[keep], sy[keep] / s[keep]])

    return run


def _numpy_detect(grey: np.ndarray, opts: DetectOptions) -> Callable[[], np.ndarray]:
    """``detect`` with the native kernel withheld: SPG's numpy labelling."""

    def run() -> np.ndarray:
        with numpy_kernels():
            return detect(grey, opts).targets.xy

    return run


def _with_stats(grey: np.ndarray) -> Callable[[], np.ndarray]:
    def run() -> np.ndarray:
        _, binary = cv2.threshold(grey, THRESHOLD - 1, 255, cv2.THRESH_BINARY)
        _, _, stats, centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
        return np.asarray(centroids[1:][stats[1:, cv2.CC_STAT_AREA] >= 4])

    return run


def _rmse(found: np.ndarray, truth: np.ndarray) -> float:
    _, d = nearest(found, truth)
    d = d[d < 2.0]  # matched targets; a distractor-free scene matches every one
    return float(np.sqrt(np.mean(d**2))) if d.size else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=30)
    parser.add_argument("--sizes", default="512,1024,2048,4096")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    state = native.status()
    kernel = "native one-pass kernel" if state.available else f"numpy (native: {state.reason})"
    print(f"bench_search: OpenCV {cv2.__version__}, {os.cpu_count()} CPUs, threshold {THRESHOLD}")
    print(f"  SPG's search: {kernel}")
    for size in (int(s) for s in args.sizes.split(",")):
        grey, truth, gate = _scene(size)
        opts = DetectOptions(threshold=THRESHOLD, gate=gate)
        contours = DetectOptions(threshold=THRESHOLD, gate=gate, method=SearchMethod.CONTOURS)
        cases: dict[str, Callable[[], np.ndarray]] = {
            "spg": lambda g=grey, o=opts: detect(g, o).targets.xy,
            "spg numpy": _numpy_detect(grey, opts),
            "contours": lambda g=grey, o=contours: detect(g, o).targets.xy,
            "peer": _peer(grey, 4),
            "withStats": _with_stats(grey),
        }
        timing, samples = paired(cases, args.repeat, warmup=3)
        found = {name: fn() for name, fn in cases.items()}
        row = {
            "size": size,
            "targets": int(truth.shape[0]),
            "found": {k: int(v.shape[0]) for k, v in found.items()},
            "median_ms": {k: v["median_us"] / 1e3 for k, v in timing.items()},
            "iqr_ms": {k: v["iqr_us"] / 1e3 for k, v in timing.items()},
            "rmse_px": {k: _rmse(v, truth) for k, v in found.items()},
        }
        # Median of the per-round ratios: the cases ran in turn, so a load change hits both.
        row["peer_over_spg"] = 1.0 / ratio(samples, "spg", "peer")
        row["contours_over_spg"] = 1.0 / ratio(samples, "spg", "contours")
        row["numpy_over_spg"] = 1.0 / ratio(samples, "spg", "spg numpy")
        row["spg_ms_per_mpx"] = row["median_ms"]["spg"] / (size * size / 1e6)
        row["numpy_identical"] = bool(np.array_equal(found["spg"], found["spg numpy"]))
        rows.append(row)
        print(f"\n{size}² with {row['targets']} targets (found {row['found']})")
        for name in cases:
            print(
                f"  {name:10s} median {row['median_ms'][name]:8.3f} ms  "
                f"IQR {row['iqr_ms'][name]:7.3f}  RMSE {row['rmse_px'][name]:.4f} px"
            )
        goal = ""
        if size == 2048:
            goal = f"   goal 2048² <= 4 ms: {'yes' if row['median_ms']['spg'] <= 4.0 else 'no'}"
        print(
            f"  peer ÷ SPG {row['peer_over_spg']:.2f} (goal >= 1)   "
            f"contours ÷ SPG {row['contours_over_spg']:.2f}   "
            f"numpy ÷ SPG {row['numpy_over_spg']:.2f}   "
            f"SPG {row['spg_ms_per_mpx']:.3f} ms per megapixel{goal}"
        )
        print(f"  SPG's centres equal the numpy path's bit for bit: {row['numpy_identical']}")
    print(f"\nload average (1 min) {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if args.json:
        print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
