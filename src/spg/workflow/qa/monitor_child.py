"""A monitoring session in a process of its own, for the annual check to signal (SIGTERM, SIGSTOP).

    python -m spg.workflow.qa.monitor_child JOB

``JOB`` is a :class:`MonitorJob` the check wrote (pickled, in its private temporary directory):
frames recorded from the room's cameras (replayed in a loop at the frame rate), the calibrated
cameras and the monitoring reference, the permit's relay (opened by the job's picklable
``open_relay``: a relay module the check serves over Modbus TCP, or the configured room's own
relay through its driver), and a copy of the records database.  The session prints
``frames N`` as its frames are committed and ``end KIND ID REASON`` when it ends; SIGTERM is
the operator's stop, as in ``spg monitor``.
"""

from __future__ import annotations

import pickle
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from spg.devices.interlock import HeartbeatInterlock
from spg.devices.protocols import Frame, Relay
from spg.devices.recording import RecordingSource
from spg.devices.rig import FrameSource, GuardedRig
from spg.geometry.dlt import DLTCamera
from spg.store import RecordStore
from spg.workflow.monitoring.run import (
    MonitoringRecords,
    MonitoringReference,
    MonitoringSettings,
    run_monitoring,
)

__all__ = ["MonitorJob", "Paced", "main"]

#: The Modbus driver's request timeout on a relay module the check serves (one write opens the
#: contact), s; a configured room's relay uses its own (room.toml).
RELAY_TIMEOUT_S = 0.2


@dataclass(frozen=True)
class MonitorJob:
    """What the child monitors, with what, and where it records."""

    recording: str
    cameras: tuple[DLTCamera, ...]
    camera_names: tuple[str, ...]
    reference: MonitoringReference
    thresholds: tuple[int, ...]
    frame_interval_s: float
    tolerance_mm: float
    open_relay: Callable[[], Relay]
    """Opens the permit relay's driver (pickled with the job: a module-level callable)."""
    heartbeat_timeout_s: float
    records: str
    key: str
    anchor: str
    calibration_ids: tuple[int, ...]
    max_frames: int
    wait_for_go: bool = False
    """Wait, once loaded, for a line on stdin before opening the relay and the records (the
    room's one relay: the check starts its children together and lets them go one by one)."""


class Paced:
    """A frame source read at the frame rate (a camera delivers one frame per interval): a
    recording, or a synthetic source that runs in virtual time.
    """

    def __init__(self, source: FrameSource, interval_s: float) -> None:
        self._source = source
        self._interval = interval_s
        self._next = time.monotonic()

    @property
    def cameras(self) -> tuple[str, ...]:
        """The source's cameras."""
        return self._source.cameras

    def read(self) -> tuple[Frame, ...]:
        """The source's next grab, one frame interval after the last."""
        self._next += self._interval
        time.sleep(max(self._next - time.monotonic(), 0.0))
        return self._source.read()

    def close(self) -> None:
        """Close the source."""
        self._source.close()


def main(job_path: Path) -> int:
    """Run the job (see the module notes); 0 when the session ended and was recorded."""
    job: MonitorJob = pickle.loads(job_path.read_bytes())
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    source = RecordingSource(job.recording, loop=True)
    source.read()  # the image decoder loaded before the first frame counts against its deadline
    if job.wait_for_go:
        print("loaded", flush=True)
        if not sys.stdin.readline():
            return 1  # the check went away: nothing was opened
    rig = GuardedRig(Paced(source, job.frame_interval_s))
    with RecordStore.open(job.records, key_path=job.key, anchor_path=job.anchor) as store:
        interlock = HeartbeatInterlock(
            job.open_relay(),
            heartbeat_timeout_s=job.heartbeat_timeout_s,
        )
        try:
            summary = run_monitoring(
                rig,
                interlock,
                list(job.cameras),
                job.reference,
                list(job.thresholds),
                permit_reason="annual QA: process-level fault check (no beam)",
                settings=MonitoringSettings(
                    tolerance_mm=job.tolerance_mm,
                    frame_interval_s=job.frame_interval_s,
                    batch_frames=5,
                    max_frames=job.max_frames,
                ),
                camera_names=list(job.camera_names),
                stop=stop.is_set,
                records=MonitoringRecords(store, list(job.calibration_ids)),
                progress=lambda done: print("frames", done, flush=True),
            )
        finally:
            interlock.close()
    print("end", summary.end.value, summary.monitoring_id, summary.reason, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
