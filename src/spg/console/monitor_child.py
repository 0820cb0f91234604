"""The console's monitoring run, rebuilt in its own process (docs/CONSOLE.md, "Monitoring in its
own process"; the plumbing is :mod:`spg.workflow.monitoring.process`).

:class:`RunSpec` is everything the child needs, all picklable: the room configuration and seed,
the database URL and calibration folder, the session and the positioning result the console's
stages left, the monitoring settings (with ``room.toml``'s ``[monitoring]`` real-time settings)
and the simulated scene as the console left it — the chair where positioning left it
(:class:`~spg.formats.sim_state.SimRoomState`), the scene's contents, occluders and the cameras'
gain and offset.  :func:`build_run` opens the room from it in the child: its own cameras (with
the console's fault injector, :class:`~spg.console.rig.ConsoleRig`), its own permit relay and
its own record-store connection.

While the run lasts the simulation panel's actions reach the child's scene as commands
(:func:`build_run`'s ``command``): ``motion`` (a :class:`~spg.sim.patient_motion.
PatientMotionModel`), ``contents``, ``occluders``, ``fault``, ``clear_faults`` and ``control``
(a camera's gain or offset, set in the live view).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spg.assembly.rooms import open_room
from spg.config import RoomConfig
from spg.console.rig import ConsoleRig, Occluder
from spg.errors import InputError
from spg.formats.sim_state import SimRoomState
from spg.sim.cameras import SceneContents
from spg.sim.patient_motion import PatientMotionModel
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.monitoring.process import ChildRun
from spg.workflow.monitoring.publish import FramePublisher
from spg.workflow.monitoring.run import MonitoringSettings, MonitoringSummary
from spg.workflow.monitoring.stage import monitor_positioned
from spg.workflow.monitoring.types import Publisher
from spg.workflow.positioning import PositioningResult
from spg.workflow.session import Session

__all__ = ["PRELOAD", "RunSpec", "build_run"]

#: What the forkserver imports once for every monitoring process.
PRELOAD = ("spg.console.monitor_child",)


@dataclass(frozen=True)
class RunSpec:
    """What the monitoring process rebuilds the console's run from (see the module notes)."""

    config: RoomConfig
    seed: int
    database: str
    calibration_dir: Path
    operator: str
    session: Session
    positioned: PositioningResult
    settings: MonitoringSettings
    permit_reason: str
    thresholds: dict[str, int] = field(default_factory=dict)
    chair: SimRoomState | None = None
    contents: SceneContents | None = None
    motion: PatientMotionModel | None = None
    occluders: tuple[Occluder, ...] = ()
    controls: dict[str, dict[str, float]] = field(default_factory=dict)


def build_run(spec: RunSpec) -> ChildRun:
    """Open the simulated room of ``spec`` in this process and set its scene as the console left
    it (runs in the monitoring process).

    Raises
    ------
    InputError
        For a room whose devices are not all simulated (they stay with the console's process).
    """
    if not spec.config.simulated:
        raise InputError(
            "monitoring from the console in its own process is built for the simulated room; "
            "handing real cameras, chair or relay over to the monitoring process is not built "
            "yet: monitor this room with spg monitor",
            source=spec.config.source,
        )
    room = open_room(spec.config, seed=spec.seed)
    assert isinstance(room, SimulatedRoom)
    try:
        if spec.chair is not None:
            room.restore(spec.chair)
        store = RecordStore.open(spec.database)
    except BaseException:
        room.close()
        raise
    try:
        ctx = room.context(store, spec.calibration_dir, operator=spec.operator)
        ctx.session = spec.session
        ctx.thresholds.update(spec.thresholds)
        rig = ConsoleRig(ctx.rig, simulated=True)
        ctx.rig = rig
        rig.occluders = tuple(spec.occluders)
        if spec.contents is not None:
            room.cameras.set_contents(spec.contents)
        for camera, values in spec.controls.items():
            for name, value in values.items():
                rig.set_control(camera, name, value)
        room.cameras.set_motion(spec.motion)
        # One grab before the loop: the first render of a fresh process builds the scene's
        # caches and takes longer than the loop's grab deadline.
        rig.grab()
        interlock = room.interlock()
    except BaseException:
        room.close()
        store.close()
        raise

    def latest() -> Any:
        g = rig.latest
        return None if g is None else (g.frames, g.arrived_s)

    def command(name: str, args: dict[str, Any]) -> str:
        if name == "motion":
            room.cameras.set_motion(args["motion"])
        elif name == "contents":
            room.cameras.set_contents(args["contents"])
        elif name == "occluders":
            rig.occluders = tuple(args["occluders"])
        elif name == "fault":
            rig.inject(args["kind"], args["camera"], int(args["grabs"]))
        elif name == "control":
            rig.set_control(args["camera"], args["name"], float(args["value"]))
        elif name == "clear_faults":
            rig.clear_faults()
        else:
            raise InputError(f"the monitoring process has no command {name!r}")
        return name

    def close() -> None:
        try:
            room.cameras.set_motion(None)
            room.close()
        finally:
            store.close()

    def run(
        stop: Callable[[], bool], publish: Publisher, publisher: FramePublisher | None
    ) -> tuple[MonitoringSummary, Session]:
        summary = monitor_positioned(
            ctx,
            spec.positioned,
            interlock,
            settings=spec.settings,
            permit_reason=spec.permit_reason,
            stop=stop,
            publish=publish,
            publisher=publisher,
        )
        return summary, ctx.session

    return ChildRun(
        interlock=interlock,
        run=run,
        latest=latest,
        command=command,
        close=close,
    )
