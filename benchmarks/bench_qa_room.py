"""Benchmark: the beam-hold latency test of a configured room, on simulators over real transports.

The room is the simulated cameras (thesis model, 25 Hz) with the chair on ``spg sim chair``'s
pseudo-terminal (driven by the serial chair driver) and the relay on ``spg sim interlock``'s
Modbus TCP server (driven by the Modbus relay driver), as a configured room sees them
(:func:`spg.assembly.qa.configured_qa_environment`).  ``beam-hold-latency`` there
(:mod:`spg.workflow.qa.crossings`) makes the chair move the phantom through the tolerance and
times both sides from the devices' own read-backs: the crossing interpolated from the chair's
position read-back, the opening from the relay's coil read-back, both on the host's monotonic
clock.  Every crossing's latency is printed as median, spread (IQR), p99 and worst, with the
read-backs' resolutions.

The reference ("peer") is the floor no loop can beat, measured in the same run: half a frame
interval (the crossing falls anywhere between two frames) plus a bare Modbus write round trip
through pymodbus' own client; the ratio says how much the loop, the chair's read-back and the
relay's read-back add to it.  The cameras render on the same cores as the loop: quote figures
from a shared machine with its load (printed).

    uv run --frozen python benchmarks/bench_qa_room.py                 # 10 crossings, ~1 minute
    uv run --frozen python benchmarks/bench_qa_room.py --crossings 30 --json room.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from bench_qa import _calibrated, _config, _modbus_round_trip_ms, _summary
from spg.assembly.devices import sim_chair_model
from spg.assembly.qa import configured_simulator_room
from spg.config import (
    ModbusInterlockConfig,
    RoomConfig,
    SerialChairConfig,
    SimChairConfig,
)
from spg.config.qa import QATolerances
from spg.sim.chair_pty import PtyChairServer
from spg.sim.relay import ModbusRelaySimulator, RelayModule
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.context import NoSetup, SceneKind
from spg.workflow.operator import Ask
from spg.workflow.qa import crossings
from spg.workflow.qa.types import QAContext


class _Physicist:
    """Says yes, and places the phantom when asked (the simulated room's scene)."""

    def __init__(self, sim: SimulatedRoom) -> None:
        self.sim = sim

    def ask(self, question: Ask, detail: str) -> bool:
        if question is Ask.PLACE_QA_PHANTOM:
            self.sim.prepare(SceneKind.TREATMENT)
        return True


def _room(chair: str, port: int, speed: float, phantom: Path) -> RoomConfig:
    """The calibrated room's cameras with the chair and the relay on their transports."""
    base = _config()
    return replace(
        base,
        chair=SerialChairConfig(chair, move_timeout_s=60.0),
        interlock=ModbusInterlockConfig("127.0.0.1", port, heartbeat_timeout_ms=500.0),
        qa=replace(
            base.qa, phantom_plan=str(phantom), chair_speed_mm_s=speed, chair_speed_deg_s=3.0
        ),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crossings", type=int, default=10, help="crossings (X, Y, Z in turn)")
    parser.add_argument("--speed", type=float, default=20.0, help="the chair's speed, mm/s")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    directory = Path(tempfile.mkdtemp(prefix="spg-bench-qa-room-"))
    load = os.getloadavg()[0]
    try:
        _calibrated(directory)  # the cameras' calibration, as a commissioning left it
        model = sim_chair_model(SimChairConfig(speed_mm_s=args.speed))
        with (
            PtyChairServer(model) as chair,
            ModbusRelaySimulator(RelayModule(1.0)) as relay,
        ):
            config = _room(chair.path, relay.port, args.speed, directory / "phantom.txt")
            sim, env = configured_simulator_room(config)
            try:
                with RecordStore.open(directory / "r.sqlite") as store:
                    ctx = sim.context(store, directory / "cal", operator="benchmark")
                    ctx.setup = NoSetup()
                    ctx.asks = _Physicist(sim)
                    tolerances = QATolerances(
                        latency_speeds_mm_s=(args.speed,),
                        latency_repeats=args.crossings,
                        latency_ms=1e4,
                    )
                    qa = QAContext(ctx, env, tolerances)
                    t0 = time.perf_counter()
                    result = crossings.chair_crossings(qa)
                    wall_s = time.perf_counter() - t0
            finally:
                sim.close()
        interval_ms = env.frame_interval_s * 1000.0
        round_trip = _modbus_round_trip_ms()
    finally:
        shutil.rmtree(directory, ignore_errors=True)
    latencies: list[float] = qa.memo.get("latencies_ms", [])
    resolutions: list[tuple[float, float]] = qa.memo.get("resolutions_ms", [])
    floor = interval_ms / 2.0 + statistics.median(round_trip)
    lat = _summary(latencies) if latencies else {}
    results = {
        "latency_ms": lat,
        "all_latencies_ms": latencies,
        "resolution_ms": {
            "chair_worst": max((c for c, _ in resolutions), default=None),
            "relay_worst": max((r for _, r in resolutions), default=None),
            "chair_median": statistics.median(c for c, _ in resolutions) if resolutions else None,
            "relay_median": statistics.median(r for _, r in resolutions) if resolutions else None,
        },
        "modbus_write_ms": _summary(round_trip),
        "floor_ms": floor,
        "status": result.status,
        "detail": result.detail,
        "load_1min": load,
        "wall_s": wall_s,
    }
    print(f"# {platform.python_version()} on {platform.machine()}, {os.cpu_count()} CPUs, load "
          f"{load:.1f} at start, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")  # fmt: skip
    if lat:
        res = results["resolution_ms"]
        assert isinstance(res, dict)
        print(f"configured-room beam-hold latency, {lat['n']} of {args.crossings} crossings by "
              f"the chair at {args.speed:g} mm/s: median {lat['median']:.1f} ms (IQR "
              f"{lat['iqr']:.1f}), p99 {lat['p99']:.1f} ms, worst {lat['worst']:.1f} ms; "
              f"resolution chair median {res['chair_median']:.1f} / worst "
              f"{res['chair_worst']:.1f} ms, relay median {res['relay_median']:.1f} / worst "
              f"{res['relay_worst']:.1f} ms; {wall_s:.0f} s")  # fmt: skip
    else:
        print("configured-room beam-hold latency: no crossing measured")
    if lat:
        within = "within" if lat["worst"] <= 100.0 else "OVER"
        print(f"goal (TG-142 gating, 100 ms): worst {lat['worst']:.1f} ms, {within}")
    print(f"test outcome (limit lifted to collect every figure): {result.status} ({result.detail})")
    mb = _summary(round_trip)
    print(f"floor: half a frame interval ({interval_ms / 2:.1f} ms) + bare Modbus write "
          f"{mb['median']:.2f} ms (IQR {mb['iqr']:.2f}) = {floor:.1f} ms; "
          f"latency / floor = {lat.get('median', float('nan')) / floor:.2f}")  # fmt: skip
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=2, default=str)


if __name__ == "__main__":
    main()
