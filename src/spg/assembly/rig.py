"""Open the camera rig a :class:`~spg.config.RoomConfig` describes, behind the frame guard.

Part of the composition root: it picks the simulated cameras (:mod:`spg.sim.cameras`), video
files and image sequences, or live OpenCV cameras for each configured camera, and wraps them in
one :class:`~spg.devices.rig.GuardedRig`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from spg.config import CameraKind, RoomConfig
from spg.config.room_model import room_for_config
from spg.devices.frame_guard import GuardSettings
from spg.devices.opencv_camera import VideoCaptureSource, VideoFileSource
from spg.devices.recording import ImageSequenceSource
from spg.devices.rig import CombinedSource, FrameSource, GuardedRig
from spg.errors import InputError
from spg.room.model import SceneContents
from spg.sim.cameras import SimulatedCameras
from spg.sim.patient_motion import PatientMotionModel

__all__ = ["open_rig", "open_rig_and_simulator"]

_VIDEO_SUFFIXES = frozenset({".avi", ".mp4", ".mkv", ".mov", ".m4v", ".mpg", ".mpeg", ".webm"})


def _expand(paths: Sequence[Path], source: str, name: str) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        if any(ch in str(p) for ch in "*?["):
            matches = sorted(p.parent.glob(p.name))
            if not matches:
                raise InputError(f"no file matches {p}", source=source, field=f"{name}.paths")
            out.extend(matches)
        else:
            out.append(p)
    return out


def open_rig(
    config: RoomConfig,
    *,
    patient_pose: Callable[[], Any] | None = None,
    clock: Callable[[], float] | None = None,
    guard: GuardSettings | None = None,
    contents: SceneContents | None = None,
    motion: PatientMotionModel | None = None,
    seed: int = 0,
) -> GuardedRig:
    """Open the rig (see :func:`open_rig_and_simulator`, which also returns the simulator)."""
    rig, _ = open_rig_and_simulator(
        config,
        patient_pose=patient_pose,
        clock=clock,
        guard=guard,
        contents=contents,
        motion=motion,
        seed=seed,
    )
    return rig


def open_rig_and_simulator(
    config: RoomConfig,
    *,
    patient_pose: Callable[[], Any] | None = None,
    clock: Callable[[], float] | None = None,
    guard: GuardSettings | None = None,
    contents: SceneContents | None = None,
    motion: PatientMotionModel | None = None,
    seed: int = 0,
) -> tuple[GuardedRig, SimulatedCameras | None]:
    """Open the camera rig a room configuration describes, behind the frame guard.

    ``kind = "sim"`` cameras render the room (:class:`~spg.sim.cameras.SimulatedCameras`,
    one simulator for all of them, with each camera's ``seed``); ``"files"`` cameras replay one
    video file or a list of image files (glob patterns expanded, sorted); ``"opencv"`` cameras
    open a device index or URL through ``VideoCapture``.

    Parameters
    ----------
    config : RoomConfig
    patient_pose : callable, optional
        The chair's ``beam_from_patient`` for the simulated cameras (the simulated chair's true
        pose); identity by default.
    clock : callable, optional
        Monotonic seconds for simulated (paced) and live cameras; virtual time for the
        simulator when omitted.
    guard : GuardSettings, optional
        Default: the simulator's frame interval, or a 20 ms sync tolerance for live cameras.
    contents : SceneContents, optional
        What the simulated room holds at first.
    motion : PatientMotionModel, optional
        Patient motion for the simulated cameras.
    seed : int
        Base seed of the simulator.

    Returns
    -------
    GuardedRig
    SimulatedCameras or None
        The simulator of the ``kind = "sim"`` cameras (to set its scene), if any.

    Raises
    ------
    InputError
        For a bad configuration (unknown station, missing file).
    DeviceFault
        When a camera cannot be opened.
    """
    room = room_for_config(config)
    simulator: SimulatedCameras | None = None
    kinds = {c.kind for c in config.cameras}
    sources: list[FrameSource] = []
    sim = [c for c in config.cameras if c.kind is CameraKind.SIM]
    interval: float | None = None
    try:
        if sim:
            sim_room = room
            if len(sim) != len(config.cameras):
                keep = tuple(c.station for c in sim)
                sim_room = replace(
                    room,
                    layout=room.layout.with_cameras(keep, None, tuple(c.name for c in sim)),
                )
            simulator = SimulatedCameras(
                sim_room,
                seed=seed,
                camera_seeds={c.name: c.seed for c in sim},
                patient_pose=patient_pose,
                contents=contents,
                motion=motion,
                clock=clock,
            )
            interval = simulator.frame_interval_s
            sources.append(simulator)
        files = [c for c in config.cameras if c.kind is CameraKind.FILES]
        videos = [
            c for c in files if len(c.paths) == 1 and c.paths[0].suffix.lower() in _VIDEO_SUFFIXES
        ]
        images = [c for c in files if c not in videos]
        if videos:
            sources.append(VideoFileSource([(c.name, c.paths[0]) for c in videos]))
        if images:
            sources.append(
                ImageSequenceSource(
                    [(c.name, _expand(c.paths, config.source, c.name)) for c in images]
                )
            )
        live = [c for c in config.cameras if c.kind is CameraKind.OPENCV]
        if live:
            devices: list[tuple[str, int | str]] = []
            for c in live:
                device: int | str | None = c.index if c.index is not None else c.url
                if device is None:
                    raise InputError("needs an index or a url", source=config.source, field=c.name)
                devices.append((c.name, device))
            sources.append(VideoCaptureSource(devices, clock=clock))
    except BaseException:
        for opened in sources:
            opened.close()
        raise
    source: FrameSource = (
        sources[0] if len(sources) == 1 else CombinedSource(sources, room.camera_names)
    )
    if guard is None:
        if kinds == {CameraKind.SIM}:
            guard = GuardSettings(frame_interval_s=interval)
        elif CameraKind.OPENCV in kinds:
            guard = GuardSettings(sync_tolerance_s=0.02)
        else:
            guard = GuardSettings()
    return GuardedRig(source, guard, clock), simulator
