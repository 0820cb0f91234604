"""The simulated chair controller served on a pseudo-terminal (``spg sim chair``).

A :class:`PtyChairServer` opens a pseudo-terminal pair (``os.openpty``), puts it in raw mode and
answers the chair protocol (docs/CHAIR_PROTOCOL.md) on the master side from a background thread;
the driver (:class:`~spg.devices.serial_chair.SerialChair`) opens the slave side's device path
like any serial port.  Link faults for tests are injected here (:class:`LinkFault`); controller
faults on the :class:`~spg.sim.chair.ChairModel`.
"""

from __future__ import annotations

import contextlib
import enum
import os
import select
import threading
import time
import tty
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
from spg.errors import DeviceFault
from spg.sim.chair import ChairModel

__all__ = ["LinkFault", "PtyChairServer", "serve_chair"]


class LinkFault(enum.Enum):
    """What the simulated link does wrong."""

    NONE = "none"
    MUTE = "mute"  #: read and ignore everything: the host times out
    DROP_ACK = "drop-ack"  #: execute commands but never send ACK
    HANG_UP_AFTER_ACK = "hang-up-after-ack"  #: close the line 50 ms after acknowledging a move


class PtyChairServer:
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
        self.model = model
        self.link_fault = LinkFault.NONE
        self.received: list[bytes] = []  # every line received, for tests
        self._poll_s = poll_s
        self._master = -1
        self._slave = -1
        self._path = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._hung_up = threading.Event()
        self._hang_up_at: float | None = None

    @property
    def path(self) -> str:
        """Device path of the slave side (open it as a serial port)."""
        if not self._path:
            raise DeviceFault("the simulated chair is not started")
        return self._path

    @property
    def hung_up(self) -> bool:
        """True once the server has closed the line (fault injection or :meth:`stop`)."""
        return self._hung_up.is_set()

    def start(self) -> str:
        """Open the pseudo-terminal, start serving and return the device path."""
        if self._thread is not None:
            raise DeviceFault("the simulated chair is already started")
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self._path = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._serve, name="sim-chair-pty", daemon=True)
        self._thread.start()
        return self._path

    def stop(self) -> None:
        """Stop serving and close the pseudo-terminal."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._hang_up()

    def __enter__(self) -> PtyChairServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _hang_up(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1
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
                    self._hang_up()
                    return
                self._write(self.model.poll())
        except OSError:
            pass  # the line was closed under the server: serving ends, as on a real hang-up
        finally:
            if not self._hung_up.is_set():
                self._hang_up()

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
