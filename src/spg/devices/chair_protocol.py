"""Wire format of the chair controller link (§7.1, §8.4.4); specified in docs/CHAIR_PROTOCOL.md.

Every message is one line of printable ASCII::

    $<body>*<HH> CR LF

``<body>`` is a verb and its fields separated by single spaces; ``<HH>`` is the XOR of every body
byte as two upper-case hexadecimal digits (as in NMEA 0183).  The host numbers every message with
a sequence number; the chair echoes it in the reply.  Lengths, translations (mm) and rotations
(degrees) are written with a sign and three decimals.

This module only converts between bytes and message objects; it keeps no state.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass

import numpy as np

from spg.errors import DeviceFault
from spg.geometry.motion import PatientMotion
from spg.room.chair import ChairAxes

__all__ = [
    "MAX_FRAME_BYTES",
    "MAX_SEQ",
    "Ack",
    "ChairErrorCode",
    "ChairMessage",
    "ChairRejected",
    "ChairState",
    "Done",
    "Fail",
    "FrameError",
    "HostMessage",
    "Move",
    "Nak",
    "PositionQuery",
    "PositionReport",
    "Reset",
    "StatusQuery",
    "StatusReport",
    "Stop",
    "Zero",
    "checksum",
    "decode_chair",
    "decode_host",
    "encode",
    "frame",
    "motion_from_move",
    "move_from_motion",
]

MAX_FRAME_BYTES = 160
MAX_SEQ = 99_999_999

_NUMBER = re.compile(r"^[+-]?\d{1,6}(\.\d{1,4})?$")
_SEQ = re.compile(r"^(0|[1-9]\d{0,7})$")
_DETAIL_FORBIDDEN = re.compile(r"[^\x20-\x7e]|[$*]")


class ChairErrorCode(enum.Enum):
    """Reasons a chair rejects a command (``NAK``) or aborts a move (``FAIL``)."""

    CHECKSUM = "E_CHECKSUM"  #: the checksum does not match the body: nothing executed
    SYNTAX = "E_SYNTAX"  #: unknown verb, wrong field count or malformed field
    RANGE = "E_RANGE"  #: a number is not finite or has too many digits
    SEQ = "E_SEQ"  #: sequence number not above the last accepted action (duplicate/stale)
    BUSY = "E_BUSY"  #: a move is in progress
    LIMIT = "E_LIMIT"  #: the target lies outside the travel limits
    NO_GAMMA = "E_NO_GAMMA"  #: a rotation about the beam axis was sent to a chair without one
    STOPPED = "E_STOPPED"  #: the emergency stop is latched; RESET first
    DRIVE = "E_DRIVE"  #: a drive or encoder fault


class ChairState(enum.Enum):
    """What the chair is doing."""

    IDLE = "IDLE"
    MOVING = "MOVING"
    STOPPED = "STOPPED"  #: emergency stop or aborted move latched until RESET


class FrameError(DeviceFault):
    """A line that is not a valid message; ``code`` says which rule it broke.

    Parameters
    ----------
    message : str
        What is wrong.
    code : ChairErrorCode
        The error code a chair answers with.
    seq : int
        The sequence number when it could be read, else 0.
    """

    def __init__(self, message: str, code: ChairErrorCode, seq: int = 0) -> None:
        super().__init__(message)
        self.code = code
        self.seq = seq


class ChairRejected(DeviceFault):
    """The chair refused a command (``NAK``) or aborted a move (``FAIL``); ``code`` says why."""

    def __init__(self, message: str, code: ChairErrorCode) -> None:
        super().__init__(message)
        self.code = code


# ---------------------------------------------------------------------------------------------
# Messages from the host (SPG) to the chair.


@dataclass(frozen=True)
class Move:
    """``MOVE seq tx ty tz alpha beta [gamma]``: a motion in the beam system (§8.4.4).

    The chair moves the patient support from its present pose ``P`` to ``m ∘ P`` where ``m`` is
    the :class:`~spg.geometry.motion.PatientMotion` with translation ``(tx, ty, tz)`` (mm) and
    rotations α, β, γ (degrees here).  ``gamma`` is ``None`` when it is not sent (five-axis
    chair).
    """

    seq: int
    translation_mm: tuple[float, float, float]
    alpha_deg: float
    beta_deg: float
    gamma_deg: float | None = None


@dataclass(frozen=True)
class Zero:
    """``ZERO seq``: move to the chair's configured zero position."""

    seq: int


