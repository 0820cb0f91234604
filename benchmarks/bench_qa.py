"""Benchmark: the QA programme's figures — beam-hold latency and dynamic localisation error.

1. **Beam-hold latency** over the simulated interlock on its real transport: the monitoring loop
   holds the beam through a :class:`~spg.devices.modbus_relay.ModbusRelay` talking Modbus TCP to
   the relay simulator on 127.0.0.1, while the phantom crosses the 2 mm tolerance at several
   speeds.  Each latency is the relay simulator's own time stamp of its contact opening minus
   the true crossing from the simulator's truth.  Median, spread (IQR), p99 and worst are
   printed.  The reference ("peer") is the floor no loop can beat: one frame interval's average
   wait for the next frame plus a bare Modbus write round trip through pymodbus' own client,
   measured in the same run; the ratio says how much the loop adds to that floor.
2. **Dynamic localisation error against speed**: the dynamic QA test (stepped chair clock, the
   hidden target tracked frame by frame) at several chair speeds; RMS and worst error.

The cameras render on the same cores as the loop, so a loaded machine lengthens the latency
(frames queue in the simulated grabber); say so when quoting figures from a shared machine.

    uv run --frozen python benchmarks/bench_qa.py                       # about a minute
    uv run --frozen python benchmarks/bench_qa.py --crossings 6 --json qa.json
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

import numpy as np
from pymodbus.client import ModbusTcpClient

from spg.config import CameraPreset, RoomConfig, SimChairConfig, default_config
from spg.config.qa import QATolerances
from spg.sim.relay import ModbusRelaySimulator, RelayModule
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.calibration import calibrate_room
from spg.workflow.qa import monthly
from spg.workflow.qa.types import QAContext


def _config(speed_mm_s: float | None = None) -> RoomConfig:
    base = default_config()
    cfg = replace(base, cameras=tuple(replace(c, model=CameraPreset.THESIS) for c in base.cameras))
    if speed_mm_s is not None:
        assert isinstance(cfg.chair, SimChairConfig)
        cfg = replace(cfg, chair=replace(cfg.chair, speed_mm_s=speed_mm_s))
    return cfg


def _calibrated(directory: Path) -> None:
    sim = SimulatedRoom(_config(), seed=0)
    try:
        with RecordStore.open(directory / "r.sqlite") as store:
            assert calibrate_room(sim.context(store, directory / "cal")).ok
    finally:
        sim.close()


def _qa(
    directory: Path, cfg: RoomConfig, tolerances: QATolerances
) -> tuple[SimulatedRoom, QAContext, RecordStore]:
    sim = SimulatedRoom(cfg, seed=0)
    store = RecordStore.open(directory / "r.sqlite")
    return (
        sim,
        QAContext(sim.context(store, directory / "cal"), sim.qa_environment(), tolerances),
        store,
    )


def _modbus_round_trip_ms(n: int = 200) -> list[float]:
    with ModbusRelaySimulator(RelayModule(5.0)) as server:
        client = ModbusTcpClient(server.host, port=server.port)
        client.connect()
        out = []
        try:
            for k in range(n):
                t0 = time.perf_counter()
                client.write_coil(0, k % 2 == 0)
                out.append((time.perf_counter() - t0) * 1000.0)
        finally:
            client.close()
    return out


def _summary(values: list[float]) -> dict[str, float]:
    q25, q50, q75, q99 = np.percentile(values, [25, 50, 75, 99])
    return {"median": float(q50), "iqr": float(q75 - q25), "p99": float(q99),
            "worst": float(max(values)), "n": len(values)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crossings", type=int, default=4, help="crossings per speed")
    parser.add_argument("--speeds", type=float, nargs="+", default=[10.0, 25.0, 50.0],
                        help="phantom speeds through the tolerance, mm/s")  # fmt: skip
    parser.add_argument("--chair-speeds", type=float, nargs="+", default=[5.0, 10.0, 20.0, 40.0],
                        help="chair speeds of the dynamic test, mm/s")  # fmt: skip
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    directory = Path(tempfile.mkdtemp(prefix="spg-bench-qa-"))
    results: dict[str, object] = {}
    try:
        _calibrated(directory)
        tol = QATolerances(latency_speeds_mm_s=tuple(args.speeds), latency_repeats=args.crossings,
                           latency_ms=1e4)  # fmt: skip
        sim, qa, store = _qa(directory, _config(), tol)
        try:
            result = monthly.beam_hold_latency(qa)
            interval_ms = qa.env.frame_interval_s * 1000.0
        finally:
            sim.close()
            store.close()
        latencies = qa.memo.get("latencies_ms", [])
        round_trip = _modbus_round_trip_ms()
        floor = interval_ms / 2.0 + statistics.median(round_trip)
        lat = _summary(latencies) if latencies else {}
        results["latency_ms"] = lat
        results["latency_detail"] = result.detail
        results["modbus_write_ms"] = _summary(round_trip)
        results["floor_ms"] = floor
        dynamic = {}
        for speed in args.chair_speeds:
            sim, qa, store = _qa(directory, _config(speed), QATolerances())
            try:
                r = monthly.dynamic_localisation(qa)
            finally:
                sim.close()
                store.close()
            dynamic[speed] = {"rms_mm": r.value, "detail": r.detail}
        results["dynamic"] = dynamic
    finally:
        shutil.rmtree(directory, ignore_errors=True)
    print(f"# {platform.python_version()} on {platform.machine()}, {os.cpu_count()} CPUs, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")  # fmt: skip
    if lat:
        print(f"beam-hold latency, {lat['n']} crossings at {args.speeds} mm/s: median "
              f"{lat['median']:.1f} ms (IQR {lat['iqr']:.1f}), p99 {lat['p99']:.1f} ms, worst "
              f"{lat['worst']:.1f} ms")  # fmt: skip
    else:
        print(f"beam-hold latency: no crossing measured ({results['latency_detail']})")
    mb = results["modbus_write_ms"]
    assert isinstance(mb, dict)
    print(f"floor: half a frame interval ({interval_ms / 2:.1f} ms) + bare Modbus write "
          f"{mb['median']:.2f} ms (IQR {mb['iqr']:.2f}) = {floor:.1f} ms; "
          f"latency / floor = {lat.get('median', float('nan')) / floor:.2f}")  # fmt: skip
    print(f"{'chair mm/s':>10} {'RMS mm':>8}  detail")
    for speed, d in dynamic.items():
        rms = d["rms_mm"]
        print(f"{speed:10g} {'-' if rms is None else f'{rms:8.3f}'}  {d['detail']}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=2, default=str)


if __name__ == "__main__":
    main()
