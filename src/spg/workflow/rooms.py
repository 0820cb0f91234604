"""Opening the configured treatment room for the workflow (``room.toml``, simulated by default).

:func:`open_room` gives the room the command-line stages run against: the
:class:`~spg.sim.room.SimulatedRoom` when every device is simulated, else a
:class:`ConfiguredRoom` on the real chair, cameras and permit relay.  Both make a
:class:`~spg.workflow.context.WorkflowContext` with :meth:`context` and release their devices
with :meth:`close`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

from spg.config import RoomConfig
from spg.devices.cameras import open_rig, room_for_config
from spg.devices.factory import open_chair, open_interlock
from spg.devices.protocols import Interlock
from spg.geometry.frames import RigidTransform
from spg.room.chair import ChairAxes, ChairGeometry, beam_from_patient
from spg.sim.room import ChairLink, SimulatedRoom
from spg.store import RecordStore
from spg.workflow.context import (
    CameraSlot,
    NoSetup,
    Survey,
    WorkflowContext,
    WorkflowSettings,
    settings_from_config,
)

__all__ = ["ConfiguredRoom", "OpenRoom", "open_room"]


class OpenRoom(Protocol):
    """What the command line needs of a room."""

    def context(
        self,
        store: RecordStore,
        calibration_dir: Path,
        *,
        settings: WorkflowSettings | None = None,
        operator: str = "operator",
    ) -> WorkflowContext:
        """A workflow context on the room."""
        ...

    def interlock(self) -> Interlock:
        """The beam permit (off)."""
        ...

    def close(self) -> None:
        """Release the devices."""
        ...


class ConfiguredRoom:
    """A room with real devices, as ``room.toml`` names them.

    The survey is the room model's: the control frame on its nominal mounts and the chair
    targets at the chair's nominal zero pose (``[chair]`` has no zero of its own for a real
    chair: its controller keeps it).
    """

    def __init__(self, config: RoomConfig) -> None:
        self.config = config
        self.room = room_for_config(config)
        self.rig = open_rig(config)
        try:
            self.chair = open_chair(config.chair)
        except BaseException:
            self.rig.close()
            raise

    def context(
        self,
        store: RecordStore,
        calibration_dir: Path,
        *,
        settings: WorkflowSettings | None = None,
        operator: str = "operator",
    ) -> WorkflowContext:
        """A workflow context on the room's devices."""
        nominal = self.room.nominal_cameras()
        slots = []
        for c in self.config.cameras:
            pixel = nominal[c.name].pixel
            assert pixel is not None
            slots.append(CameraSlot(c.name, c.channel, c.station, pixel))
        zero = RigidTransform("beam", "patient", beam_from_patient(ChairAxes(), ChairGeometry()))
        survey = Survey(
            control=self.room.control_frame.targets_beam(),
            chair_zero=self.room.chair_targets.transformed(zero),
        )
        return WorkflowContext(
            cameras=slots,
            rig=self.rig,
            chair=self.chair,
            store=store,
            survey=survey,
            nominal={c.station: nominal[c.name] for c in self.config.cameras},
            calibration_dir=calibration_dir,
            settings=settings if settings is not None else settings_from_config(self.config),
            setup=NoSetup(),
            operator=operator,
            room=self.config.name,
        )

    def interlock(self) -> Interlock:
        """The configured permit relay behind the heartbeat interlock."""
        return open_interlock(self.config.interlock)

    def close(self) -> None:
        """Release the chair and the cameras."""
        self.chair.close()
        self.rig.close()


def open_room(
    config: RoomConfig, *, seed: int = 0, link: ChairLink = ChairLink.IN_PROCESS
) -> OpenRoom:
    """The room ``config`` describes: simulated when all its devices are.

    Parameters
    ----------
    config : RoomConfig
    seed : int
        Seed of the simulated room (the same seed gives the same room in every invocation).
    link : ChairLink
        How the simulated chair is reached.

    Raises
    ------
    DeviceFault
        A real device cannot be opened.
    """
    if config.simulated:
        return SimulatedRoom(config, seed=seed, link=link)
    return ConfiguredRoom(config)
