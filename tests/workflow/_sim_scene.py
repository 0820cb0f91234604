"""The simulated NAC room at the end of positioning, ready to monitor: the one set-up that the
simulated-monitoring tests and the fault bench share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from spg.geometry.dlt import DLTCamera
from spg.geometry.frames import RigidTransform
from spg.imaging.threshold import suggest_threshold
from spg.room.elements import CameraModel
from spg.room.model import standard_room
from spg.room.presets import LayoutName, layout
from spg.sim.cameras import simulated_rig
from spg.workflow.monitoring.run import MonitoringReference


@dataclass(frozen=True, eq=False)
class PositionedScene:
    """What monitoring needs, as positioning would leave it (patient at the identity pose)."""

    room: Any
    rig: Any
    cameras: list[DLTCamera]
    pose: RigidTransform
    reference: MonitoringReference
    thresholds: list[int]

    @property
    def sim(self) -> Any:
        """The rig's simulated cameras."""
        return self.rig.source


def positioned_scene(model: CameraModel, seed: int) -> PositionedScene:
    """The NAC layout with ``model`` cameras and the given seed, after one grab: thresholds and
    visibility as positioning had them."""
    room = standard_room(room_layout=layout(LayoutName.NAC, model))
    rig = simulated_rig(room, seed=seed)
    sim = rig.source
    cameras = [DLTCamera.from_camera(sim.true_cameras[n]) for n in sim.cameras]
    pose = room.beam_from_scan(RigidTransform.identity(source="patient", target="beam"))
    head = room.head
    first = sim.read()
    grab = sim.last
    assert grab is not None
    ids = head.reference.ids
    seen = np.array([[i in grab.renders[n].ids for i in ids] for n in sim.cameras])
    reference = MonitoringReference(
        ids,
        pose.apply(head.reference.points),
        pose.apply(head.tumour[None])[0],
        pose.apply(head.entries["E1"][None])[0],
        head.reference.diameters_mm,
        seen=seen,
        neighbours_beam_mm=room.chair_targets.transformed(grab.beam_from_patient).points,
    )
    thresholds = [suggest_threshold(f.image).threshold for f in first]
    return PositionedScene(room, rig, cameras, pose, reference, thresholds)
