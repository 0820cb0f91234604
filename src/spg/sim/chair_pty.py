"""The simulated chair controller served on a pseudo-terminal (``spg sim chair``).

A :class:`PtyChairServer` opens a pseudo-terminal pair (``os.openpty``), puts it in raw mode and
answers the chair protocol (docs/CHAIR_PROTOCOL.md) on the master side from a background thread;
the driver (:class:`~spg.devices.serial_chair.SerialChair`) opens the slave side's device path
like any serial port.  Link faults for tests are injected here (:class:`LinkFault`); controller
faults on the :class:`~spg.sim.chair.ChairModel`.
"""

from __future__ import annotations

import enum
import os
import select
import threading
import time
from collections.abc import Callable

from spg.devices.chair_protocol import (
    Ack,
    ChairMessage,
    FrameError,
    Move,
    Nak,
    Zero,
    decode_host,
    encode,
)
from spg.sim.chair import ChairModel
from spg.sim.pty_server import PtyServer

__all__ = ["LinkFault", "PtyChairServer", "serve_chair"]


class LinkFault(enum.Enum):
    """What the simulated link does wrong."""

    NONE = "none"
    MUTE = "mute"  #: read and ignore everything: the host times out
    DROP_ACK = "drop-ack"  #: execute commands but never send ACK
    HANG_UP_AFTER_ACK = "hang-up-after-ack"  #: close the line 50 ms after acknowledging a move


class PtyChairServer(PtyServer):
    """Serve a :class:`ChairModel` on a pseudo-terminal from a background thread.

    Parameters
    ----------
    model : ChairModel
        The simulated controller.
    poll_s : float
        How often the thread checks for finished moves.

    Examples
    --------
    >>> with PtyChairServer(ChairModel()) as server:  # doctest: +SKIP
    ...     chair = SerialChair.open(server.path)
    """

    def __init__(self, model: ChairModel, *, poll_s: float = 0.002) -> None:
        super().__init__("the simulated chair", "sim-chair-pty")
        self.model = model
        self.link_fault = LinkFault.NONE
        self.received: list[bytes] = []  # every line received, for tests
        self._poll_s = poll_s
        self._hung_up = threading.Event()
        self._hang_up_at: float | None = None

    @property
    def hung_up(self) -> bool:
        """True once the server has closed the line (fault injection or :meth:`stop`)."""
        return self._hung_up.is_set()

    def _close_line(self) -> None:
        super()._close_line()
        self._hung_up.set()

    def _write(self, replies: list[ChairMessage]) -> None:
        for reply in replies:
            if isinstance(reply, Ack) and self.link_fault is LinkFault.DROP_ACK:
                continue
            os.write(self._master, encode(reply))

    def _serve(self) -> None:
        buffer = b""
        try:
            while not self._stop.is_set():
                readable, _, _ = select.select([self._master], [], [], self._poll_s)
                if readable:
                    data = os.read(self._master, 4096)
                    buffer += data
                    while b"\n" in buffer:
                        line, buffer = buffer.split(b"\n", 1)
                        if self._answer(line + b"\n"):
                            self._hang_up_at = time.monotonic() + 0.05
                if self._hang_up_at is not None and time.monotonic() >= self._hang_up_at:
                    self._close_line()
                    return
                self._write(self.model.poll())
        except OSError:
            pass  # the line was closed under the server: serving ends, as on a real hang-up
        finally:
            if not self._hung_up.is_set():
                self._close_line()

    def _answer(self, line: bytes) -> bool:
        """Answer one line; True when the line must now be hung up."""
        self.received.append(line)
        if self.link_fault is LinkFault.MUTE:
            return False
        try:
            message = decode_host(line)
        except FrameError as exc:
            self._write([Nak(exc.seq, exc.code, str(exc))])
            return False
        replies = self.model.handle(message)
        self._write(replies)
        accepted = any(isinstance(r, Ack) and r.seq == message.seq for r in replies)
        return (
            self.link_fault is LinkFault.HANG_UP_AFTER_ACK
            and accepted
            and isinstance(message, Move | Zero)
        )


def serve_chair(
    model: ChairModel, on_ready: Callable[[str], None], stop: threading.Event | None = None
) -> None:
    """Serve ``model`` on a pseudo-terminal until ``stop`` is set or the process is interrupted.

    Parameters
    ----------
    model : ChairModel
        The simulated controller.
    on_ready : callable
        Called once with the device path when the line is open.
    stop : threading.Event, optional
        Set it to end serving (``KeyboardInterrupt`` also ends it).
    """
    stop = stop or threading.Event()
    with PtyChairServer(model) as server:
        on_ready(server.path)
        try:
            while not stop.wait(0.2) and not server.hung_up:
                pass  # the server thread does the work; this thread only waits to be stopped
        except KeyboardInterrupt:
            return
