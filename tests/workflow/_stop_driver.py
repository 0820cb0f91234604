"""A monitoring session on the synthetic scene whose permit is a Modbus TCP relay module served
by the test, paced at the frame rate, reporting its committed frames; the test stops it with
SIGSTOP (driven by test_fault_matrix.py as a subprocess).

    python -m tests.workflow._stop_driver RECORDS HOST PORT
"""

from __future__ import annotations

import sys
from pathlib import Path

from spg.devices.interlock import HeartbeatInterlock
from spg.devices.modbus_relay import ModbusRelay
from spg.devices.rig import GuardedRig
from spg.store import RecordStore
from spg.workflow.monitoring.run import MonitoringRecords, MonitoringSettings, run_monitoring
from spg.workflow.qa.monitor_child import Paced
from tests.workflow.fault_bench import HEARTBEAT_S, RELAY_S, calibrations
from tests.workflow.test_monitoring_scene import (
    INTERVAL_S,
    THRESHOLDS,
    make_cameras,
    reference,
    rig,
)

#: The synthetic cameras (the synthetic source is paced at the frame rate by the product's
#: :class:`~spg.workflow.qa.monitor_child.Paced`, as the annual QA check's monitoring child is).
CAMERAS = make_cameras()


def main(path: Path, host: str, port: int) -> None:
    with RecordStore.open(path) as store:
        interlock = HeartbeatInterlock(
            ModbusRelay(host, port, timeout_s=RELAY_S), heartbeat_timeout_s=HEARTBEAT_S
        )
        summary = run_monitoring(
            GuardedRig(Paced(rig(cameras=CAMERAS)[1], INTERVAL_S)),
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
