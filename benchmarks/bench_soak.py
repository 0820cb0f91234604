"""The soak (issue 13): 10⁶ frames of a still patient at nominal noise through the real loop.

The simulated treatment room (the thesis' 512 × 512 cameras by default, ``--camera mv`` for the
2048 × 1536 machine-vision ones) with the patient seated and still; a bank of ``--bank``
rendered grabs, each with its own nominal sensor noise (photon, read and quantisation noise of
the renderer), is replayed with fresh frame numbers and capture times through the rig's frame
guard into ``run_monitoring`` — the loop as it runs in treatment, with every check (and any
per-target hold that lands in it), the heartbeat interlock on a simulated relay and its keeper
thread.  The patient never moves, so every hold is a false hold: the figure that must be 0.

Printed: frames, frames per second of the whole loop (grab, guard, processing, heartbeat), the
holds (0 expected, with the first hold's reason if any), the processing time per frame (median,
IQR, p99, worst) and, as the peer measured in the same run on the same bank, the independent
numpy implementation of the same decisions of ``bench_monitoring.py`` (ratio loop / peer at the
median).  A still patient at nominal noise is where a false hold would come from: a threshold
of a noise-driven statistic (a residual gate, docs/MONITORING.md) set too tight.

    uv run --frozen python benchmarks/bench_soak.py [--frames 1000000] [--camera thesis|mv]
        [--bank 64] [--seed 3] [--json]

At 10⁶ frames the thesis cameras take about 10 minutes on an idle core; ``--frames`` shortens.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from bench_monitoring import Bench, build, peer_times
from spg.config import CameraPreset
from spg.devices.frame_guard import GuardSettings
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import Frame
from spg.devices.rig import GuardedRig
from spg.sim.relay import RelayModule, SimulatedRelay
from spg.sim.room import SimulatedRoom
from spg.store.db import MonitoringEnd
from spg.workflow.monitoring.run import MonitoringSettings, run_monitoring


def build_still(seed: int, preset: CameraPreset, bank_size: int) -> tuple[Bench, SimulatedRoom]:
    """The monitoring benchmark's room and bank with the patient still."""
    return build(seed, preset, bank_size, still=True)


class Replay:
    """The bank replayed for ever with fresh frame numbers and capture times (a FrameSource)."""

    def __init__(self, bench: Bench) -> None:
        self.bench = bench
        self.k = -1
        self.interval = bench.sim.frame_interval_s

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.bench.names

    def read(self) -> tuple[Frame, ...]:
        self.k += 1
        frames, _ = self.bench.bank[self.k % len(self.bench.bank)]
        stamp = self.k * self.interval
        return tuple(Frame(f.camera, self.k, stamp, f.image) for f in frames)

    def truth(self, number: int) -> np.ndarray:
        return self.bench.bank[number % len(self.bench.bank)][1]

    def close(self) -> None:
        pass


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--camera", choices=("thesis", "mv"), default="thesis")
    parser.add_argument("--bank", type=int, default=64)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--peer-frames", type=int, default=2000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.frames < 1 or args.bank < 2:
        parser.error("--frames must be >= 1 and --bank >= 2")
    preset = CameraPreset.THESIS if args.camera == "thesis" else CameraPreset.MACHINE_VISION
    bench, room = build_still(args.seed, preset, args.bank)
    source = Replay(bench)
    rig = GuardedRig(source, GuardSettings(frame_interval_s=bench.sim.frame_interval_s))
    # Heartbeat and module watchdog with room for a loaded machine: a missed heartbeat is a
    # hold of the machine, not of the loop's decisions, and is reported as such below.
    interlock = HeartbeatInterlock(SimulatedRelay(RelayModule(2.0)), heartbeat_timeout_s=2.0)
    t0 = time.perf_counter()
    try:
        summary = run_monitoring(
            rig,
            interlock,
            bench.cameras,
            bench.reference,
            bench.thresholds,
            permit_reason="soak benchmark (no beam)",
            settings=MonitoringSettings(
                frame_interval_s=bench.sim.frame_interval_s, max_frames=args.frames
            ),
            truth=source.truth,
        )
    finally:
        interlock.close()
        room.close()
    wall_s = time.perf_counter() - t0
    held = summary.end is not MonitoringEnd.DOSE_COMPLETE
    ms = summary.trace.processing_ms[: summary.frames]
    ms = ms[np.isfinite(ms)]
    q25, q50, q75, q99 = np.percentile(ms, [25, 50, 75, 99])
    peer = peer_times(bench, min(args.peer_frames, args.frames))
    p25, p50, p75 = np.percentile(peer, [25, 50, 75])
    report = {
        "frames": summary.frames,
        "frames_requested": args.frames,
        "camera": args.camera,
        "monitored_targets": len(summary.monitored),
        "wall_s": wall_s,
        "frames_per_s": summary.frames / wall_s,
        "holds": int(held),
        "false_holds": summary.false_holds,
        "end": summary.end.value,
        "reason": summary.reason,
        "processing_ms": {
            "median": float(q50),
            "iqr": float(q75 - q25),
            "p99": float(q99),
            "max": float(ms.max()),
        },
        "peer_numpy_ms": {"median": float(p50), "iqr": float(p75 - p25), "n": int(peer.size)},
        "ratio_loop_to_peer": float(q50 / p50),
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "load": os.getloadavg(),
        },
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(
            f"soak: {summary.frames:,} of {args.frames:,} frames ({args.camera} cameras, "
            f"{len(summary.monitored)} targets monitored) in {wall_s:.1f} s: "
            f"{report['frames_per_s']:,.0f} frames/s"
        )
        print(
            f"  holds: {int(held)} (false holds by the truth: {summary.false_holds}); "
            f"end: {summary.end.value} — {summary.reason}"
        )
        print(
            f"  processing per frame: median {q50:.3f} ms (IQR {q75 - q25:.3f}), p99 {q99:.3f}, "
            f"worst {ms.max():.3f}; peer numpy {p50:.3f} ms (IQR {p75 - p25:.3f}); "
            f"ratio {q50 / p50:.2f}"
        )
        print(f"  machine: {os.cpu_count()} cpus, load {os.getloadavg()[0]:.1f}")
    return 1 if held else 0


if __name__ == "__main__":
    raise SystemExit(main())
