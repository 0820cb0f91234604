"""Benchmark of the monitoring loop in real time at 30 Hz with CPU-bound load on every core.

Issue 15's goal: with N busy processes (N = the number of CPUs), replaying rendered frames of
the simulated room (three 2048 × 1536 cameras, eight targets, breathing sway) paced at 30 frames
per second, the loop's per-frame processing time has p99 ≤ 1 ms, no frame takes more than one
frame period, and there is no false hold, for 10 minutes (``--minutes 10``; the default is a
short run).  The loop runs unchanged (``run_monitoring``, heartbeat interlock on a simulated
relay with its keeper thread, at the production limits: a 100 ms heartbeat and module
watchdog) under the real-time runner (:mod:`spg.workflow.monitoring.realtime`) with the
scheduling asked for (``--scheduling``, default ``fifo``), and then, for comparison in the same
load, without any scheduling change (``--no-compare`` skips it).

Printed per pass: the scheduling granted (and any refusal), frames, processing p50 / p99 / p99.9
/ max, frames over 1 ms and over one period, the grabs that came late (the loop was not back in
time for the next frame), how the run ended (``dose_complete`` = no hold; any hold of a still
patient is a false hold) and the load average, then the unscheduled pass's ratios to the
scheduled one (its peer in the same load).  ``--attribute`` adds a scheduled pass that says, for
each frame over 1 ms, whether the loop thread's own CPU time was over 1 ms (the kernel's cost),
it blocked (another thread held the interpreter's lock) or it was preempted.

Run time: set-up 10-20 s (rendering the bank), then each pass its length: ``--minutes 10``
takes 10.5 minutes with ``--no-compare``, and at most 21 with the comparison (the unscheduled
pass ends at its first hold, under load often within a minute).

    uv run --frozen python benchmarks/bench_realtime.py [--seconds 20 | --minutes 10]
        [--scheduling fifo|rr|nice|none] [--priority 50] [--cpus 1] [--load N] [--bank 60]
        [--no-compare] [--attribute] [--json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from typing import Any

import numpy as np

from _monitoring_peer import Replay, ReplaySource
from bench_monitoring import FrameCost, build, percentiles
from spg.config import CameraPreset, SimInterlockConfig
from spg.devices.frame_guard import GuardSettings
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.rig import GuardedRig
from spg.devices.scheduling import SchedulingRequest
from spg.sim.relay import RelayModule, SimulatedRelay
from spg.workflow.monitoring.run import MonitoringSettings, RealtimeSettings, run_monitoring

RATE_HZ = 30.0


def _burn(stop: Any) -> None:
    """A CPU-bound load: pure Python arithmetic until told to stop."""
    x = 0
    while not stop.is_set():
        for i in range(10_000):
            x = (x * 31 + i) % 1_000_003


def one_pass(
    replay: Replay, frames: int, realtime: RealtimeSettings, *, attribute: bool = False
) -> dict[str, Any]:
    """One paced run of ``frames`` frames; its figures."""
    source = ReplaySource(replay, paced=True)
    rig = GuardedRig(source, GuardSettings(frame_interval_s=replay.interval_s))
    # The production limits (room.toml's defaults): a 100 ms heartbeat, the module's watchdog.
    limits = SimInterlockConfig()
    interlock = HeartbeatInterlock(
        SimulatedRelay(RelayModule(limits.watchdog_ms / 1e3)),
        heartbeat_timeout_s=limits.heartbeat_timeout_ms / 1e3,
    )
    attribution = FrameCost() if attribute else None
    t0 = time.perf_counter()
    try:
        summary = run_monitoring(
            rig,
            interlock,
            replay.cameras,
            replay.reference,
            replay.thresholds,
            permit_reason="benchmark",
            settings=MonitoringSettings(
                frame_interval_s=replay.interval_s, max_frames=frames, realtime=realtime
            ),
            truth=source.truth,
        )
    finally:
        interlock.close()
        if attribution is not None:
            attribution.remove()
    wall_s = time.perf_counter() - t0
    ms = np.asarray(summary.trace.processing_ms)
    period_ms = 1e3 * replay.interval_s
    return {
        "realtime": summary.realtime,
        "frames": summary.frames,
        "processing_ms": percentiles(ms),
        "over_period": int((ms > period_ms).sum()),
        "late_grabs": source.late_reads,
        "end": summary.end.value,
        "reason": summary.reason,
        "false_holds": int(summary.held),  # a still patient: any hold is false
        "wall_s": wall_s,
        "attribution": None if attribution is None else _attribution_figures(attribution, ms),
    }


def _attribution_figures(cost: FrameCost, wall_ms: np.ndarray) -> dict[str, Any]:
    """Where each slow frame's time went (``--attribute``; see :class:`FrameCost`)."""
    wall, cpu, blocked, preempted = cost.aligned(wall_ms)
    slow = wall > 1.0
    return {
        "cpu_ms": percentiles(cpu),
        "slow_frames": int(slow.sum()),
        "slow_cpu_bound": int((slow & (cpu > 1.0)).sum()),
        "slow_blocked": int((slow & blocked).sum()),
        "slow_preempted": int((slow & preempted).sum()),
        "blocked_frames": int(blocked.sum()),
        "preempted_frames": int(preempted.sum()),
        "cpu_p99_over_wall_p99": float(np.percentile(cpu, 99) / np.percentile(wall, 99)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--seconds", type=float, default=20.0, help="length of each pass")
    length.add_argument("--minutes", type=float, help="length of each pass (10: the full goal)")
    parser.add_argument("--scheduling", choices=("fifo", "rr", "nice", "none"), default="fifo")
    parser.add_argument("--priority", type=int, default=50)
    parser.add_argument("--nice", type=int, default=-10)
    parser.add_argument("--cpus", type=int, nargs="*", default=[])
    parser.add_argument("--load", type=int, default=os.cpu_count() or 1, help="busy processes")
    parser.add_argument("--bank", type=int, default=60, help="rendered grabs replayed")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--no-compare", action="store_true", help="skip the unscheduled pass")
    parser.add_argument(
        "--attribute",
        action="store_true",
        help="a third pass, scheduled, attributing each slow frame (CPU, lock wait, preemption)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    seconds = args.minutes * 60.0 if args.minutes is not None else args.seconds
    frames = max(int(seconds * RATE_HZ), 60)

    bench, room = build(args.seed, CameraPreset.MACHINE_VISION, args.bank)
    room.close()
    replay = Replay(
        bench.cameras, bench.names, bench.reference, bench.thresholds, bench.bank, 1.0 / RATE_HZ
    )
    asked = RealtimeSettings(
        scheduling=SchedulingRequest(args.scheduling, args.priority, args.nice, tuple(args.cpus)),
        switch_interval_s=0.0005,  # no Python renderer in this replay: the short interval helps
    )
    passes = [("scheduled", asked)]
    if not args.no_compare:
        passes.append(("unscheduled", RealtimeSettings(scheduling=None)))
    if args.attribute:
        passes.append(("attributed", asked))

    ctx = multiprocessing.get_context("spawn")
    stop = ctx.Event()
    workers = [ctx.Process(target=_burn, args=(stop,), daemon=True) for _ in range(args.load)]
    for w in workers:
        w.start()
    time.sleep(1.0)  # let the load start
    results: dict[str, Any] = {
        "benchmark": "monitoring loop in real time (30 Hz, loaded)",
        "rate_hz": RATE_HZ,
        "frames_per_pass": frames,
        "load_processes": args.load,
        "cpus": os.cpu_count(),
        "passes": {},
    }
    try:
        for name, realtime in passes:
            results["passes"][name] = one_pass(
                replay, frames, realtime, attribute=name == "attributed"
            )
            results["passes"][name]["load_average"] = list(os.getloadavg())
    finally:
        stop.set()
        for w in workers:
            w.join(5.0)
            if w.is_alive():
                w.terminate()
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(
        f"real-time monitoring benchmark: {frames} frames a pass at {RATE_HZ:g} Hz "
        f"({frames / RATE_HZ / 60:.1f} min), {args.load} busy processes on {os.cpu_count()} CPUs"
    )
    for name, r in results["passes"].items():
        p = r["processing_ms"]
        rt = r["realtime"]
        notes = "; ".join(rt.get("notes", [])) or (
            "granted" if rt.get("policy") != "unchanged" else "nothing asked"
        )
        print(
            f"  {name}: {rt.get('policy')} (cpus {rt.get('cpus')}, {notes}); frames {r['frames']}, "
            f"processing p50 {p['p50']:.3f} (IQR {p['iqr']:.3f}), p99 {p['p99']:.3f}, p99.9 "
            f"{p['p99_9']:.3f}, max {p['max']:.3f} ms; {p['over_1ms']} over 1 ms, "
            f"{r['over_period']} over one period, {r['late_grabs']} late grabs; end {r['end']}"
            f"{'' if r['end'] == 'dose_complete' else ' (' + r['reason'] + ')'}; false holds "
            f"{r['false_holds']}; load {', '.join(f'{v:.2f}' for v in r['load_average'])}"
        )
        a = r["attribution"]
        if a is not None:
            print(
                f"    attribution: {a['slow_frames']} frames over 1 ms: {a['slow_cpu_bound']} "
                f"with over 1 ms of the loop thread's CPU, {a['slow_blocked']} blocked (lock or "
                f"I/O wait), {a['slow_preempted']} preempted; CPU p99 {a['cpu_ms']['p99']:.3f} "
                f"ms = {a['cpu_p99_over_wall_p99']:.2f} of the wall p99; all frames: "
                f"{a['blocked_frames']} blocked, {a['preempted_frames']} preempted"
            )
    runs = results["passes"]
    if "scheduled" in runs and "unscheduled" in runs:
        s, u = runs["scheduled"]["processing_ms"], runs["unscheduled"]["processing_ms"]
        print(
            f"  unscheduled / scheduled: p50 {u['p50'] / s['p50']:.2f}x, p99 "
            f"{u['p99'] / s['p99']:.2f}x, max {u['max'] / s['max']:.2f}x"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
