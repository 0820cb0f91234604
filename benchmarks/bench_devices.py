"""Benchmark: the beam permit's hot path and the device links (issue 5).

Measures, in one run:

* ``HeartbeatInterlock.heartbeat()`` — what the monitoring loop pays per frame — against the
  peer it replaces, a synchronous Modbus TCP coil write to the simulated module on 127.0.0.1
  (what a heartbeat that wrote the relay itself would cost);
* one keeper step (refresh + read-back over Modbus TCP on 127.0.0.1);
* a chair position query over the pseudo-terminal (driver ↔ simulator) and the chair protocol's
  encode + decode of a MOVE line.

Prints median and spread (interquartile range, 5th-95th percentile) in microseconds and one JSON
object with run metadata.  Usage: ``uv run --frozen python benchmarks/bench_devices.py``.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import sys

from _timing import timeit
from spg.devices.chair_protocol import Move, decode_host, encode
from spg.devices.interlock import HeartbeatInterlock
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.serial_chair import SerialChair
from spg.sim.chair import ChairModel
from spg.sim.chair_pty import PtyChairServer
from spg.sim.relay import ModbusRelaySimulator, RelayModule


def main() -> None:
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    results: dict[str, dict[str, float]] = {}
    with ModbusRelaySimulator(RelayModule(5.0)) as module:
        peer = ModbusRelay("127.0.0.1", module.port)
        results["modbus_write_coil (peer)"] = timeit(lambda: peer.set(True), 500)
        peer.set(False)
        peer.close()
        relay = ModbusRelay("127.0.0.1", module.port)
        interlock = HeartbeatInterlock(relay, heartbeat_timeout_s=10.0, start_keeper=False)
        interlock.heartbeat()
        interlock.request_permit("benchmark")
        results["heartbeat"] = timeit(interlock.heartbeat, 20000)
        results["keeper_step_modbus"] = timeit(interlock.service, 300)
        interlock.close()
    with PtyChairServer(ChairModel()) as server:
        chair = SerialChair.open(server.path)
        results["chair_position_query_pty"] = timeit(chair.position, 300)
        chair.close()
    message = Move(7, (10.0, -5.0, 3.0), 5.0, -3.0)
    results["chair_move_encode_decode"] = timeit(lambda: decode_host(encode(message)), 5000)

    for name, r in results.items():
        print(
            f"{name:28s} median {r['median_us']:9.2f} us  IQR {r['iqr_us']:8.2f}  "
            f"p05-p95 {r['p05_us']:.2f}-{r['p95_us']:.2f}  (n={r['runs']})"
        )
    ratio = results["modbus_write_coil (peer)"]["median_us"] / results["heartbeat"]["median_us"]
    print(f"heartbeat is {ratio:.0f}x cheaper than writing the relay on every frame")
    meta = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "results": results,
        "ratio_modbus_write_over_heartbeat": ratio,
    }
    print(json.dumps(meta))


if __name__ == "__main__":
    main()
