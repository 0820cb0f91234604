"""Opening the configured treatment room for the workflow (``room.toml``, simulated by default).

Part of the composition root: the only place that chooses between the simulated room and the
real devices.

:func:`open_room` gives the room the command-line stages run against: the
:class:`~spg.sim.room.SimulatedRoom` when every camera is simulated (with the configured chair
and relay, real ones or simulators on their real transports), else a :class:`ConfiguredRoom`
on the real cameras, chair and permit relay, with the survey, rasters and lenses of
``room.toml`` (:mod:`spg.assembly.room_files`).  Both make a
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
from spg.assembly.rig import open_rig_and_simulator
from spg.assembly.room_files import configured_survey, lens_cameras, sensor_pixel
from spg.config import CameraKind, RoomConfig, SimChairConfig, SimInterlockConfig
from spg.config.room_model import room_for_config
from spg.devices.protocols import Interlock
from spg.errors import InputError
from spg.formats.sim_state import SIM_STATE_FILE, SimRoomState, read_sim_state, write_sim_state
from spg.geometry.pixel import PixelGeometry
from spg.room.chair import ChairGeometry, beam_from_patient
from spg.room.model import SceneContents
from spg.sim.cameras import SimulatedCameras
from spg.sim.room import ChairLink, SimulatedRoom
from spg.store import RecordStore, default_database, local_directory
from spg.workflow.context import (
    CameraSlot,
    NoSetup,
    SceneKind,
    WorkflowContext,
    WorkflowSettings,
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


class _SimulatedCamerasSetup:
    """The operator's set-up, and the scene of the simulated cameras among real ones."""

    def __init__(self, cameras: SimulatedCameras) -> None:
        self.cameras = cameras

    def prepare(self, scene: SceneKind) -> None:
        self.cameras.set_contents(
            {
                SceneKind.CALIBRATION: SceneContents.calibration(),
                SceneKind.SYSTEM_CHECK: SceneContents.system_check(),
                SceneKind.TREATMENT: SceneContents.treatment(),
            }[scene]
        )