@dataclass(frozen=True)
class PositionQuery:
    """``POS seq``: report the axis readings."""

    seq: int


@dataclass(frozen=True)
class StatusQuery:
    """``STAT seq``: report the state and the last accepted action's sequence number."""

    seq: int


@dataclass(frozen=True)
class Stop:
    """``STOP seq``: emergency stop; always executed, whatever the sequence number."""

    seq: int


@dataclass(frozen=True)
class Reset:
    """``RESET seq``: clear a latched emergency stop or aborted move."""

    seq: int


HostMessage = Move | Zero | PositionQuery | StatusQuery | Stop | Reset

# ---------------------------------------------------------------------------------------------
# Messages from the chair to the host.


@dataclass(frozen=True)
class Ack:
    """``ACK seq``: the command was accepted (a move has started)."""

    seq: int


@dataclass(frozen=True)
class Nak:
    """``NAK seq code detail``: the command was rejected and not executed."""

    seq: int
    code: ChairErrorCode
    detail: str = ""


@dataclass(frozen=True)
class Done:
    """``DONE seq x y z rot back roll dropped``: the move ``seq`` is complete.

    ``dropped_roll_deg`` is the rotation about the beam axis that a five-axis chair could not
    execute (the collimator takes it up, §8.4.5).
    """

    seq: int
    axes: ChairAxes
    dropped_roll_deg: float


@dataclass(frozen=True)
class Fail:
    """``FAIL seq code detail``: the move ``seq`` was aborted; the chair is STOPPED."""

    seq: int
    code: ChairErrorCode
    detail: str = ""


@dataclass(frozen=True)
class PositionReport:
    """``POS seq x y z rot back roll state``: the axis readings."""

    seq: int
    axes: ChairAxes
    state: ChairState


@dataclass(frozen=True)
class StatusReport:
    """``STAT seq state last``: state and the last accepted MOVE/ZERO/RESET sequence number."""

    seq: int
    state: ChairState
    last_seq: int


ChairMessage = Ack | Nak | Done | Fail | PositionReport | StatusReport

# ---------------------------------------------------------------------------------------------
# Encoding.


def checksum(body: bytes) -> str:
    """XOR of the body bytes as two upper-case hexadecimal digits."""
    value = 0
    for byte in body:
        value ^= byte
    return f"{value:02X}"


def frame(body: str) -> bytes:
    """Wrap a body in ``$``, ``*HH`` and CR LF."""
    raw = body.encode("ascii")
    if _DETAIL_FORBIDDEN.search(body):
        raise ValueError(f"frame body may hold printable ASCII without '$' or '*': {body!r}")
    out = b"$" + raw + b"*" + checksum(raw).encode("ascii") + b"\r\n"
    if len(out) > MAX_FRAME_BYTES:
        raise ValueError(f"frame longer than {MAX_FRAME_BYTES} bytes: {body!r}")
    return out


def _num(value: float) -> str:
    if not math.isfinite(value):
        raise ValueError(f"cannot send a non-finite number: {value}")
    text = f"{value:+.3f}"
    return "+0.000" if text == "-0.000" else text


def _axes_fields(axes: ChairAxes) -> list[str]:
    return [_num(v) for v in axes.as_tuple()]


def _clean_detail(detail: str) -> str:
    return _DETAIL_FORBIDDEN.sub("?", detail)[:80]


