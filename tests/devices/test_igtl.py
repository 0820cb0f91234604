"""OpenIGTLink: our encoder byte for byte against pyigtl, the server against pyigtl's client, and
the monitoring stream (never blocking, dropping the oldest)."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pyigtl
import pytest

from spg.devices.igtl import IGTLServer, MonitoringStream, crc64, encode_string, encode_transform
from spg.errors import InputError
from spg.geometry.rotation import matrix_from_axis_angle


def _matrix(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    M = np.eye(4)
    M[:3, :3] = matrix_from_axis_angle(rng.normal(0, 0.5, 3))
    M[:3, 3] = rng.normal(0, 100, 3)
    return M


def _wait(predicate, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_crc64_is_ecma_182():
    assert crc64(b"123456789") == 0x6C40DF5F0B497347


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_transform_bytes_equal_pyigtls(seed):
    M = _matrix(seed)
    peer = pyigtl.TransformMessage(M, timestamp=1_700_000_000.0, device_name="PatientToBeam")
    assert encode_transform("PatientToBeam", M, 1_700_000_000.0) == peer.pack()


def test_string_bytes_equal_pyigtls():
    peer = pyigtl.StringMessage("OFF", timestamp=12.0, device_name="PermitState")
    assert encode_string("PermitState", "OFF", 12.0) == peer.pack()


def test_fractional_timestamp_reads_back():
    data = encode_string("PermitState", "ON", 1234.25)
    fields = pyigtl.MessageBase.parse_header(data[:58])
    assert fields["timestamp"] == pytest.approx(1234.25, abs=1e-6)
    assert fields["message_type"] == "STRING" and fields["body_size"] == len(data) - 58


def test_device_names_are_at_most_20_characters():
    with pytest.raises(InputError, match="longer than 20"):
        encode_string("A" * 21, "x", 0.0)


def test_pyigtl_client_receives_what_the_server_sends():
    M = _matrix(7)
    with IGTLServer(port=0) as server:
        client = pyigtl.OpenIGTLinkClient(port=server.port)
        try:
            assert _wait(lambda: server.clients == 1)
            server.offer(encode_transform("PatientToBeam", M, 5.0))
            server.offer(encode_string("PermitState", "ON", 5.0))
            msg = client.wait_for_message("PatientToBeam", timeout=5)
            assert msg is not None
            np.testing.assert_allclose(msg.matrix, M, atol=1e-4)  # float32 on the wire
            permit = client.wait_for_message("PermitState", timeout=5)
            assert permit is not None and permit.string == "ON"
        finally:
            client.stop()


def test_a_full_queue_drops_the_oldest_and_a_stuck_client_is_let_go():
    with IGTLServer(port=0, queue_size=4, send_timeout_s=0.02) as server:
        stuck = socket.create_connection(("127.0.0.1", server.port))
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        try:
            assert _wait(lambda: server.clients == 1)
            big = encode_string("PermitState", "X" * 60000, 0.0)
            for _ in range(200):  # never blocks, whatever the client does
                server.offer(big)
            assert server.dropped > 0

            def flood() -> bool:  # keep offering until the client's buffers are full
                server.offer(big)
                return server.clients == 0

            assert _wait(flood, timeout=10.0)  # it never read: disconnected
        finally:
            stuck.close()


def test_monitoring_stream_publishes_pose_targets_and_permit():
    targets = np.array([[0.0, 0, 0], [60, 0, 0], [0, 80, 0], [0, 0, 50]])
    pose = _matrix(3)
    tumour_scan = np.array([5.0, -10.0, 20.0])
    shift = np.array([1.0, -2.0, 0.5])
    with IGTLServer(port=0) as server:
        client = pyigtl.OpenIGTLinkClient(port=server.port)
        stream = MonitoringStream(server, beam_from_scan=pose, tumour_scan_mm=tumour_scan)
        try:
            assert _wait(lambda: server.clients == 1)
            stream.start(["R1", "R2", "R3", "R4"], targets)
            stream.publish(10.0, np.tile(shift, (4, 1)), permit_on=True)
            msg = client.wait_for_message("PatientToBeam", timeout=5)
            assert msg is not None
            expected = pose.copy()
            expected[:3, 3] += shift
            np.testing.assert_allclose(msg.matrix, expected, atol=1e-3)
            r2 = client.wait_for_message("R2ToBeam", timeout=5)
            assert r2 is not None
            np.testing.assert_allclose(r2.matrix[:3, 3], targets[1] + shift, atol=1e-4)
            tumour = client.wait_for_message("TumourToBeam", timeout=5)
            assert tumour is not None
            np.testing.assert_allclose(
                tumour.matrix[:3, 3], pose[:3, :3] @ tumour_scan + pose[:3, 3] + shift, atol=1e-3
            )
            assert client.wait_for_message("PermitState", timeout=5).string == "ON"
            stream.publish(10.04, None, permit_on=False)  # a fault: the permit only
            assert client.wait_for_message("PermitState", timeout=5).string == "OFF"
        finally:
            stream.close()
            client.stop()


def test_publish_never_blocks_and_counts_what_it_dropped():
    with IGTLServer(port=0, queue_size=8) as server:
        stream = MonitoringStream(server)
        stream.start(["A", "B", "C"], np.eye(3) * 50)
        d = np.zeros((3, 3))
        t0 = time.perf_counter()
        for k in range(20000):
            stream.publish(float(k), d, permit_on=True)
        per_call_us = (time.perf_counter() - t0) / 20000 * 1e6
        stream.close()
        assert stream.dropped_frames + server.dropped > 0
        assert per_call_us < 200  # a copy and an append (generous: the machine may be busy)


def test_port_in_use_is_a_device_fault():
    from spg.errors import DeviceFault

    with IGTLServer(port=0) as server, pytest.raises(DeviceFault, match="cannot listen"):
        IGTLServer(port=server.port)


def test_header_layout():
    data = encode_transform("X", np.eye(4), 0.0)
    version, kind, name = struct.unpack(">H12s20s", data[:34])
    assert version == 1 and kind.rstrip(b"\0") == b"TRANSFORM" and name.rstrip(b"\0") == b"X"
    assert len(data) == 58 + 48
