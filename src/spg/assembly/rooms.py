"""Opening the configured treatment room for the workflow (``room.toml``, simulated by default).

Part of the composition root: the only place that chooses between the simulated room and the
real devices.

:func:`open_room` gives the room the command-line stages run against: the
:class:`~spg.sim.room.SimulatedRoom` when every device is simulated, else a
:class:`ConfiguredRoom` on the real chair, cameras and permit relay.  Both make a
:class:`~spg.workflow.context.WorkflowContext` with :meth:`context` and release their devices
with :meth:`close`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from spg.assembly.devices import open_chair, open_interlock
from spg.assembly.rig import open_rig
from spg.config import RoomConfig
from spg.config.room_model import room_for_config
from spg.devices.protocols import Interlock
from spg.errors import InputError
from spg.geometry.frames import RigidTransform
from spg.room.chair import ChairAxes, ChairGeometry, beam_from_patient
from spg.sim.room import ChairLink, SimulatedRoom
from spg.store import RecordStore, default_database, local_directory
from spg.workflow.context import (
    NoSetup,
    Survey,
    WorkflowContext,
    WorkflowSettings,
    configured_slots,
    settings_from_config,
)
from spg.workflow.locks import stage_locks, stale_note
from spg.workflow.monitoring.aids import MonitoringAids
from spg.workflow.monitoring.stage import room_frame_interval_s
from spg.workflow.qa.environment import QAEnvironment

__all__ = ["ConfiguredRoom", "OpenRoom", "OpenStage", "open_room", "open_stage"]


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

    def monitoring_aids(self) -> MonitoringAids:
        """What the room offers the monitoring stage beyond its devices."""
        ...

    def interlock(self) -> Interlock:
        """The beam permit (off)."""
        ...

    def qa_environment(self, defects: Sequence[str] = ()) -> QAEnvironment:
        """What the room offers its QA tests (docs/QA.md); ``defects`` only when simulated."""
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
        slots = configured_slots(self.config, nominal)
        zero = RigidTransform(
            source="patient", target="beam", matrix=beam_from_patient(ChairAxes(), ChairGeometry())
        )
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
            room_name=self.config.name,
            qa_required=True,
        )

    def monitoring_aids(self) -> MonitoringAids:
        """A real room offers monitoring only its frame interval (no truth, no patient motion)."""
        return MonitoringAids(frame_interval_s=room_frame_interval_s(self))

    def interlock(self) -> Interlock:
        """The configured permit relay behind the heartbeat interlock."""
        return open_interlock(self.config.interlock)

    def qa_environment(self, defects: Sequence[str] = ()) -> QAEnvironment:
        """The relay, the placed phantom and the real-time chair (:mod:`spg.assembly.qa`).

        Raises
        ------
        InputError
            When defects are asked for (they exist only in the simulated room).
        """
        if defects:
            raise InputError(
                "--sim-defect needs the simulated room; this room.toml names real devices",
                field="--sim-defect",
            )
        from spg.assembly.qa import configured_qa_environment

        return configured_qa_environment(self.config, room_frame_interval_s(self))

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


@dataclass(frozen=True)
class OpenStage:
    """An open room and the workflow context on it and the records (see :func:`open_stage`).

    ``notes`` are for the operator: a stale lock of a dead session taken over, runs an abnormal
    end had left open and are now closed, beam-off records brought in from the journal.
    """

    room: OpenRoom
    context: WorkflowContext
    notes: tuple[str, ...] = ()


@contextmanager
def open_stage(
    config: RoomConfig,
    *,
    db: str | Path | None = None,
    calibrations: Path | None = None,
    seed: int = 0,
    operator: str = "spg command line",
) -> Iterator[OpenStage]:
    """Lock the room, open it and the records, recover, and continue the recorded session.

    Before any device is opened the room (its records database) and its real chair and relay
    are locked for the length of the stage (:func:`~spg.workflow.locks.stage_locks`: a second
    session is refused, naming the holder).  Then the records are opened and what an abnormal
    end of an earlier session left open is closed (:meth:`~spg.store.RecordStore.recover`).

    Parameters
    ----------
    config : RoomConfig
    db : Path or str, optional
        The records database, a file or a ``postgresql://`` URL (default:
        :func:`~spg.store.default_database`).
    calibrations : Path, optional
        The stations' parameter files (default: ``spg-calibrations/`` beside an SQLite file,
        in the current directory for a server database).
    seed : int
        Seed of the simulated room.
    operator : str

    Raises
    ------
    DeviceFault
        A real device cannot be opened.
    SessionBusy
        Another live session holds the room, its chair or its relay.
    """
    database = db if db is not None else default_database()
    directory = (
        calibrations if calibrations is not None else local_directory(database, "spg-calibrations")
    )
    with stage_locks(config, database) as locks:
        notes = stale_note(locks)
        room = open_room(config, seed=seed)
        try:
            with RecordStore.open(database) as store:
                notes.extend(store.recover().notes)
                context = room.context(store, directory, operator=operator)
                yield OpenStage(room, context, tuple(notes))
        finally:
            room.close()