def encode(message: HostMessage | ChairMessage) -> bytes:
    """The bytes of one message, framing included."""
    fields: list[str]
    match message:
        case Move():
            fields = ["MOVE", str(message.seq)]
            fields += [_num(v) for v in message.translation_mm]
            fields += [_num(message.alpha_deg), _num(message.beta_deg)]
            if message.gamma_deg is not None:
                fields.append(_num(message.gamma_deg))
        case Zero():
            fields = ["ZERO", str(message.seq)]
        case PositionQuery():
            fields = ["POS", str(message.seq)]
        case StatusQuery():
            fields = ["STAT", str(message.seq)]
        case Stop():
            fields = ["STOP", str(message.seq)]
        case Reset():
            fields = ["RESET", str(message.seq)]
        case Ack():
            fields = ["ACK", str(message.seq)]
        case Nak():
            fields = ["NAK", str(message.seq), message.code.value]
            if message.detail:
                fields.append(_clean_detail(message.detail))
        case Done():
            fields = ["DONE", str(message.seq), *_axes_fields(message.axes)]
            fields.append(_num(message.dropped_roll_deg))
        case Fail():
            fields = ["FAIL", str(message.seq), message.code.value]
            if message.detail:
                fields.append(_clean_detail(message.detail))
        case PositionReport():
            fields = ["POS", str(message.seq), *_axes_fields(message.axes), message.state.value]
        case StatusReport():
            fields = ["STAT", str(message.seq), message.state.value, str(message.last_seq)]
        case _:
            raise TypeError(f"not a chair protocol message: {message!r}")
    if not 0 <= message.seq <= MAX_SEQ:
        raise ValueError(f"sequence number outside 0..{MAX_SEQ}: {message.seq}")
    return frame(" ".join(fields))


# ---------------------------------------------------------------------------------------------
# Decoding.


def _unframe(line: bytes) -> list[str]:
    """Check framing and checksum; return the body's fields."""
    if len(line) > MAX_FRAME_BYTES:
        raise FrameError(f"frame longer than {MAX_FRAME_BYTES} bytes", ChairErrorCode.SYNTAX)
    text = line.rstrip(b"\r\n")
    if not text.startswith(b"$") or len(text) < 4 or text[-3:-2] != b"*":
        raise FrameError(f"not a framed message: {line!r}", ChairErrorCode.SYNTAX)
    body = text[1:-3]
    try:
        body_text = body.decode("ascii")
    except UnicodeDecodeError:
        raise FrameError(f"non-ASCII bytes in {line!r}", ChairErrorCode.SYNTAX) from None
    fields = body_text.split(" ")
    seq = 0
    if len(fields) > 1 and _SEQ.match(fields[1]):
        seq = int(fields[1])
    if checksum(body) != text[-2:].decode("ascii", errors="replace"):
        raise FrameError(
            f"checksum mismatch in {line!r} (expected {checksum(body)})",
            ChairErrorCode.CHECKSUM,
            seq,
        )
    if _DETAIL_FORBIDDEN.search(body_text):
        raise FrameError(f"forbidden character in {line!r}", ChairErrorCode.SYNTAX, seq)
    if len(fields) < 2 or not _SEQ.match(fields[1]):
        raise FrameError(f"missing or malformed sequence number in {line!r}", ChairErrorCode.SYNTAX)
    return fields


def _parse_num(text: str, seq: int) -> float:
    if not _NUMBER.match(text):
        raise FrameError(f"malformed number {text!r}", ChairErrorCode.RANGE, seq)
    return float(text)


def _expect(fields: list[str], counts: tuple[int, ...], seq: int) -> None:
    if len(fields) not in counts:
        want = " or ".join(str(c - 2) for c in counts)
        raise FrameError(
            f"{fields[0]} takes {want} field(s) after the sequence number, got {len(fields) - 2}",
            ChairErrorCode.SYNTAX,
            seq,
        )


