"""A monitoring session on the synthetic scene whose permit is a Modbus TCP relay module served
by the test, paced at the frame rate, reporting its committed frames; the test stops it with
SIGSTOP (driven by test_fault_matrix.py as a subprocess).

    python -m tests.workflow._stop_driver RECORDS HOST PORT
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from spg.devices.interlock import HeartbeatInterlock
from spg.devices.modbus_relay import ModbusRelay
from spg.store import RecordStore
from spg.workflow.monitoring.run import MonitoringRecords, MonitoringSettings, run_monitoring
from tests.workflow.fault_bench import HEARTBEAT_S, RELAY_S, calibrations
from tests.workflow.test_monitoring_scene import (
    INTERVAL_S,
    THRESHOLDS,
    make_cameras,
    reference,
    rig,
)


class _Paced:
    """The synthetic rig at the frame rate (the synthetic source runs in virtual time)."""

    def __init__(self) -> None:
        self._rig, _ = rig(cameras=CAMERAS)
        self.cameras = self._rig.cameras
        self._next = time.monotonic()

    def grab(self):  # type: ignore[no-untyped-def]
        self._next += INTERVAL_S
        time.sleep(max(self._next - time.monotonic(), 0.0))
        return self._rig.grab()

    def close(self) -> None:
        self._rig.close()


CAMERAS = make_cameras()


def main(path: Path, host: str, port: int) -> None:
    with RecordStore.open(path) as store:
        interlock = HeartbeatInterlock(
            ModbusRelay(host, port, timeout_s=RELAY_S), heartbeat_timeout_s=HEARTBEAT_S
        )
        summary = run_monitoring(
            _Paced(),
            interlock,
            CAMERAS,
            reference(),
            THRESHOLDS,
            permit_reason="fault matrix: SIGSTOP (no beam)",
            settings=MonitoringSettings(
                frame_interval_s=INTERVAL_S, batch_frames=5, max_frames=7500
            ),
            records=MonitoringRecords(store, calibrations(store, ("cam1", "cam2", "cam3"))),
            progress=lambda done: print("frames", done, flush=True),
        )
        interlock.close()
        print("end", summary.end.value, summary.reason, flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]))
