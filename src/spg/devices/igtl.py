"""OpenIGTLink (version 1 headers) for live tracking in 3D Slicer or PLUS, fed without blocking.

The wire format (openigtlink.org, "OpenIGTLink protocol", header version 1), all big-endian:

* header, 58 bytes: ``uint16`` version (1), ``char[12]`` type, ``char[20]`` device name,
  ``uint32`` seconds + ``uint32`` fraction of a second (2⁻³² s) of the timestamp, ``uint64``
  body size, ``uint64`` CRC-64 of the body (ECMA-182 polynomial 0x42F0E1EBA9EA3693, initial
  value 0, not reflected, no final XOR);
* TRANSFORM body: 12 ``float32`` — the 3×3 rotation column by column, then the translation (mm);
* STRING body: ``uint16`` character set (MIBenum; 3 = US-ASCII), ``uint16`` length, the bytes.

:class:`IGTLServer` accepts any number of clients on a TCP port (18944 by default) and sends, on
its own thread, what :meth:`IGTLServer.offer` put into a bounded queue: when the queue is full the
oldest message goes (counted in :attr:`IGTLServer.dropped`), so a slow client or none never makes
the producer wait.  A client that cannot take a message within ``send_timeout_s`` is dropped.

:class:`MonitoringStream` is what the §8.5 monitoring loop is given: :meth:`~MonitoringStream.
publish` copies one frame's target displacements (a few dozen floats) and returns; the server
thread turns the newest of them, at most ``max_rate_hz`` times a second, into messages —
``PatientToBeam`` (the patient's rigid pose, PLUS-style
``<From>To<To>`` names), ``<target>ToBeam`` per monitored target and ``TumourToBeam``, and a
STRING ``PermitState`` (``ON`` / ``OFF``).
"""

from __future__ import annotations

import collections
import selectors
import socket
import struct
import threading
import time
from collections.abc import Sequence

import numpy as np

from spg.errors import DeviceFault, InputError
from spg.geometry.similarity import ScaleMode, similarity_closed_form
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "DEFAULT_PORT",
    "IGTLServer",
    "MonitoringStream",
    "crc64",
    "encode_string",
    "encode_transform",
]

DEFAULT_PORT = 18944
_HEADER = struct.Struct(">H12s20sIIQQ")
_POLY = 0x42F0E1EBA9EA3693
_MASK = (1 << 64) - 1


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 56
        for _ in range(8):
            crc = ((crc << 1) ^ _POLY) if crc & (1 << 63) else (crc << 1)
            crc &= _MASK
        table.append(crc)
    return table


_TABLE = _crc_table()


def crc64(data: bytes) -> int:
    """CRC-64/ECMA-182 as OpenIGTLink uses it (initial 0, not reflected, no final XOR)."""
    crc = 0
    table = _TABLE
    for b in data:
        crc = table[((crc >> 56) ^ b) & 0xFF] ^ ((crc << 8) & _MASK)
    return crc


def _header(kind: str, device: str, timestamp_s: float, body: bytes) -> bytes:
    name = device.encode("ascii")
    if len(name) > 20:
        raise InputError(f"device name {device!r} is longer than 20 characters", field="device")
    seconds = int(timestamp_s)
    fraction = min(round((timestamp_s - seconds) * 2**32), 2**32 - 1)
    return _HEADER.pack(1, kind.encode("ascii"), name, seconds, fraction, len(body), crc64(body))


def encode_transform(device: str, matrix: FloatArray, timestamp_s: float) -> bytes:
    """A TRANSFORM message of the 4×4 rigid ``matrix`` (mm) from ``device``."""
    M = as_array(matrix, (4, 4), "matrix")
    values = [*M[:3, :3].T.reshape(-1), *M[:3, 3]]  # R11 R21 R31 R12 … R33 TX TY TZ
    body = struct.pack(">12f", *values)
    return _header("TRANSFORM", device, timestamp_s, body) + body


def encode_string(device: str, text: str, timestamp_s: float) -> bytes:
    """A STRING message (US-ASCII) from ``device``."""
    data = text.encode("ascii")
    body = struct.pack(">HH", 3, len(data)) + data
    return _header("STRING", device, timestamp_s, body) + body