def decode_host(line: bytes) -> HostMessage:
    """Parse a line sent by the host.

    Raises
    ------
    FrameError
        Bad framing, checksum, verb or field; ``code`` is what the chair answers with.
    """
    fields = _unframe(line)
    verb, seq = fields[0], int(fields[1])
    if verb == "MOVE":
        _expect(fields, (7, 8), seq)
        values = [_parse_num(f, seq) for f in fields[2:]]
        return Move(
            seq=seq,
            translation_mm=(values[0], values[1], values[2]),
            alpha_deg=values[3],
            beta_deg=values[4],
            gamma_deg=values[5] if len(values) == 6 else None,
        )
    simple: dict[str, type[Zero | PositionQuery | StatusQuery | Stop | Reset]] = {
        "ZERO": Zero,
        "POS": PositionQuery,
        "STAT": StatusQuery,
        "STOP": Stop,
        "RESET": Reset,
    }
    if verb in simple:
        _expect(fields, (2,), seq)
        return simple[verb](seq)
    raise FrameError(f"unknown command {verb!r}", ChairErrorCode.SYNTAX, seq)


def _parse_code(text: str, seq: int) -> ChairErrorCode:
    try:
        return ChairErrorCode(text)
    except ValueError:
        raise FrameError(f"unknown error code {text!r}", ChairErrorCode.SYNTAX, seq) from None


def _parse_state(text: str, seq: int) -> ChairState:
    try:
        return ChairState(text)
    except ValueError:
        raise FrameError(f"unknown chair state {text!r}", ChairErrorCode.SYNTAX, seq) from None


def _parse_axes(fields: list[str], seq: int) -> ChairAxes:
    v = [_parse_num(f, seq) for f in fields]
    return ChairAxes(v[0], v[1], v[2], v[3], v[4], v[5])


def decode_chair(line: bytes) -> ChairMessage:
    """Parse a line sent by the chair.

    Raises
    ------
    FrameError
        Bad framing, checksum, verb or field.
    """
    fields = _unframe(line)
    verb, seq = fields[0], int(fields[1])
    if verb == "ACK":
        _expect(fields, (2,), seq)
        return Ack(seq)
    if verb in ("NAK", "FAIL"):
        if len(fields) < 3:
            raise FrameError(f"{verb} without an error code", ChairErrorCode.SYNTAX, seq)
        code = _parse_code(fields[2], seq)
        detail = " ".join(fields[3:])
        return Nak(seq, code, detail) if verb == "NAK" else Fail(seq, code, detail)
    if verb == "DONE":
        _expect(fields, (9,), seq)
        return Done(seq, _parse_axes(fields[2:8], seq), _parse_num(fields[8], seq))
    if verb == "POS":
        _expect(fields, (9,), seq)
        return PositionReport(seq, _parse_axes(fields[2:8], seq), _parse_state(fields[8], seq))
    if verb == "STAT":
        _expect(fields, (4,), seq)
        if not _SEQ.match(fields[3]):
            raise FrameError(f"malformed sequence number {fields[3]!r}", ChairErrorCode.SYNTAX, seq)
        return StatusReport(seq, _parse_state(fields[2], seq), int(fields[3]))
    raise FrameError(f"unknown reply {verb!r}", ChairErrorCode.SYNTAX, seq)


# ---------------------------------------------------------------------------------------------
# Motions on the wire.


def move_from_motion(seq: int, motion: PatientMotion) -> Move:
    """The ``MOVE`` message for a :class:`~spg.geometry.motion.PatientMotion` (radians → degrees).

    γ is sent only when it is not zero, so a five-axis chair sees the five fields of §8.4.4.
    """
    t = motion.translation
    return Move(
        seq=seq,
        translation_mm=(float(t[0]), float(t[1]), float(t[2])),
        alpha_deg=math.degrees(motion.alpha),
        beta_deg=math.degrees(motion.beta),
        gamma_deg=math.degrees(motion.gamma) if motion.gamma != 0.0 else None,
    )


def motion_from_move(message: Move) -> PatientMotion:
    """The :class:`~spg.geometry.motion.PatientMotion` a ``MOVE`` message asks for."""
    return PatientMotion(
        translation=np.array(message.translation_mm, dtype=np.float64),
        alpha=math.radians(message.alpha_deg),
        beta=math.radians(message.beta_deg),
        gamma=math.radians(message.gamma_deg or 0.0),
    )
