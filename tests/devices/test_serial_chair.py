"""The serial chair driver over a real pseudo-terminal: exact bytes, and every fault ending in a
documented safe state (docs/CHAIR_PROTOCOL.md)."""

from __future__ import annotations

import contextlib
import math
import os
import select
import threading
import time
import tty
from collections.abc import Iterator

import numpy as np
import pytest

from spg.devices.chair_protocol import ChairErrorCode, ChairRejected, ChairState, frame
from spg.devices.protocols import Chair
from spg.devices.serial_chair import SerialChair
from spg.errors import DeviceFault
from spg.geometry.motion import PatientMotion
from spg.room.chair import ChairAxes
from spg.sim.chair import ChairFault, ChairModel
from spg.sim.chair_pty import LinkFault, PtyChairServer

ACK_S = 0.1


class ScriptedPeer:
    """The far end of a pseudo-terminal, driven line by line by the test."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def read_line(self, timeout: float = 2.0) -> bytes:
        data = b""
        deadline = time.monotonic() + timeout
        while not data.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no line from the driver (got {data!r})")
            if select.select([self.master], [], [], left)[0]:
                data += os.read(self.master, 1)
        return data

    def send(self, *lines: bytes) -> None:
        for line in lines:
            os.write(self.master, line)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@pytest.fixture
def peer() -> Iterator[ScriptedPeer]:
    p = ScriptedPeer()
    yield p
    p.close()


def open_against(peer: ScriptedPeer, last_seq: int = 0, **kwargs) -> SerialChair:
    """Open the driver while the peer answers its synchronising STAT."""
    result: list[SerialChair] = []
    thread = threading.Thread(
        target=lambda: result.append(SerialChair.open(peer.path, ack_timeout_s=0.5, **kwargs))
    )
    thread.start()
    assert peer.read_line() == b"$STAT 0*02\r\n"
    peer.send(frame(f"STAT 0 IDLE {last_seq}"))
    thread.join(2.0)
    return result[0]


def in_thread(fn) -> tuple[threading.Thread, list]:
    box: list = []

    def run() -> None:
        try:
            box.append(fn())
        except Exception as exc:
            box.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    return thread, box


def test_move_exact_bytes(peer: ScriptedPeer) -> None:
    """REQ-CHAIR-WIRE: the bytes on the line for a move, and the parsed result."""
    chair = open_against(peer, last_seq=41)
    motion = PatientMotion(np.array([10.0, -5.0, 3.0]), math.radians(5.0), math.radians(-3.0))
    thread, box = in_thread(lambda: chair.move(motion))
    assert peer.read_line() == b"$MOVE 42 +10.000 -5.000 +3.000 +5.000 -3.000*23\r\n"
    peer.send(b"$ACK 42*6F\r\n")
    peer.send(b"$DONE 42 +13.460 -11.740 +39.220 +4.990 -3.010 +0.000 -0.262*3C\r\n")
    thread.join(2.0)
    (result,) = box
    assert result.seq == 42
    assert result.axes == ChairAxes(13.46, -11.74, 39.22, 4.99, -3.01, 0.0)
    assert result.dropped_roll_deg == pytest.approx(-0.262)
    thread, box = in_thread(chair.position)
    assert peer.read_line() == b"$POS 43*6B\r\n"
    peer.send(frame("POS 43 +13.460 -11.740 +39.220 +4.990 -3.010 +0.000 IDLE"))
    thread.join(2.0)
    assert box == [result.axes]
    chair.close()


def test_unacknowledged_move_not_received_is_not_resent(peer: ScriptedPeer) -> None:
    """REQ-CHAIR-NO-REPEAT: after an ACK timeout the driver asks STAT instead of resending."""
    chair = open_against(peer)
    chair._ack_timeout_s = ACK_S  # short, once the synchronising STAT is through
    thread, box = in_thread(lambda: chair.move(PatientMotion(np.array([1.0, 0.0, 0.0]))))
    assert peer.read_line().startswith(b"$MOVE 1 ")
    assert peer.read_line() == b"$STAT 2*00\r\n"  # no second MOVE
    peer.send(frame("STAT 2 IDLE 0"))
    thread.join(2.0)
    (error,) = box
    assert isinstance(error, DeviceFault)
    assert "was not received" in str(error) and "not resent" in str(error)
    # The next move first re-synchronises.
    thread, box = in_thread(lambda: chair.move(PatientMotion(np.array([1.0, 0.0, 0.0]))))
    assert peer.read_line() == b"$STAT 3*01\r\n"
    peer.send(frame("STAT 3 IDLE 0"))
    assert peer.read_line().startswith(b"$MOVE 4 ")
    peer.send(frame("ACK 4"), frame("DONE 4 +1.000 +0.000 +0.000 +0.000 +0.000 +0.000 +0.000"))
    thread.join(2.0)
    assert box[0].axes.x_mm == 1.0
    chair.close()


def test_corrupted_acknowledgement_is_resolved_by_status(peer: ScriptedPeer) -> None:
    chair = open_against(peer)
    thread, box = in_thread(lambda: chair.move(PatientMotion(np.array([1.0, 0.0, 0.0]))))
    assert peer.read_line().startswith(b"$MOVE 1 ")
    peer.send(b"$ACK 1*00\r\n")  # bad checksum
    assert peer.read_line() == b"$STAT 2*00\r\n"
    peer.send(frame("STAT 2 MOVING 1"))  # it was accepted
    peer.send(frame("DONE 1 +1.000 +0.000 +0.000 +0.000 +0.000 +0.000 +0.000"))
    thread.join(2.0)
    assert box[0].seq == 1
    chair.close()


def test_corrupted_frame_during_a_move_stops_the_chair(peer: ScriptedPeer) -> None:
    chair = open_against(peer)
    thread, box = in_thread(lambda: chair.move(PatientMotion(np.array([1.0, 0.0, 0.0]))))
    assert peer.read_line().startswith(b"$MOVE 1 ")
    peer.send(frame("ACK 1"), b"garbage\r\n")
    assert peer.read_line() == b"$STOP 2*0A\r\n"
    peer.send(frame("ACK 2"))
    thread.join(2.0)
    assert isinstance(box[0], DeviceFault) and "emergency stop sent" in str(box[0])
    chair.close()


def test_chair_that_cannot_read_a_frame(peer: ScriptedPeer) -> None:
    chair = open_against(peer)
    thread, box = in_thread(lambda: chair.move(PatientMotion(np.array([1.0, 0.0, 0.0]))))
    peer.read_line()
    peer.send(frame("NAK 0 E_CHECKSUM checksum mismatch"))
    assert peer.read_line() == b"$STAT 2*00\r\n"
    peer.send(frame("STAT 2 IDLE 0"))
    thread.join(2.0)
    assert isinstance(box[0], DeviceFault) and "E_CHECKSUM" in str(box[0])
    chair.close()


def test_open_fails_cleanly() -> None:
    with pytest.raises(DeviceFault, match="cannot open chair port"):
        SerialChair.open("/nonexistent/tty")


def test_open_against_a_silent_chair(peer: ScriptedPeer) -> None:
    with pytest.raises(DeviceFault, match="no reply to StatusQuery"):
        SerialChair.open(peer.path, ack_timeout_s=ACK_S)


# ---------------------------------------------------------------------------------------------
# Against the simulator on its pseudo-terminal.


@pytest.fixture
def server() -> Iterator[PtyChairServer]:
    with PtyChairServer(ChairModel(speed_mm_s=2000.0, speed_deg_s=1000.0)) as s:
        yield s


def test_simulator_round_trip(server: PtyChairServer) -> None:
    chair = SerialChair.open(server.path, ack_timeout_s=0.5)
    assert isinstance(chair, Chair)
    assert chair.position() == ChairAxes()
    result = chair.move(PatientMotion(np.array([5.0, 2.0, -1.0]), math.radians(3.0)))
    assert chair.position() == result.axes
    assert chair.status().last_seq == result.seq
    assert chair.move_to_zero().axes == ChairAxes()
    with pytest.raises(ChairRejected, match="E_NO_GAMMA") as info:
        chair.move(PatientMotion(np.zeros(3), gamma=0.01))
    assert info.value.code is ChairErrorCode.NO_GAMMA
    chair.close()
    # A second session continues above the last accepted sequence number.
    again = SerialChair.open(server.path, ack_timeout_s=0.5)
    assert again.move(PatientMotion(np.array([1.0, 0.0, 0.0]))).seq > result.seq
    again.close()


def test_rejected_command_leaves_the_chair_in_place(server: PtyChairServer) -> None:
    """REQ-CHAIR-FAULT-REJECT"""
    chair = SerialChair.open(server.path)
    with pytest.raises(ChairRejected, match=r"E_LIMIT y_mm=.* outside") as info:
        chair.move(PatientMotion(np.array([0.0, 800.0, 0.0])))
    assert info.value.code is ChairErrorCode.LIMIT
    assert chair.position() == ChairAxes()
    assert chair.status().state is ChairState.IDLE
    chair.close()


def test_chair_timeout_never_resends(server: PtyChairServer) -> None:
    """REQ-CHAIR-FAULT-TIMEOUT: a silent chair → DeviceFault, the move sent exactly once."""
    chair = SerialChair.open(server.path, ack_timeout_s=ACK_S)
    server.link_fault = LinkFault.MUTE
    with pytest.raises(DeviceFault, match="may have been executed, so it is not resent"):
        chair.move(PatientMotion(np.array([1.0, 0.0, 0.0])))
    moves = [line for line in server.received if line.startswith(b"$MOVE")]
    assert len(moves) == 1
    server.link_fault = LinkFault.NONE
    status = chair.status()
    assert status.last_seq == 0 and status.state is ChairState.IDLE
    chair.close()


def test_lost_acknowledgement_is_recovered_without_resending(server: PtyChairServer) -> None:
    chair = SerialChair.open(server.path, ack_timeout_s=ACK_S)
    server.link_fault = LinkFault.DROP_ACK
    result = chair.move(PatientMotion(np.array([2.0, 0.0, 0.0])))
    assert result.axes.x_mm == 2.0
    assert [line[:7] for line in server.received if line.startswith(b"$MOVE")] == [b"$MOVE 1"]
    chair.close()


def test_lost_link_mid_move(server: PtyChairServer) -> None:
    """REQ-CHAIR-FAULT-LINK: the line drops during a move → position unknown, link down."""
    server.model._speed_mm_s = 20.0  # 1 s for 20 mm: the hang-up comes mid-move
    chair = SerialChair.open(server.path)
    server.link_fault = LinkFault.HANG_UP_AFTER_ACK
    with pytest.raises(DeviceFault, match=r"link lost during MOVE .*position is unknown"):
        chair.move(PatientMotion(np.array([20.0, 0.0, 0.0])))
    with pytest.raises(DeviceFault, match="link is down"):
        chair.position()
    chair.close()


def test_move_timeout_sends_an_emergency_stop(server: PtyChairServer) -> None:
    server.model._speed_mm_s = 1.0
    chair = SerialChair.open(server.path, move_timeout_s=0.2)
    with pytest.raises(DeviceFault, match=r"not complete within 0\.2 s; emergency stop sent"):
        chair.move(PatientMotion(np.array([10.0, 0.0, 0.0])))
    assert chair.status().state is ChairState.STOPPED
    chair.reset()
    assert chair.status().state is ChairState.IDLE
    chair.close()


def test_emergency_stop_from_another_thread(server: PtyChairServer) -> None:
    """REQ-CHAIR-STOP: STOP works while a move is waiting; the move ends in FAIL E_STOPPED."""
    server.model._speed_mm_s = 10.0
    chair = SerialChair.open(server.path)
    thread, box = in_thread(lambda: chair.move(PatientMotion(np.array([10.0, 0.0, 0.0]))))
    time.sleep(0.1)
    chair.stop()
    thread.join(2.0)
    (error,) = box
    assert isinstance(error, ChairRejected) and error.code is ChairErrorCode.STOPPED
    assert "STOPPED until RESET" in str(error)
    assert 0.0 < chair.position().x_mm < 10.0
    with pytest.raises(ChairRejected, match="E_STOPPED"):
        chair.move(PatientMotion(np.array([1.0, 0.0, 0.0])))
    chair.close()


def test_drive_fault_over_the_wire(server: PtyChairServer) -> None:
    server.model._speed_mm_s = 50.0
    chair = SerialChair.open(server.path)
    server.model.inject(ChairFault.DRIVE)
    with pytest.raises(ChairRejected, match=r"aborted MOVE .*E_DRIVE"):
        chair.move(PatientMotion(np.array([5.0, 0.0, 0.0])))
    chair.close()


def test_bad_frames_are_answered_with_a_nak(server: PtyChairServer) -> None:
    """The simulator answers garbage with NAK and executes nothing."""
    fd = os.open(server.path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, b"$MOVE 1 +1.000 +0.000 +0.000 +0.000 +0.000*00\r\n")
        reply = b""
        deadline = time.monotonic() + 2.0
        while not reply.endswith(b"\n") and time.monotonic() < deadline:
            if select.select([fd], [], [], 0.1)[0]:
                reply += os.read(fd, 256)
    finally:
        os.close(fd)
    assert reply.startswith(b"$NAK 1 E_CHECKSUM checksum mismatch")
    assert server.model.axes == ChairAxes()
