"""Front ends of the search: ``cv2.findNonZero`` against sparse ones that skip the background.

The search (:func:`spg.imaging.runs.label_components`) starts from the foreground pixels of the
thresholded image in raster order.  This times, in turn per round (``benchmarks/_paired.py``), on
``bench_search.py``'s scenes and threshold, the front end it uses and the sparse alternatives
tried for issue 15; each of the first four must give exactly the same ``(column, row)`` list:

* ``findNonZero``: ``cv2.findNonZero`` on the binary image (SPG's);
* ``flatnonzero``: ``np.flatnonzero`` and a ``divmod`` by the width;
* ``packbits``: the rows packed to bits, ``cv2.findNonZero`` on the packed image, then the
  non-zero bytes unpacked and scanned again;
* ``words32``: ``cv2.findNonZero`` on the image read as 4-byte words, the words' bytes expanded;
* ``xor ends`` (a lower bound: only the run ends, which still lack the pixels between them):
  ``cv2.bitwise_xor`` of neighbouring columns, then ``cv2.findNonZero``;
* ``8x8 blocks`` (a lower bound: only which blocks hold foreground): ``cv2.resize`` with
  ``INTER_AREA`` to an eighth, then ``cv2.findNonZero``;
* ``native search`` (not a front end, for scale: the whole labelling with every sum, from the
  grey image): :func:`spg.imaging.runs.label_image` with the native one-pass kernel, which
  replaced this front end and everything after it where the library is loaded.

Each prints the median and interquartile range (ms) and its time ÷ ``findNonZero``'s (median of
the per-round ratios).
Run: ``uv run python benchmarks/bench_search_front.py [--repeat N] [--sizes 512,2048]``.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable

import cv2
import numpy as np

from _paired import paired, ratio
from bench_search import THRESHOLD, _scene
from spg import native
from spg.imaging.runs import label_image
from spg.imaging.threshold import binary_view


def _cases(binary: np.ndarray, grey: np.ndarray) -> dict[str, Callable[[], object]]:
    height, width = binary.shape

    def find_non_zero() -> np.ndarray:
        return np.asarray(cv2.findNonZero(binary)).reshape(-1, 2)

    def flat_non_zero() -> np.ndarray:
        rows, cols = np.divmod(np.flatnonzero(binary), width)
        return np.column_stack([cols, rows])

    def packed_bits() -> np.ndarray:
        packed = np.packbits(binary, axis=1)
        at = np.asarray(cv2.findNonZero(packed)).reshape(-1, 2)
        octets = packed.reshape(-1).take(at[:, 1] * packed.shape[1] + at[:, 0])
        bits = np.asarray(cv2.findNonZero(np.unpackbits(octets).reshape(-1, 8))).reshape(-1, 2)
        word = at.take(bits[:, 1], axis=0)
        return np.column_stack([word[:, 0] * 8 + bits[:, 0], word[:, 1]])

    def words32() -> np.ndarray:
        words = binary.view(np.int32)
        at = np.asarray(cv2.findNonZero(words)).reshape(-1, 2)
        octets = words[at[:, 1], at[:, 0]].view(np.uint8).reshape(-1, 4)
        which, byte = np.nonzero(octets)
        return np.column_stack([at[which, 0] * 4 + byte, at[which, 1]])

    def xor_ends() -> np.ndarray:
        return np.asarray(cv2.findNonZero(cv2.bitwise_xor(binary[:, 1:], binary[:, :-1])))

    def blocks() -> np.ndarray:
        small = cv2.resize(binary, (width // 8, height // 8), interpolation=cv2.INTER_AREA)
        return np.asarray(cv2.findNonZero(small))

    cases = {"findNonZero": find_non_zero, "flatnonzero": flat_non_zero}
    cases.update({"packbits": packed_bits, "xor ends": xor_ends, "8x8 blocks": blocks})
    if width % 4 == 0:
        cases["words32"] = words32
    if native.status().available:
        cases["native search"] = lambda: label_image(grey, THRESHOLD)
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=50)
    parser.add_argument("--sizes", default="512,1024,2048,4096")
    args = parser.parse_args()
    print(f"bench_search_front: OpenCV {cv2.__version__}, {os.cpu_count()} CPUs")
    print(f"  native library: {native.status().reason}")
    for size in (int(s) for s in args.sizes.split(",")):
        grey, _, _ = _scene(size)
        binary = binary_view(grey, THRESHOLD)
        cases = _cases(binary, grey)
        want = cases["findNonZero"]()
        for name in ("flatnonzero", "packbits", "words32"):
            if name in cases and not np.array_equal(cases[name](), want):
                raise SystemExit(f"{name} gives other pixels than cv2.findNonZero at {size}²")
        timing, samples = paired(cases, args.repeat, warmup=3)
        print(f"\n{size}², {want.shape[0]} foreground pixels of {binary.size}")
        for name in cases:
            over = 1.0 if name == "findNonZero" else ratio(samples, name, "findNonZero")
            print(
                f"  {name:12s} median {timing[name]['median_us'] / 1e3:8.3f} ms  "
                f"IQR {timing[name]['iqr_us'] / 1e3:7.3f}  ÷ findNonZero {over:6.2f}"
            )
    print(f"\nload average (1 min) {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
