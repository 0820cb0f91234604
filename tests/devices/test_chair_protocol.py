"""The chair wire format: exact bytes, round trips and every rejection (docs/CHAIR_PROTOCOL.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from spg.devices.chair_protocol import (
    Ack,
    ChairErrorCode,
    ChairState,
    Done,
    Fail,
    FrameError,
    Move,
    Nak,
    PositionQuery,
    PositionReport,
    Reset,
    StatusQuery,
    StatusReport,
    Stop,
    Zero,
    checksum,
    decode_chair,
    decode_host,
    encode,
    frame,
    motion_from_move,
    move_from_motion,
)
from spg.geometry.motion import PatientMotion
from spg.room.chair import ChairAxes


def test_checksum_is_the_xor_of_the_body() -> None:
    assert checksum(b"STAT 0") == "02"
    assert checksum(b"") == "00"
    assert frame("POS 1") == b"$POS 1*5D\r\n"


@pytest.mark.parametrize(
    ("message", "wire", "decoded"),
    [
        (
            Move(2, (10.0, -5.0, 3.0), 5.0, -3.0),
            b"$MOVE 2 +10.000 -5.000 +3.000 +5.000 -3.000*17\r\n",
            None,
        ),
        (
            Move(9, (0.0, 0.0, -0.0004), 0.0, 0.0, 1.25),
            b"$MOVE 9 +0.000 +0.000 +0.000 +0.000 +0.000 +1.250*0E\r\n",
            Move(9, (0.0, 0.0, 0.0), 0.0, 0.0, 1.25),  # -0.0004 is sent as +0.000
        ),
        (Zero(3), b"$ZERO 3*11\r\n", None),
        (PositionQuery(1), b"$POS 1*5D\r\n", None),
        (StatusQuery(0), b"$STAT 0*02\r\n", None),
        (Stop(12), b"$STOP 12*3B\r\n", None),
        (Reset(4), b"$RESET 4*41\r\n", None),
    ],
)
def test_host_messages_exact_bytes(message, wire: bytes, decoded) -> None:
    """REQ-CHAIR-WIRE: the bytes SPG sends, and what the chair reads from them."""
    assert encode(message) == wire
    assert decode_host(wire) == (message if decoded is None else decoded)


AXES = ChairAxes(13.46, -11.74, 39.22, 4.99, -3.01, 0.0)


@pytest.mark.parametrize(
    ("message", "wire"),
    [
        (Ack(2), b"$ACK 2*5B\r\n"),
        (
            Nak(5, ChairErrorCode.LIMIT, "y_mm=760.00 outside [-550.00, 750.00]"),
            b"$NAK 5 E_LIMIT y_mm=760.00 outside [-550.00, 750.00]*4A\r\n",
        ),
        (
            Done(2, AXES, -0.262),
            b"$DONE 2 +13.460 -11.740 +39.220 +4.990 -3.010 +0.000 -0.262*08\r\n",
        ),
        (
            Fail(7, ChairErrorCode.STOPPED, "emergency stop"),
            b"$FAIL 7 E_STOPPED emergency stop*17\r\n",
        ),
        (
            PositionReport(1, AXES, ChairState.IDLE),
            b"$POS 1 +13.460 -11.740 +39.220 +4.990 -3.010 +0.000 IDLE*46\r\n",
        ),
        (StatusReport(3, ChairState.MOVING, 2), b"$STAT 3 MOVING 2*27\r\n"),
    ],
)
def test_chair_messages_exact_bytes(message, wire: bytes) -> None:
    """REQ-CHAIR-WIRE: the bytes the chair answers with."""
    assert encode(message) == wire
    assert decode_chair(wire) == message


def test_nak_detail_cannot_break_the_framing() -> None:
    wire = encode(Nak(1, ChairErrorCode.DRIVE, "bad $ and * and \u00b0"))
    assert wire == b"$NAK 1 E_DRIVE bad ? and ? and ?*7B\r\n"
    assert decode_chair(wire).detail == "bad ? and ? and ?"


@given(
    seq=st.integers(0, 99_999_999),
    t=st.tuples(*[st.floats(-1999, 1999, allow_nan=False)] * 3),
    angles=st.tuples(*[st.floats(-359, 359, allow_nan=False)] * 3),
    with_gamma=st.booleans(),
)
def test_move_round_trip(seq, t, angles, with_gamma) -> None:
    message = Move(seq, t, angles[0], angles[1], angles[2] if with_gamma else None)
    back = decode_host(encode(message))
    assert isinstance(back, Move)
    assert back.seq == seq
    np.testing.assert_allclose(back.translation_mm, t, atol=5e-4)
    np.testing.assert_allclose([back.alpha_deg, back.beta_deg], angles[:2], atol=5e-4)
    assert (back.gamma_deg is None) == (not with_gamma)


def test_motion_conversion_uses_degrees_and_omits_zero_gamma() -> None:
    motion = PatientMotion(np.array([1.0, 2.0, 3.0]), math.radians(10.0), math.radians(-4.0))
    message = move_from_motion(8, motion)
    assert message == Move(8, (1.0, 2.0, 3.0), pytest.approx(10.0), pytest.approx(-4.0), None)
    back = motion_from_move(message)
    np.testing.assert_allclose(back.as_matrix(), motion.as_matrix(), atol=1e-12)
    assert move_from_motion(1, PatientMotion(np.zeros(3), gamma=0.1)).gamma_deg == pytest.approx(
        math.degrees(0.1)
    )


@pytest.mark.parametrize(
    ("wire", "code", "seq"),
    [
        (b"$MOVE 2 +1.000 +0.000 +0.000 +0.000 +0.000*00\r\n", ChairErrorCode.CHECKSUM, 2),
        (b"MOVE 2 +1.000*00\r\n", ChairErrorCode.SYNTAX, 0),
        (b"$FLY 3*" + checksum(b"FLY 3").encode() + b"\r\n", ChairErrorCode.SYNTAX, 3),
        (frame("MOVE 4 +1.000 +2.000"), ChairErrorCode.SYNTAX, 4),
        (frame("MOVE 5 +1.000 +2.000 +3.000 +4.000 nan"), ChairErrorCode.RANGE, 5),
        (frame("MOVE 5 +1.000 +2.000 +3.000 +4.000 1e3"), ChairErrorCode.RANGE, 5),
        (frame("POS 01"), ChairErrorCode.SYNTAX, 0),
        (frame("POS"), ChairErrorCode.SYNTAX, 0),
        (frame("STOP 1 now"), ChairErrorCode.SYNTAX, 1),
        (b"$POS 1*5D" + b" " * 200 + b"\r\n", ChairErrorCode.SYNTAX, 0),
        (b"$P\xc3\xa9S 1*00\r\n", ChairErrorCode.SYNTAX, 0),
    ],
)
def test_host_rejections(wire: bytes, code: ChairErrorCode, seq: int) -> None:
    """REQ-CHAIR-REJECT: malformed frames are never executed; the code says why."""
    with pytest.raises(FrameError) as info:
        decode_host(wire)
    assert info.value.code is code
    assert info.value.seq == seq


@pytest.mark.parametrize(
    "wire",
    [
        frame("NAK 1"),
        frame("NAK 1 E_BOGUS"),
        frame("DONE 1 +1.000"),
        frame("POS 1 +0.000 +0.000 +0.000 +0.000 +0.000 +0.000 DANCING"),
        frame("STAT 1 IDLE x"),
        frame("HELLO 1"),
        b"$ACK 2*5C\r\n",
    ],
)
def test_chair_rejections(wire: bytes) -> None:
    with pytest.raises(FrameError):
        decode_chair(wire)


def test_encode_refuses_what_cannot_be_sent() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        encode(Move(1, (math.inf, 0.0, 0.0), 0.0, 0.0))
    with pytest.raises(ValueError, match="sequence"):
        encode(Ack(100_000_000))
    with pytest.raises(ValueError, match=r"'\$'"):
        frame("A $ B")
    with pytest.raises(TypeError):
        encode("POS 1")  # type: ignore[arg-type]


def test_the_documented_exchange_is_valid() -> None:
    """docs/CHAIR_PROTOCOL.md's example frames decode (checksums included)."""
    import re
    from pathlib import Path

    doc = Path(__file__).resolve().parents[2] / "docs" / "CHAIR_PROTOCOL.md"
    if not doc.exists():
        pytest.skip("docs/CHAIR_PROTOCOL.md not present")
    lines = re.findall(r"^\s+(SPG|chair) → (\$.*\*[0-9A-F]{2})$", doc.read_text(), flags=re.M)
    assert len(lines) >= 6
    for sender, text in lines:
        wire = text.encode("ascii") + b"\r\n"
        (decode_host if sender == "SPG" else decode_chair)(wire)