class IGTLServer:
    """An OpenIGTLink server sending queued messages to every connected client.

    Parameters
    ----------
    port : int
        TCP port (0: any free one, see :attr:`port`).
    host : str
        Interface to listen on (default the loopback only).
    queue_size : int
        Messages kept at most; when full the oldest is dropped.
    send_timeout_s : float
        A client that takes longer than this to accept a message is disconnected.
    """

    def __init__(
        self,
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        *,
        queue_size: int = 256,
        send_timeout_s: float = 0.05,
    ) -> None:
        if queue_size < 1:
            raise InputError("must be at least 1", field="queue_size")
        self._queue: collections.deque[bytes] = collections.deque(maxlen=queue_size)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._clients: list[socket.socket] = []
        self._lock = threading.Lock()
        self.dropped = 0
        self.sent = 0
        self.send_timeout_s = send_timeout_s
        try:
            self._listener = socket.create_server((host, port), reuse_port=False)
        except OSError as exc:
            raise DeviceFault(f"OpenIGTLink: cannot listen on {host}:{port}: {exc}") from None
        self._listener.setblocking(False)
        self.port = int(self._listener.getsockname()[1])
        self._thread = threading.Thread(target=self._serve, name="spg-igtl", daemon=True)
        self._thread.start()

    @property
    def queue_size(self) -> int:
        """The most messages kept waiting."""
        return int(self._queue.maxlen or 0)

    @property
    def clients(self) -> int:
        """Clients connected now."""
        with self._lock:
            return len(self._clients)

    def offer(self, message: bytes) -> None:
        """Queue one encoded message; never blocks (the oldest goes when the queue is full)."""
        queue = self._queue
        if len(queue) == queue.maxlen:
            self.dropped += 1
        queue.append(message)
        self._wake.set()

    def offer_many(self, messages: Sequence[bytes]) -> None:
        """Queue several messages (see :meth:`offer`)."""
        for m in messages:
            self.offer(m)

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(self.send_timeout_s)
            with self._lock:
                self._clients.append(conn)

    def _send(self, message: bytes) -> None:
        with self._lock:
            clients = list(self._clients)
        for conn in clients:
            try:
                conn.sendall(message)
            except OSError:  # slow (timeout) or gone: the stream never waits for a client
                self._forget(conn)
        self.sent += 1

    def _forget(self, conn: socket.socket) -> None:
        with self._lock:
            if conn in self._clients:
                self._clients.remove(conn)
        conn.close()

    def _serve(self) -> None:
        selector = selectors.DefaultSelector()
        selector.register(self._listener, selectors.EVENT_READ)
        try:
            while not self._stop.is_set():
                if selector.select(timeout=0):
                    self._accept()
                self._wake.wait(0.02)
                self._wake.clear()
                while self._queue and not self._stop.is_set():
                    try:
                        message = self._queue.popleft()
                    except IndexError:
                        break
                    self._send(message)
                self._reap()
        finally:
            selector.close()

    def _reap(self) -> None:
        """Drop clients that closed their end (a readable socket with nothing to read)."""
        with self._lock:
            clients = list(self._clients)
        for conn in clients:
            try:
                conn.setblocking(False)
                data = conn.recv(4096)
                if not data:
                    self._forget(conn)
                    continue
            except (BlockingIOError, InterruptedError):
                pass  # nothing waiting to be read: the client is still connected
            except OSError:
                self._forget(conn)
                continue
            try:
                conn.settimeout(self.send_timeout_s)
            except OSError:
                self._forget(conn)

    def close(self, flush_s: float = 0.5) -> None:
        """Send what is queued (at most ``flush_s``), stop the thread, close the connections."""
        deadline = time.monotonic() + flush_s
        while self._queue and self.clients and time.monotonic() < deadline:
            self._wake.set()
            time.sleep(0.005)
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)
        with self._lock:
            clients, self._clients = self._clients, []
        for conn in clients:
            conn.close()
        self._listener.close()

    def __enter__(self) -> IGTLServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MonitoringStream:
    """The monitoring loop's publisher: frames in, OpenIGTLink messages out, on another thread.

    Parameters
    ----------
    server : IGTLServer
    beam_from_scan : (4, 4) array_like, optional
        The patient's pose at the start of monitoring (the last determination, Eq. 8.1); the
        ``PatientToBeam`` transform is this pose followed by the patient's motion since. Without
        it ``PatientToBeam`` is the motion alone.
    tumour_scan_mm : (3,) array_like, optional
        The tumour in scan mm, for ``TumourToBeam`` (needs ``beam_from_scan``).
    max_rate_hz : float
        At most this many frames a second are encoded (3D Slicer redraws at 20-60 Hz); the newest
        frame wins and the others are counted in :attr:`coalesced`.  Encoding is Python work
        that holds the interpreter lock, so a lower rate leaves more of it to the loop.
    """

    def __init__(
        self,
        server: IGTLServer,
        *,
        beam_from_scan: FloatArray | None = None,
        tumour_scan_mm: FloatArray | None = None,
        max_rate_hz: float = 30.0,
    ) -> None:
        if not max_rate_hz > 0:
            raise InputError("must be positive", field="max_rate_hz")
        self.server = server
        self._period = 1.0 / max_rate_hz
        self.coalesced = 0
        self._permit_sent: bool | None = None
        self._pose = None if beam_from_scan is None else as_array(beam_from_scan, (4, 4), "pose")
        self._tumour = None if tumour_scan_mm is None else as_array(tumour_scan_mm, (3,), "tumour")
        self._ids: tuple[str, ...] = ()
        self._expected = np.zeros((0, 3))
        self._frames: collections.deque[tuple[float, FloatArray | None, bool]] = collections.deque(
            maxlen=server.queue_size
        )
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.dropped_frames = 0
        self._thread = threading.Thread(target=self._encode, name="spg-igtl-encode", daemon=True)
        self._thread.start()

    def start(self, target_ids: Sequence[str], targets_beam_mm: FloatArray) -> None:
        """The monitored targets and where they should be (beam mm), before the first frame."""
        self._ids = tuple(target_ids)
        self._expected = as_array(targets_beam_mm, (len(self._ids), 3), "targets_beam_mm").copy()

    def publish(
        self, timestamp_s: float, displacements_mm: FloatArray | None, permit_on: bool
    ) -> None:
        """One frame: the targets' displacements ``(T, 3)`` mm (None after a fault) and the permit.

        Copies the displacements and returns at once; it never raises and never blocks.
        """
        frames = self._frames
        if len(frames) == frames.maxlen:
            self.dropped_frames += 1
        frames.append(
            (timestamp_s, None if displacements_mm is None else displacements_mm.copy(), permit_on)
        )
        self._wake.set()

    def _messages(self, stamp: float, d: FloatArray | None, permit_on: bool) -> list[bytes]:
        self._permit_sent = permit_on
        out = [encode_string("PermitState", "ON" if permit_on else "OFF", stamp)]
        if d is None or not self._ids or not np.all(np.isfinite(d)):
            return out
        now = self._expected + d
        for target_id, p in zip(self._ids, now, strict=True):
            M = np.eye(4)
            M[:3, 3] = p
            out.append(encode_transform(f"{target_id}ToBeam"[:20], M, stamp))
        if len(self._ids) >= 3:
            motion = similarity_closed_form(
                self._expected, now, source="beam", target="beam", scale=ScaleMode.FIXED
            ).as_matrix()
            pose = motion if self._pose is None else motion @ self._pose
            out.append(encode_transform("PatientToBeam", pose, stamp))
            if self._tumour is not None and self._pose is not None:
                M = np.eye(4)
                M[:3, 3] = pose[:3, :3] @ self._tumour + pose[:3, 3]
                out.append(encode_transform("TumourToBeam", M, stamp))
        return out

    def _encode(self) -> None:
        frames = self._frames
        while not self._stop.is_set():
            self._wake.wait(self._period)
            self._wake.clear()
            batch = []
            while frames:
                try:
                    batch.append(frames.popleft())
                except IndexError:
                    break
            if not batch:
                continue
            self.coalesced += len(batch) - 1
            out: list[bytes] = []
            try:
                for stamp, _, permit_on in batch[:-1]:  # never lose a change of the permit
                    if permit_on is not self._permit_sent:
                        self._permit_sent = permit_on
                        text = "ON" if permit_on else "OFF"
                        out.append(encode_string("PermitState", text, stamp))
                out += self._messages(*batch[-1])
                self.server.offer_many(out)
            except Exception:  # a bad frame must not stop the stream
                self.dropped_frames += 1
            time.sleep(self._period)

    def close(self) -> None:
        """Send what is queued, then stop the encoder thread (the server stays open)."""
        deadline = time.monotonic() + 1.0
        while self._frames and time.monotonic() < deadline:
            self._wake.set()
            time.sleep(0.005)
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)
