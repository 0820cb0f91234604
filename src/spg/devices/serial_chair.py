"""The chair controller driver: the protocol of docs/CHAIR_PROTOCOL.md over a serial port.

Rules this driver keeps (§8.4.4: SPG sends the move, then waits for the chair):

* every message carries a fresh sequence number; at open the driver learns the chair's last
  accepted one (``STAT``) and continues above it;
* a move that may have been executed is never sent again: when its ``ACK`` does not come in
  time the driver asks ``STAT`` and reports what happened instead of resending;
* after any uncertain outcome (timeout, corrupted reply) the next move first asks ``STAT``;
* a move not complete within ``move_timeout_s`` is stopped (``STOP``) and reported;
* a broken link fails every waiting and later call with a :class:`~spg.errors.DeviceFault`.

A background thread reads the line and hands each reply to the call waiting for its sequence
number, so :meth:`SerialChair.stop` works from another thread while a move is running.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import serial

from spg.devices.chair_protocol import (
    Ack,
    ChairErrorCode,
    ChairMessage,
    ChairRejected,
    ChairState,
    Done,
    Fail,
    FrameError,
    HostMessage,
    Move,
    Nak,
    PositionQuery,
    PositionReport,
    Reset,
    StatusQuery,
    StatusReport,
    Stop,
    Zero,
    decode_chair,
    encode,
    move_from_motion,
)
from spg.devices.protocols import ChairMoveResult, ChairStatus
from spg.errors import DeviceFault, describe_exception
from spg.geometry.motion import PatientMotion
from spg.room.chair import ChairAxes

__all__ = ["SerialChair", "SerialLink"]


class SerialLink(Protocol):
    """The part of :class:`serial.Serial` the driver uses."""

    def read_until(self, expected: bytes = ..., size: int | None = ...) -> bytes:
        """Read up to and including ``expected`` or until the read timeout."""
        ...

    def write(self, data: bytes, /) -> int | None:
        """Write bytes."""
        ...

    def close(self) -> None:
        """Close the port."""
        ...


@dataclass(frozen=True)
class _LinkLost:
    reason: str


@dataclass(frozen=True)
class _Garbled:
    reason: str


_Event = ChairMessage | _LinkLost | _Garbled


class SerialChair:
    """A :class:`~spg.devices.protocols.Chair` on a serial line.

    Parameters
    ----------
    link : SerialLink
        An open port (see :meth:`open`); its read timeout should be short (≈ 50 ms).
    description : str
        Where the chair is, for messages (e.g. the port name).
    ack_timeout_s : float
        How long to wait for ``ACK``/``NAK`` and query replies.
    move_timeout_s : float
        How long a move may take before it is stopped and reported.
    """

    def __init__(
        self,
        link: SerialLink,
        *,
        description: str = "chair",
        ack_timeout_s: float = 0.5,
        move_timeout_s: float = 120.0,
    ) -> None:
        if not (ack_timeout_s > 0 and move_timeout_s > 0):
            raise DeviceFault("chair timeouts must be positive")
        self.description = description
        self._link = link
        self._ack_timeout_s = ack_timeout_s
        self._move_timeout_s = move_timeout_s
        self._write_lock = threading.Lock()
        self._lock = threading.Lock()
        self._waiters: dict[int, queue.Queue[_Event]] = {}
        self._lost: str | None = None
        self._closing = threading.Event()
        self._needs_sync = False
        self.unsolicited: list[ChairMessage] = []
        self._next_seq = 0
        self._reader = threading.Thread(target=self._read_loop, name="chair-reader", daemon=True)
        self._reader.start()
        try:
            status = self._status()
        except DeviceFault:
            self.close()
            raise
        self._next_seq = status.last_seq + 1

    @classmethod
    def open(
        cls,
        port: str,
        *,
        baud: int = 9600,
        ack_timeout_s: float = 0.5,
        move_timeout_s: float = 120.0,
    ) -> SerialChair:
        """Open the serial port and synchronise with the chair (``STAT``).

        Raises
        ------
        DeviceFault
            The port cannot be opened or the chair does not answer.
        """
        try:
            link = serial.Serial(port, baudrate=baud, timeout=0.05, write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceFault(f"cannot open chair port {port}: {exc}") from None
        return cls(
            link,
            description=f"chair on {port}",
            ack_timeout_s=ack_timeout_s,
            move_timeout_s=move_timeout_s,
        )

    # -- the line ------------------------------------------------------------------------------

    def _read_loop(self) -> None:
        buffer = b""
        while not self._closing.is_set():
            try:
                chunk = self._link.read_until(b"\n")
            except (serial.SerialException, OSError, TypeError, ValueError) as exc:
                if not self._closing.is_set():
                    self._fail_all(_LinkLost(describe_exception(exc)))
                return
            if not chunk:
                continue
            buffer += chunk
            if not buffer.endswith(b"\n"):
                if len(buffer) > 1024:
                    self._broadcast(_Garbled(f"unterminated data from the chair: {buffer[:40]!r}"))
                    buffer = b""
                continue
            line, buffer = buffer, b""
            try:
                message = decode_chair(line)
            except FrameError as exc:
                self._broadcast(_Garbled(f"corrupted reply from the chair: {exc}"))
                continue
            self._dispatch(message)

    def _dispatch(self, message: ChairMessage) -> None:
        if (
            isinstance(message, Nak)
            and message.seq == 0
            and message.code
            in (
                ChairErrorCode.CHECKSUM,
                ChairErrorCode.SYNTAX,
            )
        ):
            self._broadcast(
                _Garbled(f"the chair could not read a frame: {message.code.value} {message.detail}")
            )
            return
        with self._lock:
            waiter = self._waiters.get(message.seq)
            if waiter is None:
                self.unsolicited.append(message)
                del self.unsolicited[:-50]
                return
        waiter.put(message)

    def _broadcast(self, event: _Event) -> None:
        with self._lock:
            waiters = list(self._waiters.values())
        for waiter in waiters:
            waiter.put(event)

    def _fail_all(self, event: _LinkLost) -> None:
        with self._lock:
            self._lost = event.reason
        self._broadcast(event)

    def _send(self, message: HostMessage) -> queue.Queue[_Event]:
        """Register a waiter for ``message.seq`` and write the message."""
        with self._lock:
            if self._lost is not None:
                raise DeviceFault(f"{self.description}: link is down ({self._lost})")
            if self._closing.is_set():
                raise DeviceFault(f"{self.description}: closed")
            waiter: queue.Queue[_Event] = queue.Queue()
            self._waiters[message.seq] = waiter
        try:
            with self._write_lock:
                self._link.write(encode(message))
        except (serial.SerialException, OSError) as exc:
            self._release(message.seq)
            self._fail_all(_LinkLost(f"write failed: {exc}"))
            raise DeviceFault(f"{self.description}: link is down (write failed: {exc})") from None
        return waiter

    def _release(self, seq: int) -> None:
        with self._lock:
            self._waiters.pop(seq, None)

    def _take_seq(self) -> int:
        with self._lock:
            seq = self._next_seq
            self._next_seq += 1
            return seq

    @staticmethod
    def _get(waiter: queue.Queue[_Event], timeout: float) -> _Event | None:
        try:
            return waiter.get(timeout=timeout)
        except queue.Empty:
            return None

    # -- queries -------------------------------------------------------------------------------

    def _query(self, message: PositionQuery | StatusQuery) -> ChairMessage:
        waiter = self._send(message)
        try:
            event = self._get(waiter, self._ack_timeout_s)
            while isinstance(event, _Garbled):
                event = self._get(waiter, self._ack_timeout_s)
        finally:
            self._release(message.seq)
        if event is None:
            self._needs_sync = True
            raise DeviceFault(
                f"{self.description}: no reply to {type(message).__name__} "
                f"(seq {message.seq}) within {self._ack_timeout_s:.2f} s"
            )
        if isinstance(event, _LinkLost):
            raise DeviceFault(f"{self.description}: link lost ({event.reason})")
        return event

    def _status(self) -> ChairStatus:
        reply = self._query(StatusQuery(self._take_seq()))
        if not isinstance(reply, StatusReport):
            raise DeviceFault(f"{self.description}: unexpected reply to STAT: {reply!r}")
        return ChairStatus(reply.state, reply.last_seq)

    def status(self) -> ChairStatus:
        """State and the sequence number of the last accepted move; re-synchronises."""
        status = self._status()
        self._needs_sync = False
        return status

    def position(self) -> ChairAxes:
        """The present axis readings (``POS``)."""
        reply = self._query(PositionQuery(self._take_seq()))
        if not isinstance(reply, PositionReport):
            raise DeviceFault(f"{self.description}: unexpected reply to POS: {reply!r}")
        return reply.axes

    # -- commands ------------------------------------------------------------------------------

    def _command(self, message: Reset | Stop) -> None:
        verb = type(message).__name__.upper()
        waiter = self._send(message)
        try:
            event = self._get(waiter, self._ack_timeout_s)
        finally:
            self._release(message.seq)
        if isinstance(event, Ack):
            return
        if isinstance(event, Nak):
            raise ChairRejected(
                f"{self.description} rejected {verb} (seq {message.seq}): "
                f"{event.code.value} {event.detail}",
                event.code,
            )
        self._needs_sync = True
        why = "no reply" if event is None else getattr(event, "reason", repr(event))
        raise DeviceFault(f"{self.description}: {verb} (seq {message.seq}) not acknowledged: {why}")

    def stop(self) -> None:
        """Emergency stop (may be called from another thread while a move runs)."""
        self._command(Stop(self._take_seq()))

    def reset(self) -> None:
        """Clear a latched emergency stop or aborted move."""
        self._command(Reset(self._take_seq()))

    def _sync_before_move(self) -> None:
        if not self._needs_sync:
            return
        status = self._status()
        if status.state is ChairState.MOVING:
            raise DeviceFault(
                f"{self.description} is still executing move {status.last_seq}; wait for it "
                "(status()) before commanding another"
            )
        self._needs_sync = False

    def _run(self, build: Callable[[int], Move | Zero]) -> ChairMoveResult:
        self._sync_before_move()
        message = build(self._take_seq())
        verb = type(message).__name__.upper()
        waiter = self._send(message)
        try:
            return self._await_move(message, verb, waiter)
        finally:
            self._release(message.seq)

    def _await_move(
        self, message: Move | Zero, verb: str, waiter: queue.Queue[_Event]
    ) -> ChairMoveResult:
        what = f"{verb} (seq {message.seq})"
        event = self._get(waiter, self._ack_timeout_s)
        if event is None or isinstance(event, _Garbled):
            self._needs_sync = True
            why = "no acknowledgement" if event is None else event.reason
            try:
                status = self._status()
            except DeviceFault as exc:
                raise DeviceFault(
                    f"{self.description}: {what}: {why} within {self._ack_timeout_s:.2f} s and "
                    f"the status query failed ({exc}); the move may have been executed, so it is "
                    "not resent — query the chair before commanding again"
                ) from None
            if status.last_seq < message.seq:
                raise DeviceFault(
                    f"{self.description}: {what}: {why}; the chair reports it was not "
                    f"received (last accepted {status.last_seq}); nothing moved, not resent"
                )
            # The chair accepted it: the ACK was lost.  Wait for the move to finish.
            event = Ack(message.seq)
        if isinstance(event, _LinkLost):
            raise DeviceFault(
                f"{self.description}: link lost before {what} was acknowledged ({event.reason}); "
                "the move may have been executed; chair state unknown"
            )
        if isinstance(event, Nak):
            raise ChairRejected(
                f"{self.description} rejected {what}: {event.code.value} {event.detail}",
                event.code,
            )
        if isinstance(event, Ack):
            event = self._get(waiter, self._move_timeout_s)
        # A DONE or FAIL without an ACK before it: the ACK was lost, the move ran.
        if isinstance(event, _Garbled):
            self._needs_sync = True
            self._stop_quietly()
            raise DeviceFault(
                f"{self.description}: {event.reason} while {what} was running; emergency stop sent"
            )
        if event is None:
            self._needs_sync = True
            self._stop_quietly()
            raise DeviceFault(
                f"{self.description}: {what} not complete within {self._move_timeout_s:.1f} s; "
                "emergency stop sent"
            )
        if isinstance(event, _LinkLost):
            raise DeviceFault(
                f"{self.description}: link lost during {what} ({event.reason}); the chair's "
                "position is unknown — reconnect and query it before anything else"
            )
        if isinstance(event, Fail):
            raise ChairRejected(
                f"{self.description} aborted {what}: {event.code.value} {event.detail}; "
                "the chair is STOPPED until RESET",
                event.code,
            )
        if isinstance(event, Done):
            return ChairMoveResult(event.seq, event.axes, event.dropped_roll_deg)
        self._needs_sync = True
        raise DeviceFault(f"{self.description}: unexpected reply during {what}: {event!r}")

    def _stop_quietly(self) -> None:
        with contextlib.suppress(DeviceFault):
            self.stop()

    def move(self, motion: PatientMotion) -> ChairMoveResult:
        """Move the patient by ``motion`` (beam system) and wait for ``DONE``.

        Raises
        ------
        ChairRejected
            ``NAK`` (e.g. ``E_LIMIT``, ``E_NO_GAMMA``) or ``FAIL`` from the chair.
        DeviceFault
            Timeout, corrupted reply or lost link; the message says what is known.
        """
        return self._run(lambda seq: move_from_motion(seq, motion))

    def move_to_zero(self) -> ChairMoveResult:
        """Drive to the configured zero position (``ZERO``) and wait for ``DONE``."""
        return self._run(Zero)

    def close(self) -> None:
        """Stop the reader and close the port."""
        self._closing.set()
        if threading.current_thread() is not self._reader:
            self._reader.join(timeout=1.0)
        with contextlib.suppress(serial.SerialException, OSError):
            self._link.close()

    def __enter__(self) -> SerialChair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
