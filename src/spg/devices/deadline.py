"""Device reads under a deadline: a camera read that hangs becomes a fault, never a silent stall.

A driver that blocks forever (a frame grabber waiting for a frame that never comes, a camera link
that stalls) must not stall SPG silently: the monitoring loop would stop heart-beating — the
permit drops through the watchdog — but nothing would be recorded, nor would SPG exit.  So every
grab runs in a worker thread and the caller waits for it at most ``deadline_s``; a grab that does
not return in time raises :class:`~spg.errors.DeviceFault` ("no frame within 1,000 ms: the camera
read hangs"), which the loop records as a frame fault before it ends cleanly.  The hung worker is
a daemon thread and is left behind; every later grab through the same rig fails at once.

The chair and the relay drivers have their own deadlines (``ack_timeout_s``, ``move_timeout_s``,
``timeout_ms`` in ``room.toml``).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from spg.devices.protocols import CameraRig, Frame
from spg.errors import DeviceFault, InputError

__all__ = ["DEFAULT_GRAB_DEADLINE_S", "DeadlineRig", "call_within"]

#: How long a grab may take before it is a fault, seconds (a frame comes every 8 to 40 ms).
DEFAULT_GRAB_DEADLINE_S = 1.0

_T = TypeVar("_T")


def _check(deadline_s: float) -> float:
    if not 0.0 < deadline_s <= 60.0:
        raise InputError(f"must be within (0, 60] s, got {deadline_s}", field="deadline_s")
    return float(deadline_s)


def call_within(what: str, deadline_s: float, call: Callable[[], _T]) -> _T:
    """Run ``call()`` in a daemon thread and wait at most ``deadline_s`` for its result.

    Raises
    ------
    DeviceFault
        ``call`` did not return in time (``what`` names the device).
    BaseException
        Whatever ``call`` raised.
    """
    limit = _check(deadline_s)
    box: queue.SimpleQueue[tuple[bool, Any]] = queue.SimpleQueue()

    def work() -> None:
        try:
            box.put((True, call()))
        except BaseException as exc:  # handed to the caller
            box.put((False, exc))

    threading.Thread(target=work, name=f"{what} read", daemon=True).start()
    try:
        ok, value = box.get(timeout=limit)
    except queue.Empty:
        raise DeviceFault(
            f"{what}: no answer within {limit * 1000:,.0f} ms: the read hangs"
        ) from None
    if ok:
        return value
    raise value


class DeadlineRig:
    """A camera rig whose every grab must return within ``deadline_s``.

    One worker thread does the grabs (a hand-over costs tens of microseconds, outside the
    processing time, which starts when the frames arrive).  Other attributes are the rig's.

    Parameters
    ----------
    rig : CameraRig
    deadline_s : float
        Seconds a grab may take (default :data:`DEFAULT_GRAB_DEADLINE_S`).
    """

    def __init__(self, rig: CameraRig, deadline_s: float = DEFAULT_GRAB_DEADLINE_S) -> None:
        self._rig = rig
        self.deadline_s = _check(deadline_s)
        self._requests: queue.SimpleQueue[bool] = queue.SimpleQueue()
        self._results: queue.SimpleQueue[tuple[bool, Any]] = queue.SimpleQueue()
        self._hung: str | None = None
        self._worker = threading.Thread(target=self._work, name="camera grab", daemon=True)
        self._worker.start()

    def _work(self) -> None:
        while self._requests.get():
            try:
                self._results.put((True, self._rig.grab()))
            except BaseException as exc:  # handed to the caller
                self._results.put((False, exc))

    def grab(self) -> tuple[Frame, ...]:
        """One frame per camera, or :class:`~spg.errors.DeviceFault` if the grab hangs."""
        if self._hung is not None:
            raise DeviceFault(f"camera rig: {self._hung}; it has not returned since")
        self._requests.put(True)
        try:
            ok, value = self._results.get(timeout=self.deadline_s)
        except queue.Empty:
            self._hung = f"no frame within {self.deadline_s * 1000:,.0f} ms: the camera read hangs"
            raise DeviceFault(f"camera rig: {self._hung}") from None
        if ok:
            return value
        raise value

    def stop(self) -> None:
        """Stop the worker; the rig stays open (its owner closes it)."""
        self._requests.put(False)

    def close(self) -> None:
        """Stop the worker and close the rig (a hung rig is left to the process's end)."""
        self.stop()
        if self._hung is None:
            self._rig.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._rig, name)
