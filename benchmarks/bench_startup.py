"""Start-up of the ``spg`` command against ``python -c "import numpy"`` (issue 15).

Every case runs in a fresh interpreter (the same ``sys.executable``), each run right after a run
of the peer, so that a load change on a shared machine hits both alike. The cases:

* ``import spg.cli`` and ``spg --help``;
* ``spg CMD --help`` for every command in :data:`spg.cli.app.COMMANDS` (a command added later is
  measured too);
* real starts: ``spg --version``; ``spg align … --json`` (a whole run: its work is microseconds);
  ``spg transform`` on files that do not exist, which parses, loads the command's workflow and
  stops at its first input check with exit status 2 (a command's start before its own work).

Prints, per case, the median wall time and its interquartile range, the median and IQR of its
excess over the peer run just before it, the ratio of the medians, and whether issue 15's goal
holds (``spg --help`` ≤ 0.5 s; any start-up ≤ 0.3 s above the peer). The load average before and
after is printed too: on a shared machine the absolute figures are disturbed and a "no" must be
rerun idle.

Run: ``uv run python benchmarks/bench_startup.py [--rounds N] [--only NAME …] [--json]``
(29 cases, 2 × 29 × (rounds + 1) interpreter starts: about 1 min with the default 7 rounds on
an idle machine).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from spg.cli.app import COMMANDS

SPG = [sys.executable, "-m", "spg"]
PEER = ("import numpy", [sys.executable, "-c", "import numpy"], 0)
#: Issue 15's goals: ``spg --help`` <= 0.5 s; any command's start-up <= 0.3 s above the peer.
GOAL_ROOT_HELP_S = 0.5
GOAL_EXCESS_S = 0.3


def cases(missing: Path) -> list[tuple[str, list[str], int]]:
    """``(name, argv, expected exit status)`` of every case; ``missing`` names no file."""
    return [
        ("import spg.cli", [sys.executable, "-c", "import spg.cli"], 0),
        ("spg --help", [*SPG, "--help"], 0),
        *[(f"spg {name} --help", [*SPG, name, "--help"], 0) for name in COMMANDS],
        ("run: spg --version", [*SPG, "--version"], 0),
        (
            "run: spg align --json",
            [*SPG, "align", "--tumour", "0", "0", "0", "--entry", "0", "0", "100", "--json"],
            0,
        ),
        (
            "run: spg transform (no file)",
            [*SPG, "transform", "--from", str(missing), "--to", str(missing), "--json"],
            2,
        ),
    ]


def _wall(argv: list[str], expected: int) -> float:
    t0 = time.perf_counter()
    done = subprocess.run(argv, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seconds = time.perf_counter() - t0
    if done.returncode != expected:
        msg = f"{' '.join(argv)} exited {done.returncode}, not {expected}: {done.stderr[-500:]!r}"
        raise SystemExit(msg)
    return seconds


def _iqr(values: list[float]) -> float:
    q25, q75 = np.percentile(values, [25, 75])
    return float(q75 - q25)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--only", action="append", default=[], help="A case containing this.")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        every = cases(Path(tmp) / "no-such-points.txt")
        chosen = [c for c in every if not args.only or any(o in c[0] for o in args.only)]
        load_before = os.getloadavg()
        started = dt.datetime.now(dt.UTC)
        for _, argv, code in [PEER, *chosen]:  # warm the file cache and the byte-code
            _wall(argv, code)
        peer: list[float] = []
        times: dict[str, list[float]] = {name: [] for name, _, _ in chosen}
        excess: dict[str, list[float]] = {name: [] for name, _, _ in chosen}
        for _ in range(args.rounds):
            for name, argv, code in chosen:
                p = _wall(PEER[1], 0)
                t = _wall(argv, code)
                peer.append(p)
                times[name].append(t)
                excess[name].append(t - p)
        load_after = os.getloadavg()
    peer_median = float(np.median(peer))
    rows = []
    for name, _, _ in chosen:
        median = float(np.median(times[name]))
        over = float(np.median(excess[name]))
        meets = over <= GOAL_EXCESS_S
        if name == "spg --help":
            meets = meets and median <= GOAL_ROOT_HELP_S
        rows.append(
            {
                "case": name,
                "median_s": median,
                "iqr_s": _iqr(times[name]),
                "excess_over_numpy_median_s": over,
                "excess_iqr_s": _iqr(excess[name]),
                "ratio_to_numpy": median / peer_median,
                "meets_goal": meets,
            }
        )
    meta = {
        "started_utc": started.isoformat(timespec="seconds"),
        "cpus": os.cpu_count(),
        "load_average_1min_before_after": [load_before[0], load_after[0]],
        "python": sys.version.split()[0],
        "rounds": args.rounds,
    }
    if args.json:
        summary = {"peer_import_numpy_median_s": peer_median, "peer_iqr_s": _iqr(peer)}
        print(json.dumps({**meta, **summary, "cases": rows}, indent=2))
        return
    print(
        f"{meta['started_utc']}, {meta['cpus']} CPUs, load {load_before[0]:.1f} -> "
        f"{load_after[0]:.1f}, Python {meta['python']}, {args.rounds} rounds"
    )
    print(
        f"peer: python -c 'import numpy'  median {peer_median:.3f} s, IQR {_iqr(peer):.3f} s "
        f"({len(peer)} runs)"
    )
    head = f"{'case':30s} {'median s':>9s} {'IQR s':>6s} {'- numpy s':>10s} {'IQR s':>6s}"
    print(f"{head} {'÷ numpy':>8s} {'goal':>5s}")
    for row in rows:
        print(
            f"{row['case']:30s} {row['median_s']:9.3f} {row['iqr_s']:6.3f} "
            f"{row['excess_over_numpy_median_s']:+10.3f} {row['excess_iqr_s']:6.3f} "
            f"{row['ratio_to_numpy']:8.2f} {'yes' if row['meets_goal'] else 'no':>5s}"
        )


if __name__ == "__main__":
    main()
