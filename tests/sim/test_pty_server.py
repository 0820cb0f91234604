"""The pseudo-terminal server the serial simulators share."""

from __future__ import annotations

import os
import select

import pytest

from spg.errors import DeviceFault
from spg.sim.pty_server import PtyServer


class _Echo(PtyServer):
    def __init__(self) -> None:
        super().__init__("the echo", "sim-echo")

    def _serve(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self._master], [], [], 0.005)
            if readable:
                try:
                    os.write(self._master, os.read(self._master, 64).upper())
                except OSError:
                    return


def test_serves_on_its_path_and_hangs_up():
    server = _Echo()
    with pytest.raises(DeviceFault, match="the echo is not started"):
        _ = server.path
    with server:
        fd = os.open(server.path, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"ping")
            assert select.select([fd], [], [], 2.0)[0]
            assert os.read(fd, 64) == b"PING"
        finally:
            os.close(fd)
        with pytest.raises(DeviceFault, match="already started"):
            server.start()
    assert server._master == -1 and server._slave == -1


def test_a_server_without_serve_says_so():
    with pytest.raises(NotImplementedError, match="must define _serve"):
        PtyServer("x", "t")._serve()
