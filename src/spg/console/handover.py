"""Handing a room's real devices to the console's monitoring process and taking them back
(docs/CONSOLE.md, "Real devices and the monitoring process").

A serial chair, a Modbus TCP or serial permit relay and a live camera cannot be shared between
two processes: two readers of one serial port steal each other's replies, and a relay driven
from two connections has two heartbeats.  A monitoring run of the console is a process of its
own (:mod:`spg.console.monitor_child`) that opens the room's devices itself from the validated
room configuration, with the composition root's :func:`~spg.assembly.rooms.open_room`, exactly
as ``spg monitor`` does.  So in a room whose devices are not all in-process simulators,
:class:`RoomHandover` closes every device of the console's room before the child starts
(:meth:`RoomHandover.release`) and opens the room again once the child has ended and its
devices are closed (:meth:`RoomHandover.reopen`), before any stage may grab again.

The console's objects keep their identity across the hand-over: the rig the stages grab from
(:class:`~spg.console.rig.ConsoleRig`) is rebound to the new room's rig, the chair that waits
for "Move chair" (:class:`~spg.console.service.ConfirmingChair`) to the new chair, the QA screen
to the new room's QA environment; the simulated scene's contents and the cameras' gain and
offset are carried over as they are at the run's end — a gain set during the run goes to the
process that holds the cameras and is kept for their return (:meth:`RoomHandover.keep_control`).
Should the room not open again (a chair switched off during the run), the event log says so and
every stage first tries again, refused until it succeeds (:meth:`RoomHandover.require`).  A
console that closes during a run does not open the room again (:meth:`RoomHandover.close`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol

from spg.assembly.rooms import OpenRoom, open_room
from spg.config import RoomConfig
from spg.console.qa import ConsoleQA
from spg.console.rig import ConsoleRig
from spg.console.service import ConsoleStages
from spg.devices.protocols import AdjustableCameras, CameraControl
from spg.devices.rig import no_control
from spg.errors import DeviceFault, SPGError
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.context import WorkflowContext

__all__ = ["RoomHandover"]


class _Console(Protocol):
    """What the hand-over rebinds of :class:`~spg.console.server.ConsoleServer`."""

    config: RoomConfig
    settings: Any  # ConsoleSettings: its seed and calibration_dir
    store: RecordStore
    room: OpenRoom
    sim: SimulatedRoom | None
    rig: ConsoleRig
    ctx: WorkflowContext
    stages: ConsoleStages
    qa: ConsoleQA


class RoomHandover:
    """The console's room, closed while a monitoring process owns its devices (module notes).

    Parameters
    ----------
    server : ConsoleServer
        Its ``room``, ``sim``, ``rig``, ``ctx``, ``stages`` and ``qa`` are rebound on reopening.
    """

    def __init__(self, server: _Console) -> None:
        self.server = server
        self.closed = False
        self._lock = threading.Lock()

    @property
    def released(self) -> bool:
        """Whether the room is closed for a monitoring process: the console's rig is handed
        over (:attr:`~spg.console.rig.ConsoleRig.handed_over`), the one record of it.
        """
        return self.server.rig.handed_over

    @property
    def needed(self) -> bool:
        """Whether the room has a device of its own (not an in-process simulator): a real or
        separately simulated chair or relay, or a camera that is not simulated.
        """
        return not self.server.config.simulated

    def release(self) -> None:
        """Close the console's room (every device) so that the monitoring process can open it.

        The cameras' gain and offset are kept by the rig (:meth:`~spg.console.rig.ConsoleRig.
        hand_over`); what the operator changes while the run lasts — a control set in the
        monitoring process (:meth:`keep_control`), the simulated scene's contents, the
        occluders — is kept on the console's objects and is the reopened room's too.

        Raises
        ------
        DeviceFault
            The console is closing (:meth:`close`): no run is handed its devices.
        """
        s = self.server
        with self._lock:
            if self.closed:
                raise DeviceFault("the console is closing: no monitoring run can start")
            if self.released:
                return
            s.rig.hand_over(s.ctx.camera_names)
            s.room.close()

    def reopen(self) -> None:
        """Open the room again and rebind the console to it (after the monitoring process ended);
        nothing once the console is closing (:meth:`close`).

        Raises
        ------
        DeviceFault
            A device cannot be opened (the room stays released, with everything kept;
            :meth:`require` tries again).
        """
        s = self.server
        with self._lock:
            if not self.released or self.closed:
                return
            # Read now, not at the release: changed during the run, they are kept too.
            controls = s.rig.kept_controls()
            contents = s.sim.cameras.contents if s.sim is not None else None
            room: OpenRoom = open_room(s.config, seed=s.settings.seed)
            try:
                fresh = room.context(s.store, s.settings.calibration_dir, operator=s.ctx.operator)
                sim = room if isinstance(room, SimulatedRoom) else None
                if sim is not None and contents is not None:
                    sim.cameras.set_contents(contents)
                # Set on the new rig before the console's is rebound to it: a camera that
                # refuses leaves the console as it was (released, the values still kept).
                for camera, values in controls.items():
                    for name, value in values.items():
                        if not isinstance(fresh.rig, AdjustableCameras):
                            raise no_control(camera, name)
                        fresh.rig.set_control(camera, name, value)
            except BaseException:
                room.close()
                raise
            s.ctx.setup = fresh.setup
            s.stages.chair.inner = fresh.chair
            s.qa.chair = fresh.chair
            s.qa.environment = room.qa_environment
            s.room, s.sim = room, sim
            s.rig.rebind(fresh.rig)  # last: the room counts as released until it is all bound

    def keep_control(
        self, camera: str, name: str, value: float, send: Callable[[], bool]
    ) -> CameraControl:
        """Set a camera's control while a monitoring process holds the cameras: checked here,
        set there by ``send`` (False: no run holds them any more) and kept for the reopened
        room — or, should the room be back by then, set on it directly.

        Raises
        ------
        InputError
            No such control, or a value out of its range.
        SPGError
            The monitoring process refused it (its message).
        DeviceFault
            The room's devices cannot be opened again (the run has ended meanwhile).
        """
        rig = self.server.rig
        if not rig.handed_over:  # the run ended since the caller looked: set here
            self.require()
            return rig.set_control(camera, name, value)
        rig.check_control(camera, name, value)
        sent = send()
        with self._lock:
            if sent and rig.handed_over:
                return rig.keep_control(camera, name, value)
        self.require()  # the run ended meanwhile: the devices are (or come) back here
        return rig.set_control(camera, name, value)

    def close(self) -> None:
        """The console is closing: a room handed to a monitoring process is not opened again
        (the console closes the room it holds itself); waits for a reopening in progress.
        """
        with self._lock:
            self.closed = True

    def require(self) -> None:
        """Make sure the console holds its devices (a stage is about to use them).

        Raises
        ------
        DeviceFault
            The room cannot be opened again, naming why.
        """
        if not self.released:
            return
        if self.closed:
            raise DeviceFault("the console is closing: the room's devices stay closed")
        try:
            self.reopen()
        except SPGError as exc:
            raise DeviceFault(
                "the room's devices, handed to the last monitoring process, cannot be opened "
                f"again: {exc}"
            ) from exc
