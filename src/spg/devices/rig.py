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

import math
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

from spg.devices.frame_guard import FrameGuard, GuardSettings
from spg.devices.protocols import AdjustableCameras, CameraControl, Frame
from spg.errors import DeviceFault, InputError

__all__ = ["CombinedSource", "FrameSource", "GuardedRig", "checked_setting", "no_control"]


def no_control(camera: str, name: str) -> InputError:
    """The error for a control that camera ``camera`` does not have."""
    return InputError(f"camera {camera} has no {name} control", field="name")


def checked_setting(camera: str, control: CameraControl, value: float) -> float:
    """``value`` for ``control`` of ``camera`` if finite and within the control's range.

    Raises
    ------
    InputError
        Naming the camera, the control and its range.
    """
    v = float(value)
    lo, hi = control.minimum, control.maximum
    if not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
        span = f" ({lo:g} to {hi:g} {control.unit})" if lo is not None and hi is not None else ""
        raise InputError(
            f"camera {camera}: {control.name} {value} is out of range{span}", field=control.name
        )
    return v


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

    def controls(self, camera: str) -> tuple[CameraControl, ...]:
        """The source's gain/offset of ``camera`` (:class:`~spg.devices.protocols.
        AdjustableCameras`); empty when the source has none.
        """
        source = self.source
        return source.controls(camera) if isinstance(source, AdjustableCameras) else ()

    def set_control(self, camera: str, name: str, value: float) -> CameraControl:
        """Set the source's control ``name`` of ``camera`` (InputError where it has none)."""
        source = self.source
        if not isinstance(source, AdjustableCameras):
            raise no_control(camera, name)
        return source.set_control(camera, name, value)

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

    def _source_of(self, camera: str) -> FrameSource:
        for s in self._sources:
            if camera in s.cameras:
                return s
        raise InputError(f"no camera {camera!r}; cameras: {', '.join(self._order)}")

    def controls(self, camera: str) -> tuple[CameraControl, ...]:
        """The gain/offset of ``camera`` in the source that has it (empty: none)."""
        source = self._source_of(camera)
        return source.controls(camera) if isinstance(source, AdjustableCameras) else ()

    def set_control(self, camera: str, name: str, value: float) -> CameraControl:
        """Set control ``name`` of ``camera`` in the source that has it."""
        source = self._source_of(camera)
        if not isinstance(source, AdjustableCameras):
            raise no_control(camera, name)
        return source.set_control(camera, name, value)

    def read(self) -> tuple[Frame, ...]:
        """One read of every source, reordered (a source's missing frame stays missing)."""
        by_name = {f.camera: f for s in self._sources for f in s.read()}
        return tuple(by_name[n] for n in self._order if n in by_name)

    def close(self) -> None:
        """Close every source."""
        for s in self._sources:
            s.close()
