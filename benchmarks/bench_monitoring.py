"""Benchmark of the §8.5 monitoring loop over 10,000 frames: processing time and the demo figures.

The simulated treatment room (three 2048 × 1536 machine-vision cameras at 100 frames/s by
default, or the thesis' 512 × 512 CCIR cameras with ``--camera thesis``), a patient seated at a
seeded pose with eight reference targets, breathing sway throughout and, after ``--frames``
frames, a sudden movement of 3 mm.  Rendering 10,000 frames of three cameras would take
minutes, so a bank of ``--bank`` rendered grabs (with sway) is replayed with fresh frame numbers
and capture times through the rig's frame guard; the frames of the movement are rendered live.
The loop itself (``run_monitoring``) runs unchanged, with the heartbeat interlock on a simulated
relay and its keeper thread.

Each loop runs with the native frame kernel (``spg/native/monitor.c``, when the library is
loaded: ``spg.native.status()`` is printed) and again with the numpy one, on the same frames.
Printed: the monitoring figures of the issue (frames, processing p50 / p99, movement frame,
beam-off frame, false holds) and the spread of the processing time (quartiles, p99.9, max,
frames over 1 ms), with the ratio against an independent numpy implementation of the same
decisions measured on the same frames in the same run (per camera a vectorised centre of
gravity of all windows, all targets' N-view linear triangulation by batched normal equations,
a Kabsch fit for the tumour and entry points; ``benchmarks/_monitoring_peer.py``), and the
frame guard's cost per grab (inside ``grab``, outside the processing time).  A second pair of
runs scales the scene: six 2048 × 1536 cameras and 128 synthetic targets (``--scaled-frames``).

    uv run --frozen python benchmarks/bench_monitoring.py [--frames 10000] [--camera mv|thesis]
        [--bank 120] [--seed 3] [--scaled-frames 2000] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import platform
import resource
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

import spg.native
from _monitoring_peer import Replay, peer_times, scaled_scene
from _monitoring_peer import ReplaySource as BankSource
from _timing import numpy_kernels
from spg.config import CameraConfig, CameraPreset, RoomConfig
from spg.devices.frame_guard import FrameGuard, GuardSettings
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import Frame
from spg.devices.rig import GuardedRig
from spg.geometry.dlt import DLTCamera
from spg.imaging.threshold import suggest_threshold
from spg.sim.cameras import SimulatedCameras
from spg.sim.patient_motion import PatientMotionModel, SuddenMovement
from spg.sim.relay import RelayModule, SimulatedRelay
from spg.sim.room import SimulatedRoom
from spg.sim.truth import SimulatorTruth
from spg.workflow.context import SceneKind
from spg.workflow.monitoring.loop import MonitoringLoop
from spg.workflow.monitoring.run import (
    MonitoringReference,
    MonitoringSettings,
    MonitoringSummary,
    run_monitoring,
)


@dataclass
class Bench:
    sim: SimulatedCameras
    cameras: list[DLTCamera]
    names: tuple[str, ...]
    reference: MonitoringReference
    thresholds: list[int]
    truth: SimulatorTruth
    bank: list[tuple[tuple[Frame, ...], np.ndarray]]


def build(
    seed: int, preset: CameraPreset, bank_size: int, *, still: bool = False
) -> tuple[Bench, SimulatedRoom]:
    """The treatment room after positioning and a bank of grabs; the patient sways slightly,
    or keeps ``still`` (the soak's patient)."""
    cameras_cfg = tuple(
        CameraConfig(name=f"cam{i}", station=i, channel=i - 1, model=preset, seed=i)
        for i in (1, 2, 3)
    )
    room = SimulatedRoom(RoomConfig(cameras=cameras_cfg), seed=seed)
    room.prepare(SceneKind.TREATMENT)
    sim = room.cameras
    sim.set_motion(
        None if still else PatientMotionModel.breathing(0.3, period_s=4.0, phase_rad=0.7)
    )
    first = sim.read()  # the end of positioning: reference, thresholds, visibility
    grab = sim.last
    assert grab is not None
    head = room.room.head
    ids = head.reference.ids
    entry = next(iter(head.entries))
    pose = grab.beam_from_scan
    reference = MonitoringReference(
        ids,
        pose.apply(head.reference.points),
        pose.apply(head.tumour[None])[0],
        pose.apply(head.entries[entry][None])[0],
        head.reference.diameters_mm,
        seen=np.array([[i in grab.renders[n].ids for i in ids] for n in sim.cameras]),
        neighbours_beam_mm=room.room.chair_targets.transformed(grab.beam_from_patient).points,
    )
    truth = SimulatorTruth(
        sim, np.vstack([head.reference.points, head.tumour, head.entries[entry]]), pose
    )
    bank = []
    for _ in range(bank_size):
        frames = sim.read()
        assert sim.last is not None
        bank.append((frames, truth(sim.last.frame_number)))
    bench = Bench(
        sim=sim,
        cameras=[DLTCamera.from_camera(sim.true_cameras[n]) for n in sim.cameras],
        names=tuple(sim.cameras),
        reference=reference,
        thresholds=[suggest_threshold(f.image).threshold for f in first],
        truth=truth,
        bank=bank,
    )
    return bench, room


class ReplaySource:
    """The bank, replayed with fresh numbers and times, then the live movement (a FrameSource)."""

    def __init__(self, bench: Bench, switch: int, movement: PatientMotionModel) -> None:
        self.bench = bench
        self.switch = switch
        self.movement = movement
        self.k = -1
        self.interval = bench.sim.frame_interval_s
        self.live_number: int | None = None

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.bench.names

    def read(self) -> tuple[Frame, ...]:
        self.k += 1
        k = self.k
        if k < self.switch:
            frames, _ = self.bench.bank[k % len(self.bench.bank)]
        else:
            if k == self.switch:
                self.bench.sim.set_motion(self.movement)
            frames = self.bench.sim.read()
            assert self.bench.sim.last is not None
            self.live_number = self.bench.sim.last.frame_number
        stamp = k * self.interval
        return tuple(Frame(f.camera, k, stamp, f.image) for f in frames)

    def truth(self, number: int) -> np.ndarray:
        if number < self.switch:
            return self.bench.bank[number % len(self.bench.bank)][1]
        assert self.live_number is not None
        return self.bench.truth(self.live_number)

    def close(self) -> None:
        pass


@contextlib.contextmanager
def frame_kernel(which: str) -> Iterator[None]:
    """Run the loop with the ``native`` frame kernel (when the library is loaded) or the
    ``numpy`` one (the library hidden from :mod:`spg.imaging.monitor_kernel`)."""
    if which == "native":
        yield
        return
    with numpy_kernels():
        yield


def percentiles(ms: np.ndarray) -> dict[str, float]:
    q = np.percentile(ms, [25, 50, 75, 90, 99, 99.9])
    return {
        "p25": float(q[0]),
        "p50": float(q[1]),
        "p75": float(q[2]),
        "iqr": float(q[2] - q[0]),
        "p90": float(q[3]),
        "p99": float(q[4]),
        "p99_9": float(q[5]),
        "max": float(ms.max()),
        "over_1ms": int((ms > 1.0).sum()),
        "n": int(ms.size),
    }


def as_replay(bench: Bench) -> Replay:
    """The room bench's bank as a :class:`Replay` (for the peer and the scaled runs)."""
    return Replay(
        bench.cameras,
        bench.names,
        bench.reference,
        bench.thresholds,
        bench.bank,
        bench.sim.frame_interval_s,
    )


def scaled_run(n_cameras: int, n_targets: int, frames: int, peer_frames: int) -> dict[str, Any]:
    """The loop (with each frame kernel available) and the peer on a synthetic scene of
    ``n_cameras`` × ``n_targets``; ``processing_ms`` is the default kernel's."""
    replay = scaled_scene(n_cameras, n_targets, bank=6)
    runs: dict[str, dict[str, float]] = {}
    summaries: dict[str, MonitoringSummary] = {}
    for which in kernels():
        source = BankSource(replay)
        rig = GuardedRig(source, GuardSettings(frame_interval_s=replay.interval_s))
        interlock = HeartbeatInterlock(SimulatedRelay(RelayModule(0.5)), heartbeat_timeout_s=0.5)
        gc.collect()
        try:
            with frame_kernel(which):
                summary = run_monitoring(
                    rig,
                    interlock,
                    replay.cameras,
                    replay.reference,
                    replay.thresholds,
                    permit_reason="benchmark",
                    settings=MonitoringSettings(
                        frame_interval_s=replay.interval_s, max_frames=frames
                    ),
                )
        finally:
            interlock.close()
        summaries[which] = summary
        runs[which] = percentiles(np.asarray(summary.trace.processing_ms))
    summary = summaries[kernels()[0]]  # the default kernel's run, as processing_ms
    ours = runs[kernels()[0]]
    peer = percentiles(peer_times(replay, peer_frames))
    return {
        "cameras": n_cameras,
        "targets": n_targets,
        "targets_monitored": len(summary.monitored),
        "end": summary.end.value,
        "processing_ms": ours,
        "processing_ms_by_kernel": runs,
        "peer_numpy_ms": peer,
        "ratio_peer_over_loop_p50": peer["p50"] / ours["p50"],
        "ratio_peer_over_loop_p99": peer["p99"] / ours["p99"],
    }


def kernels() -> tuple[str, ...]:
    """The frame kernels to run: the default one first (native when loaded), then numpy."""
    return ("native", "numpy") if spg.native.library() is not None else ("numpy",)


def guard_cost(bench: Bench, frames: int) -> np.ndarray:
    """The frame guard's check of one grab, ms (inside ``grab``, outside the processing time)."""
    guard = FrameGuard(bench.names, GuardSettings(frame_interval_s=bench.sim.frame_interval_s))
    times = []
    for i in range(frames):
        grab, _ = bench.bank[i % len(bench.bank)]
        fresh = tuple(Frame(f.camera, i, i * 0.01, f.image) for f in grab)
        t0 = time.perf_counter()
        guard.check(fresh)
        times.append((time.perf_counter() - t0) * 1e3)
    return np.array(times)


def monitor_once(bench: Bench, frames: int, movement: PatientMotionModel) -> MonitoringSummary:
    """One monitoring run over the replayed bank and the live movement."""
    source = ReplaySource(bench, frames, movement)
    rig = GuardedRig(source, GuardSettings(frame_interval_s=bench.sim.frame_interval_s))
    interlock = HeartbeatInterlock(SimulatedRelay(RelayModule(0.5)), heartbeat_timeout_s=0.5)
    gc.collect()
    try:
        return run_monitoring(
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
        )
    finally:
        interlock.close()
        bench.sim.set_motion(PatientMotionModel.breathing(0.3, period_s=4.0, phase_rad=0.7))


class FrameCost:
    """Each frame's processing wrapped while it is installed: the loop thread's CPU time and its
    voluntary and involuntary context switches (Linux ``getrusage(RUSAGE_THREAD)``), to tell
    where a slow frame's time went: the processing itself, another thread holding the
    interpreter's lock (a voluntary switch: the loop blocked on it), or the operating system
    running something else (an involuntary switch).  The wrapper costs a few microseconds a
    frame, so a wrapped run is not the one to quote figures from.  Used by ``bench_realtime``
    (``--attribute``) too.
    """

    def __init__(self) -> None:
        self.original = MonitoringLoop._process
        self.cpu_ms: list[float] = []
        self.voluntary: list[int] = []
        self.involuntary: list[int] = []
        original = self.original

        def wrapped(loop: Any, frames: Any) -> Any:
            c0 = time.thread_time()
            r0 = resource.getrusage(resource.RUSAGE_THREAD)
            try:
                return original(loop, frames)
            finally:
                r1 = resource.getrusage(resource.RUSAGE_THREAD)
                self.cpu_ms.append((time.thread_time() - c0) * 1e3)
                self.voluntary.append(r1.ru_nvcsw - r0.ru_nvcsw)
                self.involuntary.append(r1.ru_nivcsw - r0.ru_nivcsw)

        MonitoringLoop._process = wrapped  # type: ignore[method-assign]

    def remove(self) -> None:
        """Put the loop's own processing back."""
        MonitoringLoop._process = self.original  # type: ignore[method-assign]

    def aligned(self, wall_ms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Wall time, CPU time, blocked and preempted frames, cut to the frames both have."""
        n = min(len(wall_ms), len(self.cpu_ms))
        return (
            wall_ms[:n],
            np.asarray(self.cpu_ms[:n]),
            np.asarray(self.voluntary[:n]) > 0,
            np.asarray(self.involuntary[:n]) > 0,
        )


def preemption_attribution(
    bench: Bench, frames: int, movement: PatientMotionModel
) -> dict[str, Any]:
    """A second run with each frame's processing wrapped (:class:`FrameCost`), to tell the
    loop's own cost from the time the operating system gave the CPU to another process; the
    first run's figures are the ones reported."""
    cost = FrameCost()
    try:
        summary = monitor_once(bench, frames, movement)
    finally:
        cost.remove()
    wall, cpu_ms, blocked, preempted = cost.aligned(np.asarray(summary.trace.processing_ms))
    undisturbed = ~preempted & ~blocked
    slow = wall > 1.0
    return {
        "cpu_ms": percentiles(cpu_ms),
        "wall_ms": percentiles(wall),
        "wall_ms_undisturbed": percentiles(wall[undisturbed]),
        "preempted_frames": int(preempted.sum()),
        "blocked_frames": int(blocked.sum()),
        "slow_frames": int(slow.sum()),
        "slow_frames_disturbed": int((slow & ~undisturbed).sum()),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000, help="frames before the movement")
    parser.add_argument("--bank", type=int, default=120, help="rendered grabs replayed")
    parser.add_argument("--camera", choices=("mv", "thesis"), default="mv")
    # Seed 3 seats the patient so that all eight reference targets have windows of their own in
    # the machine-vision cameras (other seats lose one or two to a neighbour, see the summary).
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--peer-frames", type=int, default=2000)
    parser.add_argument(
        "--scaled-frames", type=int, default=2000, help="frames of the 6-camera, 128-target run"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    preset = CameraPreset.MACHINE_VISION if args.camera == "mv" else CameraPreset.THESIS

    t_setup = time.perf_counter()
    bench, room = build(args.seed, preset, args.bank)
    setup_s = time.perf_counter() - t_setup
    interval = bench.sim.frame_interval_s
    movement = PatientMotionModel.breathing(0.3, period_s=4.0).with_sudden(
        SuddenMovement(
            at_s=5 * interval,
            translation_mm=np.array([2.0, -2.2, 1.0]),
            rotation_deg=np.array([0.5, -0.8, 0.3]),
            duration_s=0.3,
        )
    )
    summary = monitor_once(bench, args.frames, movement)
    by_kernel: dict[str, dict[str, Any]] = {
        kernels()[0]: {
            **percentiles(np.asarray(summary.trace.processing_ms)),
            "beam_off_frame": summary.beam_off_frame,
            "false_holds": summary.false_holds,
        }
    }
    for which in kernels()[1:]:
        with frame_kernel(which):
            other = monitor_once(bench, args.frames, movement)
        by_kernel[which] = percentiles(np.asarray(other.trace.processing_ms))
        by_kernel[which]["beam_off_frame"] = other.beam_off_frame
        by_kernel[which]["false_holds"] = other.false_holds
    attribution = preemption_attribution(bench, args.frames, movement)
    room.close()
    ms = np.asarray(summary.trace.processing_ms)
    peer = peer_times(as_replay(bench), args.peer_frames)
    scaled = scaled_run(6, 128, args.scaled_frames, min(args.peer_frames, 500))
    guard = guard_cost(bench, 1000)
    ours = percentiles(ms)
    peers = percentiles(peer)
    results = {
        "benchmark": "monitoring loop (§8.5)",
        "camera": args.camera,
        "image": list(bench.bank[0][0][0].image.shape),
        "cameras": len(bench.cameras),
        "targets_monitored": len(summary.monitored),
        "monitoring": summary.figures(),
        "frame_kernel": kernels()[0],
        "native_status": spg.native.status().reason,
        "processing_ms": ours,
        "processing_ms_by_kernel": by_kernel,
        "peer_numpy_ms": peers,
        "ratio_peer_over_loop_p50": peers["p50"] / ours["p50"],
        "ratio_peer_over_loop_p99": peers["p99"] / ours["p99"],
        "frame_guard_ms_per_grab": percentiles(guard),
        "scaled_6x128": scaled,
        "instrumented_run": attribution,
        "setup_s": setup_s,
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average": list(os.getloadavg()),
        },
    }
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    m = summary.figures()
    print(
        f"monitoring benchmark: {args.camera} cameras {results['image']}, "
        f"{results['targets_monitored']} targets monitored, seed {args.seed}"
    )
    print(
        f"  frames {m['frames']}, movement_frame {m['movement_frame']}, beam_off_frame "
        f"{m['beam_off_frame']}, false_holds {m['false_holds']}, end {m['end']} ({m['reason']})"
    )
    print(
        f"  processing ms: p50 {ours['p50']:.3f} (IQR {ours['iqr']:.3f}), p90 {ours['p90']:.3f}, "
        f"p99 {ours['p99']:.3f}, p99.9 {ours['p99_9']:.3f}, max {ours['max']:.3f}, "
        f"{ours['over_1ms']} of {ours['n']} frames over 1 ms"
    )
    print(
        f"  independent numpy (peer): p50 {peers['p50']:.3f}, p99 {peers['p99']:.3f} ms — "
        f"{results['ratio_peer_over_loop_p50']:.1f}× the loop's p50, "
        f"{results['ratio_peer_over_loop_p99']:.1f}× its p99"
    )
    print(f"  frame kernel: {kernels()[0]} (native library: {spg.native.status().reason})")
    for which, k in by_kernel.items():
        print(
            f"    {which:6s} kernel: p50 {k['p50']:.3f} (IQR {k['iqr']:.3f}), p99 {k['p99']:.3f}, "
            f"max {k['max']:.3f} ms; peer ÷ loop {peers['p50'] / k['p50']:.1f}× (p50), "
            f"{peers['p99'] / k['p99']:.1f}× (p99); beam off at frame {k['beam_off_frame']}, "
            f"{k['false_holds']} false holds"
        )
    sc = results["scaled_6x128"]
    print(
        f"  6 cameras × 128 targets ({sc['targets_monitored']} monitored, synthetic): loop p50 "
        f"{sc['processing_ms']['p50']:.3f} (IQR {sc['processing_ms']['iqr']:.3f}), p99 "
        f"{sc['processing_ms']['p99']:.3f} ms; peer p50 {sc['peer_numpy_ms']['p50']:.3f}, p99 "
        f"{sc['peer_numpy_ms']['p99']:.3f} ms — {sc['ratio_peer_over_loop_p50']:.1f}× (p50), "
        f"{sc['ratio_peer_over_loop_p99']:.1f}× (p99)"
    )
    for which, k in sc["processing_ms_by_kernel"].items():
        print(
            f"    {which:6s} kernel: p50 {k['p50']:.3f} (IQR {k['iqr']:.3f}), "
            f"p99 {k['p99']:.3f} ms; peer ÷ loop "
            f"{sc['peer_numpy_ms']['p50'] / k['p50']:.1f}× (p50), "
            f"{sc['peer_numpy_ms']['p99'] / k['p99']:.1f}× (p99)"
        )
    g = results["frame_guard_ms_per_grab"]
    print(f"  frame guard (inside grab): p50 {g['p50']:.3f} ms, p99 {g['p99']:.3f} ms per grab")
    print(
        f"  measured vs true displacement: max error {m['max_true_error_mm']:.3f} mm; "
        f"set-up {setup_s:.1f} s; load average "
        f"{', '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} CPUs"
    )
    a = attribution
    print(
        f"  instrumented run: thread CPU time p50 {a['cpu_ms']['p50']:.3f}, p99 "
        f"{a['cpu_ms']['p99']:.3f}, max {a['cpu_ms']['max']:.3f} ms; "
        f"{a['preempted_frames']} frames preempted and {a['blocked_frames']} blocked (context "
        f"switches), wall p99 {a['wall_ms_undisturbed']['p99']:.3f} ms, max "
        f"{a['wall_ms_undisturbed']['max']:.3f} ms without them; "
        f"{a['slow_frames_disturbed']} of {a['slow_frames']} frames over 1 ms were disturbed"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
