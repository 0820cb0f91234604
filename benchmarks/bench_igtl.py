"""Benchmark: the §8.5 monitoring loop's processing time with an OpenIGTLink client attached,
against none, in the same run.

The simulated room and replayed frames of ``bench_monitoring.py`` (three machine-vision cameras,
eight reference targets, breathing sway, a sudden movement at the end).  Three configurations,
interleaved ``--rounds`` times so that a busy machine disturbs them alike:

* ``none`` — no stream;
* ``client`` — :class:`~spg.devices.igtl.MonitoringStream` on an :class:`IGTLServer` with a
  pyigtl client attached (PatientToBeam, 8 targets, TumourToBeam, PermitState every frame);
* ``stuck`` — the stream with a client that connects and never reads (the server lets it go).

Printed: processing p50, IQR, p99 per configuration, the p99 ratio against ``none``, the
messages sent and dropped.

    uv run --frozen python benchmarks/bench_igtl.py [--frames 2000] [--rounds 3] [--json]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import socket
import sys
import time

import numpy as np
import pyigtl
from spg.devices.cameras import GuardedRig

from bench_monitoring import ReplaySource, build, percentiles
from spg.config import CameraPreset
from spg.devices.frame_guard import GuardSettings
from spg.devices.igtl import IGTLServer, MonitoringStream
from spg.devices.interlock import HeartbeatInterlock
from spg.sim.patient_motion import PatientMotionModel, SuddenMovement
from spg.sim.relay import RelayModule, SimulatedRelay
from spg.workflow.monitoring.run import MonitoringSettings, run_monitoring


def _run(bench, frames, movement, publisher):
    source = ReplaySource(bench, frames, movement)
    rig = GuardedRig(source, GuardSettings(frame_interval_s=bench.sim.frame_interval_s))
    interlock = HeartbeatInterlock(SimulatedRelay(RelayModule(0.5)), heartbeat_timeout_s=0.5)
    gc.collect()
    try:
        summary = run_monitoring(
            rig,
            interlock,
            bench.cameras,
            bench.reference,
            bench.thresholds,
            permit_reason="benchmark",
            settings=MonitoringSettings(
                frame_interval_s=bench.sim.frame_interval_s, max_frames=frames + 500
            ),
            truth=source.truth,
            publisher=publisher,
        )
    finally:
        interlock.close()
        bench.sim.set_motion(PatientMotionModel.breathing(0.3, period_s=4.0, phase_rad=0.7))
    return np.asarray(summary.trace.processing_ms)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--bank", type=int, default=60)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    bench, room = build(args.seed, CameraPreset.MACHINE_VISION, args.bank)
    interval = bench.sim.frame_interval_s
    movement = PatientMotionModel.breathing(0.3, period_s=4.0).with_sudden(
        SuddenMovement(at_s=5 * interval, translation_mm=np.array([2.0, -2.2, 1.0]), duration_s=0.3)
    )
    times: dict[str, list[np.ndarray]] = {"none": [], "client": [], "stuck": []}
    counts = {"sent": 0, "dropped": 0, "frames_dropped": 0}
    with IGTLServer(port=0, queue_size=512) as server:
        client = pyigtl.OpenIGTLinkClient(port=server.port)
        deadline = time.monotonic() + 5
        while server.clients < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        for _ in range(args.rounds):
            times["none"].append(_run(bench, args.frames, movement, None))
            stream = MonitoringStream(server, tumour_scan_mm=None)
            times["client"].append(_run(bench, args.frames, movement, stream))
            stream.close()
            counts["frames_dropped"] += stream.dropped_frames
            stuck = socket.create_connection(("127.0.0.1", server.port))
            stream = MonitoringStream(server)
            times["stuck"].append(_run(bench, args.frames, movement, stream))
            stream.close()
            counts["frames_dropped"] += stream.dropped_frames
            stuck.close()
        client.stop()
        counts["sent"], counts["dropped"] = server.sent, server.dropped
    room.close()
    figures = {k: percentiles(np.concatenate(v)) for k, v in times.items()}
    results = {
        "benchmark": "monitoring loop with an OpenIGTLink client vs none",
        "frames_per_run": args.frames,
        "rounds": args.rounds,
        "processing_ms": figures,
        "ratio_p99_client_over_none": figures["client"]["p99"] / figures["none"]["p99"],
        "ratio_p99_stuck_over_none": figures["stuck"]["p99"] / figures["none"]["p99"],
        "ratio_p50_client_over_none": figures["client"]["p50"] / figures["none"]["p50"],
        "messages": counts,
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average": list(os.getloadavg()),
        },
    }
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"monitoring loop with OpenIGTLink, {args.rounds} × {args.frames} frames each")
    for name, f in figures.items():
        print(
            f"  {name:6s}: p50 {f['p50']:.3f} ms (IQR {f['iqr']:.3f}), p99 {f['p99']:.3f} ms, "
            f"max {f['max']:.3f} ms, {f['over_1ms']} of {f['n']} frames over 1 ms"
        )
    print(
        f"  p99 ratio client/none {results['ratio_p99_client_over_none']:.2f}, stuck/none "
        f"{results['ratio_p99_stuck_over_none']:.2f}; p50 ratio client/none "
        f"{results['ratio_p50_client_over_none']:.2f}"
    )
    print(
        f"  messages sent {counts['sent']}, dropped {counts['dropped']} (queue), frames dropped "
        f"{counts['frames_dropped']}; load average "
        f"{', '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} CPUs"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
