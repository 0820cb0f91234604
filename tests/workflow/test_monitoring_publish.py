"""The monitoring loop feeds a live stream: every frame, the permit, and never harms itself."""

from __future__ import annotations

import numpy as np
import pyigtl

from spg.devices.igtl import IGTLServer, MonitoringStream
from spg.workflow.monitoring.run import Fault
from tests.devices.test_igtl import _wait
from tests.workflow.test_monitoring import run
from tests.workflow.test_monitoring_scene import shift, still


class Recorder:
    def __init__(self) -> None:
        self.started = None
        self.frames: list[tuple[float, np.ndarray | None, bool]] = []

    def start(self, ids, targets):
        self.started = (tuple(ids), np.array(targets))

    def publish(self, stamp, d, permit_on):
        self.frames.append((stamp, None if d is None else d.copy(), permit_on))


class Broken(Recorder):
    def publish(self, stamp, d, permit_on):
        raise RuntimeError("stream broke")


def test_every_healthy_frame_then_off_at_the_movement():
    rec = Recorder()
    summary, _, _ = run(shift(np.array([0.0, 0.0, 4.0]), start=12), publisher=rec)
    assert summary.fault is Fault.TARGET_MOVED
    assert rec.started is not None and len(rec.started[0]) >= 3
    on = [f for f in rec.frames if f[2]]
    assert len(on) == summary.beam_on_frames
    assert all(f[1] is not None and f[1].shape == (len(rec.started[0]), 3) for f in on)
    assert rec.frames[-1][2] is False and rec.frames[-1][1] is None
    stamps = [f[0] for f in on]
    assert stamps == sorted(stamps)


def test_a_broken_stream_changes_nothing_for_the_loop():
    healthy, _, _ = run(still)
    broken, _, _ = run(still, publisher=Broken())
    assert broken.end is healthy.end and broken.beam_on_frames == healthy.beam_on_frames
    assert broken.fault is None


def test_pyigtl_sees_the_monitored_patient():
    with IGTLServer(port=0) as server:
        client = pyigtl.OpenIGTLinkClient(port=server.port)
        stream = MonitoringStream(server)
        try:
            assert _wait(lambda: server.clients == 1)
            summary, _, _ = run(still, publisher=stream)
            stream.close()
            assert summary.fault is None
            pose = client.wait_for_message("PatientToBeam", timeout=5)
            assert pose is not None
            np.testing.assert_allclose(pose.matrix, np.eye(4), atol=0.05)  # still: no motion
            assert client.wait_for_message("PermitState", timeout=5).string == "OFF"  # at the end
        finally:
            client.stop()
