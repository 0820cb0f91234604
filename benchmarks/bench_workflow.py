"""Benchmark: the stages of the simulated treatment (``spg demo``), wall time per stage.

Runs the demo for a few seeds (the chair in-process, so the pseudo-terminal's latency is not
counted; the chair's moves run 50 times faster than real time) and prints, per stage, the median
and spread (min-max) of the wall time, plus the demo's figures per seed.  The first seed includes
the one-off costs of a process (the renderer's background frames, the data-snooping critical
values); they are reported separately.  There is no peer to compare against: these are the
operator's waiting times, not a hot path (the monitoring loop has its own benchmark).

    uv run --frozen python benchmarks/bench_workflow.py            # seeds 0-4
    uv run --frozen python benchmarks/bench_workflow.py --seeds 10 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

from spg.sim.demo import DemoSettings, DemoStage, run_demo
from spg.sim.room import ChairLink


def _one(seed: int) -> tuple[dict[str, float], dict[str, object]]:
    started: dict[DemoStage, float] = {}
    ended: dict[DemoStage, float] = {}

    def progress(stage: DemoStage, done: int, total: int) -> None:
        now = time.perf_counter()
        started.setdefault(stage, now)
        ended[stage] = now

    t0 = time.perf_counter()
    result = run_demo(DemoSettings(seed=seed, link=ChairLink.IN_PROCESS), progress=progress)
    total = time.perf_counter() - t0
    order = list(DemoStage)
    times = {}
    for k, stage in enumerate(order):
        begin = started[stage]
        end = started[order[k + 1]] if k + 1 < len(order) else ended[stage]
        times[stage.value] = end - begin
    times["total"] = total
    f = result.figures()
    figures = {
        "iterations": f["positioning"]["iterations"],
        "tumour_error_mm": round(f["positioning"]["tumour_error_mm"], 3),
        "entry_axis_error_deg": round(f["positioning"]["entry_axis_error_deg"], 3),
        "frames": f["monitoring"]["frames"] if f["monitoring"] else None,
        "shortfalls": result.shortfalls(),
    }
    return times, figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="number of seeds (0, 1, …)")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    runs = [_one(seed) for seed in range(args.seeds)]
    print(f"# {platform.python_version()} on {platform.machine()}, {os.cpu_count()} CPUs")
    print(f"first run (with the process's one-off costs): {runs[0][0]['total']:.2f} s")
    later = runs[1:] or runs
    print(f"{'stage':<32} {'median s':>9} {'min s':>8} {'max s':>8}")
    for stage in [s.value for s in DemoStage] + ["total"]:
        values = [r[0][stage] for r in later]
        print(f"{stage:<32} {statistics.median(values):9.3f} {min(values):8.3f} {max(values):8.3f}")
    for seed, (_, figures) in enumerate(runs):
        print(f"seed {seed}: {figures}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"runs": [{"times": t, "figures": f} for t, f in runs]}, fh, indent=2)


if __name__ == "__main__":
    main()