class ConfiguredRoom:
    """A room with real cameras, as ``room.toml`` names them.

    The survey, each real camera's raster and lens come from the files ``room.toml`` names
    (:mod:`spg.assembly.room_files`); a stage that needs one the file leaves out is refused,
    naming the key.  Simulated cameras among the real ones render the room model, with the
    patient support where the configured chair reports it at each grab.
    """

    def __init__(self, config: RoomConfig) -> None:
        self.config = config
        self.room = room_for_config(config)
        self.survey = configured_survey(config, self.room)  # file errors before any device
        self.chair = open_chair(config.chair)
        geometry = ChairGeometry(
            has_roll_axis=isinstance(config.chair, SimChairConfig) and config.chair.roll_axis
        )
        try:
            self.rig, self._simulator = open_rig_and_simulator(
                config,
                patient_pose=lambda: beam_from_patient(self.chair.position(), geometry),
                contents=SceneContents.calibration(),
            )
        except BaseException:
            self.chair.close()
            raise

    def _slots(self) -> tuple[tuple[CameraSlot, ...], dict[int, object]]:
        nominal = self.room.nominal_cameras()
        pixels: dict[str, PixelGeometry] = {}
        for c in self.config.cameras:
            if c.kind is CameraKind.SIM:
                pixel = nominal[c.name].pixel
                assert pixel is not None
                pixels[c.name] = pixel
            else:
                pixels[c.name] = sensor_pixel(self.config, c)
        slots = tuple(
            CameraSlot(c.name, c.channel, c.station, pixels[c.name]) for c in self.config.cameras
        )
        predictions: dict[int, object] = {
            c.station: nominal[c.name] for c in self.config.cameras if c.kind is CameraKind.SIM
        }
        predictions.update(lens_cameras(self.config, self.room, pixels))
        return slots, predictions

    def context(
        self,
        store: RecordStore,
        calibration_dir: Path,
        *,
        settings: WorkflowSettings | None = None,
        operator: str = "operator",
    ) -> WorkflowContext:
        """A workflow context on the room's devices.

        Raises
        ------
        InputError
            A real camera without ``sensor``, or a lens file that cannot be read (naming the
            key).
        """
        slots, predictions = self._slots()
        simulator = self._simulator
        return WorkflowContext(
            cameras=slots,
            rig=self.rig,
            chair=self.chair,
            store=store,
            survey=self.survey,
            nominal=predictions,  # type: ignore[arg-type]
            calibration_dir=calibration_dir,
            settings=settings if settings is not None else settings_from_config(self.config),
            setup=NoSetup() if simulator is None else _SimulatedCamerasSetup(simulator),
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
    """The room ``config`` describes: simulated when all its cameras are.

    With simulated cameras the chair and the relay may still be real devices (or ``spg sim
    chair`` and ``spg sim interlock`` on their real transports): they are opened here and the
    simulated scene follows the chair's reported position.  A configured ``[survey]`` replaces
    the simulated room's own survey.

    Parameters
    ----------
    config : RoomConfig
    seed : int
        Seed of the simulated room (the same seed gives the same room in every invocation).
    link : ChairLink
        How the in-process simulated chair is reached.

    Raises
    ------
    DeviceFault
        A real device cannot be opened.
    InputError
        A file ``room.toml`` names cannot be read (naming the key).
    """
    if not config.simulated_scene:
        return ConfiguredRoom(config)
    survey = None
    if config.survey.control is not None or config.survey.chair is not None:
        survey = configured_survey(config, room_for_config(config))
    if config.simulated:
        return SimulatedRoom(config, seed=seed, link=link, survey=survey)
    interlock = None
    if not isinstance(config.interlock, SimInterlockConfig):
        relay = config.interlock
        interlock = lambda: open_interlock(relay)  # noqa: E731
    chair = None if isinstance(config.chair, SimChairConfig) else open_chair(config.chair)
    try:
        return SimulatedRoom(
            config, seed=seed, link=link, chair=chair, interlock=interlock, survey=survey
        )
    except BaseException:
        if chair is not None:
            chair.close()
        raise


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
                state_file = local_directory(database, SIM_STATE_FILE)
                if isinstance(room, SimulatedRoom):
                    notes.extend(_resume(room, store, state_file))
                try:
                    context = room.context(store, directory, operator=operator)
                    yield OpenStage(room, context, tuple(notes))
                finally:
                    if isinstance(room, SimulatedRoom):
                        _keep(room, store, state_file)
        finally:
            room.close()


def _audit_seq(store: RecordStore) -> int | None:
    head = store.audit_head()
    return None if head is None else head[0]


def _resume(room: SimulatedRoom, store: RecordStore, path: Path) -> list[str]:
    """Put the simulated chair back where the last command on these records left it.

    A new (empty) database, a database with fewer audit entries than when the state was
    written (another one), another seed or another room start afresh.
    """
    if not path.is_file():
        return []
    try:
        state: SimRoomState = read_sim_state(path)
    except InputError as exc:
        return [f"the simulated room starts afresh: {exc}"]
    seq = _audit_seq(store)
    if seq is None or state.audit_seq is None or state.audit_seq > seq:
        return []
    if not room.restore(state):
        return []
    axes = state.chair_axes
    return [
        f"the simulated chair resumes where the last command left it ({path}: x {axes.x_mm:.1f}, "
        f"y {axes.y_mm:.1f}, z {axes.z_mm:.1f} mm, rotation {axes.rotation_deg:.1f}, "
        f"backrest {axes.backrest_deg:.1f} deg)"
    ]


def _keep(room: SimulatedRoom, store: RecordStore, path: Path) -> None:
    """Write the simulated room's state for the next command (a moving chair: none)."""
    try:
        state = room.state(_audit_seq(store))
    except InputError:
        state = None
    try:
        if state is None:
            path.unlink(missing_ok=True)
        else:
            write_sim_state(path, state)
    except OSError:
        pass  # the state only spares the next command a move; the records are what count
