"""The permit relay on a serial relay module speaking DCON ASCII; docs/INTERLOCK.md.

DCON is the command set of the ICP DAS I-7000 and Advantech ADAM-4000 RS-485/RS-232 modules,
which have a *host watchdog*: when the host stops sending "host OK" (``~**``) within the
configured time, the module sets its outputs to the safe value and ignores output commands
until its status is reset.  The driver uses this subset (no checksum, CR-terminated)::

    ~AA2      → !AAETT   host watchdog: E = 1 enabled, TT = timeout in 0.1 s (hex)
    ~AA1      → !AA      reset the module status (clears a host-watchdog trip)
    #AA1c01   → >        close relay channel c      (!  = refused after a watchdog trip)
    #AA1c00   → >        open relay channel c
    $AA6      → !OOII00  read back: OO = output bits (hex)
    ~**       (none)     host OK: re-arms the host watchdog

``AA`` is the module address as two hexadecimal digits.  Check the strings against your module's
manual; the module must be configured with its host watchdog enabled and the safe value "all
relays open" — :class:`DconRelay` refuses a module whose watchdog is disabled.
"""

from __future__ import annotations

import contextlib
import re
import threading
import time
from typing import Protocol

import serial

from spg.errors import DeviceFault, InputError

__all__ = ["DconRelay"]

_WDOG_REPLY = re.compile(r"^!([0-9A-F]{2})([01])([0-9A-F]{2})$")
_READ_REPLY = re.compile(r"^!([0-9A-F]{2})[0-9A-F]{2}00$")


class _Link(Protocol):
    def read(self, size: int = ..., /) -> bytes: ...
    def write(self, data: bytes, /) -> int | None: ...
    def reset_input_buffer(self) -> None: ...
    def close(self) -> None: ...


class DconRelay:
    """A :class:`~spg.devices.protocols.Relay` on one channel of a DCON relay module.

    Parameters
    ----------
    link : serial-like
        An open port (see :meth:`open`).
    address : int
        Module address (0..255).
    channel : int
        Relay channel (0..7).
    timeout_s : float
        How long to wait for a reply.
    description : str
        Where the module is, for messages.

    Raises
    ------
    DeviceFault
        The module does not answer, or its host watchdog is not enabled.
    """

    def __init__(
        self,
        link: _Link,
        *,
        address: int = 1,
        channel: int = 0,
        timeout_s: float = 0.2,
        description: str = "serial relay",
    ) -> None:
        if not 0 <= address <= 255:
            raise InputError(f"must be within 0..255, got {address}", field="address")
        if not 0 <= channel <= 7:
            raise InputError(f"must be within 0..7, got {channel}", field="channel")
        self._link = link
        self._aa = f"{address:02X}"
        self.channel = channel
        self._timeout_s = timeout_s
        self._where = description
        self._lock = threading.Lock()
        reply = self._ask(f"~{self._aa}2")
        match = _WDOG_REPLY.match(reply)
        if match is None or match.group(1) != self._aa:
            raise DeviceFault(f"{self.description}: unexpected reply to ~{self._aa}2: {reply!r}")
        if match.group(2) != "1":
            raise DeviceFault(
                f"{self.description}: the module's host watchdog is disabled; enable it "
                f"(~{self._aa}31TT) with the safe value 'all relays open' before use"
            )
        self.watchdog_s = int(match.group(3), 16) / 10.0

    @classmethod
    def open(
        cls,
        port: str,
        *,
        baud: int = 9600,
        address: int = 1,
        channel: int = 0,
        timeout_s: float = 0.2,
    ) -> DconRelay:
        """Open the serial port and check the module."""
        try:
            link = serial.Serial(port, baudrate=baud, timeout=0.01, write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceFault(f"cannot open relay port {port}: {exc}") from None
        try:
            return cls(
                link,
                address=address,
                channel=channel,
                timeout_s=timeout_s,
                description=f"serial relay on {port}",
            )
        except DeviceFault:
            link.close()
            raise

    @property
    def description(self) -> str:
        """Where the relay is."""
        return f"{self._where} (DCON module {self._aa} channel {self.channel})"

    def _write(self, command: str) -> None:
        try:
            self._link.write(command.encode("ascii") + b"\r")
        except (serial.SerialException, OSError) as exc:
            raise DeviceFault(f"{self.description}: write failed: {exc}") from None

    def _ask(self, command: str) -> str:
        """Send a command and return its reply (without CR)."""
        with self._lock:
            try:
                self._link.reset_input_buffer()
            except (serial.SerialException, OSError) as exc:
                raise DeviceFault(f"{self.description}: link failed: {exc}") from None
            self._write(command)
            deadline = time.monotonic() + self._timeout_s
            reply = b""
            while not reply.endswith(b"\r"):
                if time.monotonic() > deadline:
                    raise DeviceFault(
                        f"{self.description}: no reply to {command!r} within "
                        f"{self._timeout_s * 1000:.0f} ms"
                    )
                try:
                    reply += self._link.read(64)
                except (serial.SerialException, OSError) as exc:
                    raise DeviceFault(f"{self.description}: read failed: {exc}") from None
            return reply[:-1].decode("ascii", errors="replace")

    def set(self, closed: bool) -> None:
        """Close or open the relay; opening first resets a host-watchdog trip (``~AA1``)."""
        if not closed:
            reply = self._ask(f"~{self._aa}1")
            if reply != f"!{self._aa}":
                raise DeviceFault(f"{self.description}: status reset refused: {reply!r}")
        command = f"#{self._aa}1{self.channel}{'01' if closed else '00'}"
        reply = self._ask(command)
        if reply == "!":
            raise DeviceFault(
                f"{self.description}: {command} ignored — the module is in host-watchdog safe mode"
            )
        if reply != ">":
            raise DeviceFault(f"{self.description}: {command} refused: {reply!r}")

    def read(self) -> bool:
        """Read the relay back (``$AA6``)."""
        reply = self._ask(f"${self._aa}6")
        match = _READ_REPLY.match(reply)
        if match is None:
            raise DeviceFault(f"{self.description}: unexpected read-back {reply!r}")
        return bool(int(match.group(1), 16) >> self.channel & 1)

    def refresh(self) -> None:
        """Host OK (``~**``): re-arms the module's host watchdog; never closes the relay."""
        with self._lock:
            self._write("~**")

    def close(self) -> None:
        """Close the port (the host watchdog then opens the relay)."""
        with contextlib.suppress(serial.SerialException, OSError):
            self._link.close()
