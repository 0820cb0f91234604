"""Simulated permit relay modules with a module-side watchdog (docs/INTERLOCK.md).

* :class:`RelayModule` — the module's behaviour: a relay that opens by itself when it is not
  refreshed within the watchdog time, and stays open after such a trip until it is commanded
  open (which clears the trip) and then closed again.  Faults for tests: a relay stuck open or
  closed (read-back mismatch); a slow contact that opens ``open_delay_s`` after the command
  (the QA defect of docs/QA.md).  The module keeps the time of every opening of its contact
  (:attr:`RelayModule.openings`, on its clock): the relay side's witness of a beam hold.
* :class:`SimulatedRelay` — a :class:`~spg.devices.protocols.Relay` on a module in the same
  process (no I/O), for fast unit tests and the demo.
* :class:`ModbusRelaySimulator` — the module as a real Modbus TCP server on 127.0.0.1
  (pymodbus), ``spg sim interlock``: writing 1 to the coil closes the relay and re-arms the
  watchdog, writing 0 opens it and clears a trip, reading the coil reads the relay.
* :class:`DconRelaySimulator` — the module as a DCON ASCII device on a pseudo-terminal, for the
  serial relay driver (:mod:`spg.devices.serial_relay`).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import select
import threading
import time
from collections.abc import Callable

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import SimData, SimDevice
from pymodbus.simulator.simutils import DataType

from spg.errors import DeviceFault, InputError
from spg.sim.pty_server import PtyServer

__all__ = [
    "DconRelaySimulator",
    "ModbusRelaySimulator",
    "RelayModule",
    "SimulatedRelay",
    "serve_modbus_relay",
]


class RelayModule:
    """A relay output with a watchdog, as a relay module implements it.

    Parameters
    ----------
    watchdog_s : float
        The relay opens when it has not been closed or refreshed for this long.
    clock : callable, optional
        Monotonic seconds.
    open_delay_s : float
        How long the contact takes to open after an open command (0: at once).  A healthy
        relay opens within milliseconds; a slow one (worn contact, wrong module) is a QA
        defect.
    """

    def __init__(
        self,
        watchdog_s: float = 0.1,
        *,
        clock: Callable[[], float] = time.monotonic,
        open_delay_s: float = 0.0,
    ):
        if not 0.0 < watchdog_s <= 60.0:
            raise InputError(f"must be within (0, 60] s, got {watchdog_s}", field="watchdog_s")
        if not 0.0 <= open_delay_s <= 10.0:
            raise InputError(f"must be within [0, 10] s, got {open_delay_s}", field="open_delay_s")
        self.watchdog_s = float(watchdog_s)
        self.open_delay_s = float(open_delay_s)
        self._clock = clock
        self._lock = threading.Lock()
        self._energised = False
        self._deadline = 0.0
        self._open_at: float | None = None
        self._tripped = False
        self._stuck: bool | None = None
        self.deaf = False
        """Fault injection: the module no longer hears refreshes (its watchdog then expires)."""
        self.trips = 0
        self.openings: list[float] = []
        """Times (module clock, s) at which the contact opened, oldest first."""

    def _update(self) -> None:
        if self._energised and self._open_at is not None and self._clock() >= self._open_at:
            self._energised = False
            self.openings.append(self._open_at)
            self._open_at = None
        if self._energised and self._clock() > self._deadline:
            self._energised = False
            self._tripped = True
            self.trips += 1
            self.openings.append(self._deadline)
            self._open_at = None

    def command(self, closed: bool) -> None:
        """Close (and re-arm) or open (and clear a trip) the relay."""
        with self._lock:
            self._update()
            if closed and self.deaf and self._energised:
                return  # a refresh by rewriting the coil, not heard
            if closed:
                if not self._tripped:
                    self._energised = True
                    self._open_at = None
                    self._deadline = self._clock() + self.watchdog_s
            else:
                self._tripped = False
                if self._energised and self.open_delay_s > 0.0:
                    if self._open_at is None:
                        self._open_at = self._clock() + self.open_delay_s
                        # A slow contact stays closed until then, whatever the watchdog says.
                        self._deadline = max(self._deadline, self._open_at)
                elif self._energised:
                    self._energised = False
                    self.openings.append(self._clock())

    def clear_trip(self) -> None:
        """Clear a watchdog trip without changing the (open) relay."""
        with self._lock:
            self._update()
            self._tripped = False

    def refresh(self) -> None:
        """Re-arm the watchdog of a closed relay (a "host OK"); an open relay stays open."""
        with self._lock:
            self._update()
            if self._energised and not self.deaf:
                self._deadline = self._clock() + self.watchdog_s

    def read(self) -> bool:
        """The relay contact as read back (True = closed)."""
        with self._lock:
            self._update()
            return self._energised if self._stuck is None else self._stuck

    def opened_at(self) -> list[float]:
        """Times (module clock, s) at which the contact opened, oldest first, up to now."""
        with self._lock:
            self._update()
            return list(self.openings)

    def contact(self) -> bool:
        """The contact itself (True = closed), whatever a stuck read-back says."""
        with self._lock:
            self._update()
            return self._energised

    @property
    def tripped(self) -> bool:
        """True after a watchdog trip, until the relay is commanded open."""
        with self._lock:
            self._update()
            return self._tripped

    def stick(self, contact: bool | None) -> None:
        """Fault injection: the contact reads ``contact`` whatever is commanded (None: healthy)."""
        with self._lock:
            self._stuck = contact


class SimulatedRelay:
    """A :class:`~spg.devices.protocols.Relay` on an in-process :class:`RelayModule`."""

    def __init__(self, module: RelayModule | None = None) -> None:
        self.module = module or RelayModule()
        self._closed = False

    @property
    def description(self) -> str:
        """What the relay is."""
        return f"simulated relay (in-process, watchdog {self.module.watchdog_s * 1000:.0f} ms)"

    def _check(self) -> None:
        if self._closed:
            raise DeviceFault("simulated relay: link is closed")

    def set(self, closed: bool) -> None:
        """Command the relay."""
        self._check()
        self.module.command(closed)

    def read(self) -> bool:
        """Read the relay back."""
        self._check()
        return self.module.read()

    def refresh(self) -> None:
        """Re-arm the module watchdog."""
        self._check()
        self.module.refresh()

    def close(self) -> None:
        """Release the link (the module watchdog then opens the relay)."""
        self._closed = True


# ---------------------------------------------------------------------------------------------
# Modbus TCP


class ModbusRelaySimulator:
    """A Modbus TCP relay module (pymodbus server) on a background thread.

    Parameters
    ----------
    module : RelayModule, optional
        The relay behind the coil.
    host : str
        Address to bind; tests use 127.0.0.1.
    port : int
        TCP port; 0 picks a free one (see :attr:`port` after :meth:`start`).
    coil : int
        Coil address of the permit relay (0..65535).
    unit : int
        Modbus device id the module answers to (1..247).
    """

    def __init__(
        self,
        module: RelayModule | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        coil: int = 0,
        unit: int = 1,
    ) -> None:
        if not 0 <= coil <= 65535:
            raise InputError(f"must be within 0..65535, got {coil}", field="coil")
        if not 1 <= unit <= 247:
            raise InputError(f"must be within 1..247, got {unit}", field="unit")
        self.module = module or RelayModule()
        self.host = host
        self.coil = coil
        self.unit = unit
        self._requested_port = port
        self.port = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: ModbusTcpServer | None = None
        self._thread: threading.Thread | None = None

    async def _action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        """Tie the coil to the module: writes command it, reads show its contact."""
        if function_code not in (1, 5, 15):
            return ExcCodes.ILLEGAL_FUNCTION
        if not address <= self.coil < address + count:
            return ExcCodes.ILLEGAL_ADDRESS
        if values is not None:
            self.module.command(bool(values[self.coil - address]))
            values[self.coil - address] = self.module.read()
            return None
        index = self.coil // 16 - start_address
        bit = 1 << (self.coil % 16)
        if self.module.read():
            registers[index] |= bit
        else:
            registers[index] &= ~bit
        return None

    def start(self) -> tuple[str, int]:
        """Start serving; returns ``(host, port)``."""
        if self._thread is not None:
            raise DeviceFault("the simulated relay module is already started")
        ready = threading.Event()
        failure: list[BaseException] = []

        async def main() -> None:
            bits = [False] * ((self.coil // 16 + 1) * 16)
            device = SimDevice(
                id=self.unit,
                simdata=(
                    [SimData(0, values=bits, datatype=DataType.BITS)],
                    [SimData(0, values=[False] * 16, datatype=DataType.BITS)],
                    [SimData(0, values=0)],
                    [SimData(0, values=0)],
                ),
                action=self._action,
            )
            server = ModbusTcpServer(device, address=(self.host, self._requested_port))
            await server.serve_forever(background=True)
            listener = server.transport
            sockets = getattr(listener, "sockets", None)
            self.port = sockets[0].getsockname()[1] if sockets else self._requested_port
            self._server = server
            ready.set()
            await server.serving

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(main())
            except BaseException as exc:  # reported to start()
                failure.append(exc)
                ready.set()
            finally:
                loop.close()

        self._thread = threading.Thread(target=run, name="sim-modbus-relay", daemon=True)
        self._thread.start()
        if not ready.wait(5.0) or failure:
            why = failure[0] if failure else "timeout"
            raise DeviceFault(f"simulated relay module did not start on {self.host}: {why}")
        return self.host, self.port

    def stop(self) -> None:
        """Stop serving (clients then see a broken link)."""
        loop, server, thread = self._loop, self._server, self._thread
        if loop is None or server is None or thread is None:
            return
        with contextlib.suppress(RuntimeError, TimeoutError):
            asyncio.run_coroutine_threadsafe(server.shutdown(), loop).result(timeout=2.0)
        thread.join(timeout=2.0)
        self._server = None

    def __enter__(self) -> ModbusRelaySimulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve_modbus_relay(
    simulator: ModbusRelaySimulator,
    on_ready: Callable[[str, int], None],
    stop: threading.Event | None = None,
) -> None:
    """Serve until ``stop`` is set or the process is interrupted (``spg sim interlock``)."""
    stop = stop or threading.Event()
    with simulator:
        on_ready(simulator.host, simulator.port)
        try:
            while not stop.wait(0.2):
                pass  # the server thread does the work; this thread only waits to be stopped
        except KeyboardInterrupt:
            return


# ---------------------------------------------------------------------------------------------
# DCON ASCII on a pseudo-terminal

_SET = re.compile(r"^#([0-9A-F]{2})1([0-7])(0[01])$")
_READ = re.compile(r"^\$([0-9A-F]{2})6$")
_RESET = re.compile(r"^~([0-9A-F]{2})1$")
_WDOG = re.compile(r"^~([0-9A-F]{2})2$")


class DconRelaySimulator(PtyServer):
    """A DCON relay output module (ICP DAS I-7060 / Advantech ADAM-4060 style) on a pty.

    It implements the subset :class:`~spg.devices.serial_relay.DconRelay` uses; the host
    watchdog time is :attr:`RelayModule.watchdog_s` and the safe value is "all relays open".

    Parameters
    ----------
    module : RelayModule, optional
        The relay behind channel ``channel``.
    address : int
        Module address (0..255).
    channel : int
        Relay channel (0..7).
    watchdog_enabled : bool
        What ``~AA2`` reports; False simulates a module whose host watchdog is not enabled.
    """

    def __init__(
        self,
        module: RelayModule | None = None,
        *,
        address: int = 1,
        channel: int = 0,
        watchdog_enabled: bool = True,
    ) -> None:
        super().__init__("the simulated DCON module", "sim-dcon-relay")
        self.module = module or RelayModule()
        self.address = address
        self.channel = channel
        self.watchdog_enabled = watchdog_enabled
        self.received: list[bytes] = []

    def _serve(self) -> None:
        buffer = b""
        while not self._stop.is_set():
            try:
                readable, _, _ = select.select([self._master], [], [], 0.005)
                if not readable:
                    continue
                buffer += os.read(self._master, 1024)
            except OSError:
                return
            while b"\r" in buffer:
                line, buffer = buffer.split(b"\r", 1)
                self.received.append(line + b"\r")
                reply = self.answer(line.decode("ascii", errors="replace"))
                if reply is not None:
                    try:
                        os.write(self._master, reply.encode("ascii") + b"\r")
                    except OSError:
                        return

    def answer(self, command: str) -> str | None:
        """The module's reply to one command (without the CR), or None for no reply."""
        aa = f"{self.address:02X}"
        if command == "~**":
            self.module.refresh()
            return None
        for pattern in (_SET, _READ, _RESET, _WDOG):
            match = pattern.match(command)
            if match is not None:
                break
        else:
            return None  # DCON modules stay silent on commands they do not understand
        if match.group(1) != aa:
            return None  # another module on the bus
        if pattern is _SET:
            if int(match.group(2)) != self.channel:
                return f"?{aa}"
            if self.module.tripped:
                return "!"  # host watchdog timeout: output commands are ignored
            self.module.command(match.group(3) == "01")
            return ">"
        if pattern is _READ:
            outputs = (1 << self.channel) if self.module.read() else 0
            return f"!{outputs:02X}0000"
        if pattern is _RESET:
            self.module.clear_trip()
            return f"!{aa}"
        timeout = min(255, round(self.module.watchdog_s * 10))
        return f"!{aa}{1 if self.watchdog_enabled else 0}{timeout:02X}"
