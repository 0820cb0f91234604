"""Start-up of the ``spg`` command against ``python -c "import numpy"`` (issue 15).

Every case runs in a fresh interpreter (the same ``sys.executable``), interleaved with the peer so
that a load change on a shared machine hits both alike. Prints the median and interquartile range
of the wall time of each case, and its excess over the peer measured in the same rounds.

Run: ``uv run python benchmarks/bench_startup.py [--rounds N] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

PEER = ("import numpy", [sys.executable, "-c", "import numpy"])
CASES = [
    ("import spg.cli", [sys.executable, "-c", "import spg.cli"]),
    ("spg --help", [sys.executable, "-m", "spg", "--help"]),
    ("spg align --help", [sys.executable, "-m", "spg", "align", "--help"]),
    ("spg intersect --help", [sys.executable, "-m", "spg", "intersect", "--help"]),
    ("spg calibrate --help", [sys.executable, "-m", "spg", "calibrate", "--help"]),
    ("spg bundle --help", [sys.executable, "-m", "spg", "bundle", "--help"]),
    ("spg detect --help", [sys.executable, "-m", "spg", "detect", "--help"]),
    ("spg audit --help", [sys.executable, "-m", "spg", "audit", "--help"]),
    ("spg report --help", [sys.executable, "-m", "spg", "report", "--help"]),
    ("spg monitor --help", [sys.executable, "-m", "spg", "monitor", "--help"]),
]


def _wall(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    for _, argv in [PEER, *CASES]:  # warm the file cache and the byte-code
        _wall(argv)
    peer: list[float] = []
    times: dict[str, list[float]] = {name: [] for name, _ in CASES}
    excess: dict[str, list[float]] = {name: [] for name, _ in CASES}
    for _ in range(args.rounds):
        for name, argv in CASES:
            p = _wall(PEER[1])
            t = _wall(argv)
            peer.append(p)
            times[name].append(t)
            excess[name].append(t - p)
    rows = []
    for name, _ in CASES:
        t = np.array(times[name])
        e = np.array(excess[name])
        q25, q50, q75 = np.percentile(t, [25, 50, 75])
        rows.append(
            {
                "case": name,
                "median_s": float(q50),
                "iqr_s": float(q75 - q25),
                "excess_over_numpy_median_s": float(np.median(e)),
            }
        )
    peer_median = float(np.median(peer))
    if args.json:
        print(json.dumps({"peer_import_numpy_median_s": peer_median, "cases": rows}, indent=2))
        return
    print(f"peer: python -c 'import numpy'  median {peer_median:.3f} s ({len(peer)} runs)")
    print(f"{'case':26s} {'median s':>9s} {'IQR s':>7s} {'minus numpy s':>14s}")
    for row in rows:
        print(
            f"{row['case']:26s} {row['median_s']:9.3f} {row['iqr_s']:7.3f} "
            f"{row['excess_over_numpy_median_s']:14.3f}"
        )


if __name__ == "__main__":
    main()
