"""Camera rigs: a frame source behind the frame guard; the ``CameraRig`` of the protocols.

A rig is a *frame source* (reads one raw frame per camera) wrapped in a :class:`GuardedRig`,
which passes every grab through :class:`~spg.devices.frame_guard.FrameGuard` so that dropped,
duplicated, frozen, late or out-of-sync frames raise :class:`~spg.errors.DeviceFault` instead of
reaching the workflow.  Frame sources: recordings and image sequences
(:mod:`spg.devices.recording`), video files and live cameras (:mod:`spg.devices.opencv_camera`),
the simulated cameras (:mod:`spg.sim.cameras`), and :class:`CombinedSource` over several.
:func:`spg.assembly.rig.open_rig` builds the rig a configuration asks for.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

from spg.devices.frame_guard import FrameGuard, GuardSettings
from spg.devices.protocols import Frame
from spg.errors import DeviceFault, InputError

__all__ = ["CombinedSource", "FrameSource", "GuardedRig"]


@runtime_checkable
class FrameSource(Protocol):
    """Where raw frames come from: one frame per camera per :meth:`read`, unchecked."""

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        ...

    def read(self) -> tuple[Frame, ...]:
        """One raw frame per camera (raise :class:`~spg.errors.DeviceFault` when one fails)."""
        ...

    def close(self) -> None:
        """Release the devices or files."""
        ...


class GuardedRig:
    """A :class:`~spg.devices.protocols.CameraRig`: a frame source behind a frame guard.

    Parameters
    ----------
    source : FrameSource
    settings : GuardSettings, optional
        The guard's limits.
    clock : callable, optional
        The rig's clock, for the age check (``settings.max_age_s``).
    """

    def __init__(
        self,
        source: FrameSource,
        settings: GuardSettings | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.source = source
        self.guard = FrameGuard(source.cameras, settings, clock)
        self._closed = False

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self.source.cameras

    def grab(self) -> tuple[Frame, ...]:
        """One checked frame per camera; faults raise :class:`FrameFaultError`."""
        if self._closed:
            raise DeviceFault("the camera rig is closed")
        return self.guard.validate(self.source.read())

    def close(self) -> None:
        """Release the source (idempotent)."""
        if not self._closed:
            self._closed = True
            self.source.close()

    def __enter__(self) -> GuardedRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CombinedSource:
    """Several frame sources read as one rig, frames in a given camera order.

    Parameters
    ----------
    sources : sequence of FrameSource
        Their cameras together must be exactly ``order``.
    order : sequence of str
        Camera order of the grabs.
    """

    def __init__(self, sources: Sequence[FrameSource], order: Sequence[str]) -> None:
        names = [n for s in sources for n in s.cameras]
        if sorted(names) != sorted(order) or len(set(names)) != len(names):
            raise InputError(
                f"the sources' cameras {names} do not match the rig's {list(order)}",
                field="cameras",
            )
        self._sources = tuple(sources)
        self._order = tuple(order)

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names in grab order."""
        return self._order

    def read(self) -> tuple[Frame, ...]:
        """One read of every source, reordered (a source's missing frame stays missing)."""
        by_name = {f.camera: f for s in self._sources for f in s.read()}
        return tuple(by_name[n] for n in self._order if n in by_name)

    def close(self) -> None:
        """Close every source."""
        for s in self._sources:
            s.close()
