"""Start-up of the ``spg`` command against ``python -c "import numpy"`` (issue 15).

Every case runs in a fresh interpreter (the same ``sys.executable``), interleaved with the peer so
that a load change on a shared machine hits both alike. Prints the median and interquartile range
of the wall time of each case, and its excess over the peer measured in the same rounds.

Every command in :data:`spg.cli.app.COMMANDS` is a case (``spg CMD --help``), so a command added
later is measured too; ``--only NAME`` (repeatable) measures a few.  Each row says whether it
meets issue 15's goals (``spg --help`` ≤ 0.5 s, any start-up ≤ 0.3 s above the peer): on a shared
machine the absolute figures are disturbed and a "no" must be rerun idle.

Run: ``uv run python benchmarks/bench_startup.py [--rounds N] [--only NAME …] [--json]``
(about 2 × 24 × rounds interpreter starts: ~1 min with the default 7 rounds on an idle machine).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np

from spg.cli.app import COMMANDS

PEER = ("import numpy", [sys.executable, "-c", "import numpy"])
CASES = [
    ("import spg.cli", [sys.executable, "-c", "import spg.cli"]),
    ("spg --help", [sys.executable, "-m", "spg", "--help"]),
    *[(f"spg {name} --help", [sys.executable, "-m", "spg", name, "--help"]) for name in COMMANDS],
]
#: Issue 15's goals: ``spg --help`` <= 0.5 s; any command's start-up <= 0.3 s above the peer.
GOAL_ROOT_HELP_S = 0.5
GOAL_EXCESS_S = 0.3


def _wall(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--only", action="append", default=[], help="A case containing this.")
    args = parser.parse_args()
    cases = [c for c in CASES if not args.only or any(o in c[0] for o in args.only)]
    for _, argv in [PEER, *cases]:  # warm the file cache and the byte-code
        _wall(argv)
    peer: list[float] = []
    times: dict[str, list[float]] = {name: [] for name, _ in cases}
    excess: dict[str, list[float]] = {name: [] for name, _ in cases}
    for _ in range(args.rounds):
        for name, argv in cases:
            p = _wall(PEER[1])
            t = _wall(argv)
            peer.append(p)
            times[name].append(t)
            excess[name].append(t - p)
    rows = []
    for name, _ in cases:
        walls = np.array(times[name])
        e = np.array(excess[name])
        q25, q50, q75 = np.percentile(walls, [25, 50, 75])
        meets = float(np.median(e)) <= GOAL_EXCESS_S
        if name == "spg --help":
            meets = meets and float(q50) <= GOAL_ROOT_HELP_S
        rows.append(
            {
                "case": name,
                "median_s": float(q50),
                "iqr_s": float(q75 - q25),
                "excess_over_numpy_median_s": float(np.median(e)),
                "meets_goal": meets,
            }
        )
    peer_median = float(np.median(peer))
    if args.json:
        print(json.dumps({"peer_import_numpy_median_s": peer_median, "cases": rows}, indent=2))
        return
    print(f"peer: python -c 'import numpy'  median {peer_median:.3f} s ({len(peer)} runs)")
    print(f"{'case':28s} {'median s':>9s} {'IQR s':>7s} {'minus numpy s':>14s} {'goal':>5s}")
    for row in rows:
        print(
            f"{row['case']:28s} {row['median_s']:9.3f} {row['iqr_s']:7.3f} "
            f"{row['excess_over_numpy_median_s']:14.3f} {'yes' if row['meets_goal'] else 'no':>5s}"
        )


if __name__ == "__main__":
    main()
