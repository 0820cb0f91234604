"""A simulator that answers on a pseudo-terminal from its own thread (the serial simulators).

:class:`PtyServer` opens the pseudo-terminal, starts the serving thread, gives the device path
the driver opens as a serial port, and closes the line on :meth:`~PtyServer.stop`.  Subclasses
write ``_serve`` (read ``self._master`` until ``self._stop`` is set) and name themselves.
"""

from __future__ import annotations

import contextlib
import os
import threading
import tty
from typing import Self

from spg.errors import DeviceFault

__all__ = ["PtyServer"]


class PtyServer:
    """One pseudo-terminal served by a thread.

    Parameters
    ----------
    what : str
        What is served, for errors (``"the simulated chair"``).
    thread_name : str
        Name of the serving thread.
    """

    def __init__(self, what: str, thread_name: str) -> None:
        self._what = what
        self._thread_name = thread_name
        self._master = -1
        self._slave = -1
        self._path = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def path(self) -> str:
        """Device path of the slave side (open it as a serial port)."""
        if not self._path:
            raise DeviceFault(f"{self._what} is not started")
        return self._path

    def start(self) -> str:
        """Open the pseudo-terminal, start serving and return the device path."""
        if self._thread is not None:
            raise DeviceFault(f"{self._what} is already started")
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self._path = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._serve, name=self._thread_name, daemon=True)
        self._thread.start()
        return self._path

    def stop(self) -> None:
        """Stop serving and close the pseudo-terminal."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_line()

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _close_line(self) -> None:
        """Close both ends of the pseudo-terminal (the driver sees the line hang up)."""
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    def _serve(self) -> None:
        """Answer on ``self._master`` until ``self._stop`` is set."""
        raise NotImplementedError(f"{type(self).__name__} must define _serve")
