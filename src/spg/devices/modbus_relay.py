"""The permit relay on a Modbus TCP relay module (pymodbus client); docs/INTERLOCK.md.

The relay is one coil: writing 1 closes it, writing 0 opens it, reading the coil reads the
relay back.  The module must have a communication watchdog that opens the relay when the coil is
not rewritten in time (the simulator, :class:`~spg.sim.relay.ModbusRelaySimulator`,
does).  :meth:`ModbusRelay.refresh` reads the coil first and rewrites 1 only when it still reads
closed, so a relay the module has dropped is never closed again by a refresh, even on modules
that do not latch their watchdog trip.
"""

from __future__ import annotations

from pymodbus.client import ModbusTcpClient
from pymodbus.exceptions import ModbusException

from spg.errors import DeviceFault, InputError

__all__ = ["ModbusRelay"]


class ModbusRelay:
    """A :class:`~spg.devices.protocols.Relay` on a Modbus TCP coil.

    Parameters
    ----------
    host : str
        Module address.
    port : int
        TCP port (502 for Modbus).
    coil : int
        Coil address of the permit relay (0-based, 0..65535).
    unit : int
        Modbus device id (1..247).
    timeout_s : float
        Per-request timeout; requests are never retried (a late answer is a fault).

    Raises
    ------
    DeviceFault
        The module cannot be reached.
    """

    def __init__(
        self,
        host: str,
        port: int = 502,
        *,
        coil: int = 0,
        unit: int = 1,
        timeout_s: float = 0.2,
    ) -> None:
        if not 0 <= coil <= 65535:
            raise InputError(f"must be within 0..65535, got {coil}", field="coil")
        if not 1 <= unit <= 247:
            raise InputError(f"must be within 1..247, got {unit}", field="unit")
        if not 0.0 < timeout_s <= 10.0:
            raise InputError(f"must be within (0, 10] s, got {timeout_s}", field="timeout_s")
        self.host = host
        self.port = port
        self.coil = coil
        self.unit = unit
        self._client = ModbusTcpClient(
            host, port=port, timeout=timeout_s, retries=0, reconnect_delay=0.0
        )
        try:
            connected = self._client.connect()
        except (ModbusException, OSError) as exc:
            raise DeviceFault(f"{self.description}: cannot connect: {exc}") from None
        if not connected:
            raise DeviceFault(f"{self.description}: cannot connect")

    @property
    def description(self) -> str:
        """Where the relay is."""
        return f"modbus {self.host}:{self.port} unit {self.unit} coil {self.coil}"

    def set(self, closed: bool) -> None:
        """Write the coil (1 closes, 0 opens and clears a watchdog trip)."""
        try:
            reply = self._client.write_coil(self.coil, closed, device_id=self.unit)
        except (ModbusException, OSError) as exc:
            raise DeviceFault(f"{self.description}: write failed: {exc}") from None
        if reply.isError():
            raise DeviceFault(f"{self.description}: write refused: {reply}")

    def read(self) -> bool:
        """Read the coil back (True = relay closed)."""
        try:
            reply = self._client.read_coils(self.coil, count=1, device_id=self.unit)
        except (ModbusException, OSError) as exc:
            raise DeviceFault(f"{self.description}: read failed: {exc}") from None
        if reply.isError() or not reply.bits:
            raise DeviceFault(f"{self.description}: read refused: {reply}")
        return bool(reply.bits[0])

    def refresh(self) -> None:
        """Re-arm the module watchdog by rewriting 1 — only while the coil still reads 1.

        Raises
        ------
        DeviceFault
            The coil reads 0: the module dropped the relay (watchdog) and it stays open.
        """
        if not self.read():
            raise DeviceFault(
                f"{self.description}: relay reads OPEN while the permit is on (module watchdog "
                "expired?); not re-closed"
            )
        self.set(True)

    def close(self) -> None:
        """Close the connection (the module watchdog then opens the relay)."""
        self._client.close()
