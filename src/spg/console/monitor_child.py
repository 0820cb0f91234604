"""The console's monitoring run, rebuilt in its own process (docs/CONSOLE.md, "Monitoring in its
own process"; the plumbing is :mod:`spg.workflow.monitoring.process`).

:class:`RunSpec` is everything the child needs, all picklable: the room configuration and seed,
the database URL and calibration folder, the session and the positioning result the console's
stages left, the monitoring settings (with ``room.toml``'s ``[monitoring]`` real-time settings)
and the simulated scene as the console left it — the chair where positioning left it
(:class:`~spg.formats.sim_state.SimRoomState`), the scene's contents, occluders and the cameras'
gain and offset.  :func:`build_run` opens the room from it in the child: its own cameras (with
the console's fault injector, :class:`~spg.console.rig.ConsoleRig`), its own chair and permit
relay — real ones too, which the console has released (:mod:`spg.console.handover`) — and its
own record-store connection.

While the run lasts the simulation panel's actions reach the child's scene as commands
(:func:`build_run`'s ``command``): ``motion`` (a :class:`~spg.sim.patient_motion.
PatientMotionModel`), ``contents``, ``occluders``, ``fault``, ``clear_faults`` and ``control``
(a camera's gain or offset, set in the live view).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spg.assembly.rooms import open_room
from spg.config import RoomConfig
from spg.config.monitoring import MonitoringConfig
from spg.console.rig import ConsoleRig, Occluder
from spg.errors import InputError
from spg.formats.sim_state import SimRoomState
from spg.geometry.validate import FloatArray
from spg.sim.cameras import SceneContents
from spg.sim.patient_motion import PatientMotionModel
from spg.sim.room import SimulatedRoom
from spg.store import RecordStore
from spg.workflow.monitoring.process import ChildRun
from spg.workflow.monitoring.publish import FramePublisher
from spg.workflow.monitoring.run import MonitoringSettings, MonitoringSummary, RealtimeSettings
from spg.workflow.monitoring.stage import monitor_positioned
from spg.workflow.monitoring.types import Publisher, TruthSource
from spg.workflow.positioning import PositioningResult
from spg.workflow.session import Session

__all__ = ["PRELOAD", "RunSpec", "build_run", "loop_realtime"]

#: What the forkserver imports once for every monitoring process.
PRELOAD = ("spg.console.monitor_child",)


def loop_realtime(config: MonitoringConfig) -> RealtimeSettings:
    """The loop's real-time settings in the console's monitoring process: ``room.toml``'s
    ``[monitoring]``, and, where it names no CPUs, the last CPU of the console's (of two or more)
    for the loop once its real-time policy (``fifo``, ``rr``) is granted
    (:attr:`~spg.devices.scheduling.SchedulingRequest.realtime_cpus`).

    The console shares its machine with the web server and the browsers.  Pinned, the loop keeps
    its CPU and its caches; the simulated cameras render on the same CPU at the ordinary policy
    while the loop waits for the frame (:meth:`~spg.sim.cameras.SimulatedCameras.
    render_at_ordinary_priority`), and the live view's work keeps off it
    (:mod:`spg.workflow.monitoring.process`), so the rest of the machine's work goes to the other
    CPUs (docs/CONSOLE.md, "The loop on a CPU of its own").  A loop refused real time is not
    pinned: at an ordinary priority it must stay free to move off a busy CPU.  ``spg monitor``
    and ``spg demo`` take ``[monitoring]`` as it is.
    """
    settings = RealtimeSettings.from_config(config)
    request = settings.scheduling
    if request is None or config.cpus or config.scheduling not in ("fifo", "rr"):
        return settings
    try:
        mine = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not offered here: as the room says
        return settings
    if len(mine) < 2:
        return settings
    return dataclasses.replace(
        settings, scheduling=dataclasses.replace(request, realtime_cpus=(mine[-1],))
    )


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
    """Open the room of ``spec`` in this process and set its scene as the console left it
    (runs in the monitoring process).

    The room is opened from the validated configuration by the composition root
    (:func:`~spg.assembly.rooms.open_room`), real devices included: in a room with devices of
    its own the console has closed them before this process started
    (:class:`~spg.console.handover.RoomHandover`).  The run is ``spg monitor``'s: the room's
    monitoring aids (the simulated room's truth and target diameters) go to the same
    :func:`~spg.workflow.monitoring.stage.monitor_positioned`.

    Raises
    ------
    DeviceFault
        A device of the room cannot be opened.
    """
    room = open_room(spec.config, seed=spec.seed)
    sim = room if isinstance(room, SimulatedRoom) else None
    try:
        if sim is not None and spec.chair is not None:
            sim.restore(spec.chair)
        store = RecordStore.open(spec.database)
    except BaseException:
        room.close()
        raise
    try:
        ctx = room.context(store, spec.calibration_dir, operator=spec.operator)
        ctx.session = spec.session
        ctx.thresholds.update(spec.thresholds)
        rig = ConsoleRig(ctx.rig, simulated=sim is not None)
        ctx.rig = rig
        rig.occluders = tuple(spec.occluders)
        if sim is not None:
            # The render at the ordinary policy, on the loop's CPU while the loop waits for the
            # frame (docs/CONSOLE.md, "The loop on a CPU of its own").
            sim.cameras.render_at_ordinary_priority()
            if spec.contents is not None:
                sim.cameras.set_contents(spec.contents)
            sim.cameras.set_motion(spec.motion)
        for camera, values in spec.controls.items():
            for name, value in values.items():
                rig.set_control(camera, name, value)
        aids = room.monitoring_aids()
        positioned = spec.positioned
        truth: TruthSource | None = None
        diameters: FloatArray | float = 8.0
        if aids.truth is not None:
            truth = aids.truth.monitoring_truth(positioned.reference_ids, positioned.entry_id)
            diameters = aids.truth.target_diameters_mm(positioned.reference_ids)
        # One grab before the loop: the first render of a fresh process builds the scene's
        # caches and takes longer than the loop's grab deadline.
        rig.grab()
        interlock = room.interlock()
    except BaseException:
        room.close()
        store.close()
        raise

    def scene() -> SimulatedRoom:
        if sim is None:
            raise InputError("the simulation panel exists only in the simulated room")
        return sim

    def latest() -> Any:
        g = rig.latest
        return None if g is None else (g.frames, g.arrived_s)

    def command(name: str, args: dict[str, Any]) -> str:
        if name == "motion":
            scene().cameras.set_motion(args["motion"])
        elif name == "contents":
            scene().cameras.set_contents(args["contents"])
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
            if sim is not None:
                sim.cameras.set_motion(None)
            room.close()
        finally:
            store.close()

    def run(
        stop: Callable[[], bool], publish: Publisher, publisher: FramePublisher | None
    ) -> tuple[MonitoringSummary, Session]:
        summary = monitor_positioned(
            ctx,
            positioned,
            interlock,
            settings=spec.settings,
            permit_reason=spec.permit_reason,
            stop=stop,
            truth=truth,
            diameters_mm=diameters,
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
